"""Output-error fits by the generic shooting NLP (:mod:`.shooting`): the result of one solve as an
:class:`~greybox.fitting.oe_report.OEResult` (shared by the nonlinear fit and the linear one), and the linear
grey-box fit by multiple (or single) shooting, ``greybox identify MODEL.toml … --algorithm oe --shooting multiple``.

The linear loop is :class:`~greybox.fitting.oe_simulator.LoopSimulator`'s, its step written as a function of θ
(:meth:`~greybox.fitting.oe_simulator.LoopSimulator.theta_step`); one start from the model file's values (the
multi-start strategy is :func:`~greybox.fitting.oe.fit_output_error`'s).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import InputError
from greybox.statespace import ParametricStateSpace

from .forms import loop_excitation
from .oe_report import OEResult, bound_warnings, fit_percent
from .oe_simulator import LoopSimulator
from .shooting import ShootingFit, parameter_statistics

__all__ = ["shooting_result", "fit_output_error_shooting"]


def shooting_result(problem: ShootingFit, parameters, start: np.ndarray, *, n_plant: int, estimate_x0: bool,
                    max_iter: int, progress: Callable | None = None, started: float | None = None) -> OEResult:
    """Solve ``problem`` from θ(0) = ``start`` and report it: θ̂, σ and the correlation from the single-shooting JᵀJ,
    the fit, the bound and continuity warnings, the status.

    Parameters
    ----------
    problem : ShootingFit
    parameters : ParameterSet
        The free parameters (names, bounds).
    start : numpy.ndarray
        θ(0).
    n_plant : int
        The plant's states (the first of the loop state; x0 reports them).
    estimate_x0 : bool
        Whether x0 was estimated.
    max_iter : int
        IPOPT's iteration limit (the progress scale).
    progress : callable, optional
        ``progress(done, total)`` per IPOPT iteration.
    started : float, optional
        ``time.perf_counter()`` when the fit began (the solve's start by default).

    Returns
    -------
    OEResult
    """
    t0 = time.perf_counter() if started is None else started
    count = [0]

    def tick() -> None:
        count[0] += 1
        if progress is not None:
            progress(min(count[0], int(max_iter)), int(max_iter))

    problem.on_iteration = tick
    solution = problem.solve(start)
    E, J = problem.jacobian(solution.theta, solution.x0)
    theta = solution.theta
    std, corr, determined = parameter_statistics(E, J, theta.size)
    warnings = bound_warnings(parameters, theta)
    if solution.defect > 1e-6:
        warnings.append(f"multiple shooting ended with a continuity defect of {solution.defect:.2g} (relative)")
    y_hat, _ = problem.simulate(theta, solution.x0)
    failed = [] if solution.success else [f"IPOPT stopped with {solution.status}"]
    if not determined:
        failed.append("JᵀWJ is singular (θ not determined)")
    status = "converged" if not failed else "not converged: " + "; ".join(failed)
    return OEResult(theta=theta, theta_std=std, correlation=corr, x0=solution.x0[:n_plant] if estimate_x0 else None,
                    cost=solution.cost, rms=np.sqrt(np.mean((problem.y - y_hat) ** 2, axis=1)).tolist(),
                    fit_percent=fit_percent(problem.y, y_hat), y_hat=y_hat,
                    starts=[{"theta0": np.asarray(start).tolist(), "cost": solution.cost, "status": solution.status,
                             "iterations": solution.iterations}],
                    status=status, solver_status=solution.status, iterations=solution.iterations,
                    seconds=time.perf_counter() - t0, warnings=warnings, names=list(parameters.free_names))


def fit_output_error_shooting(model: ParametricStateSpace, w: ArrayLike, y: ArrayLike, *,
                              controller: tuple | None = None, excitation: str | None = None,
                              shooting: str = "multiple", segments: int | None = None, estimate_x0: bool = False,
                              weights: str = "variance", max_iter: int = 200,
                              progress: Callable | None = None) -> OEResult:
    """The linear output-error fit by the shooting NLP (one start, θ(0) the model file's values).

    Parameters
    ----------
    model : ParametricStateSpace
    w, y : array_like
        Excitation (rows × N) and outputs (p × N).
    controller : None or tuple
        None, (R, S) or (A_c, B_c, C_c, D_c), as :func:`~greybox.fitting.oe.fit_output_error`.
    excitation : {"reference", "input"}, optional
    shooting : {"single", "multiple"}
    segments : int, optional
        K (multiple shooting).
    estimate_x0 : bool
    weights : {"variance", "equal"}
    max_iter : int
    progress : callable, optional

    Returns
    -------
    OEResult

    Raises
    ------
    InputError
        For a bad record, controller or option.
    ComputationError
        When the loop overflows at θ(0) or at the solution.
    """
    t0 = time.perf_counter()
    if weights not in ("variance", "equal"):
        raise InputError(f"weights must be one of variance, equal, got {weights!r}")
    if model.d0 == 0:
        raise InputError("the model has no free parameters to fit")
    w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
    sim = LoopSimulator(model, controller, loop_excitation(excitation, controller is not None), y.shape[1])
    spread = np.var(y, axis=1)
    weight = 1 / np.where(spread > 0, spread, 1.0) if weights == "variance" else np.ones(y.shape[0])
    lower, upper = model.parameters.bounds()
    problem = ShootingFit(sim.theta_step(), w, y, x0=np.zeros(sim.size), lower=lower, upper=upper, weights=weight,
                          free_x0=range(model.n_states) if estimate_x0 else (), shooting=shooting,
                          segments=segments, max_iter=max_iter, name="output-error fit")
    return shooting_result(problem, model.parameters, model.parameters.theta(), n_plant=model.n_states,
                           estimate_x0=estimate_x0, max_iter=max_iter, progress=progress, started=t0)
