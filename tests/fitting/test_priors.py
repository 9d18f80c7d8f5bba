"""Priors in model files (issue 26): the TOML syntax, the output-error fit's MAP term against its closed form (a model
linear in its free parameter, where the MAP estimate is a ridge regression), RLS-2's F(0) against its definition, and
the DVD focus actuator in its locked loop, where a datasheet prior on f0 fixes what the loop cannot see (the fit lands
within 3 σ of the truth, sens·f0² within 0.5 %)."""

import math
import tomllib

import casadi as ca
import numpy as np
import pytest
from conftest import DATA
from scipy.signal import lfilter

from greybox import InputError, Parameter, ParameterSet, ParametricStateSpace
from greybox.fitting.oe import fit_output_error
from greybox.modelfile import model_from_dict

SEED = (DATA / "seed_plant.toml").read_text()


def seed_with(line: str):
    doc = tomllib.loads(SEED)
    name = next(iter(doc["parameters"]))
    value = doc["parameters"][name]
    value = value if isinstance(value, dict) else {"value": value}
    doc["parameters"][name] = {**value, **tomllib.loads(line)}
    return model_from_dict(doc, source="m.toml"), name


def test_prior_syntax():
    model, name = seed_with("prior = { sigma = 0.5 }")
    p = model.parameters[name]
    assert p.prior == (p.value, 0.5)
    model, name = seed_with("prior = { mean = 0.25, sigma = 0.1 }")
    mean, sigma = model.parameters.priors()
    assert mean[0] == 0.25 and sigma[0] == 0.1 and np.all(np.isinf(sigma[1:]))
    for bad, message in (("prior = { sigma = 0 }", "sigma > 0"), ("prior = { mean = 1 }", "missing 'sigma'"),
                         ("prior = 2.0", "must be a table"), ("prior = { sigma = 1, spread = 2 }", "spread")):
        with pytest.raises(InputError, match=message):
            seed_with(bad)


def linear_model(k=1.0, a=0.3, Ts=0.1, prior=None):
    """G(s) = k a/(s + a) with a fixed: ŷ = k·x, x the known response to u."""
    sk, sa = ca.SX.sym("k"), ca.SX.sym("a")
    params = ParameterSet([Parameter("k", k, min=0.01, max=100, prior=prior), Parameter("a", a, fixed=True)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(sk, sa),
                                matrices={"F": ca.reshape(-sa, 1, 1), "G": ca.reshape(sk * sa, 1, 1),
                                          "C": ca.DM([[1]])}, time="continuous", Ts=Ts)


def test_map_estimate_is_the_ridge_regression():
    """With ŷ = k x the MAP estimate under the prior k ~ N(μ, σp²) and noise variance v is
    k = (xᵀy + v μ/σp²)/(xᵀx + v/σp²) (in units of one residual), v the residual variance at k."""
    rng = np.random.default_rng(4)
    N = 400
    u = np.repeat(rng.standard_normal(N // 20), 20)
    x = lfilter(*linear_model(1.0).siso_polynomials()[::-1], u)
    y = 1.3 * x + 0.2 * rng.standard_normal(N)
    mu, sp = 1.0, 0.02
    res = fit_output_error(linear_model(1.1, prior=(mu, sp)), u[None], y[None], weights="equal")
    k = res.theta[0]
    v = float(np.sum((y - k * x) ** 2)) / (N - 1)  # the fit's noise estimate, in the units of y
    expected = (x @ y + v * mu / sp ** 2) / (x @ x + v / sp ** 2)
    assert k == pytest.approx(expected, rel=2e-4)  # v settles to 0.1 % between the solves
    assert mu < k < (x @ y) / (x @ x) - 0.1  # well away from the least-squares estimate
    # the posterior σ: (xᵀx/v + 1/σp²)^(-1/2)
    assert res.theta_std[0] == pytest.approx((x @ x / v + 1 / sp ** 2) ** -0.5, rel=1e-3)
    without = fit_output_error(linear_model(1.1), u[None], y[None], weights="equal")
    assert without.theta[0] == pytest.approx((x @ y) / (x @ x), rel=1e-6)


def test_rls2_initial_gain_carries_the_prior():
    """Γ'θᵀ F(0)⁻¹ Γ'θ = Γ'θᵀΓ'θ/f0 + σ̂² diag(1/σp²) (Γ'θ of full column rank)."""
    from greybox.fitting.identifier import ClosedLoopIdentifier
    from greybox.fitting.identify import _prior_start
    from greybox.fitting.laws import PAASettings
    from greybox.modelfile import load_model
    from greybox.simulation import prbs, simulate_closed_loop

    plant = load_model(DATA / "seed_plant.toml")
    R, S = np.array([0.8659, -1.2763, 0.5204]), np.array([1, -0.6283, -0.3717])
    r = prbs(2000)
    y = np.asarray(simulate_closed_loop(plant, R, S, r).y)
    y = y + 0.01 * np.random.default_rng(0).standard_normal(y.size)
    names = plant.parameters.free_names
    sigma = np.full(len(names), math.inf)
    sigma[0] = 0.05
    prior_params = ParameterSet([Parameter(p.name, p.value, min=p.min, max=p.max, fixed=p.fixed,
                                           prior=(p.value, 0.05) if p.name == names[0] else None)
                                 for p in plant.parameters])
    model = plant.with_parameters(prior_params)
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings("rls2"))
    start, blocks = _prior_start(model, ident, None, r, y, (R, S), "reference")
    m = 2 * model.n_states
    F0 = blocks["F"].reshape(m, m, order="F")
    J = np.array(model.gamma_function(jacobian=True)(start)[1])
    from greybox.fitting.oe_simulator import LoopSimulator

    noise = float(np.mean((y - LoopSimulator(model, (R, S), "reference", r.size).simulate_numeric(start, r[None])[0])
                          ** 2))
    lhs = J.T @ np.linalg.inv(F0) @ J
    rhs = J.T @ J / ident.law.f0 + noise * np.diag(np.where(np.isfinite(sigma), 1 / sigma ** 2, 0.0))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-6, atol=1e-12 * np.abs(rhs).max())


@pytest.mark.slow
def test_dvd_prior_on_f0_lands_within_three_sigma():
    """The locked-loop record of the DVD focus actuator determines only sens·f0² (and ζ·f0) well; with a datasheet
    prior f0 = 45 ± 0.9 Hz the output-error fit from 10 % off lands within 3 σ of the truth for every parameter, pins
    sens·f0² within 0.5 % and reports every parameter determined."""
    from greybox.dvd.actuator import load_actuator
    from greybox.dvd.identification import locked_loop_record

    rec = locked_loop_record()
    plant = load_actuator(DATA / "dvd_focus_actuator.toml")
    params = ParameterSet([Parameter(p.name, {"f0_hz": 49.5, "zeta": 0.11, "sens_mm_per_V": 1.1}.get(p.name, p.value),
                                     min=p.min, max=p.max, fixed=p.fixed,
                                     prior=(45.0, 0.9) if p.name == "f0_hz" else None) for p in plant.parameters])
    model = plant.with_parameters(params)
    res = fit_output_error(model, rec.r[None], rec.y[None], controller=(rec.controller.R, rec.controller.S),
                           max_iter=100)
    truth = np.array([45.0, 0.1, 1.0])
    assert np.all(np.abs(res.theta - truth) < 3 * res.theta_std), (res.theta, res.theta_std)
    f0, _, sens = res.theta
    assert abs(f0 ** 2 * sens / 45.0 ** 2 - 1) < 0.005
    assert res.identifiability.all_determined and res.converged
    assert isinstance(res.identifiability.to_dict()["relative_std"]["f0_hz"], float)
