"""The generic shooting NLP (fitting.shooting) and the nonlinear output-error fit (fitting.nonlinear_fit,
fitting.nonlinear_loop) on the EMPS friction axis: single and multiple shooting reach the same optimum, the sparse
multiple-shooting Jacobians are the finite-difference ones, the closed loop is the independent simulator of
data/make_emps_record.py, and the fit recovers the published reference values from 30 % off."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from greybox import ComputationError, InputError
from greybox.fitting.io import read_closed_loop_csv
from greybox.fitting.nonlinear_fit import fit_nonlinear, simulate_nonlinear
from greybox.fitting.nonlinear_loop import KnownController, loop_step, read_known_controller
from greybox.fitting.shooting import ShootingFit
from greybox.nonlinear import load_nonlinear, nonlinear_from_dict

DATA = Path(__file__).resolve().parents[2] / "data"
REFERENCE = np.array([95.11, 203.5, 20.39, -3.165])  # Janot, Gautier and Brunot (2019): M, Fv, Fc, offset
OFF = np.array([1.3, 0.7, 1.3, 0.7])


def generator():
    spec = importlib.util.spec_from_file_location("make_emps_record", DATA / "make_emps_record.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def axis():
    model = load_nonlinear(DATA / "friction_axis.toml")
    return model, read_known_controller(DATA / "emps_controller.toml", model)


def test_the_loop_is_the_independent_simulator(axis):
    model, controller = axis
    gen = generator()
    qg = gen.reference(3000)
    y_ref, _ = gen.simulate(qg, np.zeros(qg.size))  # numpy RK4 with 20 steps per sample, written apart from greybox
    y = simulate_nonlinear(model, REFERENCE, qg[None, :], controller=controller)[0]
    assert np.max(np.abs(y - y_ref)) < 1e-9 * np.max(np.abs(y_ref)) + 1e-12, np.max(np.abs(y - y_ref))
    # the same controller without the delay key, its q⁻¹ written into R and T instead, is the same loop
    R, T = np.concatenate([[0.0], controller.R]), np.concatenate([[0.0], controller.T])
    shifted = KnownController("rs", R=R, S=controller.S, T=T, u_max=controller.u_max, delay=0)
    same = simulate_nonlinear(model, REFERENCE, qg[None, :], controller=shifted)[0]
    assert np.max(np.abs(same - y)) < 1e-12 * np.max(np.abs(y))


def test_single_and_multiple_shooting_reach_the_same_optimum(axis):
    model, controller = axis
    data = read_closed_loop_csv(DATA / "emps_record.csv", Ts=model.Ts)
    runs = [fit_nonlinear(model, data.r[None, :4000], data.y[None, :4000], controller=controller,
                          theta0=REFERENCE * OFF, shooting=shooting, segments=segments)
            for shooting, segments in (("single", None), ("multiple", 8))]
    assert all(r.converged for r in runs), [r.status for r in runs]
    assert np.max(np.abs(runs[1].theta / runs[0].theta - 1)) < 1e-6, (runs[0].theta, runs[1].theta)


def test_the_multiple_shooting_jacobians_are_finite_differences(axis):
    model, _ = axis
    smooth = KnownController("rs", R=np.array([160720.821, 0.0, -121725.0]), S=np.array([1.0]),
                             T=np.array([38995.821]), delay=1)  # no saturation: differentiable everywhere
    step, size = loop_step(model, smooth, "reference")
    qg = generator().reference(600)
    fit = ShootingFit(step, qg[None, :], np.zeros((1, 600)), x0=np.zeros(size), lower=np.full(4, -np.inf),
                      upper=np.full(4, np.inf), free_x0=[0, 1], shooting="multiple", segments=4)
    fit._build(REFERENCE)
    z = fit.start_point(REFERENCE * OFF) + 0.01 * np.random.default_rng(1).standard_normal(fit.nz)
    JE, Jg = fit._jacobians(z)
    dense = [np.zeros((fit.nE, fit.nz)), np.zeros((fit.ng, fit.nz))]
    for matrix, values, (pattern, _, _) in zip(dense, (JE, Jg), fit._pattern):
        rows, cols = pattern.get_triplet()
        matrix[rows, cols] = values
    h = 1e-6
    for k in range(fit.nz):
        e = np.zeros(fit.nz)
        e[k] = h
        plus, minus = fit._values(z + e), fit._values(z - e)
        for matrix, a, b in zip(dense, plus, minus):
            fd = (a - b) / (2 * h)
            assert np.allclose(matrix[:, k], fd, rtol=1e-5, atol=1e-7 * max(1.0, np.max(np.abs(fd)))), k


def test_the_emps_axis_is_recovered_from_30_percent_off(axis):
    model, controller = axis
    data = read_closed_loop_csv(DATA / "emps_record.csv", Ts=model.Ts)
    result = fit_nonlinear(model, data.r[None, :], data.y[None, :], controller=controller, theta0=REFERENCE * OFF)
    assert result.converged, result.status
    assert np.all(np.abs(result.theta / REFERENCE - 1) < 0.01), result.theta / REFERENCE - 1
    assert np.all(np.isfinite(result.theta_std)) and result.fit_percent[0] > 99.9


def test_a_start_at_the_optimum_converges_at_once(axis):
    """From the file's values (the published θ, next to this record's optimum) the cost starts at the noise floor:
    the fit must stop in a few iterations, at the optimum it reaches from 30 % off (it ran IPOPT's 200-iteration
    limit there when the cost was scaled to 1 at θ(0), which amplified the gradient's rounding)."""
    model, controller = axis
    data = read_closed_loop_csv(DATA / "emps_record.csv", Ts=model.Ts)
    near = fit_nonlinear(model, data.r[None, :], data.y[None, :], controller=controller)
    far = fit_nonlinear(model, data.r[None, :], data.y[None, :], controller=controller, theta0=REFERENCE * OFF)
    assert near.converged and near.iterations <= 10, (near.status, near.iterations)
    np.testing.assert_allclose(near.theta, far.theta, rtol=1e-6)


def test_a_state_that_blows_up_names_the_sample_and_theta():
    doc = {"model": {"name": "cubic", "time": "discrete", "Ts": 1.0},
           "parameters": {"a": {"value": 0.5, "min": -10.0, "max": 10.0}}, "inputs": {"names": ["u"]},
           "states": {"names": ["x"]}, "dynamics": {"x_next": ["a*x + x**3 + u"], "y": ["x"]}}
    model = nonlinear_from_dict(doc, source="cubic.toml")
    u = np.full((1, 200), 0.3)
    with pytest.raises(ComputationError, match=r"cubic.toml: the simulated state is not finite from sample \d+ on "
                                               r"at θ = \[0.5\]"):
        fit_nonlinear(model, u, np.zeros((1, 200)))
    with pytest.raises(InputError, match="excitation rows"):
        fit_nonlinear(model, np.zeros((2, 200)), np.zeros((1, 200)))


@pytest.mark.parametrize("excitation", ["reference", "input"])
@pytest.mark.parametrize("delay", [0, 1])
def test_an_rs_controller_and_its_state_space_realisation_run_the_same_loop(excitation, delay):
    from greybox.fitting.forms import rs_state_space

    doc = {"model": {"name": "pendulum", "time": "continuous", "Ts": 0.01, "integrator": "rk4", "substeps": 2},
           "parameters": {"w": 3.0, "c": 0.4}, "inputs": {"names": ["u"]}, "states": {"names": ["p", "v"]},
           "dynamics": {"dx": ["v", "-w**2*sin(p) - c*v + u"], "y": ["p"]}}
    model = nonlinear_from_dict(doc, source="pendulum.toml")
    R, S = np.array([6.0, -5.2]), np.array([1.0, -0.6])
    # without saturation: with it the RS form's memory holds the clipped inputs (no wind-up), the state-space one not
    rs = KnownController("rs", R=R, S=S, delay=delay)
    A, B, C, D = rs_state_space(R, S)  # scipy's tf2ss of R/S: e ↦ u
    ss = KnownController("ss", A=A, B=B, C=C, D=D, delay=delay)
    r = np.sin(np.arange(400) * 0.05)[None, :] * 1.5
    y_rs = simulate_nonlinear(model, [3.0, 0.4], r, controller=rs, excitation=excitation)
    y_ss = simulate_nonlinear(model, [3.0, 0.4], r, controller=ss, excitation=excitation)
    assert np.max(np.abs(y_rs)) > 0.1
    assert np.max(np.abs(y_rs - y_ss)) < 1e-10, np.max(np.abs(y_rs - y_ss))
