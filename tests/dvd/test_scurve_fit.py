"""S-curve fits: recovery of the generating parameters within their standard errors, and a fit to an S-curve made by
an independent Gaussian-beam implementation (rms within 1.5 × noise, features matching the truth)."""

import numpy as np
import pytest
from independent_scurve import independent_scurve, true_features

from greybox import InputError
from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.scurve_features import scurve_features
from greybox.dvd.scurve_fit import fit_scurve
from greybox.dvd.scurve_io import SCurveData

TRUTH = {"astigmatism_mm": 1.15, "detector_half_um": 42.0, "gain": 0.8, "offset": 0.03, "dz0_um": 0.7, "beam_quality": 1.0}


def synthetic(kind, truth=TRUTH, noise=0.01, n=400, seed=0, span=25.0):
    model = SCurveModel(kind, default_parameters(kind).with_values(truth))
    dz = np.linspace(-span, span, n) * 1e-6
    rng = np.random.default_rng(seed)
    return SCurveData(dz=dz, e=model.evaluate(dz) + noise * rng.standard_normal(n), sigma=None, unit="um", source="synthetic")


@pytest.mark.parametrize("kind", ["analytical", "gaussian"])
def test_recovers_the_generating_parameters_within_standard_errors(kind):
    fit = fit_scurve(synthetic(kind), model=kind)
    assert fit.success
    z = {n: (fit.parameters[n].value - TRUTH[n]) / fit.std_errors[n] for n in fit.free_names}
    assert all(abs(v) < 3.5 for v in z.values()), z
    # the errors are honest: most of them within one or two standard errors
    assert np.mean([abs(v) < 2 for v in z.values()]) >= 0.6, z
    assert fit.rms_residual == pytest.approx(0.01, rel=0.1)
    assert 0.99 < fit.r2 <= 1
    assert np.allclose(np.diag(fit.correlation), 1)


def test_freeing_the_beam_quality_recovers_it():
    truth = dict(TRUTH, beam_quality=1.6)
    free = ["astigmatism_mm", "detector_half_um", "beam_quality", "gain", "offset", "dz0_um"]
    fit = fit_scurve(synthetic("gaussian", truth=truth, noise=0.003), free=free)
    assert fit.free_names == tuple(free)
    for name in free:
        assert abs(fit.parameters[name].value - truth[name]) < 4 * fit.std_errors[name], name
    # the documented correlation of beam quality with detector size and gain (greybox.dvd.optics)
    row = np.abs(fit.correlation[free.index("beam_quality")])
    assert max(row[free.index("detector_half_um")], row[free.index("gain")]) > 0.6


def test_standard_errors_match_the_scatter_over_noise_draws():
    """σ²(JᵀJ)⁻¹ against the spread of the estimates over independent noise draws (analytical model, fast)."""
    estimates, errors = [], []
    for seed in range(12):
        fit = fit_scurve(synthetic("analytical", seed=seed, noise=0.02), model="analytical", starts=1)
        estimates.append([fit.parameters[n].value for n in fit.free_names])
        errors.append([fit.std_errors[n] for n in fit.free_names])
    spread = np.std(estimates, axis=0, ddof=1)
    ratio = spread / np.mean(errors, axis=0)
    assert np.all((ratio > 0.4) & (ratio < 2.0)), ratio


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"z_a": 3.0, "slope": 12.0, "w0": 2.0, "h": 35.0, "gain": -1.7, "offset": 0.1, "dz0": -1.2},
        {"z_a": 7.0, "slope": 6.0, "w0": 4.0, "h": 70.0, "gain": 0.4, "offset": -0.02, "dz0": 0.5},
    ],
)
def test_fits_an_independent_gaussian_scurve(kwargs):
    noise = 0.01 * 2 * abs(kwargs.get("gain", 1.0)) * 0.8
    dz_um = np.linspace(-20, 20, 400) + kwargs.get("dz0", 0.0)
    rng = np.random.default_rng(7)
    e = independent_scurve(dz_um, **kwargs) + noise * rng.standard_normal(dz_um.size)
    data = SCurveData(dz=dz_um * 1e-6, e=e, sigma=None, unit="um", source="independent")
    fit = fit_scurve(data, model="gaussian")
    assert fit.success
    assert fit.rms_residual <= 1.5 * noise
    truth = true_features(**kwargs)
    got = fit.features.to_dict(1e-6)
    peak_spacing = abs(truth["dz_max"] - truth["dz_min"])
    for key in ("dz_max", "dz_min", "zero_crossing"):
        assert got[key] == pytest.approx(truth[key], abs=0.02 * peak_spacing), key
    for key in ("e_max", "e_min"):
        assert got[key] == pytest.approx(truth[key], abs=3 * noise), key
    assert got["slope_at_zero"] == pytest.approx(truth["slope_at_zero"], rel=0.03)


def test_free_and_fix_and_hessians():
    data = synthetic("analytical")
    fixed = fit_scurve(data, model="analytical", fix={"detector_half_um": 42.0})
    assert "detector_half_um" not in fixed.free_names and fixed.parameters["detector_half_um"].value == 42.0
    narrow = fit_scurve(data, model="analytical", free=["gain", "offset", "dz0_um", "astigmatism_mm"],
                        fix={"detector_half_um": 42.0})
    assert narrow.free_names == ("astigmatism_mm", "gain", "offset", "dz0_um")
    exact = fit_scurve(data, model="analytical", hessian="exact")
    gn = fit_scurve(data, model="analytical", hessian="gauss-newton")
    assert exact.rms_residual == pytest.approx(gn.rms_residual, rel=1e-6)
    with pytest.raises(InputError, match="unknown parameter 'focus'"):
        fit_scurve(data, free=["focus"])
    with pytest.raises(InputError, match="no free parameters"):
        fit_scurve(data, free=["gain"], fix={"gain": 1.0})
    with pytest.raises(InputError, match="starts must be a whole number"):
        fit_scurve(data, starts=0)


def test_features_of_the_fit_are_those_of_the_fitted_model():
    fit = fit_scurve(synthetic("gaussian"))
    again = scurve_features(SCurveModel("gaussian", fit.parameters), None, (fit.data.dz[0], fit.data.dz[-1]))
    assert again == fit.features
    d = fit.to_dict()
    for key in ("model", "parameters", "std_errors", "rms_residual", "r2", "features", "solver"):
        assert key in d
    for key in ("zero_crossing", "slope_at_zero", "dz_max", "e_max", "dz_min", "e_min"):
        assert d["features"][key] is not None
    for key in ("status", "iterations", "time_s"):
        assert key in d["solver"]


def test_short_records_fit_on_all_points_from_every_start():
    """Below the 120-point subsample the starts run on all the data; the reported status is the best start's."""
    data = synthetic("analytical", n=60, noise=0.005)
    fit = fit_scurve(data, model="analytical", starts=3)
    assert len(fit.starts) == 3
    assert fit.success and fit.iterations == min(fit.starts, key=lambda s: s["cost"])["iterations"]
    assert fit.rms_residual < 1.3 * 0.005
