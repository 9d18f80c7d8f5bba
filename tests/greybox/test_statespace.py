"""Γ(θ) and Γ'θ of ParametricStateSpace against closed forms, scipy (cont2discrete + ss2tf) and finite differences."""

import casadi as ca
import numpy as np
import pytest
import scipy.signal as ss
from conftest import DATA
from hypothesis import given
from hypothesis import strategies as st

from greybox import ComputationError, InputError, Parameter, ParameterSet, ParametricStateSpace
from greybox.modelfile import load_model, model_from_dict
from greybox.testing import random_model_document


def given_matrices(model, p):
    """F, G, C, D (or A, B, C, D) as numbers at the full parameter vector p, from the parsed expressions."""
    mats = model.symbolic_matrices()
    keys = ("A", "B", "C", "D") if model.time == "discrete" else ("F", "G", "C", "D")
    f = ca.Function("m", [model.symbols], [mats[k] for k in keys])
    return [np.array(v, dtype=float).reshape(mats[k].shape) for v, k in zip(f(p), keys)]


def scipy_gamma(model, p):
    """Reference Γ: scipy's cont2discrete (zoh or euler) then ss2tf, per input, in the layout of gamma_labels."""
    X, Y, C, D = given_matrices(model, p)
    if model.time == "continuous":
        method = "zoh" if model.discretization == "zoh" else "euler"
        X, Y, C, D, _ = ss.cont2discrete((X, Y, C, D), model.Ts, method=method)
    n = model.n_states
    entries = None
    numerators = []
    for j in range(model.n_inputs):
        num, den = ss.ss2tf(X, Y, C, D, input=j)
        entries = den[1:]
        numerators.append(num)  # (ny, n+1)
    first = 1 if model.strictly_proper else 0
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            entries = np.concatenate([entries, numerators[j][i, first:]])
    assert entries.size == len(model.gamma_labels)
    assert n == model.n_states
    return entries


def fd_jacobian(fun, p, free_index, h=1e-6):
    cols = []
    for i in free_index:
        step = h * max(1.0, abs(p[i]))
        e = np.zeros_like(p)
        e[i] = step
        cols.append((fun(p + e) - fun(p - e)) / (2 * step))
    return np.column_stack(cols)


def rel(x, ref):
    return np.linalg.norm(x - ref) / np.linalg.norm(ref)


# -- the seed's §2.5 test plant -----------------------------------------------------------------------------------------
@given(st.lists(st.floats(-3, 3), min_size=4, max_size=4))
def test_seed_plant_closed_forms(theta):
    """Γ(θ) = [θ1−θ2, θ3−θ4, θ1+θ2+θ3+θ4, −θ3] and the constant Γ'θ of the seed's §2.5."""
    model = load_model(DATA / "seed_plant.toml")
    t1, t2, t3, t4 = theta
    gamma, jac = model.gamma_and_jacobian(np.array(theta))
    np.testing.assert_allclose(gamma, [t1 - t2, t3 - t4, t1 + t2 + t3 + t4, -t3], atol=1e-13)
    np.testing.assert_array_equal(jac, [[1, -1, 0, 0], [0, 0, 1, -1], [1, 1, 1, 1], [0, 0, -1, 0]])


def test_seed_plant_nominal_values():
    model = load_model(DATA / "seed_plant.toml")
    assert model.parameters.names == ("theta1", "theta2", "theta3", "theta4")
    assert model.gamma_labels == ("a1", "a2", "b1", "b2")
    np.testing.assert_allclose(model.gamma(), [-1.5, 0.7, 1.0, 0.5], atol=1e-15)
    A, B = model.siso_polynomials()
    np.testing.assert_allclose(A, [1, -1.5, 0.7], atol=1e-15)
    np.testing.assert_allclose(B, [0, 1.0, 0.5], atol=1e-15)


# -- continuous models, exact ZOH -----------------------------------------------------------------------------------------
def actuator(discretization="zoh", Ts=1e-3):
    """A second-order actuator: θ = (ω0², 2ζω0, gain); Γ is nonlinear in θ and d0 = 3 < 2n = 4."""
    names = ("w2", "c", "k")
    syms = {n: ca.SX.sym(n) for n in names}
    w2, c, k = syms.values()
    F = ca.vertcat(ca.horzcat(0, 1), ca.horzcat(-w2, -c))
    G = ca.vertcat(0, k)
    C = ca.horzcat(1, 0)
    params = ParameterSet([Parameter("w2", (2 * np.pi * 50) ** 2), Parameter("c", 2 * 0.1 * 2 * np.pi * 50), Parameter("k", 1e5)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(*syms.values()), matrices={"F": F, "G": G, "C": C},
                                time="continuous", Ts=Ts, discretization=discretization, name="actuator")


@pytest.mark.parametrize("discretization", ["zoh", "euler"])
def test_actuator_gamma_and_jacobian_against_scipy(discretization):
    model = actuator(discretization)
    p = model.full_parameters()
    gamma, jac = model.gamma_and_jacobian()
    ref = scipy_gamma(model, p)
    assert rel(gamma, ref) <= 1e-10
    fd = fd_jacobian(lambda q: scipy_gamma(model, q), p, model.parameters.free_index)
    for col in range(jac.shape[1]):
        assert rel(jac[:, col], fd[:, col]) <= 1e-5, model.parameters.free_names[col]


def test_euler_closed_form():
    """First order (2.5): A0 = I + Ts F, B0 = Ts G, so a1 = c·Ts − 2, a2 = 1 − c·Ts + ω0²Ts², b1 = 0, b2 = k Ts²."""
    model = actuator("euler", Ts=1e-3)
    w2, c, k = model.full_parameters()
    Ts = model.Ts
    np.testing.assert_allclose(model.gamma(), [c * Ts - 2, 1 - c * Ts + w2 * Ts**2, 0, k * Ts**2], rtol=1e-12, atol=1e-15)


model_specs = st.tuples(st.integers(0, 10_000), st.integers(1, 6), st.sampled_from(["continuous", "discrete"]),
                        st.integers(1, 2), st.integers(1, 2), st.booleans())


@given(model_specs)
def test_random_models_gamma_against_scipy(spec):
    seed, n, time, nu, ny, feedthrough = spec
    model = model_from_dict(random_model_document(n, time=time, n_inputs=nu, n_outputs=ny, feedthrough=feedthrough, seed=seed))
    p = model.full_parameters()
    assert rel(model.gamma(), scipy_gamma(model, p)) <= 1e-8


@given(st.integers(0, 10_000), st.integers(1, 4), st.sampled_from(["continuous", "discrete"]))
def test_random_models_jacobian_against_finite_differences(seed, n, time):
    model = model_from_dict(random_model_document(n, time=time, seed=seed, feedthrough=seed % 2 == 0))
    p = model.full_parameters()
    _, jac = model.gamma_and_jacobian()
    fd = fd_jacobian(lambda q: scipy_gamma(model, q), p, model.parameters.free_index)
    for col in range(jac.shape[1]):
        scale = max(np.linalg.norm(fd[:, col]), 1e-8)
        assert np.linalg.norm(jac[:, col] - fd[:, col]) / scale <= 1e-4


def test_fixed_parameters_drop_their_columns():
    model = actuator()
    full = model.jacobian()
    fixed = ParametricStateSpace(parameters=model.parameters.with_fixed({"c": True}), symbols=model.symbols,
                                 matrices=model.symbolic_matrices(), time="continuous", Ts=model.Ts)
    np.testing.assert_allclose(fixed.jacobian(), full[:, [0, 2]], rtol=1e-14)
    assert fixed.d0 == 2
    np.testing.assert_allclose(fixed.gamma({"c": 40.0}), model.gamma({"c": 40.0}), rtol=1e-14)


def test_gamma_function_is_symbolic_and_matches():
    model = actuator()
    f = model.gamma_function(jacobian=True)
    theta = model.parameters.theta() * 1.1
    gamma, jac = f(theta)
    g_ref, j_ref = model.gamma_and_jacobian(theta)
    np.testing.assert_allclose(np.array(gamma).ravel(), g_ref, rtol=1e-14)
    np.testing.assert_allclose(np.array(jac), j_ref, rtol=1e-12)
    # it embeds in a larger graph: d/dθ of ‖Γ(θ)‖² by AD against 2 Γ'θᵀ Γ
    t = ca.MX.sym("t", model.d0)
    grad = ca.Function("g", [t], [ca.gradient(ca.sumsqr(model.gamma_function()(t)), t)])(theta)
    np.testing.assert_allclose(np.array(grad).ravel(), 2 * j_ref.T @ g_ref, rtol=1e-10)


def test_zoh_accuracy_holds_when_theta_moves_far():
    """The number of squarings follows ‖F·Ts‖ at the θ evaluated, not the nominal θ."""
    model = actuator(Ts=1e-3)
    far = {"w2": (2 * np.pi * 2000) ** 2, "c": 2 * 0.05 * 2 * np.pi * 2000}
    p = model.full_parameters(far)
    assert rel(model.gamma(far), scipy_gamma(model, p)) <= 1e-10


# -- structure, poles, zeros, frequency response ------------------------------------------------------------------------
def test_mimo_poles_zeros_dc_gain_against_python_control():
    control = pytest.importorskip("control")
    model = model_from_dict(random_model_document(3, time="continuous", n_inputs=2, n_outputs=2, feedthrough=True, seed=5))
    m = model.discrete_matrices()
    sys = control.ss(m.A, m.B, m.C, m.D, model.Ts)
    np.testing.assert_allclose(np.sort_complex(model.poles()), np.sort_complex(control.poles(sys)), atol=1e-12)
    np.testing.assert_allclose(model.dc_gain(), control.dcgain(sys), rtol=1e-10)
    freqs = np.array([0.01, 0.1, 0.3]) / model.Ts
    ours = model.frequency_response(freqs)
    ref = sys(np.exp(2j * np.pi * freqs * model.Ts))  # (ny, nu, nf)
    np.testing.assert_allclose(ours, np.moveaxis(ref, -1, 0), rtol=1e-10)
    # invariant zeros: the system matrix loses rank there
    for z in model.zeros():
        pencil = np.block([[m.A - z * np.eye(3), m.B], [m.C, m.D]])
        s = np.linalg.svd(pencil, compute_uv=False)
        assert s[-1] / s[0] < 1e-9


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_siso_zeros_and_delay_in_frequency_response():
    pytest.importorskip("control")
    doc = random_model_document(3, time="discrete", seed=11)
    doc["model"]["delay"] = 2
    model = model_from_dict(doc)
    A, B = model.siso_polynomials()
    from greybox.interop import polynomials_to_tf as to_transfer_function

    tf = to_transfer_function(A, B, model.delay, model.Ts)
    ss_zeros = ss.ss2zpk(*[model.discrete_matrices().__dict__[k] for k in "ABCD"])[0]
    np.testing.assert_allclose(np.sort_complex(model.zeros()), np.sort_complex(ss_zeros), atol=1e-9)
    freqs = np.array([0.02, 0.2, 0.45])
    np.testing.assert_allclose(model.frequency_response(freqs)[:, 0, 0], tf(np.exp(2j * np.pi * freqs)), rtol=1e-10)


def test_shape_and_value_errors():
    k = ca.SX.sym("k")
    params = ParameterSet([Parameter("k", 1.0)])
    with pytest.raises(InputError, match=r"matrix G is 2×1, expected 1×1"):
        ParametricStateSpace(parameters=params, symbols=k, matrices={"F": -k, "G": ca.SX([[1], [2]]), "C": 1},
                             time="continuous", Ts=0.1)
    with pytest.raises(InputError, match="missing matrices C"):
        ParametricStateSpace(parameters=params, symbols=k, matrices={"A": k, "B": 1})
    with pytest.raises(InputError, match="Ts must be"):
        ParametricStateSpace(parameters=params, symbols=k, matrices={"A": k, "B": 1, "C": 1}, Ts=-1)
    model = ParametricStateSpace(parameters=params, symbols=k, matrices={"F": k, "G": 1, "C": 1}, time="continuous", Ts=1.0)
    with pytest.raises(ComputationError, match="not finite"):
        model.gamma({"k": 1000.0})  # e^{1000} overflows
    with pytest.raises(InputError, match="expected SISO"):
        model_from_dict(random_model_document(2, n_outputs=2)).siso_polynomials()
