"""The output-error fit's global strategy (``strategy="auto"``, the CLI's default): many cheap local descents from
well-spread starts, the best by **training** cost polished by IPOPT.

Starts, in this order:

1. the model file's values θ(0);
2. a black-box estimate mapped to the grey box (open loop only): a least-squares ARX model with as many states as the
   grey box (lags 0 … ⌈n/p⌉ of u, 1 … ⌈n/p⌉ of y), and θ fitted from θ(0) to its Markov parameters (its responses to
   an impulse on each input) by the same least squares;
3. a scrambled Sobol design (:class:`scipy.stats.qmc.Sobol`, seeded) in the model's bounds: log-uniform for a
   parameter whose bounds are both positive, uniform for other finite bounds, and for a parameter without two finite
   bounds θ(0)·e^{0.5 z} (z standard normal by the design's inverse CDF; z itself where θ(0) = 0), clipped to its
   bounds.

Each start is a bounded Levenberg–Marquardt descent on the residuals and exact Jacobian of
:class:`~greybox.fitting.oe_sensitivity.SensitivityResidual` (Gauss–Newton on the n_x × n_x normal equations, the
steps projected on the bounds), up to ``descent_iterations`` Jacobians; the ``refine`` best are then continued to
convergence. The start with the lowest training cost wins (never a validation score: validation must stay
independent) and IPOPT polishes it, exactly as a single start would be. A time budget
bounds the whole, in the process's CPU time (so that a loaded machine gives the same result, later): starts not
reached are not run (the report says how many ran), a descent running at the deadline stops where it is. Ctrl-C
stops the same way and returns the best so far, flagged ``interrupted``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from greybox.errors import ComputationError

__all__ = ["STRATEGIES", "DEFAULT_TIME_BUDGET_S", "DEFAULT_DESIGN_STARTS", "design_starts", "black_box_start",
           "run_auto", "AUTO_POLISH_ITERATIONS"]

STRATEGIES = ("auto", "single")
DEFAULT_TIME_BUDGET_S = 100.0
"""The cap on ``auto``'s starts and polish: a safety limit, not the plan (the CD-arm study's plan takes about a minute
on 2 cores and ends within 120 s with the set-up). The screening stops at 60 % of it, the continued descents at
85 %, the polish at 100 %; a phase cut short makes the result depend on the machine's speed, and the report says so."""
DEFAULT_DESIGN_STARTS = 16
"""Space-filling starts of ``auto`` (besides θ(0) and the black-box start), as many as the time budget allows."""
AUTO_POLISH_ITERATIONS = 100
"""IPOPT's iterations in ``auto``'s polish at most: the descents have converged or nearly (IPOPT's iteration costs
several of theirs)."""
RELATIVE_TIE = 1e-3  # starts whose cost is within 0.1 % of the best "reached the best"


def design_starts(problem, count: int, seed: int = 0) -> list[np.ndarray]:
    """``count`` space-filling starts in the model's bounds (scrambled Sobol, seeded; see the module's text).

    Parameters
    ----------
    problem : OutputErrorFit
        Gives θ(0) and the bounds.
    count : int
        Number of points.
    seed : int
        The scrambling seed.

    Returns
    -------
    list of numpy.ndarray
    """
    from scipy.stats import norm, qmc

    if count <= 0:
        return []
    theta0 = problem.model.parameters.theta()
    lower, upper = problem.model.parameters.bounds()
    d = theta0.size
    points = qmc.Sobol(d, scramble=True, seed=seed).random_base2(max(0, math.ceil(math.log2(count))))[:count]
    finite = np.isfinite(lower) & np.isfinite(upper)
    positive = finite & (lower > 0) & (upper > 0)
    z = norm.ppf(np.clip(points, 1e-6, 1 - 1e-6))
    free = np.where(theta0 != 0, theta0 * np.exp(0.5 * z), z)
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.exp(np.log(np.where(positive, lower, 1.0))
                      + points * (np.log(np.where(positive, upper, 1.0)) - np.log(np.where(positive, lower, 1.0))))
    uniform = np.where(finite, lower, 0.0) + points * np.where(finite, upper - lower, 0.0)
    out = np.where(positive, logs, np.where(finite, uniform, free))
    return [np.clip(row, lower, upper) for row in out]


def _arx_markov(u: np.ndarray, y: np.ndarray, order: int, impulses: np.ndarray) -> np.ndarray:
    """A MIMO ARX model y(k) = −Σ_{i=1..na} A_i y(k−i) + Σ_{j=0..na} B_j u(k−j) by least squares (na = ⌈order/p⌉),
    simulated on ``impulses`` (m × N): its Markov parameters laid out as a record."""
    p, m = y.shape[0], u.shape[0]
    na = max(1, math.ceil(order / p))
    N = y.shape[1]
    rows = [np.concatenate([-y[:, k - i] for i in range(1, na + 1)] + [u[:, k - j] for j in range(na + 1)])
            for k in range(na, N)]
    theta = np.linalg.lstsq(np.array(rows), y[:, na:].T, rcond=None)[0].T
    A = [theta[:, p * i : p * (i + 1)] for i in range(na)]
    B = [theta[:, p * na + m * j : p * na + m * (j + 1)] for j in range(na + 1)]
    out = np.zeros((p, impulses.shape[1]))
    for k in range(impulses.shape[1]):
        acc = sum(B[j] @ impulses[:, k - j] for j in range(na + 1) if k - j >= 0)
        acc = acc - sum(A[i - 1] @ out[:, k - i] for i in range(1, na + 1) if k - i >= 0)
        out[:, k] = acc
    return out


def black_box_start(problem, descend: Callable) -> np.ndarray | None:
    """θ fitted from θ(0) to the Markov parameters of an ARX model of the grey box's order (open loop only; None
    in closed loop or when the ARX model's response is not finite).

    Parameters
    ----------
    problem : OutputErrorFit
        The problem (its record gives the ARX model).
    descend : callable
        ``descend(residual, x_start) -> dict`` (the strategy's local least squares).

    Returns
    -------
    numpy.ndarray or None
    """
    from .oe_sensitivity import SensitivityResidual

    if problem.sim.kind != "open":
        return None
    m, N = problem.w.shape
    impulses = np.zeros((m, N))
    for j in range(m):
        impulses[j, j * (N // m)] = 1.0  # one impulse per input, each response given N/m samples to decay
    markov = _arx_markov(problem.w, problem.y, problem.model.n_states, impulses)
    if not np.all(np.isfinite(markov)) or np.max(np.abs(markov)) > 1e12:
        return None
    residual = SensitivityResidual(problem, impulses, markov)
    start = np.concatenate([problem.model.parameters.theta() / problem.scale, np.zeros(problem.nx - problem.model.d0)])
    out = descend(residual, start)
    return out["x"][: problem.model.d0] * problem.scale


def _descend(residual, x_start: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, iterations: int,
             deadline: float) -> dict:
    """One bounded Levenberg–Marquardt descent (Gauss–Newton steps damped by λ·diag(JᵀJ), projected on the bounds,
    accepted when the cost falls), up to ``iterations`` Jacobians; stops at ``deadline`` where it is. The normal
    equations are n_x × n_x: no factorisation of the tall Jacobian per step."""
    x = np.clip(np.asarray(x_start, float), lbx, ubx)
    E, J = residual.evaluate(x)
    cost = 0.5 * float(E @ E)
    if not math.isfinite(cost):
        return {"x": x, "cost": math.inf, "status": "not finite at the start", "iterations": 0}
    lam, status, k = 1e-3, "iteration limit", 0
    while k < iterations:
        k += 1
        if time.process_time() > deadline:
            status = "ran out of time"
            break
        g, H = J.T @ E, J.T @ J
        diag = np.maximum(np.diag(H), 1e-12 * max(1.0, float(np.max(np.diag(H)))))
        accepted = False
        while lam < 1e12:
            try:
                step = np.linalg.solve(H + lam * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            trial = np.clip(x + step, lbx, ubx)
            E_t, J_t = residual.evaluate(trial)
            cost_t = 0.5 * float(E_t @ E_t)
            if math.isfinite(cost_t) and cost_t < cost:
                accepted = True
                break
            lam *= 4
        if not accepted:
            status = "converged"  # no damped step lowers the cost: a local minimum (to round-off)
            break
        decrease = (cost - cost_t) / max(cost, 1e-300)
        x, E, J, cost = trial, E_t, J_t, cost_t
        lam = max(lam / 3, 1e-9)
        if decrease < 1e-10:
            status = "converged"
            break
    return {"x": x, "cost": cost, "status": status, "iterations": k}


def run_auto(problem, *, design: int = DEFAULT_DESIGN_STARTS, seed: int = 0, time_budget: float = DEFAULT_TIME_BUDGET_S,
             descent_iterations: int = 40, refine: int = 3, refine_iterations: int = 400,
             progress: Callable | None = None) -> dict:
    """The strategy's starts and descents on a built problem (the polish is the caller's).

    Parameters
    ----------
    problem : OutputErrorFit
        The problem.
    design : int
        Space-filling starts.
    seed : int
        The design's seed.
    time_budget : float
        Seconds of the process's CPU time for all starts (descents stop at it): a loaded machine takes longer in
        wall time but gives the same result.
    descent_iterations : int
        Jacobians per screening descent at most.
    refine : int
        The best starts after screening, each continued for up to ``refine_iterations`` more.
    refine_iterations : int
        Jacobians per continued descent at most.
    progress : callable, optional
        ``progress(done, total)`` after each start.

    Returns
    -------
    dict
        ``best`` (x, cost), ``runs`` (per start: origin, θ(0), θ, x, cost, status, iterations, seconds),
        ``planned`` (descents planned: starts and continuations), ``interrupted`` (Ctrl-C), ``cut_short`` (the
        phases the budget cut), ``deadline`` (the budget's end, in :func:`time.process_time` seconds).

    Raises
    ------
    ComputationError
        When no start reached a finite cost.
    """
    from .oe_sensitivity import SensitivityResidual

    t0, c0 = time.perf_counter(), time.process_time()  # wall time for the report, CPU time for the budget
    end = c0 + float(time_budget)
    deadline = c0 + 0.6 * float(time_budget)  # the screening's; the continued descents' is set below
    d0 = problem.model.d0
    lbx, ubx = problem.lbx, problem.ubx
    residual = SensitivityResidual(problem)
    zeros = np.zeros(problem.nx - d0)
    runs: list[dict] = []
    best = None
    interrupted = False
    planned = (2 if problem.sim.kind == "open" else 1) + int(design) + int(refine)
    done = [0]

    def descend(res, x, iterations=descent_iterations):
        return _descend(res, x, lbx, ubx, iterations, deadline)

    cut: list[str] = []

    def tick() -> None:
        done[0] += 1
        if progress is not None:
            progress(min(done[0], planned), planned)

    def attempt(origin: str, theta_start: np.ndarray) -> None:
        nonlocal best
        started = time.perf_counter()
        out = descend(residual, np.concatenate([np.asarray(theta_start, float) / problem.scale, zeros]))
        runs.append({"origin": origin, "theta0": np.asarray(theta_start, float).tolist(),
                     "theta": (out["x"][:d0] * problem.scale).tolist(), "x": out["x"], "cost": out["cost"],
                     "status": out["status"], "iterations": out["iterations"],
                     "seconds": time.perf_counter() - started})
        if math.isfinite(out["cost"]) and (best is None or out["cost"] < best["cost"]):
            best = {"x": out["x"], "cost": out["cost"]}
        tick()

    def carry_on(run: dict) -> None:
        nonlocal best
        started = time.perf_counter()
        out = descend(residual, run["x"], refine_iterations)
        if out["cost"] <= run["cost"]:
            run.update(x=out["x"], theta=(out["x"][:d0] * problem.scale).tolist(), cost=out["cost"],
                       status=out["status"], iterations=run["iterations"] + out["iterations"])
        run["seconds"] += time.perf_counter() - started
        if math.isfinite(run["cost"]) and run["cost"] < best["cost"]:
            best = {"x": run["x"], "cost": run["cost"]}
        tick()

    try:
        attempt("θ(0), the model file's values", problem.model.parameters.theta())
        if problem.sim.kind == "open" and time.process_time() < deadline:
            theta_bb = black_box_start(problem, descend)
            if theta_bb is not None and time.process_time() < deadline:
                attempt("black box: ARX Markov parameters", theta_bb)
        for k, theta_start in enumerate(design_starts(problem, int(design), seed)):
            if time.process_time() >= deadline:
                break
            attempt(f"Sobol point {k + 1}", theta_start)
        if len(runs) < planned - int(refine) or any(r["status"] == "ran out of time" for r in runs):
            cut.append("screening")
        done[0] = planned - int(refine)
        deadline = c0 + 0.85 * float(time_budget)
        for run in sorted((r for r in runs if math.isfinite(r["cost"])), key=lambda r: r["cost"])[: int(refine)]:
            if time.process_time() >= deadline:
                cut.append("continued descents")
                break
            carry_on(run)
            if run["status"] == "ran out of time":
                cut.append("continued descents")
    except KeyboardInterrupt:
        interrupted = True
    if best is None:
        if interrupted:
            raise KeyboardInterrupt
        raise ComputationError("output-error fit: no start reached a finite cost (the model is unstable on the record "
                               "at every start?); give θ(0) closer to the data or tighter bounds")
    return {"best": best, "runs": runs, "planned": planned, "interrupted": interrupted, "cut_short": sorted(set(cut)),
            "deadline": end, "seconds": time.perf_counter() - t0}
