"""The output-error fit's global strategy (fitting/oe_strategy.py) and its fast residual (fitting/oe_sensitivity.py).

References: the residual and Jacobian against OutputErrorFit's own CasADi AD graph; the design against
scipy.stats.qmc.Sobol itself; the strategy against the true parameters of a simulated lightly damped two-mode system,
from a start where one IPOPT start is shown to fail."""

import math
import tomllib

import numpy as np
import pytest
from conftest import DATA
from scipy.stats import qmc

from greybox import InputError
from greybox.fitting.oe import OutputErrorFit, fit_output_error
from greybox.fitting.oe_sensitivity import SensitivityResidual
from greybox.fitting.oe_strategy import design_starts
from greybox.modelfile import load_model, model_from_dict

TWO_MODES = """[model]
time = "continuous"
Ts = 1.0
[parameters]
w1 = {{ value = {w1}, min = 0.05, max = 3.0 }}
z1 = {{ value = 0.05, min = 0.005, max = 1.0 }}
w2 = {{ value = {w2}, min = 0.05, max = 3.0 }}
z2 = {{ value = 0.05, min = 0.005, max = 1.0 }}
g1 = 1.0
g2 = 1.0
[matrices]
F = [[0, 1, 0, 0], ["-w1**2", "-2*z1*w1", 0, 0], [0, 0, 0, 1], [0, 0, "-w2**2", "-2*z2*w2"]]
G = [[0], ["g1*w1**2"], [0], ["g2*w2**2"]]
C = [[1, 0, 1, 0]]
"""
TRUTH = {"w1": 0.3, "z1": 0.01, "w2": 1.1, "z2": 0.01, "g1": 1.0, "g2": 0.5}


def two_modes(w1=0.9, w2=2.2):
    return model_from_dict(tomllib.loads(TWO_MODES.format(w1=w1, w2=w2)))


def two_mode_record(seed: int, N: int = 800):
    truth = two_modes().with_parameters(two_modes().parameters.with_values(TRUTH))
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.standard_normal(N // 4), 4)[None, :]
    from greybox.fitting.oe import LoopSimulator

    y = LoopSimulator(truth, None, "input", N).simulate_numeric(truth.parameters.theta(), u)
    return u, y + 0.01 * np.std(y) * rng.standard_normal(y.shape)


def test_the_sensitivity_residual_is_the_ad_graph_open_loop_with_x0():
    u, y = two_mode_record(0)
    problem = OutputErrorFit(two_modes(), u, y, estimate_x0=True)
    fast = SensitivityResidual(problem)
    rng = np.random.default_rng(1)
    for _ in range(3):
        x = np.concatenate([1 + 0.2 * rng.standard_normal(6), 0.3 * rng.standard_normal(4)])
        E, J = fast.evaluate(x)
        E_ref, J_ref = (np.array(v) for v in problem.residual(x))
        np.testing.assert_allclose(E, E_ref.ravel(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(J, J_ref, rtol=1e-8, atol=1e-12 * np.abs(J_ref).max())


@pytest.mark.parametrize("excitation", ["reference", "input"])
def test_the_sensitivity_residual_is_the_ad_graph_in_closed_loop(excitation):
    from greybox.simulation import simulate_closed_loop

    R, S = np.array([0.8659, -1.2763, 0.5204]), np.array([1, -0.6283, -0.3717])  # tests/fitting/test_oe.py's loop
    model = load_model(DATA / "seed_plant.toml")
    rng = np.random.default_rng(1)
    r = np.repeat(np.sign(rng.standard_normal(300)), 2)
    y = simulate_closed_loop(model, R, S, r, excitation=excitation).y
    problem = OutputErrorFit(model, r[None], y[None], controller=(R, S), excitation=excitation)
    fast = SensitivityResidual(problem)
    x = model.parameters.theta() / problem.scale * np.array([0.98, 1.01, 1.02, 0.99])  # near the truth
    E, J = fast.evaluate(x)
    E_ref, J_ref = (np.array(v) for v in problem.residual(x))
    assert np.all(np.isfinite(J_ref))
    np.testing.assert_allclose(E, E_ref.ravel(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(J, J_ref, rtol=1e-8, atol=1e-12 * np.abs(J_ref).max())


def test_the_design_is_scipys_sobol_log_scaled_for_positive_bounds():
    u, y = two_mode_record(0)
    problem = OutputErrorFit(two_modes(), u, y)
    points = np.array(design_starts(problem, 8, seed=3))
    unit = qmc.Sobol(6, scramble=True, seed=3).random_base2(3)
    lower, upper = problem.model.parameters.bounds()
    positive = np.isfinite(lower) & np.isfinite(upper)
    np.testing.assert_allclose(points[:, positive],
                               np.exp(np.log(lower[positive]) + unit[:, positive] * np.log(upper[positive] / lower[positive])))
    from scipy.stats import norm

    theta0 = problem.model.parameters.theta()
    np.testing.assert_allclose(points[:, ~positive], theta0[~positive] * np.exp(0.5 * norm.ppf(unit[:, ~positive])))
    assert design_starts(problem, 8, seed=3)[5].tolist() == points[5].tolist()  # reproducible


def _frequencies_found(result) -> bool:
    return np.allclose(sorted(result.theta[[0, 2]]), [TRUTH["w1"], TRUTH["w2"]], rtol=0.01)


@pytest.mark.slow
def test_auto_finds_the_two_modes_where_one_start_fails():
    """From ω(0) = (0.6, 0.7) rad/sample, ζ(0) = 0.05, against the truth (0.3, 1.1), ζ = 0.01: one IPOPT start ends
    in a local optimum on most of 10 noise seeds (a merged mode with huge gains); auto, from the same file, recovers
    both modes on every seed by its training cost alone."""
    failed = 0
    for seed in range(10):
        u, y = two_mode_record(seed)
        model = two_modes(0.6, 0.7)
        single = fit_output_error(model, u, y, strategy="single")
        auto = fit_output_error(model, u, y, strategy="auto", seed=seed)
        failed += not _frequencies_found(single)
        assert _frequencies_found(auto) and min(auto.fit_percent) > 98 and auto.converged, seed
        assert auto.cost <= single.cost * (1 + 1e-9) and not auto.strategy["interrupted"]
        costs = [s["cost"] for s in auto.starts]
        assert auto.strategy["reached_best"] == sum(c <= min(costs) * 1.001 for c in costs) >= 1
    assert failed >= 6


def test_ctrl_c_returns_the_best_so_far():
    u, y = two_mode_record(0)
    calls = []

    def progress(done, total):
        calls.append(done)
        if done == 3:
            raise KeyboardInterrupt

    result = fit_output_error(two_modes(), u, y, strategy="auto", progress=progress)
    assert result.strategy["interrupted"] and result.status.startswith("interrupted")
    assert len(result.starts) == 3 and math.isclose(result.cost, min(s["cost"] for s in result.starts))


def test_bad_strategy_options():
    u, y = two_mode_record(0)
    with pytest.raises(InputError, match="strategy must be one of auto, single"):
        fit_output_error(two_modes(), u, y, strategy="global")
    with pytest.raises(InputError, match="time_budget must be a positive"):
        fit_output_error(two_modes(), u, y, strategy="auto", time_budget=0)
