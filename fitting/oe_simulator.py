"""ŷ(θ, x0) of a grey-box model over a record, for the output-error fit and its validation: the model simulated by
``mapaccum`` — open loop (u = the measured input), or in closed loop with the known controller (an RS controller
S u = T r − R y for SISO, or a state-space controller e ↦ u for MIMO), driven by the excitation. A(θ), B(θ), C(θ),
D(θ) are the model's sampled matrices (exact ZOH, first order, or discrete), formed once per iterate outside the
recursion; feedthrough D ≠ 0 is accepted (with d = 0 in closed loop the algebraic loop is solved exactly,
(S0 + R0 D) u = …). Numeric simulation runs the step natively compiled, chunk by chunk.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import ChunkRunners, compiled
from greybox.errors import InputError
from greybox.limits import MAX_RECORD, check_cap
from greybox.polynomials import as_poly
from greybox.statespace import ParametricStateSpace

__all__ = ["LoopSimulator", "SIMULATION_CHUNK"]

SIMULATION_CHUNK = 8192  # samples per compiled call of a numeric simulation


class LoopSimulator:
    """ŷ(θ, x0) of a grey-box model over a record, as a CasADi graph (``mapaccum`` over the samples).

    Parameters
    ----------
    model : ParametricStateSpace
        The model (feedthrough allowed).
    controller : None, tuple (R, S) or tuple (A_c, B_c, C_c, D_c)
        None for open loop (w = u), an RS controller (SISO), or a state-space controller e ↦ u.
    excitation : {"input", "reference"}
        Where w enters in closed loop: added to u (S u = S r − R y) or at the reference (S u = R (r − y)).
    samples : int
        N.

    Raises
    ------
    InputError
        When the controller does not fit the model, or open loop is asked with excitation at the reference.
    """

    def __init__(self, model: ParametricStateSpace, controller: tuple | None, excitation: str, samples: int):
        if excitation not in ("input", "reference"):
            raise InputError(f"excitation must be 'input' or 'reference', got {excitation!r}")
        check_cap(samples, MAX_RECORD, "record length")
        self.model, self.excitation, self.N = model, excitation, int(samples)
        n, m, p, d = model.n_states, model.n_inputs, model.n_outputs, model.delay
        self.n, self.m, self.p, self.d = n, m, p, d
        self.kind = "open" if controller is None else ("rs" if len(controller) == 2 else "ss")
        if self.kind == "open" and excitation != "input":
            raise InputError("open loop (no controller) needs the excitation at the input: the record's u")
        if self.kind == "rs":
            if not model.is_siso:
                raise InputError("an RS controller (R, S) is SISO; give a state-space controller [controller] A, B, C, D "
                                 "for a model with several inputs or outputs")
            R, S = (as_poly(v, name=k) for v, k in zip(controller, "RS"))
            if abs(S[0]) < 1e-12:
                raise InputError("S(0) must not be 0")
            self.R, self.S = R, S
            self.T = R if excitation == "reference" else S
        elif self.kind == "ss":
            Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(v, dtype=float)) for v in controller)
            if Bc.shape[1] != p or Cc.shape[0] != m or Dc.shape != (m, p) or Ac.shape[0] != Bc.shape[0]:
                raise InputError(f"controller shapes do not fit a {p}-output, {m}-input model: A {Ac.shape}, "
                                 f"B {Bc.shape}, C {Cc.shape}, D {Dc.shape}")
            self.controller = (Ac, Bc, Cc, Dc)
        self.w_rows = m if self.kind == "open" or excitation == "input" else p
        self._build()

    # the state: plant x (n), input delay registers (d·m), then the controller's memory
    def _controller_size(self) -> int:
        if self.kind == "rs":
            return (self.R.size - 1) + (self.S.size - 1) + (self.T.size - 1)
        if self.kind == "ss":
            return self.controller[0].shape[0] if self.controller[0].size else 0
        return 0

    def _build(self) -> None:
        n, m, p, d = self.n, self.m, self.p, self.d
        nc = self._controller_size()
        size = n + d * m + nc
        self.size = size
        s, w = ca.SX.sym("s", size), ca.SX.sym("w", self.w_rows)
        A, B, C, D = (ca.SX.sym(k, *shape) for k, shape in
                      (("A", (n, n)), ("B", (n, m)), ("C", (p, n)), ("D", (p, m))))
        x = s[:n]
        reg = ca.reshape(s[n : n + d * m], m, d) if d else None  # column 0 newest
        c = s[n + d * m :] if nc else ca.SX(0, 1)  # (slicing past the end gives 1 × 0, which vertcat counts as a row)
        if self.kind == "open":
            u = w
        if self.kind == "open" or d:
            u_in = reg[:, d - 1] if d else u  # u(k − d)
            y = ca.mtimes(C, x) + ca.mtimes(D, u_in)
            if self.kind != "open":
                u, c_next, _ = self._control(c, w, y, None)
        else:
            # d = 0 with feedback: y = Cx + Du and u depends on y(k): solve the algebraic loop
            u, c_next, y = self._control(c, w, ca.mtimes(C, x), D)
            u_in = u
        x_next = ca.mtimes(A, x) + ca.mtimes(B, u_in)
        parts = [x_next]
        if d:
            parts.append(ca.vec(ca.horzcat(u, reg[:, : d - 1])) if d > 1 else u)
        if self.kind != "open":
            parts.append(c_next)
        step = ca.Function("oe_step", [s, w, ca.vec(A), ca.vec(B), ca.vec(C), ca.vec(D)],
                           [ca.vertcat(*parts) if parts else s, y])
        self.step = step

    def theta_step(self) -> ca.Function:
        """The loop's step with the sampled matrices substituted, (s, w, θ) ↦ (s_next, y), θ the free parameters
        (the fixed ones at their values): the step :class:`~greybox.fitting.shooting.ShootingFit` takes. SX when the
        matrices expand to SX, else MX (A(θ), B(θ), C(θ), D(θ) are then formed at every sample)."""
        model = self.model
        try:
            matrices, kind = model._f_matrices.expand(), ca.SX
        except RuntimeError:  # pragma: no cover - an operation with no SX form
            matrices, kind = model._f_matrices, ca.MX
        s, w, theta = kind.sym("s", self.size), kind.sym("w", self.w_rows), kind.sym("theta", model.d0)
        p = kind(ca.DM(model.parameters.values()))
        for k, i in enumerate(model.parameters.free_index):
            p[int(i)] = theta[k]
        s_next, y = self.step(s, w, *(ca.vec(v) for v in matrices(p)))
        return ca.Function("linear_loop", [s, w, theta], [s_next, y], ["s", "w", "theta"], ["s_next", "y"])

    @cached_property
    def run(self) -> ca.Function:
        """The step accumulated over the N samples, for symbolic use (the fit's graph, x0's least squares): built on
        first use, since its construction grows with N (about 5 s at 10⁶) and numeric simulation does not need it."""
        return self.step.mapaccum("oe_sim", self.N)

    def _control(self, c, w, y, D):
        """u(k), the controller's next memory and y(k); with D given, y = y_free + D u is solved with u (d = 0)."""
        if self.kind == "rs":
            R, S, T = self.R, self.S, self.T
            nR, nS = R.size - 1, S.size - 1
            yh, uh, rh = c[:nR], c[nR : nR + nS], c[nR + nS :]
            rest = (T[0] * w[0] + sum(T[i] * rh[i - 1] for i in range(1, T.size))
                    - sum(R[i] * yh[i - 1] for i in range(1, R.size)) - sum(S[i] * uh[i - 1] for i in range(1, S.size)))
            if D is None:
                u = (rest - R[0] * y[0]) / S[0]
                y_out = y
            else:
                u = (rest - R[0] * y[0]) / (S[0] + R[0] * D[0, 0])
                y_out = y + D * u
            shift = lambda h, v: ca.vertcat(v, h[:-1]) if h.numel() else h  # noqa: E731
            return ca.vertcat(u), ca.vertcat(shift(yh, y_out[0]), shift(uh, u), shift(rh, w[0])), y_out
        Ac, Bc, Cc, Dc = (ca.DM(v) for v in self.controller)
        nc = c.numel()
        xc_term = ca.mtimes(Cc, c) if nc else ca.DM.zeros(self.m, 1)
        if D is None:
            e = (w - y) if self.excitation == "reference" else -y
            u = xc_term + ca.mtimes(Dc, e) + (w if self.excitation == "input" else 0)
            return u, ((ca.mtimes(Ac, c) + ca.mtimes(Bc, e)) if nc else c), y
        # (I + Dc D) u = Cc xc + Dc (r − y_free) [reference]  or  Cc xc − Dc y_free + r [input]
        rhs = xc_term + (ca.mtimes(Dc, w - y) if self.excitation == "reference" else -ca.mtimes(Dc, y) + w)
        u = ca.solve(ca.DM.eye(self.m) + ca.mtimes(Dc, D), rhs)
        y_out = y + ca.mtimes(D, u)
        e = (w - y_out) if self.excitation == "reference" else -y_out
        return u, ((ca.mtimes(Ac, c) + ca.mtimes(Bc, e)) if nc else c), y_out

    def matrices(self, theta):
        """A0, B0, C0, D0 at θ (symbolic or numeric), vectorised, the fixed parameters at their values."""
        model = self.model
        p = ca.MX(model.parameters.values()) if isinstance(theta, ca.MX) else ca.DM(model.parameters.values())
        for k, i in enumerate(model.parameters.free_index):
            p[int(i)] = theta[k]
        return [ca.vec(v) for v in model._f_matrices(p)]

    def simulate(self, theta, w, x0=None):
        """ŷ (p × N) at θ from the excitation w (rows × N), plant initial state x0 (zero by default)."""
        s0 = ca.DM.zeros(self.size, 1) if x0 is None else ca.vertcat(x0, ca.DM.zeros(self.size - self.n, 1))
        return self.run(s0, w, *self.matrices(theta))[1]

    def simulate_numeric(self, theta: ArrayLike, w: ArrayLike, x0: ArrayLike | None = None) -> np.ndarray:
        """ŷ as a numpy array.

        Parameters
        ----------
        theta : array_like
            θ.
        w : array_like
            Excitation, rows × N.
        x0 : array_like, optional
            Plant initial state.

        Returns
        -------
        numpy.ndarray
            p × N.
        """
        w = np.atleast_2d(np.asarray(w, float))
        if w.shape[1] != self.N:
            raise InputError(f"the excitation has {w.shape[1]} samples, the simulator {self.N}")
        mats = [np.array(v).ravel() for v in self.matrices(np.asarray(theta, float))]
        state = np.zeros(self.size)
        if x0 is not None:
            state[: self.n] = np.asarray(x0, float)
        y = np.empty((self.p, self.N))
        for begin in range(0, self.N, SIMULATION_CHUNK):  # compiled chunks: the graph's own VM is ~50× slower
            end = min(begin + SIMULATION_CHUNK, self.N)
            last, out = self._runners(end - begin)(state, w[:, begin:end], *mats)
            state, y[:, begin:end] = np.array(last).ravel(), np.array(out)
        return y

    @cached_property
    def _runners(self) -> ChunkRunners:
        return ChunkRunners(compiled(self.step, optimize="-O3"), self.step, SIMULATION_CHUNK)

    def initial_state(self, theta: ArrayLike, w: ArrayLike, y: ArrayLike) -> np.ndarray:
        """x0 by least squares: ŷ is affine in x0, ŷ = ŷ(x0 = 0) + O x0.

        Parameters
        ----------
        theta : array_like
            θ.
        w, y : array_like
            Excitation and measured outputs.

        Returns
        -------
        numpy.ndarray
            x0 (n).
        """
        x0 = ca.MX.sym("x0", self.n)
        Y = ca.vec(self.simulate(ca.DM(np.asarray(theta, float)), ca.DM(np.atleast_2d(w)), x0))
        f = ca.Function("obs", [x0], [Y, ca.jacobian(Y, x0)])
        base, O = (np.array(v) for v in f(np.zeros(self.n)))
        target = np.asarray(y, float).reshape(-1, order="F") - base.ravel()
        return np.linalg.lstsq(O, target, rcond=None)[0]
