"""Nonlinear model files (greybox.nonlinear): the integrators against scipy's solve_ivp at tight tolerance, RK4's
order of convergence, the linearisation against finite differences and, for a model that is linear already, the
linear path exactly; bad files."""

import math

import casadi
import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from greybox import ComputationError, InputError
from greybox.modelfile import model_from_dict
from greybox.nonlinear import nonlinear_from_dict


def vdp(integrator="rk4", substeps=10, **extra):
    """A driven Van der Pol oscillator with a nonlinear output."""
    return {"model": {"name": "vdp", "time": "continuous", "Ts": 0.05, "integrator": integrator,
                      **({"substeps": substeps} if integrator == "rk4" else {}), **extra},
            "parameters": {"mu": {"value": 1.5, "min": 0.0, "max": 10.0}, "w": 2.0},
            "inputs": {"names": ["u"]},
            "states": {"names": ["p", "v"], "x0": [0.5, -0.2]},
            "dynamics": {"dx": ["v", "mu*(1 - p**2)*v - w**2*p + u"], "y": ["p", "tanh(v)"]}}


def reference(u, Ts=0.05, mu=1.5, w=2.0, x0=(0.5, -0.2)):
    """solve_ivp sample by sample, the input held (rtol 1e-12)."""
    x, xs = np.array(x0, float), [np.array(x0, float)]
    for uk in u:
        sol = scipy.integrate.solve_ivp(lambda t, z, uk=uk: [z[1], mu * (1 - z[0] ** 2) * z[1] - w**2 * z[0] + uk],
                                        (0.0, Ts), x, rtol=1e-12, atol=1e-13, method="DOP853")
        x = sol.y[:, -1]
        xs.append(x)
    return np.array(xs)


U = np.sin(np.arange(60) * 0.3) + 0.5 * (np.arange(60) % 7 == 0)


@pytest.mark.parametrize("integrator, substeps", [("rk4", 40), ("cvodes", None)])
def test_the_integrators_match_solve_ivp(integrator, substeps):
    model = nonlinear_from_dict(vdp(integrator, substeps or 1), source="vdp.toml")
    y, x = model.simulate(U)
    ref = reference(U)
    assert np.max(np.abs(x - ref)) < 1e-9, np.max(np.abs(x - ref))
    assert np.allclose(y[:, 0], ref[:-1, 0], atol=1e-9) and np.allclose(y[:, 1], np.tanh(ref[:-1, 1]), atol=1e-9)


def test_rk4_converges_at_fourth_order():
    ref = reference(U[:20])
    errors = [np.max(np.abs(nonlinear_from_dict(vdp("rk4", n), source="v").simulate(U[:20])[1] - ref))
              for n in (1, 2, 4)]
    ratios = [errors[k] / errors[k + 1] for k in range(2)]
    assert all(12 < r < 20 for r in ratios), (errors, ratios)  # 2⁴ = 16


def test_the_linearisation_is_the_finite_difference_one():
    model = nonlinear_from_dict(vdp(), source="v")
    xo, uo = np.array([0.3, -0.7]), np.array([0.2])
    lin = model.linearize(xo, uo)["matrices"]
    mu, w = 1.5, 2.0

    def f(x, u):
        return np.array([x[1], mu * (1 - x[0] ** 2) * x[1] - w**2 * x[0] + u[0]])

    def g(x, u):
        return np.array([x[0], math.tanh(x[1])])

    h = 1e-6
    for key, fun, wrt, point in (("F", f, 0, xo), ("G", f, 1, uo), ("C", g, 0, xo), ("D", g, 1, uo)):
        cols = []
        for k in range(point.size):
            e = np.zeros(point.size)
            e[k] = h
            args_p, args_m = [xo, uo], [xo, uo]
            args_p[wrt], args_m[wrt] = point + e, point - e
            cols.append((fun(*args_p) - fun(*args_m)) / (2 * h))
        assert np.allclose(np.array(lin[key]), np.array(cols).T, atol=1e-8), key


def test_a_linear_model_is_the_linear_path_exactly():
    linear = {"model": {"name": "servo", "time": "continuous", "Ts": 0.001, "discretization": "zoh"},
              "parameters": {"f0": 50.0, "zeta": 0.1, "k": 1.0},
              "matrices": {"F": [[0, 1], ["-(2*pi*f0)**2", "-2*zeta*2*pi*f0"]], "G": [[0], ["k*(2*pi*f0)**2"]],
                           "C": [[1, 0]]}}
    nonlinear = {"model": {"name": "servo", "time": "continuous", "Ts": 0.001, "integrator": "cvodes"},
                 "parameters": {"f0": 50.0, "zeta": 0.1, "k": 1.0}, "inputs": {"names": ["u"]},
                 "states": {"names": ["x", "v"]},
                 "dynamics": {"dx": ["v", "-(2*pi*f0)**2*x - 2*zeta*2*pi*f0*v + k*(2*pi*f0)**2*u"], "y": ["x"]}}
    lin_model = model_from_dict(linear, source="l.toml")
    nl = nonlinear_from_dict(nonlinear, source="n.toml")
    doc = nl.linearize([0.0, 0.0], [0.0])
    theta = lin_model.parameters.values()
    symbolic = lin_model.symbolic_matrices()
    for key in ("F", "G", "C"):
        exact = np.array(casadi.Function("m", [lin_model.symbols], [symbolic[key]])(theta), float)
        assert np.array_equal(np.array(doc["matrices"][key]), exact), key
    # and its simulation is the exact ZOH discretisation (cvodes at 1e-10)
    relinear = model_from_dict(doc, source="relinear")
    assert "equilibrium" in doc["model"]["description"]
    F, G = np.array(doc["matrices"]["F"]), np.array(doc["matrices"]["G"])
    Ad, Bd, *_ = scipy.signal.cont2discrete((F, G, np.eye(2), np.zeros((2, 1))), 0.001, method="zoh")
    u = np.random.default_rng(0).standard_normal(200)
    x, xs = np.zeros(2), [np.zeros(2)]
    for uk in u:
        x = Ad @ x + Bd[:, 0] * uk
        xs.append(x)
    _, states = nl.simulate(u)
    assert np.max(np.abs(states - np.array(xs))) < 1e-8 * np.max(np.abs(xs))
    assert relinear.time == "continuous"


@pytest.mark.parametrize("change, fragment", [
    (lambda d: d["dynamics"].update(dx=["v", "mu*q"]), "undefined name 'q' (parameters, states and inputs: mu, p, u, v, w)"),
    (lambda d: d["dynamics"].update(dx=["v"]), "dx has 1 entries, expected 2"),
    (lambda d: d["dynamics"].update(dx=["v", "-p - 0.1*abs(v)"]), "abs() is not differentiable"),
    (lambda d: d["dynamics"].update(y=["log(p - 0.5)"]), "y[0] is not finite at x0"),
    (lambda d: d["dynamics"].update(x_next=["p", "v"]), "x_next is for discrete models"),
    (lambda d: d["states"].update(names=["p", "mu"]), "'mu' is both a parameter and a state"),
    (lambda d: d["model"].update(integrator="euler"), "integrator must be one of rk4, cvodes"),
    (lambda d: d["model"].update(substeps=0), "substeps"),
    (lambda d: d["states"].update(x0=[1.0]), "x0 must be 2 finite numbers"),
    (lambda d: d.pop("inputs"), "missing [inputs]"),
])
def test_bad_files_are_named(change, fragment):
    doc = vdp()
    change(doc)
    with pytest.raises(InputError, match="^vdp.toml: ") as err:
        nonlinear_from_dict(doc, source="vdp.toml")
    assert fragment in str(err.value), str(err.value)


def test_a_state_that_blows_up_is_a_computation_error():
    doc = vdp()
    doc["dynamics"]["dx"] = ["p**2 + 10", "v"]  # p' = p² + 10: finite-time blow-up
    model = nonlinear_from_dict(doc, source="b.toml")
    with pytest.raises(ComputationError, match="b.toml: the state is not finite from sample"):
        model.simulate(np.zeros(400))
    with pytest.raises(InputError, match="u must be"):
        model.simulate(np.zeros((5, 3)))
