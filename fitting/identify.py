"""Closed-loop identification as one call: run the adaptation, validate the estimate, report.

:func:`identify` (SISO, RS controller) and :func:`identify_mimo` (several outputs, state-space controller) return an
:class:`IdentificationReport`, a value with ``to_dict()`` (the JSON of ``greybox identify``), ``text()`` and
``plot()``.

The verdict (:func:`verdict`): "converged" only when every check behind it passes — θ̂ in D_s (the estimated closed
loop is stable), θ̂ settled (it moves less than ``settle_tolerance`` relative over the last quarter of the last
pass), the uncorrelation test |RN(i)| ≤ 2.17/√N for i = 1 … n + d (every output), and no parameter ending on a bound
of the model file, and, when the record holds the plant input u, the controller matching it (:func:`controller_match`),
and (SISO laws) every parameter determined by the record (:mod:`greybox.fitting.identifiability` of the output-error
information at θ̂, the model file's priors included). Otherwise the status names each failed check with its numbers, e.g.
``not converged: uncorrelation test failed, max |RN| 0.65 > 0.040``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import ComputationError
from greybox.limits import check_identify_work, check_step_work
from greybox.statespace import ParametricStateSpace

from .analysis import convexity, estimated_closed_loop, spr_check, spr_check_mimo, validate
from .identifiability import Identifiability, identifiability
from .identifier import GAIN_SAFETY, ClosedLoopIdentifier, gain_bound
from .identify_report import IdentificationReport
from .laws import LAWS, AdaptationLaw, PAASettings
from .mimo import MultivariableIdentifier, validate_mimo
from .monitor import SETTLE_FRACTION, PAAResult, check_record, predictor_memory
from .oe import OEReport

__all__ = ["IdentificationReport", "identify", "identify_mimo", "identify_records", "record_row", "RECORD_FIELDS",
           "verdict", "SETTLE_TOLERANCE", "controller_match", "CONTROLLER_MISMATCH"]

SETTLE_TOLERANCE = 0.01  # θ̂ has settled when max ‖θ̂(k) − θ̂(N)‖/‖θ̂(N)‖ over the settle window is below this
CONTROLLER_MISMATCH = 0.05  # the largest normalised equation error of the controller on a record's u (see below)


def controller_match(R: ArrayLike, S: ArrayLike, r: ArrayLike, y: ArrayLike, u: ArrayLike, *,
                     excitation: str = "reference", tolerance: float = CONTROLLER_MISMATCH) -> dict:
    """Does the controller S u = R (r − y) explain the record's u? The equation error of the controller on the record.

    With reference excitation the controller's law is S(q⁻¹) u(k) = R(q⁻¹) (r(k) − y(k)); with the excitation at the
    input, S (u − r) = −R y. The equation error v(k) = S u − R (r − y) (resp. S (u − r) + R y) needs no initial state
    (it is a finite filter; its first max(nR, nS) samples, which reach before the record, are dropped) and is zero for
    the record's own controller up to the noise on u. The mismatch is the normalised rms

        ρ = std(v) / max(std(S u), std(R e)),      e = r − y   (resp. u − r and −y),

    standard deviations so that constant offsets (an operating point, removed means) do not count: ρ ≈ 0 for the
    right controller, ρ = |1 − g| / max(1, |g|) for the right controller with its R scaled by g (so 10 % gain error
    gives 0.09), and ρ of order 1 for an unrelated one. ``tolerance`` (default :data:`CONTROLLER_MISMATCH` = 0.05)
    leaves room for a u recorded with noise or rounding 5 % (26 dB) below the control signal.

    Parameters
    ----------
    R, S : array_like
        The controller (q⁰ term first).
    r, y, u : array_like
        The record's excitation, output and plant input (1-D, the same length).
    excitation : {"reference", "input"}
        Where r enters.
    tolerance : float
        The largest ρ accepted.

    Returns
    -------
    dict
        ``mismatch`` (ρ), ``tolerance``, ``passed`` and ``samples`` (those compared).
    """
    from scipy.signal import lfilter

    R, S = np.asarray(R, dtype=float).ravel(), np.asarray(S, dtype=float).ravel()
    r, y, u = (np.asarray(v, dtype=float).ravel() for v in (r, y, u))
    if not r.size == y.size == u.size:
        from greybox.errors import InputError

        raise InputError(f"r, y and u have {r.size}, {y.size} and {u.size} samples; they need the same length")
    left, right = (u, r - y) if excitation == "reference" else (u - r, -y)
    Su, Re = lfilter(S, [1.0], left), lfilter(R, [1.0], right)
    skip = max(R.size, S.size) - 1
    Su, Re = Su[skip:], Re[skip:]
    scale = max(float(np.std(Su)), float(np.std(Re))) if Su.size else 0.0
    mismatch = float(np.std(Su - Re) / scale) if scale > 0 else 0.0
    return {"mismatch": mismatch, "tolerance": float(tolerance), "passed": bool(mismatch <= tolerance),
            "samples": int(Su.size)}


def verdict(result: PAAResult, in_ds: bool, uncorrelation: dict, at_bounds: dict[str, float], *,
            settle_tolerance: float = SETTLE_TOLERANCE, controller: dict | None = None,
            identified: Identifiability | None = None) -> tuple[str, dict]:
    """The status of a recursive run and the checks behind it.

    Parameters
    ----------
    result : PAAResult
        The run (its ``drift``).
    in_ds : bool
        θ̂ ∈ D_s.
    uncorrelation : dict
        ``rn`` (a list, or one list per output), ``threshold`` and ``passed``.
    at_bounds : dict
        Parameters whose final value is on a bound of the model file, with the bound.
    settle_tolerance : float
        The largest relative drift of θ̂ that counts as settled.
    controller : dict, optional
        :func:`controller_match` of the record's u, when the record holds u.
    identified : Identifiability, optional
        What the record determines (:func:`greybox.fitting.identifiability.identifiability`): "converged" needs
        every parameter determined.

    Returns
    -------
    status : str
        "converged", or "not converged: " and each failed check with its numbers.
    checks : dict
        ``converged``, ``in_Ds``, ``settled`` (drift, tolerance, window, passed), ``uncorrelation`` (max_rn,
        threshold, passed) and ``at_bounds``.
    """
    rn = np.abs(np.asarray(uncorrelation["rn"], dtype=float))
    max_rn = float(np.max(rn)) if rn.size else 0.0
    threshold = float(uncorrelation["threshold"])
    settled = bool(np.isfinite(result.drift) and result.drift <= settle_tolerance)
    failed = []
    if controller is not None and not controller["passed"]:
        failed.append(f"the controller does not match the record's u (normalised rms equation error "
                      f"{controller['mismatch']:.3g} > {controller['tolerance']:.3g}): is it the record's controller?")
    if not in_ds:
        failed.append("the estimated closed loop is outside D_s (unstable)")
    if not uncorrelation["passed"]:
        failed.append(f"uncorrelation test failed, max |RN| {max_rn:.3g} > {threshold:.3g}")
    if not settled:
        failed.append(f"θ̂ has not settled, it still moves by {100 * result.drift:.3g} % > "
                      f"{100 * settle_tolerance:.3g} % over the last {100 * SETTLE_FRACTION:.0f} % of the last pass")
    if at_bounds:
        failed.append("θ̂ ends on a bound of the model file: " + ", ".join(f"{k} = {v:.6g}" for k, v in at_bounds.items()))
    if identified is not None and not identified.all_determined:
        failed.append("the record does not determine θ: " + identified.failures())
    checks = {"converged": not failed, "in_Ds": bool(in_ds),
              "settled": {"drift": result.drift, "tolerance": settle_tolerance, "window_fraction": SETTLE_FRACTION,
                          "passed": settled},
              "uncorrelation": {"max_rn": max_rn, "threshold": threshold, "passed": bool(uncorrelation["passed"])},
              "at_bounds": at_bounds}
    if controller is not None:
        checks["controller"] = dict(controller)
    if identified is not None:
        checks["identifiability"] = {"passed": identified.all_determined, "undetermined": list(identified.undetermined)}
    return ("converged" if not failed else "not converged: " + "; ".join(failed)), checks


def _at_bounds(model: ParametricStateSpace, theta: np.ndarray) -> dict[str, float]:
    """The free parameters that end on (within 1e-9 relative of) a bound, with the bound."""
    lower, upper = model.parameters.bounds()
    out = {}
    for name, value, lo, hi in zip(model.parameters.free_names, theta, lower, upper):
        for bound in (lo, hi):
            if np.isfinite(bound) and abs(value - bound) <= 1e-9 * max(1.0, abs(bound)):
                out[name] = float(bound)
    return out


def _gain_note(bound: dict) -> str:
    """What the stable-gain estimate says about the law's gain (:func:`greybox.fitting.identifier.gain_bound`)."""
    head = f"{bound['gain']} = {bound['value']:.4g}"
    what = "2 / max ‖Γ'θᵀφ‖² at θ̂(0)" if bound["gain"] == "alpha" else "2 min (1 + α2‖φ‖²)/‖Γ'θᵀφ‖² at θ̂(0)"
    if bound["exceeded"]:
        return (f"{head} exceeds the stable-gain estimate {bound['bound']:.4g} ({what}, measured regressor): expect "
                "divergence, lower it")
    return (f"{head} is above 1/{GAIN_SAFETY:g} of the stable-gain estimate {bound['bound']:.4g} ({what}, measured "
            "regressor): the estimate is not a divergence threshold (gains down to 0.39 × it have diverged), it may "
            f"diverge; below {bound['caution_above']:.4g} is the cautious range")


def _run_warnings(result: PAAResult, bound: dict | None) -> list[str]:
    notes = []
    if bound and (bound["exceeded"] or bound["caution"]):
        notes.append(_gain_note(bound))
    for name, count in result.bound_hits.items():
        notes.append(f"θ̂ was held at a bound of {name} (model file) at {count} samples")
    return notes

#: The columns of a batch summary row (:func:`record_row`), in order; the θ̂ entries follow them.
RECORD_FIELDS = ("data", "status", "message", "algorithm", "samples", "final_eps_rms", "uncorrelation_max", "in_Ds",
                 "json")


_WARNED: set[str] = set()


def _deprecated(old: str, new: str) -> None:
    """One DeprecationWarning per old call form and process."""
    if old not in _WARNED:
        import warnings

        _WARNED.add(old)
        warnings.warn(f"{old} is deprecated; use {new}", DeprecationWarning, stacklevel=3)


def _law_settings(algorithm: str | None, settings: PAASettings | AdaptationLaw | None):
    """The adaptation law from ``algorithm`` or ``settings`` (refused when they disagree); "mimo" is RLS-2's."""
    from greybox.errors import InputError

    law = "rls2" if algorithm == "mimo" else algorithm
    if settings is None:
        if law is not None and law not in LAWS:
            raise InputError(f"algorithm must be one of {', '.join(LAWS)} (the recursive laws), 'mimo' (the "
                             f"multivariable RLS (2.30)) or 'oe' (the offline output-error fit), got {algorithm!r}")
        return PAASettings(algorithm=law or "rls2")
    name = settings.algorithm if isinstance(settings, PAASettings) else getattr(settings, "name", None)
    if law is not None and name is not None and name != law:
        raise InputError(f"algorithm={algorithm!r} but the settings are for {name!r}: give one of them")
    return settings


def _rows(rec, name: str, count: int) -> np.ndarray:
    """``count`` signals of a record as rows: ``name`` alone for one, else name1 … name<count>."""
    names = [name] if count == 1 else [f"{name}{i}" for i in range(1, count + 1)]
    return np.vstack([rec.signal(n) for n in names])


def _is_pair(record: object) -> bool:
    return isinstance(record, (tuple, list)) and len(record) == 2


def _siso_record(record: object, model: ParametricStateSpace, w_name: str, y_name: str):
    """A :class:`greybox.record.Record` of a SISO record: any form of :func:`.forms.as_record`, or a pair (w, y)."""
    from greybox.record import Record

    from .forms import as_record

    if _is_pair(record):
        return Record({w_name: np.ravel(record[0]), y_name: np.ravel(record[1])}, Ts=model.Ts)
    return as_record(record, Ts=model.Ts)


def _record_arrays(record: object, model: ParametricStateSpace, w_name: str, w_rows: int, y_name: str,
                   data_source: str | None) -> tuple[np.ndarray, np.ndarray, str]:
    """(w, y, source) as rows × N arrays from a pair of arrays (w, y) or a record whose signals are w/y or w1…, y1…."""
    from .forms import as_record

    if _is_pair(record):
        w, y = (np.atleast_2d(np.asarray(v, dtype=float)) for v in record)
        return w, y, "<arrays>" if data_source is None else data_source
    rec = as_record(record, Ts=model.Ts)
    return (_rows(rec, w_name, w_rows), _rows(rec, y_name, model.n_outputs),
            rec.source if data_source is None else data_source)


def identify(model: ParametricStateSpace, record: object, controller: object = None, *legacy: ArrayLike,
             algorithm: str | None = None, settings: PAASettings | AdaptationLaw | None = None,
             excitation: str | None = None, signals: tuple[str, str] | None = None, theta0: ArrayLike | None = None,
             passes: int = 1, history: bool = True, progress: Callable | None = None,
             settle_tolerance: float = SETTLE_TOLERANCE, theta_true: ArrayLike | None = None,
             covariance: bool = True, model_source: str = "<model>", data_source: str | None = None,
             **oe_options: object) -> IdentificationReport | OEReport:
    """Identify θ of a model from a record and its controller, then validate and give the verdict (:func:`verdict`):
    one call for the SISO laws, the multivariable law and the offline output-error fit.

    The recursive closed-loop output-error laws (``algorithm`` "rls2", "igm1", "igm2", "gm2", "gm2n") need an RS
    controller and a SISO model; "mimo" (the default for a model with several inputs or outputs, or a state-space
    controller) is the multivariable RLS (2.30); ``algorithm="oe"`` is the offline output-error fit
    (:func:`greybox.fitting.oe.fit_output_error`), in closed loop or, with ``controller=None``, in open loop from the
    record's u. The old form ``identify(model, R, S, r, y, ...)`` still works, with a DeprecationWarning.

    Parameters
    ----------
    model : ParametricStateSpace
        Strictly proper model (a feedthrough is allowed for "oe"); θ̂(0) is its parameter values unless ``theta0`` is
        given.
    record : Record, mapping, pandas.DataFrame, str, Path or (w, y)
        The data (:func:`greybox.fitting.forms.as_record`): signals r and y in closed loop, u and y in open loop
        (several channels: r1 …, u1 …, y1 …), or a pair of arrays (w, y), rows × N. A SISO closed-loop record that
        also holds u is checked against the controller (:func:`controller_match`).
    controller : RSController, (R, S), (R, S, Ts), control.TransferFunction, scipy.signal.dlti, str, Path, \
(A_c, B_c, C_c, D_c) or None
        The controller e ↦ u: an RS form (:func:`greybox.fitting.forms.as_controller`), a state-space controller
        (:func:`greybox.fitting.forms.as_state_space`; "mimo" and "oe"), or None for open loop ("oe" only).
    *legacy : array_like
        r, y of the deprecated form ``identify(model, R, S, r, y)`` (then ``record`` is R and ``controller`` is S).
    algorithm : str, optional
        A law of :data:`greybox.fitting.laws.LAWS` ("rls2" (default), "igm1", "igm2", "gm2", "gm2n"), "mimo" or "oe".
    settings : PAASettings or AdaptationLaw, optional
        The adaptation law and its gains (``algorithm`` alone gives the law's defaults; "mimo" takes RLS-2's).
    excitation : {"reference", "input"}, optional
        Where r enters (:func:`greybox.fitting.forms.loop_excitation`: the reference in closed loop, the input in open
        loop).
    signals : (str, str), optional
        The names of the excitation and output signals in the record (default ("r", "y"), open loop ("u", "y")).
    theta0 : array_like or dict, optional
        θ̂(0): the d0 free parameters in the model's order, or a dict by name (the others at the model file's
        values); the model file's values by default.
    passes : int
        Passes over the record (recursive laws).
    history : bool
        Keep θ̂(k) and ε°(k) (needed by :meth:`IdentificationReport.plot`); the verdict does not depend on it.
    progress : callable, optional
        ``progress(done, total)`` while the record runs.
    settle_tolerance : float
        The relative drift of θ̂ below which it has settled.
    theta_true : array_like, optional
        The true θ (drawn dashed in the plot).
    covariance : bool
        Compute θ̂'s output-error covariance σ̂²(JᵀJ)⁻¹ (then ``report.theta[name].std``; SISO laws).
    model_source, data_source : str
        Names for the report (``data_source`` defaults to the record's source).
    **oe_options
        For "oe": ``estimate_x0``, ``starts``, ``seed``, ``weights``, ``max_iter`` of
        :func:`greybox.fitting.oe.fit_output_error`.

    Returns
    -------
    IdentificationReport or OEReport
        An :class:`greybox.fitting.oe.OEReport` for ``algorithm="oe"``.

    Raises
    ------
    InputError
        When the model, controller, settings or record are not valid (a missing signal is named), the sampling periods
        disagree, open loop is asked of a recursive law, or r is not persistently exciting enough.
    ComputationError
        When the adaptation diverges (the sample is named).
    """
    from greybox.errors import InputError

    from .forms import as_controller, is_state_space, loop_excitation, theta_and_covariance
    from .responses import output_error_information

    if legacy:
        if len(legacy) != 2:
            raise InputError("the old form is identify(model, R, S, r, y): give r and y, or a Record")
        _deprecated("identify(model, R, S, r, y)", "identify(model, {'r': r, 'y': y}, (R, S))")
        R, S = record, controller
        record, controller = {"r": legacy[0], "y": legacy[1]}, (R, S)
        r_arr, y_arr = (np.asarray(v, dtype=float).ravel() for v in legacy)
        if r_arr.size != y_arr.size:
            raise InputError(f"r has {r_arr.size} samples, y has {y_arr.size}")
    algorithm = algorithm.lower() if isinstance(algorithm, str) else algorithm
    multivariable = algorithm == "mimo" or (algorithm != "oe" and (not model.is_siso or is_state_space(controller)))
    w_name, y_name = signals or ("r", "y")
    if algorithm != "oe" and not multivariable:  # the SISO laws: record and controller checked before anything else
        rec = _siso_record(record, model, w_name, y_name)
        K = as_controller(controller, Ts=model.Ts)
    if theta0 is not None:  # a vector of the d0 free parameters or a dict by name, finite: checked before any work
        theta0 = theta_and_covariance(model, theta0)[0]
    if algorithm == "oe":
        excitation = loop_excitation(excitation, controller is not None)
        return _identify_oe(model, record, controller, excitation, signals, theta0, model_source, data_source,
                            oe_options)
    if oe_options:
        raise InputError(f"{', '.join(oe_options)}: options of algorithm='oe' only")
    if controller is None:
        raise InputError("controller=None (open loop) is for algorithm='oe'; the recursive laws identify in closed loop "
                         "with a known controller")
    excitation = loop_excitation(excitation, True)
    settings = _law_settings(algorithm, settings)
    if multivariable:
        return _identify_mimo(model, record, controller, settings, excitation, (w_name, y_name), theta0, passes,
                              history, progress, settle_tolerance, model_source, data_source)
    source = rec.source if data_source is None else data_source
    r, y = np.array(rec.signal(w_name)), np.array(rec.signal(y_name))
    R, S = K.R, K.S
    memory = predictor_memory(model.n_states, model.delay, R, S)
    # the run's own check, before anything compiles
    check_record(r, model.d0, memory, passes, order=min(model.d0, 2 * model.n_states))
    check_identify_work(f"{source}: identify", model.delay, r.size, passes)
    check_step_work(f"{source}: identify", model.n_states, 1, 1, model.d0, r.size, passes)
    ident = ClosedLoopIdentifier(model, R, S, excitation=excitation, settings=settings)
    theta0, blocks = _prior_start(model, ident, theta0, r, y, (R, S), excitation)
    bound = gain_bound(ident, r, y, theta0)
    try:
        result = ident.run(r, y, theta0=theta0, passes=passes, history=history, progress=progress, blocks=blocks)
    except ComputationError as exc:
        if bound and bound["exceeded"]:
            raise ComputationError(f"{exc} ({bound['gain']} = {bound['value']:.4g} exceeds the stable-gain estimate "
                                   f"{bound['bound']:.4g} from the record)") from None
        if bound and bound["caution"]:
            raise ComputationError(f"{exc} ({bound['gain']} = {bound['value']:.4g} is above 1/{GAIN_SAFETY:g} of the "
                                   f"stable-gain estimate {bound['bound']:.4g} from the record, which is not a "
                                   "divergence threshold)") from None
        raise
    check = validate(model, result.theta, R, S, r, y, excitation=excitation)
    n = model.n_states
    validation = {**check,
                  "spr": spr_check(S, estimated_closed_loop(model, result.theta, R, S), ident.law.lambda2_max),
                  "convexity": convexity(model, result.theta, R, S, r, y, excitation=excitation)}
    match = None
    if "u" in rec and "u" not in (w_name, y_name):  # the record's plant input: does the controller explain it?
        match = controller_match(R, S, r, y, rec.signal("u"), excitation=excitation)
    cov = identified = None
    if covariance and check["in_Ds"]:
        info = output_error_information(model, result.theta, {w_name: r, y_name: y}, K, excitation=excitation,
                                        signals=(w_name, y_name))
        prior_sigma = model.parameters.priors()[1]
        info = info + np.diag(1 / prior_sigma ** 2)  # the priors' information (0 where none)
        if np.all(np.isfinite(info)):
            identified = identifiability(info, result.theta, model.parameters.free_names,
                                         source="output-error JᵀJ/σ̂² at θ̂" + (" with the priors"
                                                                               if np.isfinite(prior_sigma).any() else ""))
            cov = np.linalg.inv(info) if np.linalg.cond(info) <= 1e14 else None
    status, checks = verdict(result, check["in_Ds"], check["uncorrelation"], _at_bounds(model, result.theta),
                             settle_tolerance=settle_tolerance, controller=match, identified=identified)
    truth = None if theta_true is None else np.asarray(theta_true, dtype=float).ravel()
    if truth is not None and truth.size != model.d0:
        raise InputError(f"theta_true has {truth.size} values, the model {model.d0}")
    return IdentificationReport(model=model_source, data=source, result=result, law=ident.law.to_dict(),
                                parameter_names=model.parameters.free_names,
                                gamma={"a": result.gamma[:n].tolist(), "b": result.gamma[n:].tolist()},
                                validation=validation, status=status, checks=checks,
                                warnings=_run_warnings(result, bound) + (
                                    ["identifiability: " + identified.notes()]
                                    if identified is not None and identified.notes() else []),
                                gain_bound=bound, covariance=cov,
                                theta_true=truth, identifiability=identified,
                                gain_identifiability=_gain_identifiability(model, result, ident.law))


def _prior_start(model: ParametricStateSpace, ident: ClosedLoopIdentifier, theta0, r, y, controller, excitation):
    """θ̂(0) and RLS-2's F(0) from the model file's priors: the parameters with a prior start at its mean, and
    F(0)⁻¹ = I/f0 + σ̂² Γ'θ⁺ᵀ diag(1/σ_p²) Γ'θ⁺ (the prior's information carried to Γ, Γ'θ at θ̂(0); σ̂² the output
    error's variance at θ̂(0), an upper bound on the noise), so that σ̂²F(0) is the prior's covariance of Γ. The gradient
    laws have no gain matrix: they only start at the mean. (None, None) without priors."""
    mean, sigma = model.parameters.priors()
    has = np.isfinite(sigma)
    if not has.any():
        return theta0, None
    start = model.parameters.theta() if theta0 is None else np.array(theta0, dtype=float)
    start[has] = mean[has]
    law = ident.law
    if "F" not in law.blocks(model.n_states, model.d0, 1, 1):
        return start, None
    from .oe_simulator import LoopSimulator

    y_hat = LoopSimulator(model, controller, excitation, r.size).simulate_numeric(start, r[None])[0]
    noise = float(np.mean((y - y_hat) ** 2))
    J = np.array(model.gamma_function(jacobian=True)(start)[1])
    pinv = np.linalg.pinv(J)
    info = pinv.T @ np.diag(np.where(has, 1 / np.where(has, sigma, 1.0) ** 2, 0.0)) @ pinv
    F0 = np.linalg.inv(np.eye(J.shape[0]) / law.f0 + noise * info)
    return start, {"F": (0.5 * (F0 + F0.T)).ravel(order="F")}


def _gain_identifiability(model: ParametricStateSpace, result: PAAResult, law) -> Identifiability | None:
    """RLS-2's own view: the information Γ'θᵀ F(N)⁻¹ Γ'θ / (λ2 σ̂²) of its adaptation gain (F(N)⁻¹ = λ1 F(N−1)⁻¹ +
    λ2 φφᵀ (2.29) accumulates the regressor's excitation), σ̂ the a-posteriori ε rms; None for the gradient laws."""
    F = result.law_state.get("F")
    sigma = result.final_eps_post_rms
    if F is None or not (math.isfinite(sigma) and sigma > 0):
        return None
    m = int(round(math.sqrt(F.size)))
    F = F.reshape(m, m, order="F")
    J = np.array(model.gamma_function(jacobian=True)(result.theta)[1])
    try:
        info = J.T @ np.linalg.solve(F, J) / (float(getattr(law, "lambda2", 1.0) or 1.0) * sigma ** 2)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(info)):
        return None
    return identifiability(info, result.theta, model.parameters.free_names, source="RLS-2 Γ'θᵀF(N)⁻¹Γ'θ/σ̂²")


def _identify_oe(model, record, controller, excitation, signals, theta0, model_source, data_source,
                 options) -> OEReport:
    """``identify(..., algorithm="oe")``: the offline output-error fit and its validation by simulation."""
    from greybox.errors import InputError

    from .forms import as_controller, as_state_space, is_state_space
    from .oe import fit_output_error, validate_simulation
    from .oe_report import training_source

    allowed = {"estimate_x0", "starts", "seed", "weights", "max_iter"}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise InputError(f"unknown option {unknown[0]!r} of algorithm='oe' (it takes {', '.join(sorted(allowed))})")
    if theta0 is not None:
        model = model.with_parameters(model.parameters.with_theta(np.asarray(theta0, float)))
    if controller is None:
        loop, description = None, "open loop"
    elif is_state_space(controller) or not model.is_siso:
        loop = as_state_space(controller, model)
        description = f"closed loop with a state-space controller, excitation at the {excitation}"
    else:
        K = as_controller(controller, Ts=model.Ts)
        loop, description = (K.R, K.S), f"closed loop with {K.name}, excitation at the {excitation}"
    w_name, y_name = signals or (("u", "y") if loop is None else ("r", "y"))
    rows = model.n_inputs if loop is None or excitation == "input" else model.n_outputs
    w, y, source = _record_arrays(record, model, w_name, rows, y_name, data_source)
    result = fit_output_error(model, w, y, controller=loop, excitation=excitation, **options)
    validation = validate_simulation(model, result.theta, w, y, controller=loop, excitation=excitation,
                                     estimate_x0=bool(options.get("estimate_x0", False)), source=training_source(source))
    return OEReport(model=model_source, data=source, names=model.parameters.free_names, result=result,
                    loop=description, validation=validation)


def _identify_mimo(model, record, controller, settings, excitation, signals, theta0, passes, history, progress,
                   settle_tolerance, model_source, data_source) -> IdentificationReport:
    """``identify`` with the multivariable law (2.30): the run, the uncorrelation test per output, D_s, SPR and the
    verdict."""
    from .forms import as_state_space

    loop = as_state_space(controller, model)
    rows = model.n_inputs if excitation == "input" else model.n_outputs
    r, y, source = _record_arrays(record, model, signals[0], rows, signals[1], data_source)
    check_record(r, model.d0, model.delay + model.n_states, passes)
    check_identify_work(f"{source}: identify", model.delay, r.shape[1], passes)
    check_step_work(f"{source}: identify", model.n_states, model.n_inputs, model.n_outputs, model.d0, r.shape[1],
                    passes)
    ident = MultivariableIdentifier(model, loop, excitation=excitation, settings=settings)
    result = ident.run(r, y, theta0=theta0, passes=passes, history=history, progress=progress)
    A, B = model.polynomials(result.theta)
    check = validate_mimo(model, result.theta, ident.controller, r, y, excitation=excitation)
    validation = {**check, "spr": spr_check_mimo(model, result.theta, ident.controller, ident.law.lambda2_max)}
    status, checks = verdict(result, check["in_Ds"], check["uncorrelation"], _at_bounds(model, result.theta),
                             settle_tolerance=settle_tolerance)
    return IdentificationReport(model=model_source, data=source, result=result, law=ident.law.to_dict(),
                                parameter_names=model.parameters.free_names,
                                gamma={"a": A[1:].tolist(), "b": B[:, :, 1:].tolist()}, validation=validation,
                                status=status, checks=checks, outputs=model.n_outputs,
                                warnings=_run_warnings(result, None))


def identify_mimo(model: ParametricStateSpace, controller: tuple, r: ArrayLike, y: ArrayLike, *,
                  data_source: str = "<data>", **options: object) -> IdentificationReport:
    """Deprecated: ``identify(model, (r, y), controller, algorithm="mimo", ...)``.

    Parameters
    ----------
    model : ParametricStateSpace
        A strictly proper model with p outputs and m inputs.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c) of the controller e ↦ u.
    r, y : array_like
        Records, (m or p) × N and p × N.
    data_source : str
        The record's name for the report.
    **options
        The keywords of :func:`identify`.

    Returns
    -------
    IdentificationReport
    """
    _deprecated("identify_mimo(model, controller, r, y)", "identify(model, (r, y), controller, algorithm='mimo')")
    return identify(model, (r, y), tuple(controller), algorithm="mimo", data_source=data_source, **options)


def _identify_task(model: ParametricStateSpace, record: object, controller: object, options: dict) -> dict:
    """Worker: one record's identification, its report's JSON."""
    return identify(model, record, controller, history=False, **options).to_dict()


def identify_records(model: ParametricStateSpace, records: list, controller: object, *, algorithm: str | None = None,
                     settings: PAASettings | AdaptationLaw | None = None, excitation: str | None = None,
                     theta0: ArrayLike | None = None, passes: int = 1, settle_tolerance: float = SETTLE_TOLERANCE,
                     model_source: str | None = None, executor=None, on_result=None, progress=None) -> list:
    """:func:`identify` of one model on several records, one task per record (see :mod:`greybox.parallel`).

    Parameters
    ----------
    model : ParametricStateSpace
        The model (pickled to the workers, which compile the step once each).
    records : list
        The records, each a form :func:`identify` takes (a :class:`greybox.record.Record`, a mapping, a pair of
        arrays; the caller reads the files).
    controller : object
        The controller, the same for every record (any form of :func:`identify` but None).
    algorithm, settings, excitation, theta0, passes, settle_tolerance
        As for :func:`identify` (the recursive laws and "mimo").
    model_source : str, optional
        The model's name in the reports (default: the model's source).
    executor : concurrent.futures.Executor, optional
        Where the tasks run (this process by default).
    on_result : callable, optional
        ``on_result(index, result)`` as each record finishes (write its JSON here).
    progress : callable, optional
        ``progress(done, total, index)``.

    Returns
    -------
    list
        Per record, the report's JSON (:meth:`IdentificationReport.to_dict`) or the exception it raised.

    Raises
    ------
    InputError
        For ``algorithm="oe"`` (its report has no verdict row: fit one record at a time).
    """
    from greybox.errors import InputError
    from greybox.parallel import SerialExecutor, run_tasks

    if isinstance(algorithm, str) and algorithm.lower() == "oe":
        raise InputError("identify_records runs the recursive laws; fit output error one record at a time")
    options = {"algorithm": algorithm, "settings": settings, "excitation": excitation, "theta0": theta0,
               "passes": passes, "settle_tolerance": settle_tolerance,
               "model_source": model_source or model.source or "<model>"}
    arguments = [(model, record, controller, options) for record in records]
    return run_tasks(executor or SerialExecutor(), _identify_task, arguments, on_result=on_result,
                     progress=progress)


def record_row(record: str, result) -> dict:
    """The summary row of one record's result (a report's JSON or an exception).

    Parameters
    ----------
    record : str
        The record's file.
    result : dict or BaseException
        From :func:`identify_records`.

    Returns
    -------
    dict
        The :data:`RECORD_FIELDS`, with the θ̂ entries after them.
    """
    from greybox.errors import InputError

    if isinstance(result, BaseException):
        status = "input error" if isinstance(result, InputError) else "failed"
        return {"data": record, "status": status, "message": str(result)}
    return {"data": record, "status": result["status"], "message": "", "algorithm": result["algorithm"],
            "samples": result["samples"], "final_eps_rms": result["final_eps_rms"],
            "uncorrelation_max": result["checks"]["uncorrelation"]["max_rn"], "in_Ds": result["validation"]["in_Ds"],
            **result["theta"]}
