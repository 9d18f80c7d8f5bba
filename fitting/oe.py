"""Offline output-error fitting of grey-box models (the batch fit MATLAB's ``greyest`` gives): minimise
Σ_i w_i Σ_k (y_i(k) − ŷ_i(k, θ))² over the whole record with IPOPT (CasADi nlpsol).

ŷ(θ) is the grey-box model simulated by ``mapaccum`` — open loop (u = the measured input), or in closed loop with the
known controller (an RS controller S u = T r − R y for SISO, or a state-space controller e ↦ u for MIMO), driven by the
excitation r. A(θ), B(θ), C(θ), D(θ) are the model's sampled matrices (exact ZOH, first order, or discrete), formed
once per iterate outside the recursion; feedthrough D ≠ 0 is accepted (with d = 0 in closed loop the algebraic loop
is solved exactly, (S0 + R0 D) u = …). Exact gradients by AD; the Hessian is Gauss–Newton, JᵀWJ with J = ∂ŷ/∂θ;
the model file's bounds are IPOPT's bounds; several starts (θ̂(0) first, then random points in the bounds or
log-normal perturbations of θ̂(0)); optional initial-state estimation (x0 joins the decision variables).

Weights: w_i = 1 / var(y_i) by default (each output counts by its fit, as the NRMSE fit % does), or 1 ("equal").
Standard errors: σ̂² (JᵀWJ)⁻¹ with σ̂² = Σ w e² / (Np − n_x), and the correlation matrix.

Validation: NRMSE fit = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) per output by simulation from the input (or excitation) alone, x0
by least squares on the validation data when asked (ŷ is affine in x0).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import compiled
from greybox.errors import ComputationError, InputError
from greybox.ipopt import IpoptSolver
from greybox.limits import MAX_OE_SAMPLES, MAX_RECORD, MAX_SOLVER_ITERATIONS, MAX_STARTS, check_cap, check_oe_work
from greybox.polynomials import as_poly
from greybox.results import Estimate, Result
from greybox.statespace import ParametricStateSpace
from greybox.validate import whole

from .paa import ChunkRunners

__all__ = ["LoopSimulator", "OEResult", "OEReport", "OutputErrorFit", "fit_output_error", "fit_percent",
           "validate_simulation", "json_validation", "compare_figure", "split_record", "WEIGHTS"]

WEIGHTS = ("variance", "equal")
SIMULATION_CHUNK = 8192  # samples per compiled call of a numeric simulation


def fit_percent(y: ArrayLike, y_hat: ArrayLike) -> list[float]:
    """NRMSE fit per output: 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖).

    Parameters
    ----------
    y, y_hat : array_like
        Measured and simulated outputs, p × N (or N).

    Returns
    -------
    list of float
    """
    y, y_hat = np.atleast_2d(np.asarray(y, float)), np.atleast_2d(np.asarray(y_hat, float))
    out = []
    for a, b in zip(y, y_hat):
        spread = np.linalg.norm(a - a.mean())
        out.append(float(100 * (1 - np.linalg.norm(a - b) / spread)) if spread > 0 else -math.inf)
    return out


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


@dataclass(repr=False)
class OEResult(Result):
    """The outcome of an output-error fit (one-line ``repr``; ``str`` the fit's numbers).

    Attributes
    ----------
    theta : numpy.ndarray
        θ̂.
    theta_std : numpy.ndarray
        Standard errors, √diag(σ̂²(JᵀWJ)⁻¹) (NaN where JᵀWJ is singular).
    correlation : numpy.ndarray
        Correlation matrix of θ̂.
    x0 : numpy.ndarray or None
        The estimated initial state.
    cost : float
        ½ Σ w e² / N at θ̂.
    rms : list of float
        rms error per output on the training data.
    fit_percent : list of float
        NRMSE fit per output on the training data.
    y_hat : numpy.ndarray
        ŷ on the training data, p × N.
    starts : list of dict
        Per start: θ(0), the final cost, IPOPT's status and iterations.
    status : str
        "converged" when IPOPT converged and JᵀWJ is non-singular, else "not converged: …".
    solver_status : str
        IPOPT's return status of the best start.
    iterations : int
        IPOPT's iterations of the best start.
    seconds : float
        Wall time of all starts.
    warnings : list of str
        Notes (parameters on a bound, poorly determined directions).
    """

    theta: np.ndarray
    theta_std: np.ndarray
    correlation: np.ndarray
    x0: np.ndarray | None
    cost: float
    rms: list
    fit_percent: list
    y_hat: np.ndarray
    starts: list
    status: str
    solver_status: str
    iterations: int
    seconds: float
    warnings: list = field(default_factory=list)

    @property
    def converged(self) -> bool:
        """IPOPT converged and θ̂ is determined."""
        return self.status == "converged"

    @property
    def covariance(self) -> np.ndarray | None:
        """θ̂'s covariance, the correlation scaled by the standard errors (None where one is undetermined)."""
        std = np.asarray(self.theta_std, float)
        return np.asarray(self.correlation, float) * np.outer(std, std) if np.all(np.isfinite(std)) else None

    def summary(self) -> str:
        """Parameters, training fit, IPOPT status and the verdict on one line.

        Returns
        -------
        str
        """
        fits = ", ".join(f"{v:.1f} %" for v in self.fit_percent)
        return f"{self.theta.size} parameters, training fit {fits}, IPOPT {self.solver_status}, {self.status}"

    def text(self) -> str:
        """The summary and θ̂ ± σ.

        Returns
        -------
        str
        """
        return "\n".join([self.summary()] + [f"  θ{i + 1} = {v: .8g} ± {s:.3g}" for i, (v, s) in
                                              enumerate(zip(self.theta, self.theta_std))])


class OutputErrorFit:
    """The output-error NLP for one model, record and loop, built once and solved from several starts.

    Parameters
    ----------
    model : ParametricStateSpace
        The model; its free parameters are θ, their bounds IPOPT's.
    w, y : array_like
        Excitation (the input u in open loop) rows × N, and measured outputs p × N.
    controller : None or tuple
        See :class:`LoopSimulator`.
    excitation : {"input", "reference"}
        Where w enters.
    estimate_x0 : bool
        Estimate the plant's initial state too.
    weights : {"variance", "equal"}
        w_i = 1/var(y_i) or 1.
    max_iter : int
        IPOPT's iteration limit per start.

    Raises
    ------
    InputError
        When shapes do not fit, the record is too short or not finite, or an option is unknown.
    """

    def __init__(self, model: ParametricStateSpace, w: ArrayLike, y: ArrayLike, *, controller: tuple | None = None,
                 excitation: str = "input", estimate_x0: bool = False, weights: str = "variance", max_iter: int = 200):
        w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
        if weights not in WEIGHTS:
            raise InputError(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
        max_iter = whole(max_iter, "max_iter", minimum=1)
        check_cap(max_iter, MAX_SOLVER_ITERATIONS, "max_iter")
        if model.d0 == 0:
            raise InputError("the model has no free parameters to fit")
        if y.shape[0] != model.n_outputs:
            raise InputError(f"the record has {y.shape[0]} outputs, the model {model.n_outputs}")
        if w.shape[1] != y.shape[1]:
            raise InputError(f"the excitation has {w.shape[1]} samples, the outputs {y.shape[1]}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(y))):
            raise InputError("the record must be finite")
        N = y.shape[1]
        check_cap(N * y.shape[0], MAX_OE_SAMPLES, "samples × outputs of an output-error fit",
                  cost="its Jacobian holds that many rows per parameter")
        n_x = model.d0 + (model.n_states if estimate_x0 else 0)
        if N * y.shape[0] <= n_x:
            raise InputError(f"{N} samples × {y.shape[0]} outputs do not determine {n_x} unknowns")
        self.sim = LoopSimulator(model, controller, excitation, N)
        if w.shape[0] != self.sim.w_rows:
            what = "inputs u" if self.sim.kind == "open" or excitation == "input" else "references r"
            raise InputError(f"the record has {w.shape[0]} excitation rows, the loop needs {self.sim.w_rows} {what}")
        if np.all(np.ptp(w, axis=1) == 0):
            raise InputError("the excitation is constant in every column: nothing to fit")
        self.model, self.w, self.y, self.N = model, w, y, N
        self.estimate_x0 = estimate_x0
        spread = np.var(y, axis=1)
        self.weight = 1 / np.where(spread > 0, spread, 1.0) if weights == "variance" else np.ones(y.shape[0])
        self.max_iter = max_iter
        self._build()

    def _build(self) -> None:
        model, sim = self.model, self.sim
        d0, n = model.d0, model.n_states
        theta0 = model.parameters.theta()
        self.scale = np.where(np.abs(theta0) > 0, np.abs(theta0), 1.0)
        nx = d0 + (n if self.estimate_x0 else 0)
        X = ca.MX.sym("x", nx)
        theta = X[:d0] * ca.DM(self.scale)
        x0 = X[d0:] if self.estimate_x0 else None
        Y = sim.simulate(theta, ca.DM(self.w), x0)
        sw = ca.DM(np.sqrt(self.weight / self.N))
        E = ca.vec(ca.mtimes(ca.diag(sw), Y - ca.DM(self.y)))  # weighted residuals, column by column
        J = ca.jacobian(E, X)
        f = 0.5 * ca.sumsqr(E)
        self.residual = ca.Function("oe_residual", [X], [E, J])
        lam_f, lam_g, P = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0), ca.MX.sym("p", 0)
        hess = ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.triu(lam_f * ca.mtimes(J.T, J))],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self.on_iteration = None  # set per solve for progress reports
        # the bounds are physical and usually inactive: start the barrier small and keep the start where it is
        opts = {"ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-6, "ipopt.max_iter": self.max_iter, "hess_lag": hess,
                "calc_lam_p": False, "ipopt.mu_init": 1e-5, "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8,
                "show_eval_warnings": False}
        self.solver = IpoptSolver("oe_fit", {"x": X, "f": f}, opts, on_iteration=self._iteration)
        lower, upper = model.parameters.bounds()
        inf = np.full(n if self.estimate_x0 else 0, np.inf)
        self.lbx = np.concatenate([lower / self.scale, -inf])
        self.ubx = np.concatenate([upper / self.scale, inf])
        self.nx = nx

    def _iteration(self) -> None:
        if self.on_iteration is not None:
            self.on_iteration()

    def solve_from(self, theta0: np.ndarray, x0: np.ndarray | None = None) -> dict:
        """One IPOPT solve from θ(0) (and x0(0)); returns x, cost, status, iterations.

        Parameters
        ----------
        theta0 : numpy.ndarray
            The start.
        x0 : numpy.ndarray, optional
            The initial-state start (zero by default).

        Returns
        -------
        dict
        """
        start = np.concatenate([np.asarray(theta0, float) / self.scale,
                                np.zeros(self.model.n_states) if self.estimate_x0 and x0 is None else
                                (np.asarray(x0, float) if self.estimate_x0 else np.zeros(0))])
        start[: self.model.d0] = np.clip(start[: self.model.d0], self.lbx[: self.model.d0], self.ubx[: self.model.d0])
        sol, run = self.solver.solve(x0=start, lbx=self.lbx, ubx=self.ubx)
        x, cost = np.array(sol["x"]).ravel(), float(sol["f"])
        begin = self._cost(start)
        if not (cost <= begin):  # IPOPT can end above its start (restoration, iteration limit): keep the start
            x, cost = start, begin
        return {"x": x, "cost": cost, "status": run.status, "iterations": run.iterations, "success": run.success}

    def _cost(self, x: np.ndarray) -> float:
        with np.errstate(all="ignore"):
            E = np.array(self.residual(x)[0]).ravel()
            value = 0.5 * float(E @ E)
        return value if math.isfinite(value) else math.inf

    def cost_at(self, theta: np.ndarray) -> float:
        """½ Σ w e² / N at θ (x0 = 0); inf when the simulation overflows.

        Parameters
        ----------
        theta : numpy.ndarray
            θ.

        Returns
        -------
        float
        """
        return self._cost(np.concatenate([np.asarray(theta, float) / self.scale, np.zeros(self.nx - self.model.d0)]))

    def starts(self, count: int, seed: int = 0) -> list[np.ndarray]:
        """θ(0) and ``count − 1`` random starts with a finite cost (the simulated loop does not overflow): uniform
        in finite bounds, else θ(0)·exp(N(0, 0.5²)) (N(0, 1) where θ(0) is 0), clipped to the bounds; up to 50 draws
        per start.

        Parameters
        ----------
        count : int
            Number of starts.
        seed : int
            Random seed.

        Returns
        -------
        list of numpy.ndarray
        """
        rng = np.random.default_rng(seed)
        theta0 = self.model.parameters.theta()
        lower, upper = self.model.parameters.bounds()
        finite = np.isfinite(lower) & np.isfinite(upper)
        width = np.where(finite, upper - lower, 0.0)
        base = np.where(finite, lower, 0.0)
        out = [theta0]
        for _ in range(count - 1):
            for _ in range(50):
                guess = np.where(theta0 != 0, theta0 * np.exp(0.5 * rng.standard_normal(theta0.size)),
                                 rng.standard_normal(theta0.size))
                guess = np.clip(np.where(finite, base + rng.random(theta0.size) * width, guess), lower, upper)
                if math.isfinite(self.cost_at(guess)):
                    out.append(guess)
                    break
        return out


def fit_output_error(model: ParametricStateSpace, w: ArrayLike, y: ArrayLike, *, controller: tuple | None = None,
                     excitation: str = "input", estimate_x0: bool = False, starts: int = 1, seed: int = 0,
                     weights: str = "variance", max_iter: int = 200, progress: Callable | None = None) -> OEResult:
    """Fit θ (and x0) by output error over the whole record, from ``starts`` starts; the best cost wins.

    Parameters
    ----------
    model : ParametricStateSpace
        The model; θ(0) is its parameter values.
    w, y : array_like
        Excitation (rows × N: the inputs u in open loop, r in closed loop) and outputs (p × N).
    controller : None or tuple
        None (open loop), (R, S) or (A_c, B_c, C_c, D_c).
    excitation : {"input", "reference"}
        Where w enters in closed loop.
    estimate_x0 : bool
        Estimate the plant's initial state.
    starts : int
        Number of starts (1 … :data:`greybox.limits.MAX_STARTS`).
    seed : int
        Seed of the random starts.
    weights : {"variance", "equal"}
        Output weights.
    max_iter : int
        IPOPT iterations per start.
    progress : callable, optional
        ``progress(done, total)`` at every IPOPT iteration and after each start, on a scale of ``starts × max_iter``
        (a start that converges early jumps to its end).

    Returns
    -------
    OEResult

    Raises
    ------
    InputError
        For a bad record, model, controller or option.
    ComputationError
        When no start produced a finite cost.
    """
    starts = whole(starts, "starts", minimum=1)
    check_cap(starts, MAX_STARTS, "starts")
    iterations = whole(max_iter, "max_iter", minimum=1)
    check_cap(iterations, MAX_SOLVER_ITERATIONS, "max_iter")
    outputs, samples = np.atleast_2d(np.asarray(y)).shape  # the record's own checks follow in OutputErrorFit
    unknowns = model.d0 + (model.n_states if estimate_x0 else 0)
    check_oe_work("output-error fit", samples, outputs, unknowns, starts, iterations)
    t0 = time.perf_counter()
    problem = OutputErrorFit(model, w, y, controller=controller, excitation=excitation, estimate_x0=estimate_x0,
                             weights=weights, max_iter=max_iter)
    if not math.isfinite(problem.cost_at(model.parameters.theta())) and starts == 1:
        raise ComputationError("output-error fit: the model at θ(0) overflows on this record (strongly unstable "
                               "loop); give a θ(0) at which it is stable, or --starts > 1")
    runs, best = [], None
    total, count = int(starts) * int(max_iter), [0]

    def tick() -> None:
        count[0] += 1
        if progress is not None:
            progress(min(len(runs) * int(max_iter) + count[0], total), total)

    problem.on_iteration = tick
    for i, theta_start in enumerate(problem.starts(int(starts), seed)):
        count[0] = 0
        out = problem.solve_from(theta_start)
        runs.append({"theta0": theta_start.tolist(), "cost": out["cost"], "status": out["status"],
                     "iterations": out["iterations"]})
        if math.isfinite(out["cost"]) and (best is None or out["cost"] < best["cost"]):
            best = out
        if progress is not None:
            progress((i + 1) * int(max_iter), total)
    if best is None:
        raise ComputationError("output-error fit: no start reached a finite cost (the model is unstable on the record "
                               "at every start?); give θ(0) closer to the data or tighter bounds")
    return _result(problem, best, runs, time.perf_counter() - t0)


def _result(problem: OutputErrorFit, best: dict, runs: list, seconds: float) -> OEResult:
    model, d0 = problem.model, problem.model.d0
    x = best["x"]
    theta = x[:d0] * problem.scale
    x0 = x[d0:] if problem.estimate_x0 else None
    E, J = (np.array(v) for v in problem.residual(x))
    E = E.ravel()
    dof = max(E.size - problem.nx, 1)
    sigma2 = float(E @ E) / dof
    scale = np.concatenate([problem.scale, np.ones(problem.nx - d0)])
    Js = J / scale  # ∂E/∂(θ, x0) in the parameters' own units
    H = Js.T @ Js
    warnings = []
    try:
        cond = np.linalg.cond(H)
        cov = np.linalg.inv(H) * sigma2 if np.isfinite(cond) and cond < 1e14 else None
    except np.linalg.LinAlgError:
        cov = None
    if cov is None:
        std = np.full(d0, np.nan)
        corr = np.full((d0, d0), np.nan)  # the status says why
    else:
        std = np.sqrt(np.clip(np.diag(cov)[:d0], 0, None))
        corr = cov[:d0, :d0] / np.outer(std, std) if np.all(std > 0) else np.full((d0, d0), np.nan)
    lower, upper = model.parameters.bounds()
    on_bound = [name for name, v, lo, hi in zip(model.parameters.free_names, theta, lower, upper)
                if (np.isfinite(lo) and abs(v - lo) <= 1e-7 * max(1, abs(lo)))
                or (np.isfinite(hi) and abs(v - hi) <= 1e-7 * max(1, abs(hi)))]
    if on_bound:
        warnings.append("θ̂ is on a bound of the model file: " + ", ".join(on_bound))
    y_hat = problem.sim.simulate_numeric(theta, problem.w, x0)
    failed = []
    if not best["success"]:
        failed.append(f"IPOPT stopped with {best['status']}")
    if cov is None:
        failed.append("JᵀWJ is singular (θ not determined)")
    status = "converged" if not failed else "not converged: " + "; ".join(failed)
    return OEResult(theta=theta, theta_std=std, correlation=corr, x0=x0, cost=best["cost"],
                    rms=np.sqrt(np.mean((problem.y - y_hat) ** 2, axis=1)).tolist(),
                    fit_percent=fit_percent(problem.y, y_hat), y_hat=y_hat, starts=runs, status=status,
                    solver_status=best["status"], iterations=best["iterations"], seconds=seconds, warnings=warnings)


def validate_simulation(model: ParametricStateSpace, theta: ArrayLike, w: ArrayLike, y: ArrayLike, *,
                        controller: tuple | None = None, excitation: str = "input", estimate_x0: bool = False,
                        source: str = "<validation>") -> dict:
    """Validation by simulation from the excitation alone: NRMSE fit per output, x0 by least squares on these data
    when ``estimate_x0`` (zero otherwise), the residual autocorrelation with its 2.17/√N bound.

    Parameters
    ----------
    model : ParametricStateSpace
        The model.
    theta : array_like
        θ̂.
    w, y : array_like
        Excitation (rows × N) and outputs (p × N) of the validation data.
    controller : None or tuple
        The loop (see :class:`LoopSimulator`).
    excitation : {"input", "reference"}
        Where w enters.
    estimate_x0 : bool
        Estimate x0 on these data.
    source : str
        Where the data came from.

    Returns
    -------
    dict
        ``data``, ``samples``, ``fit_percent``, ``rms``, ``x0``, ``residual_autocorrelation`` (lags 1…20 per output,
        ``bound``) and, for the plot, ``y`` and ``y_hat`` (not JSON: :func:`json_validation` drops them).
    """
    w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
    sim = LoopSimulator(model, controller, excitation, y.shape[1])
    theta = np.asarray(theta, float)
    x0 = sim.initial_state(theta, w, y) if estimate_x0 else None
    y_hat = sim.simulate_numeric(theta, w, x0)
    e = y - y_hat
    lags = min(20, y.shape[1] - 1)
    acf = []
    for row in e:
        c = row - row.mean()
        denom = float(c @ c) or 1.0
        acf.append([float(c[i:] @ c[:-i] / denom) for i in range(1, lags + 1)])
    return {"data": source, "samples": int(y.shape[1]), "fit_percent": fit_percent(y, y_hat),
            "rms": np.sqrt(np.mean(e**2, axis=1)).tolist(), "x0": None if x0 is None else x0.tolist(),
            "residual_autocorrelation": {"lags": list(range(1, lags + 1)), "values": acf,
                                         "bound": 2.17 / math.sqrt(y.shape[1])},
            "y": y, "y_hat": y_hat}


def json_validation(validation: dict | None) -> dict | None:
    """The validation dict without its signal arrays.

    Parameters
    ----------
    validation : dict or None
        From :func:`validate_simulation`.

    Returns
    -------
    dict or None
    """
    return None if validation is None else {k: v for k, v in validation.items() if k not in ("y", "y_hat")}


_BESIDE = {"fontsize": "small", "loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}  # off the traces


def compare_figure(validation: dict, title: str = "", ax: object = None):
    """The ``compare`` analogue: measured against simulated per output (fit % in the legend, beside the axes: the
    traces fill them), and the residual autocorrelation with its bound.

    Parameters
    ----------
    validation : dict
        From :func:`validate_simulation`.
    title : str
        The figure's title.
    ax : sequence of p + 1 matplotlib Axes, optional
        Where to draw; a new figure when None.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from greybox.results import figure_axes

    y, y_hat = validation["y"], validation["y_hat"]
    p = y.shape[0]
    new = ax is None
    fig, axes = figure_axes(ax, size=(11.5, 2.4 * (p + 1)), nrows=p + 1, squeeze=False)
    axes = np.ravel(axes)
    for i in range(p):
        ax = axes[i]
        ax.plot(y[i], lw=0.8, color="0.3", label=f"measured y{i + 1 if p > 1 else ''}")
        ax.plot(y_hat[i], lw=0.8, color="C1", label=f"simulated: fit {validation['fit_percent'][i]:.1f} %")
        ax.legend(**_BESIDE)
        ax.grid(alpha=0.3)
        ax.set_ylabel(f"y{i + 1}" if p > 1 else "y")
    axes[p - 1].set_xlabel(f"sample ({validation['data']})")
    acf = validation["residual_autocorrelation"]
    ax = axes[p]
    for i, values in enumerate(acf["values"]):
        ax.stem(np.array(acf["lags"]) + 0.15 * i, values, linefmt=f"C{i}-", markerfmt=f"C{i}o", basefmt=" ",
                label=f"residual {i + 1}")
    ax.axhline(acf["bound"], color="k", ls="--", lw=0.8)
    ax.axhline(-acf["bound"], color="k", ls="--", lw=0.8, label="±2.17/√N")
    ax.set_xlabel("lag")
    ax.set_ylabel("autocorrelation")
    ax.legend(**_BESIDE)
    ax.grid(alpha=0.3)
    if title:
        axes[0].set_title(title, fontsize="small")
    if new:
        fig.tight_layout()
    return fig


@dataclass(repr=False)
class OEReport(Result):
    """An output-error fit with its validation: a one-line ``repr``, ``str`` = :meth:`text`, ``theta`` as
    :class:`~greybox.results.Estimate` values, ``to_dict()`` (the JSON of ``greybox identify --algorithm oe``) and
    ``plot()``.

    Attributes
    ----------
    model, data : str
        Sources.
    names : tuple of str
        The free parameters.
    result : OEResult
        The fit.
    loop : str
        "open loop" or a description of the controller.
    validation : dict or None
        From :func:`validate_simulation` (the training data's own when no validation data were given).
    """

    model: str
    data: str
    names: tuple
    result: OEResult
    loop: str
    validation: dict | None = None

    @property
    def status(self) -> str:
        """The fit's status."""
        return self.result.status

    @property
    def converged(self) -> bool:
        """IPOPT converged and θ̂ is determined."""
        return self.result.converged

    @property
    def covariance(self) -> np.ndarray | None:
        """θ̂'s covariance (:attr:`OEResult.covariance`)."""
        return self.result.covariance

    @property
    def theta(self) -> dict:
        """θ̂ by parameter name, each an :class:`~greybox.results.Estimate` with its standard error."""
        return {n: Estimate(float(v), float(s)) for n, v, s in zip(self.names, self.result.theta, self.result.theta_std)}

    def summary(self) -> str:
        """Loop, fits and status on one line.

        Returns
        -------
        str
        """
        r = self.result
        theta = ", ".join(f"{n}={float(v):.4g}" for n, v in list(zip(self.names, r.theta))[:5])
        fits = ", ".join(f"{v:.1f} %" for v in (self.validation or {}).get("fit_percent", r.fit_percent))
        return f"oe, {self.loop}, θ̂ = [{theta}{', …' if len(self.names) > 5 else ''}], fit {fits}, {self.status}"

    def to_dict(self) -> dict:
        """model, data, algorithm, loop, theta, theta_std, correlation, x0, fit_percent (training), validation,
        starts, solver_status, iterations, seconds, status, warnings (undetermined standard errors are null)."""
        r = self.result
        names = list(self.names)
        finite = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731 - undetermined: null in the JSON
        return {"model": self.model, "data": self.data, "algorithm": "oe", "loop": self.loop,
                "samples": int(r.y_hat.shape[1]), "theta": dict(zip(names, map(float, r.theta))),
                "theta_std": dict(zip(names, map(finite, r.theta_std))),
                "correlation": {"names": names, "matrix": [[finite(v) for v in row] for row in np.asarray(r.correlation)]},
                "x0": None if r.x0 is None else r.x0.tolist(), "cost": r.cost, "rms": r.rms,
                "fit_percent": r.fit_percent, "validation": json_validation(self.validation), "starts": r.starts,
                "solver_status": r.solver_status, "iterations": r.iterations, "seconds": r.seconds,
                "status": r.status, "warnings": r.warnings}

    def text(self) -> str:
        """θ̂ ± σ, the fits, the status."""
        r = self.result
        fits = ", ".join(f"{v:.1f} %" for v in r.fit_percent)
        lines = [f"{self.data}: output-error fit ({self.loop}), {len(r.starts)} start(s), IPOPT {r.solver_status} "
                 f"in {r.iterations} iterations, {r.seconds:.2f} s; status {r.status}",
                 f"  training fit {fits}"]
        if self.validation is not None:
            v = self.validation
            lines.append(f"  validation fit ({v['data']}, {v['samples']} samples): "
                         + ", ".join(f"{x:.1f} %" for x in v["fit_percent"]))
        lines += [f"  {name:<16} = {value: .8g} ± {std:.3g}" for name, value, std in zip(self.names, r.theta,
                                                                                       r.theta_std)]
        return "\n".join(lines)

    def plot(self, ax: object = None) -> object:
        """The compare figure of the validation (or training) data.

        Parameters
        ----------
        ax : sequence of p + 1 matplotlib Axes, optional
            Where to draw; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        return compare_figure(self.validation, f"output-error fit — {self.status}", ax)


def split_record(w: ArrayLike, y: ArrayLike, *, fraction: float | None = None, validation: tuple | None = None,
                 remove_means: bool = False) -> tuple:
    """Training and validation records: the last ``fraction`` held out, or a separate validation record; with
    ``remove_means`` the training means of w and y are subtracted from both.

    Parameters
    ----------
    w, y : array_like
        Excitation (rows × N) and outputs (p × N).
    fraction : float, optional
        The held-out part: a fraction in (0, 1), or a whole number ≥ 1 of samples.
    validation : tuple (w2, y2), optional
        A separate validation record.
    remove_means : bool
        Subtract the training means.

    Returns
    -------
    (w_train, y_train, w_val, y_val) : tuple of numpy.ndarray (the last two None without validation data)

    Raises
    ------
    InputError
        When the fraction is out of range or leaves fewer than 10 samples on a side.
    """
    w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
    wv = yv = None
    if fraction is not None:
        whole = isinstance(fraction, (int, float)) and fraction >= 1 and float(fraction).is_integer()
        if not (isinstance(fraction, (int, float)) and (0 < fraction < 1 or whole)):
            raise InputError(f"validate must be a fraction in (0, 1) or a whole number of samples, got {fraction!r}")
        cut = w.shape[1] - int(fraction) if whole else int(round(w.shape[1] * (1 - fraction)))
        if cut < 10 or w.shape[1] - cut < 10:
            raise InputError(f"validate fraction {fraction} leaves {cut} training and {w.shape[1] - cut} validation "
                             "samples; at least 10 each are needed")
        w, y, wv, yv = w[:, :cut], y[:, :cut], w[:, cut:], y[:, cut:]
    elif validation is not None:
        wv, yv = (np.atleast_2d(np.asarray(v, float)) for v in validation)
        if wv.shape[0] != w.shape[0] or yv.shape[0] != y.shape[0]:
            raise InputError(f"the validation record has {wv.shape[0]} excitation and {yv.shape[0]} output rows, the "
                             f"training record {w.shape[0]} and {y.shape[0]}")
    if remove_means:
        mw, my = w.mean(axis=1, keepdims=True), y.mean(axis=1, keepdims=True)
        w, y = w - mw, y - my
        if wv is not None:
            wv, yv = wv - mw, yv - my
    return w, y, wv, yv
