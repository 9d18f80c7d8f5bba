"""The pupil S-curve model (greybox.dvd.optics_pupil) and --model auto, against the wave-optics reference.

References: scipy's quadrature for the rings' power shares; greybox.dvd.wave (scalar wave optics, an independent
computation: the Collins integral of the truncated, aplanatically defocused pupil field) for the curves; the
configuration's own truth for the fitted parameters.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.optics_pupil import annulus_weights
from greybox.dvd.scurve_fit import fit_scurve
from greybox.dvd.wave import WaveOptics, load_reference, reference_curve, wave_scurve

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("fill", [0.7, 1.0, np.inf])
def test_ring_shares_are_the_truncated_beams_power(fill):
    edges, weights = annulus_weights(fill, 10)
    profile = (lambda r: np.exp(-2 * r**2 / fill**2) * r) if np.isfinite(fill) else (lambda r: r)
    total = quad(profile, 0, 1)[0]
    expected = [quad(profile, lo, hi)[0] / total for lo, hi in zip(edges[:-1], edges[1:])]
    assert np.allclose(weights, expected, rtol=1e-10, atol=0)


def test_a_large_detector_collects_the_whole_beam():
    """Σ/|gain| is the fraction on the detector: 1 for a detector far larger than the spot (the shares sum to 1)."""
    model = SCurveModel("pupil", default_parameters().with_values({"detector_half_um": 2000.0}))
    _, sigma, _ = model.evaluate_all(np.linspace(-15e-6, 15e-6, 7))
    assert np.allclose(sigma, 1.0, atol=1e-9)


@pytest.mark.slow
def test_pupil_model_follows_the_wave_reference_where_the_gaussian_does_not():
    """Noise-free wave-optics curve of a fill-1 truncated, aberration-free pick-up (not a fixture of test_wave):
    the pupil model's fit stays within 0.4 % of the peak with the astigmatism within 2 % and the detector within
    3 %; the Gaussian model's best fit (0.48 % of the peak, measured) puts the aplanatic defocus into the
    astigmatism, more than 5 % off."""
    optics = WaveOptics(astigmatism_mm=0.95, detector_half_um=52.0, gain=1.2)
    dz = np.linspace(-16.0, 16.0, 161)
    curve = wave_scurve(dz, optics)
    peak = float(np.max(np.abs(curve.focus_error)))
    pupil = fit_scurve(dz, curve.focus_error, unit="um", model="pupil")
    gaussian = fit_scurve(dz, curve.focus_error, unit="um", model="gaussian")
    assert pupil.rms_residual / peak < 0.004
    assert abs(float(pupil.parameters["astigmatism_mm"]) / 0.95 - 1) < 0.02
    assert abs(float(pupil.parameters["detector_half_um"]) / 52.0 - 1) < 0.03
    assert gaussian.rms_residual > 1.5 * pupil.rms_residual
    assert abs(float(gaussian.parameters["astigmatism_mm"]) / 0.95 - 1) > 0.05


def _reference_features(dz, e):
    cs = CubicSpline(dz, e)
    i_max, i_min = int(np.argmax(e)), int(np.argmin(e))
    zero = brentq(cs, *sorted((dz[i_max], dz[i_min])))
    fine = np.linspace(dz[0], dz[-1], 40001)
    v = cs(fine)
    return {"zero": zero, "slope": float(cs(zero, 1)), "dz_max": fine[np.argmax(v)], "dz_min": fine[np.argmin(v)],
            "e_max": float(v.max()), "e_min": float(v.min())}


@pytest.fixture(scope="module")
def ideal_case():
    config = load_reference(ROOT / "data" / "wave_case_ideal.toml")
    noisy = reference_curve(config)
    clean = wave_scurve(config.dz_um, config.optics)
    fit = fit_scurve(config.dz_um, noisy.focus_error, unit="um", sum=noisy.sum)  # the defaults: model and free auto
    return config, fit, _reference_features(config.dz_um, clean.focus_error)


@pytest.mark.slow
def test_default_fit_of_the_ideal_wave_case(ideal_case):
    """docs/scurve_fit.md, "Against wave optics: two cases": the default fit chooses the pupil model, reaches the
    noise floor's rms and recovers the optics (issue 30's targets)."""
    config, fit, ref = ideal_case
    o = config.optics
    assert fit.kind == "pupil"
    for signal in ("e_F", "sum"):
        assert fit.fit_quality["signals"][signal]["rms_over_noise"] <= 1.1
    p = fit.parameters
    assert abs(float(p["astigmatism_mm"]) / o.astigmatism_mm - 1) < 0.02
    assert abs(float(p["detector_half_um"]) / o.detector_half_um - 1) < 0.05
    assert abs(float(p["beam_quality"]) - 1) < 0.1
    assert abs(float(p["imbalance"]) - o.imbalance) < 0.01
    f = fit.features
    spacing = ref["dz_max"] - ref["dz_min"]
    assert abs(f.zero_crossing / 1e-6 - ref["zero"]) < 0.01
    assert abs(f.dz_max / 1e-6 - ref["dz_max"]) < 0.01 * spacing
    assert abs(f.dz_min / 1e-6 - ref["dz_min"]) < 0.01 * spacing
    assert abs(f.e_max / ref["e_max"] - 1) < 0.01 and abs(f.e_min / ref["e_min"] - 1) < 0.01


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the pupil model's slope at zero is 5 % low on this case: the hard pupil edge's "
                   "Fresnel blur at the detector's edge (about 18 µm) is not modelled (docs/scurve_fit.md)")
def test_slope_at_zero_of_the_ideal_wave_case(ideal_case):
    _, fit, ref = ideal_case
    assert abs(fit.features.slope_at_zero * 1e-6 / ref["slope"] - 1) < 0.01
