"""Offline output-error fitting (identification issue §3) against independent references: scipy's least_squares on a
residual simulated by scipy.signal.lfilter, the closed-loop simulation of greybox.simulation, the truth of synthetic
MIMO records with feedthrough, and numpy's lstsq for the initial state."""

import casadi as ca
import numpy as np
import pytest
from conftest import DATA
from scipy.optimize import least_squares
from scipy.signal import lfilter

from greybox import InputError, Parameter, ParameterSet, ParametricStateSpace
from greybox.fitting.oe import LoopSimulator, fit_output_error, fit_percent, split_record, validate_simulation
from greybox.modelfile import load_model
from greybox.simulation import simulate_closed_loop

R = np.array([0.8659, -1.2763, 0.5204])
S = np.array([1, -0.6283, -0.3717])


def first_order(k=2.0, a=0.3, Ts=0.1):
    """G(s) = k a / (s + a), sampled by ZOH: y(k+1) = e^{−aTs} y(k) + k(1 − e^{−aTs}) u(k)."""
    ks, as_ = ca.SX.sym("k"), ca.SX.sym("a")
    params = ParameterSet([Parameter("k", k, min=0.01, max=100), Parameter("a", a, min=1e-3, max=100)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(ks, as_),
                                matrices={"F": ca.reshape(-as_, 1, 1), "G": ca.reshape(ks * as_, 1, 1), "C": ca.DM([[1]])},
                                time="continuous", Ts=Ts)


def test_open_loop_fit_matches_scipy_least_squares():
    truth = first_order(2.0, 0.3)
    rng = np.random.default_rng(0)
    u = np.repeat(rng.standard_normal(100), 10)
    y = lfilter(*truth.siso_polynomials()[::-1], u) + 0.05 * rng.standard_normal(u.size)
    model = first_order(1.0, 1.0)
    res = fit_output_error(model, u[None], y[None], weights="equal")
    assert res.converged

    def residual(p):
        e = np.exp(-p[1] * 0.1)
        return lfilter([0, p[0] * (1 - e)], [1, -e], u) - y

    ref = least_squares(residual, [1.0, 1.0], method="lm", xtol=1e-14, ftol=1e-14)
    np.testing.assert_allclose(res.theta, ref.x, rtol=1e-6)
    J = ref.jac
    sigma2 = ref.fun @ ref.fun / (u.size - 2)
    np.testing.assert_allclose(res.theta_std, np.sqrt(np.diag(sigma2 * np.linalg.inv(J.T @ J))), rtol=1e-3)
    assert res.fit_percent[0] == pytest.approx(fit_percent(y, y + residual(ref.x))[0], abs=1e-6)
    assert abs(res.correlation[0, 1]) < 1 and res.correlation[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize("excitation", ["reference", "input"])
def test_closed_loop_fit_recovers_the_seed_plant(excitation):
    """The §2.5 plant in closed loop with its RS controller, from the same start as the recursive laws."""
    model = load_model(DATA / "seed_plant.toml")
    truth = model.parameters.theta()
    rng = np.random.default_rng(1)
    r = np.repeat(np.sign(rng.standard_normal(1000)), 2)
    y = simulate_closed_loop(model, R, S, r, excitation=excitation, p=0.05 * rng.standard_normal(r.size)).y
    np.testing.assert_allclose(LoopSimulator(model, (R, S), excitation, r.size).simulate_numeric(truth, r[None]),
                               simulate_closed_loop(model, R, S, r, excitation=excitation).y[None], atol=1e-11)
    start = model.with_parameters(model.parameters.with_values({"theta1": 0.3, "theta2": 1.0, "theta3": 0.0,
                                                                "theta4": -0.5}))
    res = fit_output_error(start, r[None], y[None], controller=(R, S), excitation=excitation, starts=2)
    assert res.converged
    assert np.all(np.abs(res.theta - truth) < 4 * res.theta_std + 1e-3)


def two_by_two_with_feedthrough(values):
    """x(k+1) = diag(a1, a2) x + I u, y = [[c11, c12], [0, c22]] x + [[d1, 0], [0, d2]] u."""
    names = ("a1", "a2", "c11", "c12", "c22", "d1", "d2")
    s = {n: ca.SX.sym(n) for n in names}
    A = ca.diag(ca.vertcat(s["a1"], s["a2"]))
    C = ca.vertcat(ca.horzcat(s["c11"], s["c12"]), ca.horzcat(0, s["c22"]))
    D = ca.diag(ca.vertcat(s["d1"], s["d2"]))
    bounds = {"a1": (-0.99, 0.99), "a2": (-0.99, 0.99)}
    params = ParameterSet([Parameter(n, v, *bounds.get(n, (-np.inf, np.inf))) for n, v in zip(names, values)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(*s.values()),
                                matrices={"A": A, "B": ca.DM.eye(2), "C": C, "D": D}, time="discrete")


def test_mimo_open_loop_with_feedthrough_and_initial_state():
    truth = np.array([0.8, -0.5, 1.0, 0.4, 0.7, -1.3, 0.5])
    plant = two_by_two_with_feedthrough(truth)
    rng = np.random.default_rng(2)
    N = 800
    u = rng.standard_normal((2, N))
    x0 = np.array([3.0, -2.0])
    sim = LoopSimulator(plant, None, "input", N)
    y = sim.simulate_numeric(truth, u, x0) + 0.02 * rng.standard_normal((2, N))
    # the simulator against a plain numpy recursion
    m = plant.discrete_matrices()
    x, ref = x0.copy(), np.zeros((2, N))
    for k in range(N):
        ref[:, k] = m.C @ x + m.D @ u[:, k]
        x = m.A @ x + m.B @ u[:, k]
    np.testing.assert_allclose(sim.simulate_numeric(truth, u, x0), ref, atol=1e-12)
    model = two_by_two_with_feedthrough([0.3, 0.1, 0.5, 0.0, 0.5, -1.0, 1.0])
    res = fit_output_error(model, u, y, estimate_x0=True, starts=3)
    assert res.converged and min(res.fit_percent) > 95
    np.testing.assert_allclose(res.theta, truth, atol=0.02)
    np.testing.assert_allclose(res.x0, x0, atol=0.2)
    # x0 by least squares on validation data, against numpy's lstsq on the observability columns
    check = validate_simulation(model, truth, u[:, :200], y[:, :200], estimate_x0=True)
    O = np.column_stack([LoopSimulator(plant, None, "input", 200).simulate_numeric(truth, 0 * u[:, :200], e).ravel("F")
                         for e in np.eye(2)])
    base = LoopSimulator(plant, None, "input", 200).simulate_numeric(truth, u[:, :200])
    expected = np.linalg.lstsq(O, (y[:, :200] - base).ravel("F"), rcond=None)[0]
    np.testing.assert_allclose(check["x0"], expected, rtol=1e-8)


def test_fit_percent_and_split():
    y = np.array([[1.0, 2.0, 3.0, 4.0]])
    assert fit_percent(y, y)[0] == 100.0
    assert fit_percent(y, np.full_like(y, 2.5))[0] == pytest.approx(0.0)
    w, yy = np.arange(100.0)[None], np.arange(100.0)[None] * 2
    wt, yt, wv, yv = split_record(w, yy, fraction=25, remove_means=True)
    assert wt.shape[1] == 75 and wv.shape[1] == 25 and wt.mean() == pytest.approx(0)
    assert wv[0, 0] == pytest.approx(75 - 37.0)
    with pytest.raises(InputError, match="fraction in"):
        split_record(w, yy, fraction=1.5)


def test_bad_inputs_are_refused():
    model = first_order()
    with pytest.raises(InputError, match="outputs"):
        fit_output_error(model, np.ones((1, 50)), np.ones((2, 50)))
    with pytest.raises(InputError, match="constant"):
        fit_output_error(model, np.ones((1, 50)), np.ones((1, 50)))
    with pytest.raises(InputError, match="open loop"):
        LoopSimulator(model, None, "reference", 10)
    with pytest.raises(InputError, match="starts"):
        fit_output_error(model, np.arange(50.0)[None], np.arange(50.0)[None], starts=0)


def test_a_record_longer_than_one_simulation_chunk_fits_and_simulates():
    """Past SIMULATION_CHUNK samples the numeric simulation runs several chunks (a full chunk once asked for a compiled
    loop that the simulator's step, with the model's matrices as inputs, cannot be: an internal error after the fit)."""
    from greybox.fitting.oe_simulator import SIMULATION_CHUNK

    truth = first_order(2.0, 0.3)
    rng = np.random.default_rng(3)
    N = 2 * SIMULATION_CHUNK + 123
    u = np.repeat(rng.standard_normal(N // 10 + 1), 10)[:N]
    exact = lfilter(*truth.siso_polynomials()[::-1], u)
    sim = LoopSimulator(truth, None, "input", N)
    np.testing.assert_allclose(sim.simulate_numeric(truth.parameters.theta(), u[None])[0], exact, atol=1e-12)
    res = fit_output_error(first_order(1.0, 1.0), u[None], (exact + 0.05 * rng.standard_normal(N))[None])
    assert res.converged and np.allclose(res.theta, [2.0, 0.3], rtol=0.02)
