"""Offline output-error fit of nonlinear grey-box models (:mod:`greybox.nonlinear`): open loop, or in closed loop with
a known linear controller as it runs (:mod:`.nonlinear_loop`: RS with its own T or state space, saturation, delay),
by single or multiple shooting (:mod:`.shooting`), IPOPT with the Gauss–Newton Hessian.

The cost is Σ_i w_i/N Σ_k (y_i(k) − ŷ_i(k, θ))², ŷ the loop simulated from the excitation alone (the reference, or u
in open loop), w_i = 1/var(y_i) by default ("variance") or 1 ("equal"). θ's standard errors come from JᵀJ of the
single-shooting residuals at θ̂ (σ̂² (JᵀJ)⁻¹), with the correlation matrix; the result is the linear fit's
:class:`~greybox.fitting.oe_report.OEResult`, so the report, the JSON and the plot are the same.

The recursive laws (RLS-2, IGM, GM) need Γ'θ of a linear model; they do not apply to a nonlinear one.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import InputError
from greybox.nonlinear import NonlinearModel

from .forms import loop_excitation
from .nonlinear_loop import KnownController, loop_step
from .oe_report import OEResult, simulation_summary
from .oe_shooting import shooting_result
from .shooting import ShootingFit

__all__ = ["fit_nonlinear", "simulate_nonlinear", "validate_nonlinear", "WEIGHTS", "RECURSIVE_REFUSAL"]

WEIGHTS = ("variance", "equal")
RECURSIVE_REFUSAL = ("the recursive laws need Γ'θ of a linear model; a nonlinear model is fitted offline by "
                     "--algorithm oe")


def _problem(model: NonlinearModel, w, y, controller, excitation, *, estimate_x0=False, weights="variance",
             **options) -> ShootingFit:
    if weights not in WEIGHTS:
        raise InputError(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    excitation = loop_excitation(excitation, controller is not None)
    w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
    step, size = loop_step(model, controller, excitation)
    if w.shape[0] != step.size1_in(1):
        what = "inputs u" if controller is None else ("references r" if excitation == "reference" else "inputs")
        raise InputError(f"the record has {w.shape[0]} excitation rows, the loop needs {step.size1_in(1)} {what}")
    if y.shape[0] != step.size1_out(1):
        raise InputError(f"the record has {y.shape[0]} outputs, {model.source} {step.size1_out(1)}")
    x0 = np.zeros(size)
    x0[: len(model.states)] = model.x0
    spread = np.var(y, axis=1)
    weight = 1 / np.where(spread > 0, spread, 1.0) if weights == "variance" else np.ones(y.shape[0])
    lower, upper = model.parameters.bounds()
    return ShootingFit(step, w, y, x0=x0, lower=lower, upper=upper, weights=weight,
                       free_x0=range(len(model.states)) if estimate_x0 else (), name=model.source, **options)


def fit_nonlinear(model: NonlinearModel, w: ArrayLike, y: ArrayLike, *, controller: KnownController | None = None,
                  excitation: str | None = None, shooting: str = "single", segments: int | None = None,
                  estimate_x0: bool = False, weights: str = "variance", max_iter: int = 200,
                  theta0: ArrayLike | None = None, progress: Callable | None = None) -> OEResult:
    """Fit θ (and x0) of a nonlinear model by output error over the whole record.

    Parameters
    ----------
    model : NonlinearModel
        Its free parameters are θ, their bounds IPOPT's, their values θ(0).
    w, y : array_like
        Excitation (rows × N: u in open loop, r in closed loop) and outputs (p × N).
    controller : KnownController, optional
        None for open loop.
    excitation : {"reference", "input"}, optional
        Where w enters in closed loop (the reference by default).
    shooting : {"single", "multiple"}
        The NLP (:mod:`.shooting`).
    segments : int, optional
        K for multiple shooting.
    estimate_x0 : bool
        Estimate the plant's initial state (the controller starts at rest).
    weights : {"variance", "equal"}
        Output weights.
    max_iter : int
        IPOPT's iterations.
    theta0 : array_like, optional
        The start (the model's free values by default).
    progress : callable, optional
        ``progress(done, total)`` at every IPOPT iteration, on a scale of ``max_iter``.

    Returns
    -------
    OEResult
        θ̂, σ, correlation, fit, ŷ, status.

    Raises
    ------
    InputError
        For a bad record, controller or option.
    ComputationError
        When the loop's state is not finite at θ(0) or at the solution (naming the sample and θ).
    """
    t0 = time.perf_counter()
    d0 = model.parameters.d0
    if d0 == 0:
        raise InputError(f"{model.source}: the model has no free parameters to fit")
    problem = _problem(model, w, y, controller, excitation, estimate_x0=estimate_x0, weights=weights,
                       shooting=shooting, segments=segments, max_iter=max_iter)
    start = model.parameters.theta() if theta0 is None else np.asarray(theta0, float).ravel()
    return shooting_result(problem, model.parameters, start, n_plant=len(model.states), estimate_x0=estimate_x0,
                           max_iter=max_iter, progress=progress, started=t0)


def simulate_nonlinear(model: NonlinearModel, theta: ArrayLike, w: ArrayLike, *,
                       controller: KnownController | None = None, excitation: str | None = None,
                       x0: ArrayLike | None = None) -> np.ndarray:
    """ŷ (p × N) of the model in its loop at θ (the free parameters) from the excitation alone.

    Parameters
    ----------
    model : NonlinearModel
    theta : array_like
        The free parameters.
    w : array_like
        The excitation, rows × N.
    controller : KnownController, optional
    excitation : {"reference", "input"}, optional
    x0 : array_like, optional
        The plant's initial state (the model's by default).

    Returns
    -------
    numpy.ndarray
    """
    w = np.atleast_2d(np.asarray(w, float))
    excitation = loop_excitation(excitation, controller is not None)
    step, size = loop_step(model, controller, excitation)
    start = np.zeros(size)
    start[: len(model.states)] = model.x0 if x0 is None else np.asarray(x0, float)
    problem = ShootingFit(step, w, np.zeros((step.size1_out(1), w.shape[1])), x0=start,
                          lower=model.parameters.bounds()[0], upper=model.parameters.bounds()[1], name=model.source)
    problem.check_finite(np.asarray(theta, float))
    return problem.simulate(np.asarray(theta, float))[0]


def validate_nonlinear(model: NonlinearModel, theta: ArrayLike, w: ArrayLike, y: ArrayLike, *,
                       controller: KnownController | None = None, excitation: str | None = None,
                       x0: ArrayLike | None = None, source: str = "<validation>") -> dict:
    """Validation by simulation from the excitation alone (:func:`~greybox.fitting.oe_report.simulation_summary`).

    Parameters
    ----------
    model : NonlinearModel
    theta : array_like
        θ̂ (the free parameters).
    w, y : array_like
        Excitation and outputs of the validation data.
    controller : KnownController, optional
    excitation : {"reference", "input"}, optional
    x0 : array_like, optional
        The plant's initial state (the model's by default).
    source : str
        Where the data came from.

    Returns
    -------
    dict
    """
    y_hat = simulate_nonlinear(model, theta, w, controller=controller, excitation=excitation, x0=x0)
    return simulation_summary(y, y_hat, source, x0)
