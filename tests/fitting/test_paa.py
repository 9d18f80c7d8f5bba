"""Closed-loop output-error identification: the CasADi recursion against the numpy loop, Landau's CLID demo, the
seed's §2.5 plant, a nonlinear continuous-time grey-box actuator, bias under feedback, GM-2's AD sensitivity."""

import casadi as ca
import numpy as np
import pytest
from conftest import DATA

from greybox import ComputationError, InputError, Parameter, ParameterSet, ParametricStateSpace
from greybox.fitting.analysis import convexity, in_Ds, spr_check, validate
from greybox.fitting.paa import ClosedLoopIdentifier, PAASettings, run_numpy
from greybox.modelfile import load_model
from greybox.simulation import simulate_closed_loop

R = np.array([0.8659, -1.2763, 0.5204])
S = np.array([1, -0.6283, -0.3717])


def prbs(n_cells=7, divider=2, length=2000, seed=1):
    """Maximum-length PRBS from an n-cell shift register (x^7 + x^6 + 1), each bit held ``divider`` samples."""
    state = [1] * (n_cells - 1) + [seed % 2 or 1]
    out = []
    while len(out) < length:
        bit = state[6] ^ state[5]
        out += [1.0 if state[-1] else -1.0] * divider
        state = [bit] + state[:-1]
    return np.array(out[:length])


def seed_record(noise=0.02, N=2000, seed=0, coloured=False):
    model = load_model(DATA / "seed_plant.toml")
    rng = np.random.default_rng(seed)
    r = prbs(length=N)
    e = noise * rng.standard_normal(N)
    if coloured:
        from scipy.signal import lfilter

        e = lfilter([1.0], [1, -0.9], e)
    sim = simulate_closed_loop(model, R, S, r, p=e)
    return model, r, sim


@pytest.mark.parametrize("algorithm, schedule, gains", [
    ("rls2", "decreasing", {}), ("rls2", "constant", {}), ("rls2", "variable", {}), ("rls2", "variable", {"lambda2": 0.6}),
    ("rls2", "constant", {"lambda2": 0.0, "f0": 0.01, "lambda1": 0.999}), ("rls2", "constant_trace", {"f0": 1.0}),
    ("igm1", "variable", {"alpha1": 0.08, "alpha2": 0.5}), ("igm2", "variable", {"alpha1": 0.3}),
    ("gm2", "variable", {"alpha": 0.015}), ("gm2n", "variable", {"alpha1": 0.2})])
def test_compiled_recursion_matches_numpy_loop(algorithm, schedule, gains):
    """Every law (2.26)–(2.29) against run_numpy, the plain per-sample loop written from the equations; constant
    trace keeps tr F = tr F(0), so it needs a small F(0)."""
    model, r, sim = seed_record(N=600)
    gains = {"f0": 1000.0, "lambda1": 0.97, **gains}
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm=algorithm, schedule=schedule, **gains))
    start = model.parameters.theta() * 0.6
    res = ident.run(r, sim.y, theta0=start, chunk=250)
    thetas, eps = run_numpy(ident, r, sim.y, theta0=start)
    np.testing.assert_allclose(res.theta_history, thetas, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res.eps_prior, eps, rtol=1e-9, atol=1e-10)


def test_landau_clid_demo_rls2_within_a_few_percent():
    """Plant A = 1 − 1.5q⁻¹ + 0.7q⁻², B = q⁻¹ + 0.5q⁻², controller of Landau's CLID demo, PRBS (7 cells, divider 2);
    Landau's CLOE reached a = (−1.4808, 0.6716), b = (0.9527, 0.4900)."""
    model, r, sim = seed_record(noise=0.1, N=2540)
    res = ClosedLoopIdentifier(model, R, S).run(r, sim.y, theta0=np.zeros(4))
    truth = np.array([-1.5, 0.7, 1.0, 0.5])
    assert np.all(np.abs(res.gamma - truth) <= 0.04 * np.abs(truth)), res.gamma
    landau = np.array([-1.4808, 0.6716, 0.9527, 0.4900])
    assert np.linalg.norm(res.gamma - truth) <= np.linalg.norm(landau - truth)


def test_seed_experiment_rls2_converges_faster_than_igm2():
    model, r, sim = seed_record(noise=0.05, N=3000)
    truth = model.parameters.theta()
    start = np.array([0.3, 1.0, 0.0, -0.5])
    fast = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="rls2")).run(
        r, sim.y, theta0=start, theta_true=truth)
    slow = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="igm2")).run(
        r, sim.y, theta0=start, theta_true=truth)
    for k in (100, 300, 1000):
        assert fast.distance[k] < slow.distance[k]
    assert fast.distance[-1] < 0.05 and slow.distance[-1] < 0.2


def actuator_model(values):
    names = ("w2", "c", "k")
    syms = {n: ca.SX.sym(n) for n in names}
    w2, c, k = syms.values()
    F = ca.vertcat(ca.horzcat(0, 1), ca.horzcat(-w2, -c))
    params = ParameterSet([Parameter(n, v) for n, v in zip(names, values)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(*syms.values()),
                                matrices={"F": F, "G": ca.vertcat(0, k), "C": ca.horzcat(1, 0)},
                                time="continuous", Ts=0.01, discretization="zoh", name="actuator")


def test_continuous_grey_box_actuator_from_50_percent_off():
    """θ = (ω0², 2ζω0, gain), sampled exactly: Γ nonlinear in θ, d0 = 3 < 2n = 4."""
    truth = np.array([(2 * np.pi * 2.0) ** 2, 2 * 0.3 * 2 * np.pi * 2.0, (2 * np.pi * 2.0) ** 2])
    plant = actuator_model(truth)
    from greybox.control_design.bezout import solve_bezout
    from greybox.control_design.poles import desired_polynomial

    A, B = plant.siso_polynomials()
    sol = solve_bezout(A, B, 0, desired_polynomial([{"frequency_hz": 3.0, "damping": 0.8}], 0.01), HS=[1, -1])
    rng = np.random.default_rng(3)
    N = 6000
    r = prbs(length=N, divider=4)
    sim = simulate_closed_loop(plant, sol.R, sol.S, r, p=0.005 * rng.standard_normal(N))
    start = truth * np.array([1.5, 0.5, 1.5])
    model = actuator_model(start)
    res = ClosedLoopIdentifier(model, sol.R, sol.S).run(r, sim.y, passes=2)
    assert np.all(np.abs(res.theta - truth) <= 0.03 * truth), res.theta / truth
    conv = convexity(model, res.theta, sol.R, sol.S, r, sim.y)
    assert not conv["linear"] and len(conv["hessian_eigenvalues"]) == 3


@pytest.mark.slow
def test_an_exactly_sampled_model_runs_natively_on_long_records(monkeypatch):
    """The MX step of a ZOH model (the matrix exponential is not expanded) is compiled into the native chunk loop for
    long runs: θ̂ as the numpy per-sample loop gives it (first compile ~20 s per machine, then cached)."""
    import greybox.fitting.identifier as identifier

    monkeypatch.setattr(identifier, "MX_COMPILE_SAMPLES", 10_000)
    truth = np.array([(2 * np.pi * 2.0) ** 2, 2 * 0.3 * 2 * np.pi * 2.0, (2 * np.pi * 2.0) ** 2])
    plant = actuator_model(truth)
    from greybox.control_design.bezout import solve_bezout
    from greybox.control_design.poles import desired_polynomial

    A, B = plant.siso_polynomials()
    sol = solve_bezout(A, B, 0, desired_polynomial([{"frequency_hz": 3.0, "damping": 0.8}], 0.01), HS=[1, -1])
    N = 20_000  # two full chunks of 8192 and a shorter last one
    r = prbs(length=N, divider=4)
    y = simulate_closed_loop(plant, sol.R, sol.S, r, p=0.005 * np.random.default_rng(3).standard_normal(N)).y
    ident = ClosedLoopIdentifier(actuator_model(truth * np.array([1.5, 0.5, 1.5])), sol.R, sol.S)
    res = ident.run(r, y)
    (runners,) = ident._runners.values()
    assert runners.compile_mx and "_loop" in runners(runners.chunk).name()
    thetas, _ = run_numpy(ident, r, y)
    np.testing.assert_allclose(res.theta, thetas[-1], rtol=1e-8)


def test_closed_loop_output_error_is_unbiased_where_least_squares_is_not():
    model, r, sim = seed_record(noise=0.1, N=6000, coloured=True)
    truth = np.array([-1.5, 0.7, 1.0, 0.5])
    # direct least squares on (u, y): ARX regression y(k) = −a1 y(k−1) − a2 y(k−2) + b1 u(k−1) + b2 u(k−2)
    y, u = sim.y, sim.u
    Phi = np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2]])
    ls = np.linalg.lstsq(Phi, y[2:], rcond=None)[0]
    cloe = ClosedLoopIdentifier(model, R, S, settings=PAASettings(schedule="decreasing")).run(
        r, sim.y, theta0=np.zeros(4), passes=2).gamma
    assert np.linalg.norm(ls - truth) > 3 * np.linalg.norm(cloe - truth)
    assert np.linalg.norm(cloe - truth) < 0.05


def test_gm2_regressor_sensitivity_matches_finite_differences():
    """GM-2's ∂φ/∂θ̂ comes from forward AD of the predictor recursion; check it against perturbed predictor runs."""
    model, r, sim = seed_record(N=300)
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="gm2", alpha=1e-12))
    theta = model.parameters.theta() * 0.9
    x = ident.initial_state(theta)
    run = ident.step.mapaccum("m", 50)
    X = np.array(run(x, np.vstack([r[:50], sim.y[:50]])[:, :50])[0])[:, -1]
    lo, hi = ident._offsets["dy"]
    dy = X[lo:hi].reshape(ident.ny, ident.d0, order="F")

    def yhat(th):
        return simulate_closed_loop(model, R, S, r[:50], theta=th).y

    h = 1e-6
    for j in range(ident.d0):
        e = np.zeros(ident.d0)
        e[j] = h
        fd = (yhat(theta + e)[49] - yhat(theta - e)[49]) / (2 * h)
        assert dy[0, j] == pytest.approx(fd, rel=1e-4, abs=1e-8)


def test_divergence_names_the_sample_and_errors():
    model, r, sim = seed_record(N=400)
    with pytest.raises(ComputationError, match=r"diverged at sample \d+.*smaller gain"):
        ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="igm1", alpha1=500.0, alpha2=0.0)).run(r, sim.y)
    with pytest.raises(InputError, match="at least 10·d0"):
        ClosedLoopIdentifier(model, R, S).run(r[:30], sim.y[:30])
    with pytest.raises(InputError, match="algorithm must be one of"):
        PAASettings(algorithm="newton")


def test_history_is_optional_and_passes_continue():
    model, r, sim = seed_record(N=1000)
    ident = ClosedLoopIdentifier(model, R, S)
    light = ident.run(r, sim.y, theta0=np.zeros(4), history=False, passes=2)
    full = ident.run(r, sim.y, theta0=np.zeros(4), history=True, passes=2)
    assert light.eps_prior is None and light.theta_history is None
    np.testing.assert_allclose(light.theta, full.theta, rtol=1e-12)
    assert full.theta_history.shape == (2000, 4)


def test_analysis_helpers():
    model, r, sim = seed_record(N=2000)
    theta = model.parameters.theta()
    assert in_Ds(model, theta, R, S)
    assert convexity(model, theta, R, S, r, sim.y)["linear"]
    # S has an integrator, so S/P − λ2/2 is −λ2/2 at ω = 0: not SPR, and the worst frequency is 0
    verdict = spr_check(S, sim.P, 1.0)
    assert not verdict["spr"] and verdict["worst_omega_rad_per_sample"] == 0.0
    assert spr_check([1.0], sim.P, 0.0)["min_real"] == pytest.approx(
        min(np.real(1 / np.polyval(sim.P[::-1], np.exp(-1j * np.linspace(0, np.pi, 4096))))), rel=1e-9)
    check = validate(model, theta, R, S, r, sim.y)
    assert check["uncorrelation"]["passed"] and check["in_Ds"]


def test_seed_example_script(tmp_path):
    import subprocess
    import sys

    from conftest import ROOT

    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "seed_2_5.py"), "--plot", str(tmp_path / "s.png"),
                           "--samples", "1500"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "RLS-2 converges faster: True" in proc.stdout
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_mimo_spr_reduces_to_the_siso_check_and_closeness():
    import scipy.signal as ss

    from greybox.fitting.analysis import closed_loop_comparison, spr_check_mimo

    model, r, sim = seed_record(N=3000, noise=0.01)
    theta = model.parameters.theta()
    for lam2 in (0.0, 1.0):
        siso = spr_check(S, sim.P, lam2, n_freq=512)
        mimo = spr_check_mimo(model, theta, ss.tf2ss(R, S), lam2, n_freq=512)
        assert mimo["min_eigenvalue"] == pytest.approx(siso["min_real"], abs=1e-9)
        assert mimo["worst_omega_rad_per_sample"] == pytest.approx(siso["worst_omega_rad_per_sample"], abs=1e-9)
    close = closed_loop_comparison(model, theta, R, S, r, sim.y)
    assert close["max_pole_distance"] < 0.01 and close["max_response_gap_db"] < 0.1
    wrong = closed_loop_comparison(model, theta * np.array([1.0, 1.0, 1.3, 1.0]), R, S, r, sim.y)
    assert wrong["max_response_gap_db"] > 3.0 and wrong["max_pole_distance"] > 0.1


def test_seed_claims_example(tmp_path):
    """examples/seed_claims.py on a small grid: it runs and finds RLS-2 fastest (docs/identification.md has the full
    20 × 5 table)."""
    import json
    import subprocess
    import sys

    from conftest import ROOT

    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "seed_claims.py"), "--seeds", "3", "--starts", "2",
                           "--json", str(tmp_path / "c.json")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "RLS-2 converges fastest: True" in proc.stdout
    out = json.loads((tmp_path / "c.json").read_text())
    assert set(out) == {"rls2", "igm1", "igm2", "gm2"} and all(v["diverged"] == 0 for v in out.values())
