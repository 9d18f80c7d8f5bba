"""Long S-curves fitted on Hermite knots (_scurve_residuals._KnotResiduals) against the exact per-point evaluation.

References: the per-point residual, gradient and Gauss–Newton matrix of _Residuals (every point through
the compiled model) at the same parameters; the fit with the per-point evaluation on the same data; the exact model
between the knots.
"""

import numpy as np
import pytest

import greybox.dvd.scurve_fit as F
from greybox.dvd._scurve_residuals import _KnotResiduals, _Residuals
from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.scurve_io import SCurveData

TRUTH = {"astigmatism_mm": 1.1, "detector_half_um": 45.0, "gain": 0.85, "offset": 0.025, "dz0_um": 0.35,
         "imbalance": 0.04, "sum_offset": 0.01}


def long_curve(kind, n, *, joint=False, seed=3):
    model = SCurveModel(kind, default_parameters(kind).with_values(TRUTH))
    rng = np.random.default_rng(seed)
    dz = np.sort(rng.uniform(-20e-6, 20e-6, n))
    e, s = model.evaluate_signals(dz)
    return SCurveData(dz=dz, e=e + 0.008 * rng.standard_normal(n),
                      sigma=s + 0.01 * rng.standard_normal(n) if joint else None, unit="um", source="long",
                      sum_kind="quadrants" if joint else None)


# the Gaussian model is smooth (interpolation error ∝ h⁴: 3e-9 at 2048 knots); the uniform ellipse has kinks where
# its edge crosses the detector's (about ∝ h^1.5: 32 768 knots for 3e-8), which the fit's refinement finds by itself
@pytest.mark.parametrize("kind, joint, count", [("gaussian", False, 2048), ("analytical", True, 32768)])
def test_knot_residuals_match_the_per_point_ones(kind, joint, count):
    data = long_curve(kind, 25_000, joint=joint)
    params = default_parameters(kind).with_fixed({"imbalance": False, "sum_offset": not joint})
    model = SCurveModel(kind, params)
    free = params.free_names
    start = F.start_values(data, kind, params, 1)[0]
    scale = F.variable_scales(free, start, data)
    weights = (1 / 0.008, 1 / 0.01) if joint else (1.0, 1.0)
    s = data.sigma
    exact = _Residuals(model, data.dz, data.e, s, weights, scale)
    knots = _KnotResiduals(model, data.dz, data.e, s, weights, scale, count)
    p = params.values()
    tol = 1e-6 if kind == "gaussian" else 1e-5
    rng = np.random.default_rng(0)
    for _ in range(3):  # away from the optimum too: the residual is not small there
        x = np.array([start[n] for n in free]) / scale * (1 + 0.02 * rng.standard_normal(len(free)))
        f0, g0 = exact.value_gradient(x, p)
        f1, g1 = knots.value_gradient(x, p)
        assert f1 == pytest.approx(f0, rel=1e-7)
        assert knots.cost(x, p) == pytest.approx(exact.cost(x, p), rel=1e-7)
        np.testing.assert_allclose(g1, g0, rtol=tol, atol=tol / 10 * np.abs(g0).max())
        H0, H1 = exact.gauss_newton(x, p), knots.gauss_newton(x, p)
        np.testing.assert_allclose(H1, H0, rtol=tol, atol=tol / 10 * np.abs(H0).max())
        (r0, J0), (r1, J1) = exact.at(x, p), knots.at(x, p)
        assert np.max(np.abs(r1 - r0)) < 1e-7 * np.ptp(r0)
        # pointwise, the ellipse's Jacobian jumps at its kinks (the interpolant smooths them over a knot interval)
        assert np.linalg.norm(J1 - J0) < 10 * tol * np.linalg.norm(J0)
        if kind == "gaussian":
            assert np.max(np.abs(J1 - J0)) < 1e-6 * np.abs(J0).max()
        assert knots.table_error(knots.full(x, p)) < F.KNOT_TOLERANCE


def test_a_long_fit_on_knots_is_the_per_point_fit(monkeypatch):
    data = long_curve("analytical", 30_000, joint=True)
    free = ["astigmatism_mm", "detector_half_um", "gain", "offset", "dz0_um", "imbalance"]
    on_knots = F.fit_scurve(data, model="analytical", free=free)
    assert on_knots.tabulation["knots"] >= F.FIT_KNOTS  # refined for the analytical model's kinks
    assert on_knots.tabulation["max_relative_error"] < F.KNOT_TOLERANCE
    assert "Hermite knots" in on_knots.text() and on_knots.to_dict()["solver"]["tabulation"] == on_knots.tabulation
    monkeypatch.setattr(F, "KNOTS_ABOVE", 10**9)
    per_point = F.fit_scurve(data, model="analytical", free=free)
    assert per_point.tabulation is None
    assert set(on_knots.free_names) == set(per_point.free_names) >= set(free) | {"sum_offset"}
    for name in per_point.free_names:
        delta = on_knots.parameters[name].value - per_point.parameters[name].value
        assert abs(delta) < 1e-3 * per_point.std_errors[name], name
        assert on_knots.std_errors[name] == pytest.approx(per_point.std_errors[name], rel=1e-5)
    assert on_knots.rms_residual == pytest.approx(per_point.rms_residual, rel=1e-8)
    assert on_knots.verdict == per_point.verdict


def test_too_few_knots_are_refined_until_the_interpolant_is_exact(monkeypatch):
    monkeypatch.setattr(F, "FIT_KNOTS", 16)  # far too coarse for features a micrometre wide
    data = long_curve("analytical", 24_000)
    free = ["astigmatism_mm", "detector_half_um", "gain", "offset", "dz0_um"]
    fit = F.fit_scurve(data, model="analytical", free=free)
    assert fit.tabulation["knots"] > 16 and fit.tabulation["max_relative_error"] < F.KNOT_TOLERANCE
    monkeypatch.setattr(F, "KNOTS_ABOVE", 10**9)
    ref = F.fit_scurve(data, model="analytical", free=free)
    for name in free:
        assert abs(fit.parameters[name].value - ref.parameters[name].value) < 1e-3 * ref.std_errors[name], name
