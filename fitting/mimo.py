"""MIMO closed-loop output-error adaptation (2.30) for multi-output grey-box models.

The model has p outputs and m inputs, Γ = [a1..an, B_11, B_12, …, B_pm] (the common denominator and one numerator per
output/input pair, greybox/statespace.py). The predictor ŷ(k+1) = Φ(k)ᵀ Γ(θ̂) runs in closed loop with a known MIMO
controller given in state space, x_c(k+1) = A_c x_c + B_c e, û = C_c x_c + D_c e, with e = r − ŷ (excitation at the
reference) or e = −ŷ and û += r (excitation at the plant input). Φ(k) is dim Γ × p: column i holds −ŷ_i(k) …
−ŷ_i(k−n+1) in the a-rows and û_j(k−d) … û_j(k−d−n+1) in the rows of the block (i, j).

The adaptation (2.30) with Λ1 = λ1(k) I and Λ2 = λ2(k) I, 0 < λ1 ≤ 1, 0 ≤ λ2 < 2, the SISO schedules (decreasing,
constant or variable forgetting with a constant λ2; constant trace with λ2(k) = λ1(k)) and the guard
F(k)⁻¹ > αF(0)⁻¹ (forgetting stops at a sample where λmax(F(k+1)) would reach f0/α, tested exactly by
:func:`greybox.fitting.symbolic_steps.exceeds_guard`):

    F(k+1) = (1/λ1){F − FΦ[(λ1/λ2)I + ΦᵀFΦ]⁻¹ΦᵀF}   (i.e. F(k+1)⁻¹ = λ1 F(k)⁻¹ + λ2 ΦΦᵀ),
    θ̂(k+1) = θ̂(k) + J⁺ F(k+1) Φ(k) ε°(k+1),
    ε(k+1) = y(k+1) − Φᵀ(k)Γ(θ̂(k+1))   (the a posteriori error (2.25), formed and reported).

How the seed's (2.30) is read: it writes θ̂(k+1) = θ̂(k) + J⁻¹F(k+1)Φ ε(k+1) with ε(k+1) = (I + ΦᵀF(k)Φ)⁻¹ε°(k+1),
which taken literally normalises twice (F(k+1)Φ = F(k)Φ(I + ΦᵀF(k)Φ)⁻¹ for λ1 = λ2 = 1 already contains the factor).
The standard integral PAA it generalises is θ̂(k+1) = θ̂(k) + F(k)Φ ε(k+1) = θ̂(k) + F(k+1)Φ ε°(k+1), one normalisation;
this module implements that, and the identity ε(k+1) = (I + ΦᵀF(k)Φ)⁻¹ε°(k+1) is then exact for linear Γ = Mθ with
λ1 = λ2 = 1 (tested), which is the sense in which the seed's last line holds. J⁺ is the scale-invariant
pseudoinverse of Γ'θ used by RLS-2. For p = m = 1 it is RLS-2 exactly (tested). With a strongly nonlinear Γ(θ) and a
start far off, use a moderate F(0) (f0 ≈ 10): the first Γ-space steps scale with f0 and, mapped through J⁺, can
overshoot. θ̂ is projected onto the model file's bounds after every step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import ChunkRunners, compiled
from greybox.errors import ComputationError, InputError
from greybox.polynomials import STABILITY_TOLERANCE
from greybox.statespace import ParametricStateSpace

from .analysis import uncorrelation_test
from .laws import PAASettings
from .monitor import PAAResult, RunMonitor, accumulators, bound_hits, check_record, fold_record
from .oe import LoopSimulator
from .symbolic_steps import exceeds_guard, pinv_step, project

__all__ = ["MultivariableIdentifier", "closed_loop_matrix", "in_Ds_mimo", "validate_mimo"]


def closed_loop_matrix(model: ParametricStateSpace, theta: ArrayLike, controller: tuple) -> np.ndarray:
    """The state matrix of the estimated closed loop: the model at θ̂, its input delay as a chain of registers, and
    the state-space controller e ↦ u (e = −y in the loop's homogeneous part).

    Parameters
    ----------
    model : ParametricStateSpace
        The model (p outputs, m inputs).
    theta : array_like or dict
        The estimate θ̂.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c) of the controller e ↦ u.

    Returns
    -------
    numpy.ndarray
        The (n + d·m + n_c)-square closed-loop state matrix.
    """
    m = model.discrete_matrices(theta)
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(v, dtype=float)) for v in controller)
    n, nc, d, nu = model.n_states, Ac.shape[0] if Ac.size else 0, model.delay, model.n_inputs
    size = n + d * nu + nc
    Acl = np.zeros((size, size))
    Acl[:n, :n] = m.A
    u_of_x = -Dc @ m.C
    if d:
        Acl[:n, n + (d - 1) * nu : n + d * nu] = m.B
        for k in range(1, d):
            Acl[n + k * nu : n + (k + 1) * nu, n + (k - 1) * nu : n + k * nu] = np.eye(nu)
        Acl[n : n + nu, :n] = u_of_x
        if nc:
            Acl[n : n + nu, n + d * nu :] = Cc
    else:
        Acl[:n, :n] += m.B @ u_of_x
        if nc:
            Acl[:n, n:] = m.B @ Cc
    if nc:
        Acl[n + d * nu :, :n] = -Bc @ m.C
        Acl[n + d * nu :, n + d * nu :] = Ac
    return Acl


def validate_mimo(model: ParametricStateSpace, theta: ArrayLike, controller: tuple, r: ArrayLike, y: ArrayLike, *,
                  excitation: str = "reference") -> dict:
    """Landau's uncorrelation test per output for the MIMO law (:func:`greybox.fitting.analysis.uncorrelation_test`), the
    predictor at θ̂ fixed simulated by :class:`greybox.fitting.oe.LoopSimulator` (the same loop the output-error fit uses).

    Parameters
    ----------
    model : ParametricStateSpace
        The model.
    theta : array_like
        θ̂.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c).
    r, y : array_like
        The record.
    excitation : {"reference", "input"}
        Where r enters.

    Returns
    -------
    dict
        ``uncorrelation`` (``rn`` per output, ``threshold``, ``passed``), ``in_Ds`` and ``eps_rms`` per output.
    """
    y = np.atleast_2d(np.asarray(y, dtype=float))
    y_hat = LoopSimulator(model, controller, excitation, y.shape[1]).simulate_numeric(theta, r)
    eps = y - y_hat
    return {"uncorrelation": uncorrelation_test(y, y_hat, model.n_states + model.delay),
            "in_Ds": in_Ds_mimo(model, theta, controller), "eps_rms": np.sqrt(np.mean(eps**2, axis=1)).tolist()}


def in_Ds_mimo(model: ParametricStateSpace, theta: ArrayLike, controller: tuple) -> bool:
    """θ̂ ∈ D_s for a MIMO loop: every eigenvalue of :func:`closed_loop_matrix` inside the unit circle.

    Parameters
    ----------
    model : ParametricStateSpace
        The model.
    theta : array_like or dict
        The estimate θ̂.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c).

    Returns
    -------
    bool
    """
    Acl = closed_loop_matrix(model, theta, controller)
    if not Acl.size:
        return True
    return bool(np.all(np.isfinite(Acl)) and np.max(np.abs(np.linalg.eigvals(Acl))) < 1 - STABILITY_TOLERANCE)


class MultivariableIdentifier:
    """MIMO closed-loop output-error identification (2.30) with a state-space controller; RLS-2 for one output.

    Parameters
    ----------
    model : ParametricStateSpace
        A strictly proper model with p outputs and m inputs.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c) of the controller e ↦ u (m × p).
    excitation : {"reference", "input"}
        Where the excitation r enters.
    settings : PAASettings, optional
        RLS-2 gains and schedule (constant trace excepted).

    Raises
    ------
    InputError
        When the model has a feedthrough, the controller's shapes do not fit, or the settings are not RLS-2.
    """

    def __init__(self, model: ParametricStateSpace, controller: tuple, *, excitation: str = "reference",
                 settings: PAASettings | None = None):
        settings = PAASettings() if settings is None else settings
        if not model.strictly_proper:
            raise InputError("the model must be strictly proper (D = 0) for the CLOE predictor")
        if excitation not in ("reference", "input"):
            raise InputError(f"excitation must be 'reference' or 'input', got {excitation!r}")
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(v, dtype=float)) for v in controller)
        p, m = model.n_outputs, model.n_inputs
        if Bc.shape[1] != p or Cc.shape[0] != m or Dc.shape != (m, p) or Ac.shape[0] != Bc.shape[0]:
            raise InputError(f"controller shapes do not fit a {p}-output, {m}-input model: A {Ac.shape}, "
                             f"B {Bc.shape}, C {Cc.shape}, D {Dc.shape}")
        if settings.algorithm != "rls2":
            raise InputError(f"the MIMO adaptation is the RLS form (2.30): algorithm must be 'rls2', got "
                             f"{settings.algorithm!r}")
        self.model, self.settings, self.excitation = model, settings, excitation
        self.law = settings.law()  # RLS-2's schedule, gains and guard
        self.controller = (Ac, Bc, Cc, Dc)
        self.n, self.d, self.d0, self.p, self.m = model.n_states, model.delay, model.d0, p, m
        self.nc = Ac.shape[0]
        self._build()

    def _regressor(self, yh, uh):
        """Φ (dim Γ × p) from ŷ history (n × p, row 0 newest) and û history ((n + d) × m)."""
        n, d, p, m = self.n, self.d, self.p, self.m
        cols = []
        for i in range(p):
            blocks = [-yh[:n, i]]
            for ii in range(p):
                for j in range(m):
                    blocks.append(uh[d : d + n, j] if ii == i else ca.DM.zeros(n, 1))
            cols.append(ca.vertcat(*blocks))
        return ca.horzcat(*cols)

    def _build(self):
        s, n, d, d0, p, m = self.law, self.n, self.d, self.d0, self.p, self.m
        dim = n + p * m * n
        Ac, Bc, Cc, Dc = (ca.DM(v) for v in self.controller)
        expandable = self.model.time == "discrete" or self.model.discretization == "euler"
        X = ca.SX if expandable else ca.MX
        sizes = [("theta", d0), ("F", dim * dim), ("lam", 1), ("hits", d0), ("acc", 3), ("yh", n * p),
                 ("uh", (n + d) * m), ("xc", self.nc)]
        offsets, pos = {}, 0
        for key, size in sizes:
            offsets[key] = (pos, pos + size)
            pos += size
        self._offsets, self._size = offsets, pos
        x, z = X.sym("x", pos), X.sym("z", m + p if self.excitation == "input" else p + p)
        part = lambda key: x[offsets[key][0] : offsets[key][1]]  # noqa: E731
        theta, lam = part("theta"), part("lam")
        F = ca.reshape(part("F"), dim, dim)
        yh = ca.reshape(part("yh"), n, p)
        uh = ca.reshape(part("uh"), n + d, m)
        xc = part("xc")
        nr = m if self.excitation == "input" else p
        r_next, y_next = z[:nr], z[nr:]
        f = self.model.gamma_function(jacobian=True)
        f = f.expand() if expandable else f
        gamma, J = f(theta)
        Phi = self._regressor(yh, uh)
        eps_prior = y_next - ca.mtimes(Phi.T, gamma)
        FPhi = ca.mtimes(F, Phi)
        PFP = ca.mtimes(Phi.T, FPhi)
        if s.schedule == "constant_trace":
            # λ1 = λ2 with tr F(k+1) = tr F(0): tr F(k+1) = (tr F − tr[FΦ(I + ΦᵀFΦ)⁻¹ΦᵀF]) / λ1
            lam1 = (ca.trace(F) - ca.trace(ca.mtimes(FPhi, ca.solve(ca.DM.eye(p) + PFP, FPhi.T)))) / (s.f0 * dim)
            lam2 = lam1
        else:
            lam1 = {"decreasing": ca.DM(1.0), "constant": ca.DM(s.lambda1)}.get(s.schedule, lam[0])
            lam2 = ca.DM(s.lambda2)
        # F(k+1) = (1/λ1){F − FΦ[(λ1/λ2)I + ΦᵀFΦ]⁻¹ΦᵀF}, as λ2 FΦ(λ1 I + λ2 ΦᵀFΦ)⁻¹ΦᵀF so that λ2 = 0 is allowed
        F_new = (F - lam2 * ca.mtimes(FPhi, ca.solve(lam1 * ca.DM.eye(p) + lam2 * PFP, FPhi.T))) / lam1
        # guard F(k)⁻¹ > αF(0)⁻¹, i.e. λmax(F(k+1)) < f0/α: where the new F would break it, stop forgetting (λ1 = 1)
        F_plain = F - lam2 * ca.mtimes(FPhi, ca.solve(ca.DM.eye(p) + lam2 * PFP, FPhi.T))
        forgetting = F_new
        F_new = ca.if_else(exceeds_guard(lambda i, j: forgetting[i, j], dim, s.f0 / s.guard), F_plain, forgetting)
        step_gamma = ca.mtimes(ca.mtimes(F_new, Phi), eps_prior)  # F(k+1)Φ ε°(k+1) (see the module docstring)
        theta_new, hit = project(theta + pinv_step(J, step_gamma, s.rcond), *self.model.parameters.bounds())
        y_post = ca.mtimes(Phi.T, f(theta_new)[0])
        eps_post = y_next - y_post  # ε(k+1) (2.25); = (I + ΦᵀF(k)Φ)⁻¹ε°(k+1) for linear Γ and λ1 = λ2 = 1 (tested)
        e = (r_next - y_post) if self.excitation == "reference" else -y_post
        u_new = ca.mtimes(Cc, xc) + ca.mtimes(Dc, e)
        if self.excitation == "input":
            u_new = u_new + r_next
        xc_new = ca.mtimes(Ac, xc) + ca.mtimes(Bc, e)
        yh_new = ca.vertcat(y_post.T, yh[:-1, :]) if n > 1 else y_post.T
        uh_new = ca.vertcat(u_new.T, uh[:-1, :]) if n + d > 1 else u_new.T
        lam_next = s.lambda0 * lam[0] + 1 - s.lambda0 if s.schedule == "variable" else lam[0]
        x_next = ca.vertcat(theta_new, ca.vec(F_new), lam_next, part("hits") + hit,
                            accumulators(eps_prior, eps_post, theta_new, part("acc")), ca.vec(yh_new), ca.vec(uh_new),
                            xc_new)
        step = ca.Function("mimo_step", [x, z], [x_next, ca.vertcat(eps_prior, eps_post, theta_new)], ["x", "z"],
                           ["x_next", "out"])
        self.step = compiled(step, optimize="-O3") if expandable else step
        self._runners: dict[int, ChunkRunners] = {}
        self._sx_step = step if expandable else None
        self._dim = dim

    def _chunk_runners(self, chunk: int) -> ChunkRunners:
        """The folded step for chunks of ``chunk`` samples, built once per identifier."""
        if chunk not in self._runners:
            self._runners[chunk] = ChunkRunners(self.step, self._sx_step, chunk)
        return self._runners[chunk]

    def initial_state(self, theta0=None) -> np.ndarray:
        """The step's state at k = 0: θ̂(0), F(0) = f0·I, λ1(0), empty histories and controller state.

        """
        x = np.zeros(self._size)
        lo, hi = self._offsets["theta"]
        x[lo:hi] = self.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float)
        lo, hi = self._offsets["F"]
        x[lo:hi] = (self.law.f0 * np.eye(self._dim)).ravel(order="F")
        x[self._offsets["lam"][0]] = self.law.initial_lambda()
        return x

    def run(self, r, y, *, theta0=None, passes: int = 1, chunk: int = 4096, history: bool = True,
            progress=None) -> PAAResult:
        """Run the adaptation (2.30) over the record, ``passes`` times.

        Parameters
        ----------
        r, y : array_like
            Excitation ((m or p) × N) and outputs (p × N).
        theta0 : array_like, optional
            θ̂(0); the model's parameter values by default.
        passes : int
            Passes over the record.
        chunk : int
            Samples per call of the compiled fold.
        history : bool
            Keep ε°(k) and θ̂(k) for every sample.
        progress : callable, optional
            ``progress(done, total)`` after every chunk.

        Returns
        -------
        PAAResult
            ``eps_prior`` holds ε°(k), p × (passes·N).

        Raises
        ------
        InputError
            When the record's shape does not fit the model or it is too short.
        ComputationError
            When θ̂ becomes non-finite (the sample is named) or the estimated loop leaves D_s.
        """
        r, y = np.atleast_2d(np.asarray(r, dtype=float)), np.atleast_2d(np.asarray(y, dtype=float))
        if y.shape[0] != self.p:
            raise InputError(f"y has {y.shape[0]} rows (outputs), the model {self.p}")
        if r.shape[1] != y.shape[1]:
            raise InputError(f"r has {r.shape[1]} samples, y has {y.shape[1]}")
        N = y.shape[1]
        if N < 10 * self.d0:
            raise InputError(f"{N} samples; at least 10·d0 = {10 * self.d0} are needed")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(y))):
            raise InputError("r and y must be finite")
        check_record(r, self.d0, self.d + self.n, passes, order=min(self.d0, self._dim))
        x = self.initial_state(theta0)
        lo, hi = self._offsets["theta"]
        monitor = RunMonitor("mimo", N, passes, self.d0, 1 + np.linalg.norm(x[lo:hi]), self.in_Ds, history)
        x = fold_record(monitor, self._chunk_runners(chunk), x, np.vstack([r, y]), offsets=self._offsets,
                        reset=slice(self._offsets["yh"][0], self._size), outputs=self.p, progress=progress)
        theta = x[lo:hi]
        rms_prior, rms_post = monitor.rms()
        return PAAResult(algorithm="mimo", theta=theta, gamma=self.model.gamma(theta), samples=N, passes=passes,
                         eps_prior=np.hstack(monitor.eps_hist) if history else None,
                         theta_history=np.vstack(monitor.theta_hist) if history else None, distance=None,
                         final_eps_rms=rms_prior, final_eps_post_rms=rms_post, drift=monitor.drift(theta),
                         bound_hits=bound_hits(self.model, x[slice(*self._offsets["hits"])]))

    def in_Ds(self, theta: ArrayLike) -> bool:
        """θ̂ ∈ D_s for this loop (:func:`in_Ds_mimo`); False when the model cannot be evaluated at θ̂.

        Parameters
        ----------
        theta : array_like
            θ̂.

        Returns
        -------
        bool
        """
        try:
            return in_Ds_mimo(self.model, np.asarray(theta, float), self.controller)
        except (ComputationError, InputError, np.linalg.LinAlgError):
            return False
