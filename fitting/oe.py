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

This module holds the fit; the simulator is :mod:`.oe_simulator`, the results, the validation and the report are
:mod:`.oe_report`. Their public names are re-exported here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import ComputationError, InputError
from greybox.ipopt import IpoptSolver
from greybox.limits import MAX_OE_SAMPLES, MAX_SOLVER_ITERATIONS, MAX_STARTS, check_cap, check_oe_work
from greybox.statespace import ParametricStateSpace
from greybox.validate import whole

from .forms import loop_excitation
from .identifiability import identifiability
from .oe_report import (
    OEReport,
    OEResult,
    bound_warnings,
    compare_figure,
    fit_percent,
    json_validation,
    split_record,
    start_landscape,
    validate_simulation,
)
from .oe_simulator import LoopSimulator

__all__ = ["LoopSimulator", "OEResult", "OEReport", "OutputErrorFit", "fit_output_error", "fit_percent",
           "validate_simulation", "json_validation", "compare_figure", "split_record", "start_landscape", "WEIGHTS"]

WEIGHTS = ("variance", "equal")


class OutputErrorFit:
    """The output-error NLP for one model, record and loop, built once and solved from several starts.

    Parameters
    ----------
    model : ParametricStateSpace
        The model; its free parameters are θ, their bounds IPOPT's.
    w, y : array_like
        Excitation (the input u in open loop) rows × N, and measured outputs p × N.
    controller : None or tuple
        See :class:`~greybox.fitting.oe_simulator.LoopSimulator`.
    excitation : {"reference", "input"}, optional
        Where w enters in closed loop (:func:`~greybox.fitting.forms.loop_excitation`: the reference by default; the
        input in open loop).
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
                 excitation: str | None = None, estimate_x0: bool = False, weights: str = "variance",
                 max_iter: int = 200):
        w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
        excitation = loop_excitation(excitation, controller is not None)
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
        self.data_rows = int(E.numel())
        # priors (MAP): rows √v·(θ − mean)/σ, v the noise variance of one residual row (an NLP parameter, updated
        # between solves), so that ½‖E‖² is the negative log-posterior times v
        mean, sigma = model.parameters.priors()
        self.prior = np.isfinite(sigma)
        P = ca.MX.sym("p", 1 if self.prior.any() else 0)
        if self.prior.any():
            k = np.flatnonzero(self.prior)
            E = ca.vertcat(E, ca.sqrt(P[0]) * (theta[k.tolist()] - ca.DM(mean[k])) / ca.DM(sigma[k]))
        J = ca.jacobian(E, X)
        f = 0.5 * ca.sumsqr(E)
        self._residual = ca.Function("oe_residual", [X, P], [E, J])
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
        hess = ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.triu(lam_f * ca.mtimes(J.T, J))],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self.on_iteration = None  # set per solve for progress reports
        # the bounds are physical and usually inactive: start the barrier small and keep the start where it is
        opts = {"ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-6, "ipopt.max_iter": self.max_iter, "hess_lag": hess,
                "calc_lam_p": False, "ipopt.mu_init": 1e-5, "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8,
                "show_eval_warnings": False}
        self.solver = IpoptSolver("oe_fit", {"x": X, "f": f, "p": P}, opts, on_iteration=self._iteration)
        self.noise = 0.0  # v of the prior rows
        lower, upper = model.parameters.bounds()
        inf = np.full(n if self.estimate_x0 else 0, np.inf)
        self.lbx = np.concatenate([lower / self.scale, -inf])
        self.ubx = np.concatenate([upper / self.scale, inf])
        self.nx = nx

    def _iteration(self) -> None:
        if self.on_iteration is not None:
            self.on_iteration()

    def residual(self, x: np.ndarray) -> tuple:
        """The weighted residuals E (data rows, then the priors' rows) and ∂E/∂x at the scaled decision vector x
        (θ/scale, then x0), as CasADi matrices.

        Parameters
        ----------
        x : numpy.ndarray

        Returns
        -------
        (casadi.DM, casadi.DM)
        """
        return self._residual(x, [self.noise] if self.prior.any() else [])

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
        if not self.prior.any():
            return self._solve(start)
        # MAP: v from the residuals at the start, then at each solution until it settles (0.1 %, at most 8 solves,
        # each started where the last ended)
        self.noise = self._data_variance(start)
        iterations = 0
        for _ in range(8):
            out = self._solve(start)
            iterations += out["iterations"]
            v = self._data_variance(out["x"])
            settled = abs(v - self.noise) <= 1e-3 * self.noise
            self.noise, start = v, out["x"]
            if settled:
                break
        out = {**out, "iterations": iterations, "cost": self._cost(out["x"])}
        return out

    def _solve(self, start: np.ndarray) -> dict:
        p = [self.noise] if self.prior.any() else []
        sol, run = self.solver.solve(x0=start, lbx=self.lbx, ubx=self.ubx, p=p)
        x, cost = np.array(sol["x"]).ravel(), float(sol["f"])
        begin = self._cost(start)
        if not (cost <= begin):  # IPOPT can end above its start (restoration, iteration limit): keep the start
            x, cost = start, begin
        return {"x": x, "cost": cost, "status": run.status, "iterations": run.iterations, "success": run.success}

    def _data_variance(self, x: np.ndarray) -> float:
        """The noise variance of one residual row, Σ E²/(rows − unknowns) over the record's rows at x."""
        with np.errstate(all="ignore"):
            E = np.array(self.residual(x)[0]).ravel()[: self.data_rows]
            value = float(E @ E) / max(self.data_rows - self.nx, 1)
        return value if math.isfinite(value) and value > 0 else np.finfo(float).tiny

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
                     excitation: str | None = None, estimate_x0: bool = False, starts: int = 1, seed: int = 0,
                     weights: str = "variance", max_iter: int = 200, progress: Callable | None = None,
                     strategy: str = "single", time_budget: float | None = None,
                     design_starts: int | None = None) -> OEResult:
    """Fit θ (and x0) by output error over the whole record, from ``starts`` starts or by the global strategy
    (``strategy="auto"``, :mod:`.oe_strategy`); the best training cost wins.

    Parameters
    ----------
    model : ParametricStateSpace
        The model; θ(0) is its parameter values.
    w, y : array_like
        Excitation (rows × N: the inputs u in open loop, r in closed loop) and outputs (p × N).
    controller : None or tuple
        None (open loop), (R, S) or (A_c, B_c, C_c, D_c).
    excitation : {"reference", "input"}, optional
        Where w enters in closed loop (:func:`~greybox.fitting.forms.loop_excitation`: the reference by default; the
        input in open loop).
    estimate_x0 : bool
        Estimate the plant's initial state.
    starts : int
        Number of IPOPT starts of ``strategy="single"`` (1 … :data:`greybox.limits.MAX_STARTS`): θ(0), then random
        ones.
    seed : int
        Seed of the random starts (of the Sobol design with ``auto``).
    weights : {"variance", "equal"}
        Output weights.
    max_iter : int
        IPOPT iterations per start (with ``auto``, of its polish: at most
        :data:`~greybox.fitting.oe_strategy.AUTO_POLISH_ITERATIONS`).
    progress : callable, optional
        ``progress(done, total)`` at every IPOPT iteration and after each start, on a scale of ``starts × max_iter``
        (a start that converges early jumps to its end); with ``auto``, after each of its starts.
    strategy : {"single", "auto"}
        ``single``: ``starts`` IPOPT starts (the default here; the CLI's default is ``auto``). ``auto``: θ(0), a
        black-box start (open loop) and a Sobol design in the bounds, each a fast Levenberg–Marquardt descent, the
        best by training cost polished by IPOPT (``max_iter``), all within ``time_budget``; the result's
        ``strategy`` says what ran, and its ``starts`` list every start's origin and cost.
    time_budget : float, optional
        Seconds of CPU time for ``auto`` (default :data:`~greybox.fitting.oe_strategy.DEFAULT_TIME_BUDGET_S`).
    design_starts : int, optional
        Sobol starts of ``auto`` (default :data:`~greybox.fitting.oe_strategy.DEFAULT_DESIGN_STARTS`).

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
    from .oe_strategy import AUTO_POLISH_ITERATIONS, DEFAULT_DESIGN_STARTS, DEFAULT_TIME_BUDGET_S, STRATEGIES

    if strategy not in STRATEGIES:
        raise InputError(f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    if strategy == "auto":
        design = DEFAULT_DESIGN_STARTS if design_starts is None else whole(design_starts, "design_starts", minimum=0)
        check_cap(design + 2, MAX_STARTS, "starts")
        budget = DEFAULT_TIME_BUDGET_S if time_budget is None else float(time_budget)
        if not (math.isfinite(budget) and budget > 0):
            raise InputError(f"time_budget must be a positive number of seconds, got {time_budget!r}")
        starts = 1
    starts = whole(starts, "starts", minimum=1)
    check_cap(starts, MAX_STARTS, "starts")
    iterations = whole(max_iter, "max_iter", minimum=1)
    check_cap(iterations, MAX_SOLVER_ITERATIONS, "max_iter")
    outputs, samples = np.atleast_2d(np.asarray(y)).shape  # the record's own checks follow in OutputErrorFit
    unknowns = model.d0 + (model.n_states if estimate_x0 else 0)
    check_oe_work("output-error fit", samples, outputs, unknowns, starts, iterations)
    t0 = time.perf_counter()
    polish = min(int(max_iter), AUTO_POLISH_ITERATIONS) if strategy == "auto" else max_iter
    problem = OutputErrorFit(model, w, y, controller=controller, excitation=excitation, estimate_x0=estimate_x0,
                             weights=weights, max_iter=polish)
    if strategy == "auto":
        return _fit_auto(problem, design, seed, budget, progress, t0)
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


def _fit_auto(problem: OutputErrorFit, design: int, seed: int, budget: float, progress, t0: float) -> OEResult:
    """The global strategy's starts (:func:`.oe_strategy.run_auto`), then IPOPT from the winner, stopped at the
    budget's end (the winner's own point is kept then, as when IPOPT does not lower its cost)."""
    from .oe_strategy import RELATIVE_TIE, run_auto

    outcome = run_auto(problem, design=design, seed=seed, time_budget=budget, progress=progress)
    d0 = problem.model.d0
    x = outcome["best"]["x"]
    best = {"x": x, "cost": outcome["best"]["cost"], "status": "polish", "iterations": 0, "success": False}
    polish = "not run: interrupted (Ctrl-C)" if outcome["interrupted"] else ""
    deadline = outcome["deadline"]
    if not outcome["interrupted"]:
        if time.process_time() >= deadline:
            polish = "not run: the time budget was spent"
            outcome["cut_short"].append("polish")
        else:
            timed_out = [False]

            def stop_at_deadline() -> None:
                if time.process_time() > deadline and not timed_out[0]:
                    timed_out[0] = True
                    problem.solver.interrupt.requested = True  # IPOPT stops at its next iteration

            problem.on_iteration = stop_at_deadline
            try:
                out = problem.solve_from(x[:d0] * problem.scale, x[d0:] if problem.estimate_x0 else None)
                best = out
                polish = f"IPOPT {out['status']} in {out['iterations']} iterations"
            except KeyboardInterrupt:
                if not timed_out[0]:
                    outcome["interrupted"] = True
                    polish = "stopped: interrupted (Ctrl-C)"
                else:
                    polish = "stopped at the end of the time budget"
                    outcome["cut_short"].append("polish")
            finally:
                problem.on_iteration = None
    runs = [{k: v for k, v in run.items() if k != "x"} for run in outcome["runs"]]
    finite = [r["cost"] for r in runs if math.isfinite(r["cost"])]
    low = min(finite) if finite else best["cost"]  # the landscape's best: the polish only refines the winner
    info = {"name": "auto", "planned": outcome["planned"], "ran": len(runs), "time_budget_s": budget,
            "cut_short": outcome["cut_short"], "interrupted": outcome["interrupted"], "polish": polish,
            "reached_best": sum(1 for c in finite if c <= low * (1 + RELATIVE_TIE)), "tie_relative": RELATIVE_TIE}
    result = _result(problem, best, runs, time.perf_counter() - t0)
    result.strategy = info
    if outcome["interrupted"]:
        result.status = f"interrupted (Ctrl-C): the best of {len(runs)} start(s) so far"
    return result


def _result(problem: OutputErrorFit, best: dict, runs: list, seconds: float) -> OEResult:
    model, d0 = problem.model, problem.model.d0
    x = best["x"]
    theta = x[:d0] * problem.scale
    x0 = x[d0:] if problem.estimate_x0 else None
    E, J = (np.array(v) for v in problem.residual(x))
    E = E.ravel()[: problem.data_rows]  # J keeps the prior rows: JᵀJ/σ̂² is the posterior information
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
    warnings += bound_warnings(model.parameters, theta)
    y_hat = problem.sim.simulate_numeric(theta, problem.w, x0)
    report = identifiability(_theta_information(H, d0) / max(sigma2, np.finfo(float).tiny), theta,
                             model.parameters.free_names, source="JᵀWJ/σ̂²")
    failed = []
    if not best["success"]:
        failed.append("IPOPT's polish did not run to its end (time budget)" if best["status"] == "polish" else
                      f"IPOPT stopped with {best['status']}")
    if cov is None:
        failed.append("JᵀWJ is singular (θ not determined)")
    if not report.all_determined:
        failed.append("the record does not determine θ: " + report.failures())
    if report.notes():
        warnings.append("identifiability: " + report.notes())
    status = "converged" if not failed else "not converged: " + "; ".join(failed)
    return OEResult(theta=theta, theta_std=std, correlation=corr, x0=x0, cost=best["cost"],
                    rms=np.sqrt(np.mean((problem.y - y_hat) ** 2, axis=1)).tolist(),
                    fit_percent=fit_percent(problem.y, y_hat), y_hat=y_hat, starts=runs, status=status,
                    solver_status=best["status"], iterations=best["iterations"], seconds=seconds, warnings=warnings,
                    identifiability=report, names=list(model.parameters.free_names))


def _theta_information(H: np.ndarray, d0: int) -> np.ndarray:
    """θ's block of the information with the initial state (when estimated) eliminated: the Schur complement."""
    if H.shape[0] == d0:
        return H
    Htt, Htx, Hxx = H[:d0, :d0], H[:d0, d0:], H[d0:, d0:]
    return Htt - Htx @ np.linalg.pinv(Hxx) @ Htx.T
