"""K_act and K_RS3 for the DVD focus loop, the PSD comparison and the robustness analysis.

References: python-control's stability_margins (phase margin, crossover, stability margin = modulus margin) on the
discrete loop built independently from the polynomials; the closed-loop S_yp prediction for the simulated PSD.
"""

import math

import control
import numpy as np
import pytest
from conftest import DATA

from greybox.dvd.actuator import load_actuator
from greybox.dvd.controllers import designed_controller, standard_controller
from greybox.dvd.disc import Disc
from greybox.dvd.focus_loop import FocusLoop
from greybox.dvd.optics import SCurveModel
from greybox.dvd.study import compare_psd, robustness_over_actuator, syp_db
from greybox.errors import ComputationError, InputError
from greybox.rs import RSController

HARMONIC_FREQUENCIES = [15, 30, 45, 60, 33, 66, 99, 132]


@pytest.fixture(scope="module")
def loop():
    return FocusLoop(load_actuator(DATA / "dvd_focus_actuator.toml"), SCurveModel("gaussian"))


@pytest.fixture(scope="module")
def designs(loop):
    A, B, d = loop.design_plant()
    standard = standard_controller(A, B, d, loop.Ts)
    designed = designed_controller(A, B, d, loop.Ts, standard.controller)
    return standard, designed


def python_control_loop_for(A, B, d, c: RSController):
    """L(z) = z⁻ᵈ B R / (A S) of the plant (A, B, d) as a python-control TransferFunction (q⁻¹ arrays read as
    powers of z, equal length)."""
    num = np.convolve(np.concatenate([np.zeros(d), B]), c.R)
    den = np.convolve(A, c.S)
    n = max(num.size, den.size)
    return control.tf(np.pad(num, (0, n - num.size)), np.pad(den, (0, n - den.size)), c.Ts)


def python_control_loop(loop, c: RSController):
    """L(z) of the loop's design plant with c (:func:`python_control_loop_for`)."""
    return python_control_loop_for(*loop.design_plant(), c)


@pytest.mark.filterwarnings("ignore:stability_margins:UserWarning")  # python-control picks its 'frd' method here
def test_standard_controller_has_the_requested_crossover_and_phase_margin(loop, designs):
    standard, _ = designs
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(python_control_loop(loop, standard.controller))
    assert pm == pytest.approx(40.0, abs=0.05)
    assert wgc / (2 * math.pi) == pytest.approx(2000.0, rel=1e-3)
    assert sm == pytest.approx(standard.margins.modulus, abs=2e-3)
    assert standard.controller.order == 3 and standard.capture.order == 2
    # the capture controller is K_act without the PI term (s + ω_i)/s: their ratio is 1 + ω_i/(jω) (Tustin-warped)
    assert abs(np.sum(standard.controller.S)) < 1e-12 and abs(np.sum(standard.capture.S)) > 1e-3
    f = np.array([5000.0])
    z = np.exp(-2j * np.pi * f * loop.Ts)
    k = lambda c: np.polyval(c.R[::-1], z) / np.polyval(c.S[::-1], z)  # noqa: E731
    ratio = k(standard.controller) / k(standard.capture)
    assert abs(ratio - (1 - 1j * standard.continuous["f_i_hz"] / f)) < 3e-3


def test_standard_controller_errors(loop):
    A, B, d = loop.design_plant()
    with pytest.raises(ComputationError, match="out of reach"):
        standard_controller(A, B, d, loop.Ts, crossover_hz=15000.0, phase_margin_deg=70.0)
    with pytest.raises(InputError):
        standard_controller(A, B, d, loop.Ts, crossover_hz=-1.0)


def test_designed_controller_is_third_order_with_margin_and_more_rejection(loop, designs):
    standard, designed = designs
    c = designed.controller
    assert c.R.size == 4 and c.S.size == 4 and c.order == 3
    assert abs(np.sum(c.S)) < 1e-9 * np.abs(c.S).sum()          # H_S = 1 − q⁻¹ kept: integrator
    assert abs(np.sum(c.R * (-1.0) ** np.arange(4))) < 1e-9 * np.abs(c.R).sum()  # H_R = 1 + q⁻¹: zero at Nyquist
    _, _, sm, *_ = control.stability_margins(python_control_loop(loop, c))
    assert sm >= 0.5 - 1e-3 and designed.margins.modulus >= 0.5
    gain = syp_db(loop, standard.controller, HARMONIC_FREQUENCIES) - syp_db(loop, c, HARMONIC_FREQUENCIES)
    assert np.all(gain > 10.0), gain
    assert designed.stability_measure < 1  # small-gain certificate of the weighted reduction


def test_both_controllers_stable_over_the_actuator_uncertainty_set(loop, designs):
    standard, designed = designs
    rob = robustness_over_actuator(loop, [standard.controller, designed.controller],
                                   {"f0_hz": 0.2, "zeta": 0.5, "sens_mm_per_V": 0.3}, points=3)
    assert rob["n_plants"] == 27
    for r in rob["controllers"]:
        assert r["all_stable"] and r["min_modulus"] > 0.1 and len(r["points"]) == 27
    # an independent closed-loop pole check at the worst corner for K_RS3
    worst = rob["controllers"][1]["worst_modulus_theta"]
    A, B, d = loop.design_plant(worst)
    c = designed.controller
    AS, qBR = np.convolve(A, c.S), np.convolve(np.concatenate([np.zeros(d), B]), c.R)
    n = max(AS.size, qBR.size)
    P = np.pad(AS, (0, n - AS.size)) + np.pad(qBR, (0, n - qBR.size))  # q⁻¹ coefficients = z-polynomial of degree n−1
    assert np.max(np.abs(np.roots(P))) < 1
    # robust performance: |S_yp| at the harmonics on every plant, checked against python-control at the worst one
    harmonics = [15.0, 30.0, 33.0, 132.0]
    perf = robustness_over_actuator(loop, [designed.controller], {"f0_hz": 0.2, "zeta": 0.5, "sens_mm_per_V": 0.3},
                                    points=3, harmonics_hz=harmonics)["controllers"][0]["performance"]
    assert [h["f_hz"] for h in perf] == harmonics
    for h in perf:
        assert h["worst_db"] >= h["nominal_db"] - 1e-12
        A, B, d = loop.design_plant(h["worst_theta"])
        L = python_control_loop_for(A, B, d, c)
        z = np.exp(2j * np.pi * h["f_hz"] * loop.Ts)
        assert 20 * np.log10(abs(1 / (1 + L(z)))) == pytest.approx(h["worst_db"], abs=1e-6)
    nominal = syp_db(loop, designed.controller, harmonics)
    np.testing.assert_allclose([h["nominal_db"] for h in perf], nominal, atol=1e-9)
    # and a controller with four times the gain is reported unstable
    hot = RSController("hot", 4 * standard.controller.R, standard.controller.S, loop.Ts)
    bad = robustness_over_actuator(loop, [hot], {"sens_mm_per_V": 0.3}, points=3)
    assert not bad["controllers"][0]["all_stable"] and bad["controllers"][0]["unstable_points"]


def test_simulated_psd_matches_the_linear_prediction_and_favours_k_rs3(loop, designs):
    standard, designed = designs
    discs = [Disc(f_rot_hz=15.0, noise_rms_V=0.0005), Disc(f_rot_hz=33.0, noise_rms_V=0.0005)]
    comp = compare_psd(loop, [standard.controller, designed.controller], discs, duration_s=0.45, settle_s=0.1,
                       fade_s=0.05, segment_target=16384)
    data = comp.to_dict()
    assert [c["name"] for c in data["controllers"]] == ["K_act", "K_RS3"]
    for c in data["controllers"]:
        assert len(c["harmonics"]) == 8 and {"f_hz", "psd_db"} <= set(c["harmonics"][0])
        for h in c["harmonics"]:
            assert h["psd_db"] == pytest.approx(h["linear_prediction_db"], abs=0.5)
        assert all(case["stayed_locked"] for case in c["cases"])
    a, b = data["controllers"]
    for ha, hb in zip(a["harmonics"], b["harmonics"]):
        assert hb["psd_db"] < ha["psd_db"] - 10, (ha, hb)
    assert b["rms_error_um"] < a["rms_error_um"]
    assert b["margins"]["modulus"] >= 0.5


def test_robust_design_meets_its_margin_over_the_uncertainty_set(loop, designs):
    from greybox.dvd.actuator import uncertainty_set

    standard, nominal = designs
    box = {"f0_hz": 0.2, "zeta": 0.5, "sens_mm_per_V": 0.3}
    plants = [loop.design_plant(t) for t in uncertainty_set(loop.actuator, box)[1:]]
    A, B, d = loop.design_plant()
    robust = designed_controller(A, B, d, loop.Ts, standard.controller, check_plants=plants, robust_modulus_margin=0.29)
    rob = robustness_over_actuator(loop, [robust.controller], box)["controllers"][0]
    assert rob["all_stable"] and rob["min_modulus"] >= 0.29
    assert robust.margins.modulus >= 0.5 and robust.checked_plants == 26
    # robustness costs rejection, but it still beats K_act at every harmonic
    gain = syp_db(loop, standard.controller, HARMONIC_FREQUENCIES) - syp_db(loop, robust.controller, HARMONIC_FREQUENCIES)
    nominal_gain = syp_db(loop, standard.controller, HARMONIC_FREQUENCIES) - syp_db(loop, nominal.controller,
                                                                                  HARMONIC_FREQUENCIES)
    assert np.all(gain > 5.0) and np.all(gain < nominal_gain)


def test_measured_syp_on_the_nonlinear_loop_matches_the_model():
    """Seed Fig. 4.2 as measured on a drive: Welch cross-spectra of an injected disturbance and e_F, within 1 dB of
    the model's |S_yp| wherever the coherence exceeds 0.9 (the case study's loop and controllers)."""
    from greybox.dvd.case_study import setup
    from greybox.dvd.study import measured_syp

    focus = setup(DATA / "dvd_pickup.toml", "focus")
    for c in (focus.standard.controller, focus.designed.controller):
        m = measured_syp(focus.loop, c, seed=5)
        good = m["coherence"] > 0.9
        assert good.sum() > 1000 and m["max_abs_defocus_um"] < 3.0  # well inside the S-curve's linear range
        assert m["f_hz"][good].max() > 30_000
        assert np.max(np.abs(m["measured_db"] - m["model_db"])[good]) < 1.0, c.name
        if c.name == "K_act":  # its rejected band stands above the FE noise down to the disc's harmonics
            assert m["f_hz"][good].min() < 60
        # the model curve is the independent python-control evaluation of the loop
        A, B, d = focus.loop.design_plant()
        L = python_control_loop_for(A, B, d, c)
        f = m["f_hz"][::400]
        ref = 20 * np.log10(np.abs(1 / (1 + L(np.exp(2j * np.pi * f * focus.loop.Ts)))))
        np.testing.assert_allclose(m["model_db"][::400], ref, atol=1e-6)
