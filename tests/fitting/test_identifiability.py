"""Identifiability reports (issue 26) against independent references: a closed form (a model where only the product
k1·k2 is identifiable, checked against the output-error σ of the same record fitted in the parametrisation (g = k1·k2,
a)), and the Cramér–Rao bound of the DVD actuator's locked-loop record computed here by central differences of a
scipy simulation (scipy.signal.cont2discrete + lfilter), independently of greybox's sampling and simulators."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.signal import cont2discrete, lfilter

from greybox import Parameter, ParameterSet, ParametricStateSpace
from greybox.fitting.identifiability import combination_text, identifiability
from greybox.fitting.oe import fit_output_error


def product_model(k1=2.0, k2=0.5, a=0.3, Ts=0.1):
    """G(s) = k1·k2·a/(s + a): only the product k1·k2 and a are identifiable."""
    s1, s2, sa = ca.SX.sym("k1"), ca.SX.sym("k2"), ca.SX.sym("a")
    params = ParameterSet([Parameter("k1", k1, min=0.01, max=100), Parameter("k2", k2, min=0.01, max=100),
                           Parameter("a", a, min=1e-3, max=100)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(s1, s2, sa),
                                matrices={"F": ca.reshape(-sa, 1, 1), "G": ca.reshape(s1 * s2 * sa, 1, 1),
                                          "C": ca.DM([[1]])}, time="continuous", Ts=Ts)


def gain_model(g=1.0, a=0.3, Ts=0.1):
    sg, sa = ca.SX.sym("g"), ca.SX.sym("a")
    params = ParameterSet([Parameter("g", g, min=0.01, max=100), Parameter("a", a, min=1e-3, max=100)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(sg, sa),
                                matrices={"F": ca.reshape(-sa, 1, 1), "G": ca.reshape(sg * sa, 1, 1),
                                          "C": ca.DM([[1]])}, time="continuous", Ts=Ts)


def test_combination_text():
    assert combination_text(["f0_hz", "zeta", "sens"], [2, 0, 1]) == "f0_hz²·sens"
    assert combination_text(["a", "b"], [1, -2]) == "a·b⁻²"


def test_only_the_product_is_determined_and_its_sigma_is_the_gain_parametrisation_s():
    rng = np.random.default_rng(1)
    N = 1500
    u = np.repeat(rng.standard_normal(N // 10), 10)
    truth = gain_model(1.0, 0.3)
    y = lfilter(*truth.siso_polynomials()[::-1], u) + 0.05 * rng.standard_normal(N)
    reference = fit_output_error(gain_model(1.2, 0.4), u[None], y[None], weights="equal")
    assert reference.converged
    res = fit_output_error(product_model(2.4, 0.5, 0.4), u[None], y[None], weights="equal")
    assert not res.converged  # k1 and k2 are not separately determined
    report = res.identifiability
    assert set(report.undetermined) == {"k1", "k2"} and report.determined == ["a"]
    assert any("k1 and k2 are not separately determined (ρ = −1.000)" in w for w in report.warnings)
    line = next(w for w in report.warnings if w.startswith("k1·k2 is"))
    # the relative σ of k1·k2 is that of g in the (g, a) fit of the same record
    product = res.theta[0] * res.theta[1]
    assert product == pytest.approx(reference.theta[0], rel=1e-4)
    expected = reference.theta_std[0] / reference.theta[0]
    sigma = next(c["relative_std"] for c in report.combinations if c["combination"] == "k1·k2")
    assert sigma == pytest.approx(expected, rel=1e-3)
    assert f"σ {100 * expected:.2g} %" in line
    assert report.relative_std[2] == pytest.approx(reference.theta_std[1] / reference.theta[1], rel=1e-3)
    assert "the record does not determine θ" in res.status and "k1 and k2" in res.status
    doc = report.to_dict()
    assert doc["relative_std"]["k1"] is None and doc["undetermined"] == ["k1", "k2"]


def test_a_well_determined_fit_has_no_warning():
    rng = np.random.default_rng(2)
    u = np.repeat(rng.standard_normal(150), 10)
    truth = gain_model(1.0, 0.3)
    y = lfilter(*truth.siso_polynomials()[::-1], u) + 0.05 * rng.standard_normal(u.size)
    res = fit_output_error(gain_model(1.2, 0.4), u[None], y[None])
    assert res.converged and res.identifiability.all_determined and res.identifiability.warnings == []


def _scipy_locked_loop(theta, K, r, Ts):
    """The lens position of the locked loop at θ = (f0, ζ, sens), noise-free, by scipy alone."""
    f0, zeta, sens = theta
    w0, tau = 2 * math.pi * f0, 30e-6 / 6.0
    F = np.array([[0, 1, 0], [-w0 ** 2, -2 * zeta * w0, w0 ** 2 * sens], [0, 0, -1 / tau]])
    G = np.array([[0], [0], [1 / tau]])
    C = np.array([[1000.0, 0, 0]])
    Ad, Bd, Cd, _, _ = cont2discrete((F, G, C, np.zeros((1, 1))), Ts, method="zoh")
    A = np.poly(Ad)
    B = np.poly(Ad - Bd @ Cd) - A  # C adj(zI − A) B: det(zI − A + BC) − det(zI − A), q⁰ term 0
    dB = np.concatenate([[0.0], B])  # one sample of delay
    R, S = np.asarray(K.R), np.asarray(K.S)
    AS, BR = np.convolve(A, S), np.convolve(dB, R)
    n = max(AS.size, BR.size)
    P = np.pad(AS, (0, n - AS.size)) + np.pad(BR, (0, n - BR.size))
    return lfilter(BR, P, r)


@pytest.fixture(scope="module")
def dvd():
    from greybox.dvd.identification import locked_loop_record

    return locked_loop_record()


def test_dvd_locked_loop_record_is_the_oe_simulator_s_loop(dvd):
    """Issue 26's bug (an exactly sampled model's OE simulation over more than one chunk): greybox's closed-loop
    simulator of the ZOH actuator reproduces the scipy loop of the record to 1e-9 µm over all 52 920 samples."""
    from conftest import DATA

    from greybox.dvd.actuator import load_actuator
    from greybox.fitting.oe import LoopSimulator

    model = load_actuator(DATA / "dvd_focus_actuator.toml")
    sim = LoopSimulator(model, (dvd.controller.R, dvd.controller.S), "reference", dvd.r.size)
    y = sim.simulate_numeric(model.parameters.theta(), dvd.r[None])[0]
    reference = _scipy_locked_loop([45.0, 0.1, 1.0], dvd.controller, dvd.r, dvd.Ts)
    np.testing.assert_allclose(y, reference, atol=1e-9)


def test_dvd_cramer_rao_bound_matches_an_independent_computation(dvd):
    """The identifiability of the locked-loop record at the truth: σ per parameter and of f0²·sens against the CRB
    (JᵀJ/σ̂²)⁻¹ with J by central differences of the scipy loop in log θ, σ̂² the residual variance at the truth."""
    from conftest import DATA

    from greybox.dvd.actuator import load_actuator
    from greybox.fitting.responses import output_error_information

    model = load_actuator(DATA / "dvd_focus_actuator.toml")
    theta = np.array([45.0, 0.1, 1.0])
    cols = []
    for i in range(3):
        h = 1e-5
        up, down = theta.copy(), theta.copy()
        up[i] *= math.exp(h)
        down[i] *= math.exp(-h)
        cols.append((_scipy_locked_loop(up, dvd.controller, dvd.r, dvd.Ts)
                     - _scipy_locked_loop(down, dvd.controller, dvd.r, dvd.Ts)) / (2 * h))
    J = np.array(cols).T
    # the residual at the truth is the noise seen through the loop's output sensitivity A S / P: its variance, not
    # 0.02², is the output-error estimate's σ̂²
    e = dvd.y - _scipy_locked_loop(theta, dvd.controller, dvd.r, dvd.Ts)
    sigma2 = float(e @ e) / (e.size - 3)
    crb = np.linalg.inv(J.T @ J / sigma2)  # in log θ
    c = np.array([2.0, 0.0, 1.0])
    info = output_error_information(model, theta, {"r": dvd.r, "y": dvd.y}, (dvd.controller.R, dvd.controller.S))
    report = identifiability(info, theta, model.parameters.free_names)
    np.testing.assert_allclose(report.relative_std, np.sqrt(np.diag(crb)), rtol=0.01)
    sigma = next(c["relative_std"] for c in report.combinations if c["combination"] == "f0_hz²·sens_mm_per_V")
    assert sigma == pytest.approx(math.sqrt(c @ crb @ c), rel=0.01)
    assert report.undetermined == ["f0_hz", "sens_mm_per_V"] and report.imprecise == ["f0_hz", "zeta", "sens_mm_per_V"]
    assert "zeta is determined only to σ 16 %" in report.warnings
    assert report.failures().startswith("f0_hz and sens_mm_per_V are not separately determined (ρ = −1.000); "
                                        "f0_hz²·sens_mm_per_V is, σ 0.021 %") and "zeta is determined" not in \
        report.failures() and report.notes() == "zeta is determined only to σ 16 %"
    assert report.warnings[0] == "f0_hz and sens_mm_per_V are not separately determined (ρ = −1.000)"
    assert any(w.startswith("f0_hz²·sens_mm_per_V is, σ") for w in report.warnings)


@pytest.mark.slow
def test_dvd_output_error_fit_stays_in_ds_and_pins_the_determined_combination(dvd):
    """Without a prior, from 10 % off (sens·f0² 33 % off), 20 IPOPT iterations: θ̂ stays in D_s and off the model
    file's bounds, sens·f0² within 0.5 % of the truth (1.0·45²), and the status names f0 and sens as not separately
    determined instead of saying "converged"."""
    from conftest import DATA

    from greybox.dvd.actuator import load_actuator
    from greybox.polynomials import is_stable
    from greybox.rs import closed_loop_polynomial

    plant = load_actuator(DATA / "dvd_focus_actuator.toml")
    model = plant.with_parameters(plant.parameters.with_values({"f0_hz": 49.5, "zeta": 0.11, "sens_mm_per_V": 1.1}))
    K = (dvd.controller.R, dvd.controller.S)
    res = fit_output_error(model, dvd.r[None], dvd.y[None], controller=K, max_iter=20)
    f0, zeta, sens = res.theta
    assert abs(f0 ** 2 * sens / 45.0 ** 2 - 1) < 0.005
    A, B = model.siso_polynomials(res.theta)
    assert is_stable(closed_loop_polynomial(A, B, model.delay, *K))
    lower, upper = model.parameters.bounds()
    assert np.all(res.theta > 1.01 * lower) and np.all(res.theta < 0.99 * upper)
    assert not res.converged and "f0_hz and sens_mm_per_V are not separately determined" in res.status
    assert "f0_hz²·sens_mm_per_V is, σ" in res.status
