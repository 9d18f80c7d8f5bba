"""Fitting S-curves to measured data: CasADi nlpsol with IPOPT, exact derivatives, bounds, scaled parameters.

Problem: minimise ½ Σ_i (e_F(Δz_i; θ) − e_i)² over the free pick-up parameters θ within their bounds. The optimiser
works on x = θ / scale, each scale taken from the start value or from the data (the offset from the signal's span, Δz0
from the peak spacing), so every variable is O(1). The residual and its gradient are natively compiled and mapped over
the data (:mod:`greybox.compiled`). IPOPT gets the gradient Jᵀr from CasADi AD and, by default, the Gauss–Newton
Hessian JᵀJ with a light Marquardt damping; when that stalls it finishes with the exact Hessian of the Lagrangian
(``hessian="exact"`` uses it throughout).

Start values are found from the data (:mod:`.scurve_start`): the peaks and the baseline of the tails fix gain, offset
and Δz0 (the midpoint of the peaks); the peak spacing fixes the astigmatic distance through the nominal model's own
peak spacing; a multi-start over the detector size (and beam quality) covers the shape of the lobes. The starts run on
a subsample of at most 120 points and the best one is refined on all the data.

Report (:mod:`.scurve_result`): parameters with standard errors from σ²(JᵀJ)⁻¹ at the optimum (σ² = SSR/(N − d0)),
their correlation matrix, rms residual, R², IPOPT's status and iteration count, the features of the fitted curve and
their sensitivities; with ``free="auto"`` the F-test selection of the free set (:mod:`.scurve_select`).

This module holds the fit; its parts live in :mod:`.scurve_start`, :mod:`.scurve_select`, :mod:`.scurve_result` and
the private NLP modules (the residuals, the CasADi callbacks and the IPOPT problem). The public names of those parts
are re-exported here.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import ComputationError, InputError
from greybox.fitting.analysis import EXACT_FIT, positive_correlation_test
from greybox.limits import MAX_SCURVE_EXACT, check_product
from greybox.parameters import ParameterSet

from ._scurve_nlp import _finish, _Problem, _Solution
from .optics import SCurveModel, default_parameters
from .scurve_features import feature_sensitivities, relative_sensitivities, scurve_features
from .scurve_io import SCurveData, dz_unit, noise_level
from .scurve_result import FittedParameter, FittedParameters, SCurveFit
from .scurve_select import (
    CORRELATION_BOUND,
    NESTED_MAX_ITER,
    OPTIONAL,
    SELECTION_ALPHA,
    StructureSelection,
    _correlation,
    _covariance,
    _select,
)
from .scurve_start import SUBSAMPLE, start_values, variable_scales

__all__ = ["SCurveFit", "fit_scurve", "FittedParameter", "FittedParameters", "StructureSelection", "start_values",
           "variable_scales", "OPTIONAL", "SELECTION_ALPHA", "CORRELATION_BOUND"]

HESSIANS = ("exact", "gauss-newton")
AUTO_MODELS = ("gaussian", "pupil")  # model="auto": the core fit of each; the smaller cost wins (same free set)
COARSE_MAX_ITER = 60
SELECTION_POINTS = 4000  # larger curves choose their free set on this many evenly spaced points
KNOTS_ABOVE = 20_000  # Gauss–Newton fits on more rows evaluate the model on Hermite knots (_KnotResiduals)
FIT_KNOTS = 2048  # the first knot count; refined (×4) until the interpolants are within KNOT_TOLERANCE
MAX_FIT_KNOTS = 131_072
KNOT_TOLERANCE = 1e-7  # of each signal's peak-to-peak, measured between the knots


def _sum_channel(data: SCurveData, use_sum: bool) -> tuple[np.ndarray | None, tuple[str, ...]]:
    """The Σ signal to fit with e_F and its nuisance parameters (sum_offset, and sum_gain for a separate sum column)."""
    if not use_sum or data.sigma is None:
        return None, ()
    return data.sigma, ("sum_offset", "sum_gain") if data.sum_kind == "column" else ("sum_offset",)


def _weights(data: SCurveData, s: np.ndarray | None) -> tuple[float, float]:
    """1/σ per signal from :func:`noise_level` (1 for e_F alone, which leaves the cost in V²)."""
    if s is None:
        return 1.0, 1.0

    def noise(y):
        return max(noise_level(y, data.dz), 1e-9 * max(float(np.ptp(y)), 1e-300))

    return 1.0 / noise(data.e), 1.0 / noise(s)


def _fit_free_set(params, model, data, s, weights, hessian, starts, candidates=None, warm=None,
                  max_iter: int = 100) -> _Solution:
    """Fit one free set: from the multi-start ``candidates`` (coarse subsample, then all the data), or from ``warm``
    (a dict of values: a nested fit from the previous optimum, all the data, at most ``max_iter`` iterations)."""
    free_names = params.free_names
    start = candidates[0] if warm is None else warm
    scale = variable_scales(free_names, start, data)
    lb, ub = params.bounds()
    lbx, ubx = lb / scale, ub / scale
    base_model = SCurveModel(model, params)
    full = params.values()
    knots = FIT_KNOTS if hessian == "gauss-newton" and data.dz.size > KNOTS_ABOVE else None
    fine = _Problem(base_model, data.dz, data.e, s, weights, scale, hessian, max_iter=max_iter, knots=knots)
    if warm is not None:
        x0 = np.clip(np.array([warm[n] for n in free_names]) / scale, lbx, ubx)
        x, _, run = fine.solve(x0, lbx, ubx, full)
        if not np.all(np.isfinite(x)):
            raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({run.status})")
        sol = _Solution(params, x, scale, run, run.iterations, fine, hessian)
        return _finish(_refine_knots(sol, base_model, data, s, weights, max_iter), full)
    sub = np.unique(np.linspace(0, data.dz.size - 1, min(SUBSAMPLE, data.dz.size)).round().astype(int))
    coarse = (_Problem(base_model, data.dz[sub], data.e[sub], None if s is None else s[sub], weights, scale, hessian,
                       max_iter=COARSE_MAX_ITER) if sub.size < data.dz.size else None)
    records = []
    best = None
    for cand in candidates[:starts]:
        x0 = np.clip(np.array([cand[n] for n in free_names]) / scale, lbx, ubx)
        x, cost, run = (coarse or fine).solve(x0, lbx, ubx, full)
        records.append({"start": {n: float(cand[n]) for n in free_names}, "cost": cost,
                        "status": run.status, "iterations": run.iterations})
        if np.isfinite(cost) and np.all(np.isfinite(x)) and (best is None or cost < best[1]):
            best = (x, cost, run)
    if best is None:
        raise ComputationError(f"{data.source}: IPOPT failed from every start ({records[-1]['status']})")
    x, cost, run = fine.solve(best[0], lbx, ubx, full) if coarse is not None else best
    if not np.all(np.isfinite(x)):
        raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({run.status})")
    sol = _Solution(params, x, scale, run, run.iterations, fine, hessian, records=records)
    return _finish(_refine_knots(sol, base_model, data, s, weights, max_iter), full)


def _refine_knots(sol: _Solution, model: SCurveModel, data, s, weights, max_iter: int) -> _Solution:
    """A fit on Hermite knots is kept when the interpolants at its optimum are within :data:`KNOT_TOLERANCE` of the
    exact model; otherwise the knots are multiplied by 4 and the fit resumes from the optimum, up to
    :data:`MAX_FIT_KNOTS`, after which the exact per-point evaluation finishes the fit."""
    full = sol.params.values()
    lb, ub = sol.params.bounds()
    while sol.problem.knots is not None:
        residuals = sol.problem.residuals
        error = residuals.table_error(residuals.full(sol.x, full))
        sol.tabulation = {"knots": sol.problem.knots, "max_relative_error": error}
        if error <= KNOT_TOLERANCE:
            return sol
        knots = sol.problem.knots * 4 if sol.problem.knots * 4 <= min(MAX_FIT_KNOTS, data.dz.size) else None
        problem = _Problem(model, data.dz, data.e, s, weights, sol.scale, sol.hessian, max_iter=max_iter, knots=knots)
        x, _, run = problem.solve(sol.x, lb / sol.scale, ub / sol.scale, full)
        if not np.all(np.isfinite(x)):
            raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({run.status})")
        sol = _Solution(sol.params, x, sol.scale, run, sol.iterations + run.iterations, problem,
                        sol.hessian, records=sol.records)
    return sol


def _exact_finish(sol: _Solution, model: str, data, s, weights) -> _Solution:
    """Gauss–Newton converges slowly along a valley of nearly collinear parameters: finish with the exact Hessian
    (not after a fit on Hermite knots: the exact Hessian needs the per-point graph that the knots avoid)."""
    if sol.converged or sol.hessian != "gauss-newton" or sol.problem.knots is not None:
        return sol
    full = sol.params.values()
    lb, ub = sol.params.bounds()
    problem = _Problem(SCurveModel(model, sol.params), data.dz, data.e, s, weights, sol.scale, "exact")
    x2, _, run2 = problem.solve(sol.x, lb / sol.scale, ub / sol.scale, full)
    if not np.all(np.isfinite(x2)):
        return sol
    r2, _ = problem.residual(x2, full)
    if float(r2 @ r2) > sol.ssr:
        return sol
    out = _Solution(sol.params, x2, sol.scale, run2, sol.iterations + run2.iterations, problem,
                    "gauss-newton, then exact", records=sol.records)
    return _finish(out, full)


def _quality(residual: np.ndarray, dz: np.ndarray, d_share: float, signal: np.ndarray) -> dict:
    """The lack-of-fit check of one signal: the rms residual (N − d0 degrees of freedom) over :func:`noise_level` of
    the residual (what a cubic cannot follow over 9 points: the noise, not a smooth misfit), which must stay below
    1 + max(0.1, 2.25/√N) (three spreads of the ratio for white noise, at least the 10 % of the goal), and the
    one-sided autocorrelation test of the residuals in Δz order (:func:`greybox.fitting.analysis.positive_correlation_test`,
    α = 0.01: a missing smooth term correlates neighbouring residuals positively). A residual below
    :data:`~fitting.analysis.EXACT_FIT` of the signal's rms is an exact fit and passes."""
    N = residual.size
    noise = noise_level(residual, dz)
    rms = float(np.sqrt(residual @ residual / max(N - d_share, 1)))
    exact = rms <= EXACT_FIT * float(np.sqrt(np.mean(signal**2)))
    ratio = 1.0 if exact else (rms / noise if noise > 0 else float("inf"))
    test = positive_correlation_test(residual)
    if exact:
        test["passed"] = True
    bound = 1.0 + max(0.1, 2.25 / np.sqrt(N))
    ok = bool(test["passed"] and ratio <= bound)
    return {"rms_dof": rms, "noise_estimate": noise, "rms_over_noise": float(ratio), "rms_bound": float(bound),
            "residual_test": test, "at_noise_floor": ok}


def _quadrant_gains(data: SCurveData, model: str, params: ParameterSet) -> dict | None:
    """Per-quadrant gain and offset, V_q ≈ g_q P_q + o_q by linear least squares against the fitted model's quadrant
    powers (P_A = P_C = P_AC/2, P_B = P_D = P_BD/2; the pairs swap when the fitted gain is negative)."""
    if data.quadrants is None:
        return None
    unit = params.with_values({"gain": 1.0, "offset": 0.0, "imbalance": 0.0})
    diff, frac, _ = SCurveModel(model, unit).evaluate_all(data.dz)
    p_ac, p_bd = (frac + diff) / 4, (frac - diff) / 4
    if params["gain"].value < 0:
        p_ac, p_bd = p_bd, p_ac
    out = {}
    for q, column, power in zip("ABCD", data.quadrants.T, (p_ac, p_bd, p_ac, p_bd)):
        X = np.column_stack([power, np.ones_like(power)])
        coef, *_ = np.linalg.lstsq(X, column, rcond=None)
        r = column - X @ coef
        cov = float(r @ r) / max(column.size - 2, 1) * np.linalg.inv(X.T @ X)
        out[q] = {"gain": float(coef[0]), "gain_std_error": float(np.sqrt(cov[0, 0])), "offset": float(coef[1]),
                  "rms_residual": float(np.sqrt(np.mean(r**2)))}
    mean = np.mean([v["gain"] for v in out.values()])
    for v in out.values():
        v["relative"] = float(v["gain"] / mean) if mean else float("nan")
    return out


def _as_data(dz, e, unit: str, sum) -> SCurveData:
    """fit_scurve's data: an SCurveData as given, or one from arrays in ``unit``."""
    if isinstance(dz, SCurveData):
        if e is not None or sum is not None:
            raise InputError("fit_scurve: give an SCurveData alone, or the arrays dz and e (and sum), not both")
        if dz_unit(unit) not in ("um", dz.unit):
            raise InputError(f"fit_scurve: unit={unit!r}, but the SCurveData's Δz is reported in {dz.unit} (its dz is "
                             "in metres); leave unit out")
        return dz
    if e is None:
        raise InputError("fit_scurve(dz, e): e_F is missing (give dz and e as arrays, or an SCurveData)")
    return SCurveData.from_arrays(dz, e, unit=unit, sum=sum, source="<arrays>")


def fit_scurve(
    dz: ArrayLike | SCurveData,
    e: ArrayLike | None = None,
    *,
    unit: str = "um",
    sum: ArrayLike | None = None,
    model: str = "auto",
    free: list[str] | str | None = "auto",
    fix: dict[str, float] | None = None,
    starts: int = 4,
    hessian: str = "gauss-newton",
    parameters: ParameterSet | None = None,
    use_sum: bool = True,
) -> SCurveFit:
    """Fit the pick-up model to a measured S-curve (e_F, and Σ when the data have it).

    ``fit_scurve(dz, e, unit="um")`` fits arrays; ``fit_scurve(data)`` an :class:`~greybox.dvd.scurve_io.SCurveData`
    (from :func:`~greybox.dvd.scurve_io.read_scurve_csv` or :meth:`SCurveData.from_arrays`). Data that are not a focus
    sweep are refused before any fit, the message naming the unit: a Δz span outside 0.1 µm … 10 mm, e_F without a
    positive and a negative peak about its baseline, NaN or inf, arrays of different lengths, fewer than 20 points.

    Parameters
    ----------
    dz : array_like or SCurveData
        Δz in ``unit`` (1-D; sorted here, repeated Δz averaged), or an SCurveData (then ``e`` and ``sum`` are not
        given).
    e : array_like, optional
        e_F in volts, the same length as ``dz``.
    unit : {"um", "nm", "mm", "m"}
        The unit of ``dz`` given as an array (µm by default; "µm" is accepted). An SCurveData carries its own.
    sum : array_like, optional
        A separately amplified sum signal Σ in volts, fitted with e_F (with its own ``sum_gain`` and ``sum_offset``).
    model : {"auto", "gaussian", "pupil", "analytical"}
        "auto" (the default): the core fit (the free set before the selection) with each of :data:`AUTO_MODELS`,
        and the model of the smaller cost goes on (both have the same free parameters, so the cost decides; the
        Gaussian beam of :mod:`greybox.dvd.optics`, or the truncated beam with the aplanatic defocus and per-plane
        diffraction floors of :mod:`greybox.dvd.optics_pupil`, which has no parameter more). The choice is in
        ``fit.model_choice``.
    free : "auto", list of str or None
        "auto" (or None): the identifiable core set (the model's default free set), then each optional parameter of
        :data:`OPTIONAL` kept only when an F-test of the nested models says so (:func:`_select`; on more than
        :data:`SELECTION_POINTS` points the core fit and the selection run on that many evenly spaced points and the
        chosen set is then fitted to all of them). A list: exactly
        those parameters, no selection. With a Σ signal, ``sum_offset`` (and ``sum_gain`` for a separate sum column)
        are freed too unless fixed.
    fix : dict, optional
        Parameters to fix, with their values (applied after ``free``; never candidates).
    starts : int
        Number of multi-start candidates (1–7) of the core fit.
    hessian : {"exact", "gauss-newton"}
    parameters : ParameterSet, optional
        Nominal values, bounds and free set; :func:`greybox.dvd.optics.default_parameters` when None.
    use_sum : bool
        Fit Σ together with e_F when the data have it (weights 1/σ from each signal's noise estimate).

    Returns
    -------
    SCurveFit

    Raises
    ------
    InputError
        When the data are not a focus sweep (above), when ``e`` or ``sum`` accompany an SCurveData or ``e`` is
        missing, when the Hessian or starts option, a free or fixed name is not valid, or every parameter is fixed.
    ComputationError
        When IPOPT fails from every start or returns non-finite parameters.
    """
    data = _as_data(dz, e, unit, sum)
    if hessian not in HESSIANS:
        raise InputError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    if not isinstance(starts, int) or isinstance(starts, bool) or not 1 <= starts <= 7:
        raise InputError(f"starts must be a whole number from 1 to 7, got {starts!r}")
    auto = free is None or (isinstance(free, str) and free == "auto")
    if isinstance(free, str) and not auto:
        raise InputError(f"free must be 'auto' or a list of parameter names, got {free!r}")
    if model != "auto" and model not in ("gaussian", "pupil", "analytical"):
        raise InputError(f"model must be one of auto, gaussian, pupil, analytical, got {model!r}")
    params = default_parameters("gaussian" if model == "auto" else model) if parameters is None else parameters
    s, nuisance = _sum_channel(data, use_sum)
    fix = dict(fix or {})
    for name in fix:
        params[name]  # raises InputError naming an unknown parameter
    chosen = list(params.free_names) if auto else list(free)
    for name in chosen:
        params[name]
    chosen += [n for n in nuisance if n not in chosen]
    params = params.with_fixed({n: n not in chosen for n in params.names})
    if fix:
        params = params.with_values(fix).with_fixed({n: True for n in fix})
    if params.d0 == 0:
        raise InputError("no free parameters to fit: every parameter is fixed")
    d0 = params.d0
    if data.dz.size <= d0:
        raise InputError(f"{data.source}: {data.dz.size} points for {d0} free parameters")
    warnings = list(data.warnings)
    t_start = time.perf_counter()
    weights = _weights(data, s)
    full_size = data.dz.size * (1 if s is None else 2)

    optional = [n for n in OPTIONAL if n not in params.free_names and n not in fix] if auto else []
    big = bool(optional) and data.dz.size > SELECTION_POINTS
    if hessian == "exact":  # the fits on all the points: one (warm) after a selection on a subset, else every start
        check_product({"points (rows, × 2 with the sum)": full_size, "starts on all the points": 1 if big else starts},
                      MAX_SCURVE_EXACT, f"{data.source}: hessian = exact",
                      cost="up to about 1.7 ms per point and start; the Gauss–Newton Hessian takes a 17th of that")
    fit_data, s_fit, size = data, s, full_size
    if big:  # the core fit and the selection on evenly spaced points, then the chosen set on all the data
        keep = np.unique(np.linspace(0, data.dz.size - 1, SELECTION_POINTS).round().astype(int))
        s_fit = None if s is None else s[keep]
        fit_data = SCurveData(dz=data.dz[keep], e=data.e[keep], sigma=s_fit, unit=data.unit, source=data.source,
                              sum_kind=data.sum_kind if s is not None else None)
        size = keep.size * (1 if s is None else 2)
    model_choice = None
    if model == "auto":
        core, failures = {}, {}
        for kind in AUTO_MODELS:  # a model whose core fit fails leaves the choice to the other
            try:
                core[kind] = _fit_free_set(params, kind, fit_data, s_fit, weights, hessian, starts,
                                           candidates=start_values(data, kind, params, starts))
            except ComputationError as exc:
                if len(failures) == len(AUTO_MODELS) - 1:
                    raise
                failures[kind] = str(exc)
        model = min(core, key=lambda k: core[k].ssr)
        sol = core[model]
        model_choice = {"candidates": list(AUTO_MODELS), "costs": {k: v.ssr for k, v in core.items()},
                        "chosen": model, "failed": failures}
        warnings += [f"--model auto: the {kind} model's core fit failed ({why}); {model} goes on"
                     for kind, why in failures.items()]
    else:
        sol = _fit_free_set(params, model, fit_data, s_fit, weights, hessian, starts,
                            candidates=start_values(data, model, params, starts))
    records = sol.records
    structure: list[dict] = []
    if optional and size > d0 + 1:
        def refit(nested: ParameterSet) -> _Solution:
            return _fit_free_set(nested, model, fit_data, s_fit, weights, hessian, 1, warm=nested.as_dict(),
                                 max_iter=NESTED_MAX_ITER)

        sol, structure = _select(sol, optional, model, fit_data, s_fit, weights, size, refit)
    if big:
        sol = _fit_free_set(sol.params, model, data, s, weights, hessian, 1, warm=sol.params.as_dict())
    sol.records = records
    sol = _exact_finish(sol, model, data, s, weights)
    status, success = sol.run.status, sol.converged
    if not success:
        warnings.append(f"IPOPT did not converge: {status}")

    fitted_params = sol.params
    free_names = fitted_params.free_names
    d0 = fitted_params.d0
    r, cov, _, singular = _covariance(sol)
    if singular:
        warnings.append("JᵀJ is singular at the optimum: the free parameters are not all identifiable from this curve "
                        "(standard errors use the pseudo-inverse)")
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    corr = _correlation(cov)
    lb, ub = fitted_params.bounds()
    for name, value, lo, hi in zip(free_names, fitted_params.theta(), lb, ub):
        if min(value - lo, hi - value) <= 1e-6 * max(hi - lo, 1.0):
            warnings.append(f"{name} ends on its bound [{lo:g}, {hi:g}] at {value:.6g}: its standard error is not "
                            "meaningful there")
    for i in range(d0):
        for j in range(i + 1, d0):
            if abs(corr[i, j]) > CORRELATION_BOUND:
                warnings.append(f"{free_names[i]} and {free_names[j]} are nearly collinear on this curve "
                                f"(correlation {corr[i, j]:+.4f}); consider fixing one of them")
    N = data.dz.size
    w_e, w_s = weights
    residual = r[:N] / w_e  # prediction − data, in volts
    fitted = data.e + residual
    share = d0 if s is None else d0 / 2
    quality = {"e_F": _quality(residual, data.dz, share, data.e)}
    sum_fitted = sum_residual = None
    if s is not None:
        sum_residual = r[N:] / w_s
        sum_fitted = s + sum_residual
        quality["sum"] = _quality(sum_residual, data.dz, share, s)
    floor = all(q["at_noise_floor"] for q in quality.values())
    fit_quality = {
        "verdict": "at the noise floor" if floor else "structured residuals: the model misses something",
        "rms_over_noise": quality["e_F"]["rms_over_noise"],
        "residual_test": quality["e_F"]["residual_test"],
        "signals": quality,
    }
    if not floor:
        bad = [f"{name} rms/noise {q['rms_over_noise']:.3g} (bound {q['rms_bound']:.3g}), "
               f"autocorrelation p = {q['residual_test']['p_value']:.2g}"
               for name, q in quality.items() if not q["at_noise_floor"]]
        warnings.append("structured residuals: the model misses something (" + "; ".join(bad) + ")")
    ssr_e = float(residual @ residual)
    sst = float(np.sum((data.e - data.e.mean()) ** 2))
    fit_model = SCurveModel(model, fitted_params)
    features = scurve_features(fit_model, None, (data.dz[0], data.dz[-1]))
    if features.zero_crossing is None:
        warnings.append("the fitted e_F does not cross zero between its peaks (offset larger than a peak)")
    sens = feature_sensitivities(fit_model, features)
    rel = relative_sensitivities(sens, features, fitted_params.as_dict())
    std_errors = {n: float(v) for n, v in zip(free_names, std)}
    return SCurveFit(
        kind=model,
        parameters=FittedParameters(fitted_params, std_errors),
        std_errors=std_errors,
        correlation=corr,
        rms_residual=float(np.sqrt(ssr_e / N)),
        r2=1.0 - ssr_e / sst if sst > 0 else float("nan"),
        status=status,
        success=success,
        iterations=sol.iterations,
        hessian=sol.hessian,
        time_s=time.perf_counter() - t_start,
        features=features,
        sensitivities=sens,
        relative_sensitivities=rel,
        data=data,
        fitted=fitted,
        noise_estimate=quality["e_F"]["noise_estimate"],
        starts=records,
        warnings=warnings,
        structure=StructureSelection(structure),
        fit_quality=fit_quality,
        sum_fitted=sum_fitted,
        sum_rms_residual=None if sum_residual is None else float(np.sqrt(np.mean(sum_residual**2))),
        weights=(w_e, w_s) if s is not None else None,
        quadrant_gains=_quadrant_gains(data, model, fitted_params),
        tabulation=sol.tabulation,
        model_choice=model_choice,
    )
