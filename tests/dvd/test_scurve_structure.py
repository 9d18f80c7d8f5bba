"""S-curve fits that choose their free set from the data (F-test of nested fits), fit e_F and Σ together, estimate
per-quadrant gains and say when the residuals show a model mismatch (issue 16)."""

from collections import Counter

import numpy as np
import pytest
from independent_scurve import independent_quadrants, independent_signals, true_features

from greybox import InputError
from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.scurve_fit import CORRELATION_BOUND, OPTIONAL, SELECTION_ALPHA, fit_scurve
from greybox.dvd.scurve_io import SCurveData

CORE = {"astigmatism_mm": 1.15, "detector_half_um": 42.0, "gain": 0.8, "offset": 0.03, "dz0_um": 0.7}
CORE_FREE = ["astigmatism_mm", "detector_half_um", "gain", "offset", "dz0_um"]


def synthetic(truth, noise, n=300, seed=0, *, sum_noise=None, quadrant_gains=None, sum_column=False):
    """A curve from greybox's own Gaussian model: e_F only, or with Σ (VA..VD, or a separate sum column)."""
    model = SCurveModel("gaussian", default_parameters().with_values(truth))
    dz = np.linspace(-20, 20, n) * 1e-6
    rng = np.random.default_rng(seed)
    e, s = model.evaluate_signals(dz)
    if sum_noise is None:
        return SCurveData(dz=dz, e=e + noise * rng.standard_normal(n), sigma=None, unit="um", source="synthetic")
    if sum_column:
        return SCurveData(dz=dz, e=e + noise * rng.standard_normal(n), sigma=s + sum_noise * rng.standard_normal(n),
                          unit="um", source="synthetic", sum_kind="column")
    # quadrants: P_A = P_C = P_AC/2, P_B = P_D = P_BD/2 of the unit-gain model; V_q = g_q P_q + o_q + noise
    unit = model.parameters.with_values({"gain": 1.0, "offset": 0.0, "imbalance": 0.0})
    diff, frac, _ = SCurveModel("gaussian", unit).evaluate_all(dz)
    p_ac, p_bd = (frac + diff) / 4, (frac - diff) / 4
    g = truth.get("gain", 1.0)
    kappa = truth.get("imbalance", 0.0)
    gains = quadrant_gains or (g * (1 + kappa),) * 2
    ga, gc = gains
    gb = gd = g * (1 - kappa)
    o = truth.get("offset", 0.0) / 4  # the e_F offset, split over the channels; Σ gets 4 × 0.005 V
    quad = np.column_stack([ga * p_ac, gb * p_bd, gc * p_ac, gd * p_bd]) + 0.005 + np.array([o, -o, o, -o])
    quad += noise / 2 * rng.standard_normal(quad.shape)
    va, vb, vc, vd = quad.T
    return SCurveData(dz=dz, e=(va + vc) - (vb + vd), sigma=quad.sum(axis=1), unit="um", source="synthetic",
                      quadrants=quad)


@pytest.mark.slow
def test_selection_recovers_the_generating_structure():
    """Optional parameters absent from the generator are left out in ≥ 95 % of 40 noise draws; present ones (a 4 %
    channel imbalance, M² = 2) are kept in every draw."""
    absent, present = Counter(), Counter()
    for seed in range(40):
        fit = fit_scurve(synthetic(CORE, 0.01, seed=seed), starts=2)
        absent.update(d["parameter"] for d in fit.structure if d["kept"])
        assert [d["parameter"] for d in fit.structure] == [n for n in OPTIONAL]
        fit = fit_scurve(synthetic(dict(CORE, imbalance=0.04, beam_quality=2.0), 0.005, seed=seed), starts=2)
        present.update(d["parameter"] for d in fit.structure if d["kept"])
    assert all(absent[n] <= 2 for n in OPTIONAL), absent
    assert present["imbalance"] == 40 and present["beam_quality"] == 40, present
    assert present["gap_mm"] <= 2 and present["detector_shift_um"] <= 2, present


def test_structure_report_and_explicit_free_list():
    data = synthetic(dict(CORE, imbalance=0.04), 0.008, seed=3)
    fit = fit_scurve(data)
    rows = {d["parameter"]: d for d in fit.structure}
    assert rows["imbalance"]["kept"] and rows["imbalance"]["p_value"] < SELECTION_ALPHA
    assert fit.parameters["imbalance"].value == pytest.approx(0.04, abs=4 * fit.std_errors["imbalance"])
    # δ_L is a shift of Δz0 to first order: never fitted, reported as collinear
    assert not rows["detector_shift_um"]["kept"] and rows["detector_shift_um"]["max_correlation"] >= CORRELATION_BOUND
    assert "collinear with dz0_um" in rows["detector_shift_um"]["reason"]
    for d in fit.structure:
        if d["statistic"] is not None:
            assert d["kept"] == (d["p_value"] < SELECTION_ALPHA and d["max_correlation"] < CORRELATION_BOUND)
    # the F statistic is the nested models' cost ratio: refit the two models directly
    core = fit_scurve(data, free=CORE_FREE)
    bigger = fit_scurve(data, free=CORE_FREE + ["imbalance"])
    N, d1 = data.dz.size, len(CORE_FREE) + 1
    ssr0, ssr1 = N * core.rms_residual**2, N * bigger.rms_residual**2
    assert rows["imbalance"]["statistic"] == pytest.approx((ssr0 - ssr1) / (ssr1 / (N - d1)), rel=1e-3)
    assert bigger.structure == [] and bigger.free_names == tuple(CORE_FREE[:5]) + ("imbalance",)
    doc = fit.to_dict()
    assert [d["parameter"] for d in doc["structure"]] == list(OPTIONAL)
    assert {"verdict", "rms_over_noise", "residual_test"} <= set(doc["fit_quality"])
    assert "free set chosen from the data" in fit.text() and "imbalance" in fit.text()
    with pytest.raises(InputError, match="free must be 'auto'"):
        fit_scurve(data, free="all")


def test_joint_fit_of_e_and_sum_against_separate_fits():
    """Σ adds information: the joint fit (1/σ weights) agrees with the e_F-only fit within its errors, its standard
    errors are smaller, and its JᵀJ is the sum of the e_F and Σ blocks' (the Fisher information adds)."""
    truth = dict(CORE, imbalance=0.03)
    data = synthetic(truth, 0.01, seed=4, sum_noise=0.01)
    free = CORE_FREE + ["imbalance"]
    joint = fit_scurve(data, free=free)
    alone = fit_scurve(data, free=free, use_sum=False)
    assert joint.sum_fitted is not None and alone.sum_fitted is None
    assert joint.free_names == alone.free_names + ("sum_offset",)
    for name in free:
        assert abs(joint.parameters[name].value - alone.parameters[name].value) < 3 * alone.std_errors[name], name
        assert joint.std_errors[name] < alone.std_errors[name], name
        assert abs(joint.parameters[name].value - truth[name]) < 4 * joint.std_errors[name], name
    # the information identity at the joint optimum, from the model's own derivatives by finite differences
    model = SCurveModel("gaussian", joint.parameters)
    theta = joint.parameters.theta()
    w_e, w_s = joint.weights

    def signals(th):
        return model.evaluate_signals(data.dz, joint.parameters.with_theta(th).values())

    steps = 1e-6 * np.maximum(np.abs(theta), 1e-3)
    cols_e, cols_s = [], []
    for k, h in enumerate(steps):
        up, down = theta.copy(), theta.copy()
        up[k] += h
        down[k] -= h
        (eu, su), (ed, sd) = signals(up), signals(down)
        cols_e.append((eu - ed) / (2 * h))
        cols_s.append((su - sd) / (2 * h))
    Je, Js = w_e * np.array(cols_e).T, w_s * np.array(cols_s).T
    ssr = np.sum((w_e * (data.e - joint.fitted)) ** 2) + np.sum((w_s * (data.sigma - joint.sum_fitted)) ** 2)
    cov = ssr / (2 * data.dz.size - theta.size) * np.linalg.inv(Je.T @ Je + Js.T @ Js)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [joint.std_errors[n] for n in joint.free_names], rtol=1e-3)
    # the weights are the inverse noise estimates of each signal (true noise: 0.01 on e_F, 0.01 on Σ)
    assert 1 / w_e == pytest.approx(0.01, rel=0.15) and 1 / w_s == pytest.approx(0.01, rel=0.15)


def test_joint_fit_with_a_separate_sum_column_frees_its_gain():
    truth = dict(CORE, sum_gain=2.5, sum_offset=0.2)
    data = synthetic(truth, 0.005, seed=6, sum_noise=0.02, sum_column=True)
    fit = fit_scurve(data)
    assert {"sum_gain", "sum_offset"} <= set(fit.free_names)
    assert fit.parameters["sum_gain"].value == pytest.approx(2.5, abs=4 * fit.std_errors["sum_gain"])
    assert fit.parameters["sum_offset"].value == pytest.approx(0.2, abs=4 * fit.std_errors["sum_offset"])
    assert fit.verdict == "at the noise floor"
    assert fit.to_dict()["sum"]["source"] == "column"


def test_quadrant_gains_from_single_channels():
    """VA..VD with A and C gains 3 % apart: the pair sums give gain and κ; the single channels give each gain."""
    g, kappa = 0.8, 0.02
    ga, gc = g * (1 + kappa) * 1.03, g * (1 + kappa) * 0.97
    truth = dict(CORE, gain=g, imbalance=kappa)
    data = synthetic(truth, 0.006, seed=8, sum_noise=0.0, quadrant_gains=(ga, gc))
    fit = fit_scurve(data)
    q = fit.quadrant_gains
    for name, value in zip("ABCD", (ga, g * (1 - kappa), gc, g * (1 - kappa))):
        assert q[name]["gain"] == pytest.approx(value, abs=4 * q[name]["gain_std_error"]), name
        assert q[name]["offset"] == pytest.approx(0.005 + (0.03 / 4 if name in "AC" else -0.03 / 4), abs=2e-3), name
    # the fitted e_F gain and κ are the pair means
    assert fit.parameters["gain"].value * (1 + fit.parameters["imbalance"].value) == pytest.approx(
        (ga + gc) / 2, rel=0.01)
    assert "quadrant gains" in fit.text()


def test_lack_of_fit_verdict():
    """The model's own curve is at the noise floor; the same curve with a 4 % imbalance fitted without it has
    structured residuals (and says so in a warning)."""
    good = fit_scurve(synthetic(CORE, 0.01, seed=0))
    assert good.verdict == "at the noise floor"
    q = good.fit_quality
    assert q["rms_over_noise"] == pytest.approx(1.0, abs=0.1) and q["residual_test"]["passed"]
    bad = fit_scurve(synthetic(dict(CORE, imbalance=0.04), 0.01, seed=1), free=CORE_FREE)
    assert bad.verdict == "structured residuals: the model misses something"
    assert not bad.fit_quality["residual_test"]["passed"]
    assert any(w.startswith("structured residuals") for w in bad.warnings)
    assert not any(w.startswith("structured residuals") for w in good.warnings)


CURVES = [  # from the independent generator: waists 1–8 µm, imbalance up to 5 %, small lateral detector offsets
    dict(w0=1.0, h=40.0, imbalance=0.05, dx=2.0),
    dict(w0=3.0, z_a=3.0, slope=12.0, h=35.0, gain=-1.7, offset=0.1, dz0=-1.2, imbalance=-0.03, dy=1.5),
    dict(w0=8.0, z_a=7.0, slope=6.0, h=70.0, gain=0.4, offset=-0.02, dz0=0.5, imbalance=0.05),
]


@pytest.mark.parametrize("kwargs", CURVES)
def test_independent_curves_fit_at_their_noise_with_the_automatic_free_set(kwargs):
    """The issue's goal: ≤ 1.1 × the noise put on the curve, features within 1 % of the peak spacing."""
    noise = 0.016 * abs(kwargs.get("gain", 1.0))
    dz_um = np.linspace(-20, 20, 400) + kwargs.get("dz0", 0.0)
    e = independent_signals(dz_um, **kwargs, grid=100)[0] + noise * np.random.default_rng(7).standard_normal(400)
    fit = fit_scurve(SCurveData(dz=dz_um * 1e-6, e=e, sigma=None, unit="um", source="independent"))
    assert fit.rms_residual <= 1.1 * noise
    truth = true_features(**kwargs, grid=100)
    got = fit.features.to_dict(1e-6)
    spacing = abs(truth["dz_max"] - truth["dz_min"])
    for key in ("dz_max", "dz_min", "zero_crossing"):
        assert got[key] == pytest.approx(truth[key], abs=0.01 * spacing), key
    if abs(kwargs.get("imbalance", 0.0)) >= 0.03:
        assert "imbalance" in fit.free_names


def test_independent_quadrants_are_point_symmetric_without_offset():
    """The generator's own check: with the detector centred, P_A = P_C and P_B = P_D (the model's assumption)."""
    A, B, C, D = independent_quadrants(np.array([-6.0, 0.0, 4.0]), grid=80)
    np.testing.assert_allclose(A, C, rtol=1e-12)
    np.testing.assert_allclose(B, D, rtol=1e-12)
    A, B, C, D = independent_quadrants(np.array([-6.0, 4.0]), grid=80, dx=3.0)
    assert np.all(np.abs(A - C) > 1e-4)
