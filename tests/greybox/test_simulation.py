"""Closed-loop simulation against a per-sample difference-equation loop and python-control."""

import numpy as np
import pytest
from conftest import DATA

from greybox import InputError
from greybox.modelfile import load_model
from greybox.rs import closed_loop_polynomial
from greybox.simulation import simulate_closed_loop

# Landau's CLID demo plant and controller (see the identification issue)
A = np.array([1, -1.5, 0.7])
B = np.array([0, 1.0, 0.5])
R = np.array([0.8659, -1.2763, 0.5204])
S = np.array([1, -0.6283, -0.3717])


def loop_reference(A, B, d, R, S, r, p, excitation):
    """The difference equations, sample by sample: A y_p = q⁻ᵈ B u, y = y_p + p, and the controller law."""
    N = r.size
    u, yp, y = np.zeros(N), np.zeros(N), np.zeros(N)
    Bd = np.concatenate([np.zeros(d), B])
    past = lambda x, c, k: sum(c[i] * x[k - i] for i in range(1, len(c)) if k - i >= 0)  # noqa: E731
    for k in range(N):
        # plant output at k needs u(k) only through Bd[0] (zero unless d = 0 and b0 ≠ 0)
        yp_free = -past(yp, A, k) + past(u, Bd, k)
        if excitation == "reference":  # S u = R (r − y)
            rhs = sum(R[i] * (r[k - i] - y[k - i]) for i in range(1, len(R)) if k - i >= 0) - past(u, S, k)
            # S0 u(k) = R0 (r(k) − yp_free − Bd0 u(k) − p(k)) + rhs
            u[k] = (R[0] * (r[k] - yp_free - p[k]) + rhs) / (S[0] + R[0] * Bd[0])
        else:  # S u = S r − R y
            rhs = sum(S[i] * r[k - i] for i in range(1, len(S)) if k - i >= 0) - past(u, S, k)
            rhs -= sum(R[i] * y[k - i] for i in range(1, len(R)) if k - i >= 0)
            u[k] = (S[0] * r[k] - R[0] * (yp_free + p[k]) + rhs) / (S[0] + R[0] * Bd[0])
        yp[k] = yp_free + Bd[0] * u[k]
        y[k] = yp[k] + p[k]
    return u, y


@pytest.mark.parametrize("excitation", ["reference", "input"])
@pytest.mark.parametrize("d", [0, 2])
def test_matches_per_sample_loop(excitation, d):
    rng = np.random.default_rng(1)
    r = np.sign(rng.standard_normal(300))
    p = 0.1 * rng.standard_normal(300)
    out = simulate_closed_loop((A, B, d), R, S, r, excitation=excitation, p=p)
    u_ref, y_ref = loop_reference(A, B, d, R, S, r, p, excitation)
    np.testing.assert_allclose(out.u, u_ref, atol=1e-10)
    np.testing.assert_allclose(out.y, y_ref, atol=1e-10)
    np.testing.assert_array_equal(out.r, r)


def test_feedthrough_plant_is_handled():
    """b0 ≠ 0 and d = 0: an algebraic loop that is well posed when S0 + b0 R0 ≠ 0."""
    B0 = np.array([0.3, 1.0, 0.5])
    r = np.ones(50)
    out = simulate_closed_loop((A, B0, 0), R, S, r)
    u_ref, y_ref = loop_reference(A, B0, 0, R, S, r, np.zeros(50), "reference")
    np.testing.assert_allclose(out.y, y_ref, atol=1e-10)


def test_against_python_control_feedback():
    control = pytest.importorskip("control")
    from greybox.interop import polynomials_to_tf as to_transfer_function

    d, Ts = 1, 0.01
    G = to_transfer_function(A, B, d, Ts)
    K = control.TransferFunction(R, S, Ts)  # R and S have equal lengths, so q⁻¹ arrays read as z-polynomials
    T = control.feedback(G * K, 1)
    rng = np.random.default_rng(2)
    r = rng.standard_normal(200)
    t = np.arange(200) * Ts
    _, y_ref = control.forced_response(T, T=t, U=r)
    out = simulate_closed_loop((A, B, d), R, S, r, Ts=Ts)
    np.testing.assert_allclose(out.y, y_ref, atol=1e-9)
    np.testing.assert_allclose(out.t, t)


def test_model_plant_and_closed_loop_polynomial():
    model = load_model(DATA / "seed_plant.toml")
    r = np.ones(100)
    out = simulate_closed_loop(model, R, S, r)
    Am, Bm = model.siso_polynomials()
    np.testing.assert_allclose(out.y, simulate_closed_loop((Am, Bm, 0), R, S, r).y)
    np.testing.assert_allclose(out.P, np.convolve(Am, S) + np.convolve(Bm, R))
    np.testing.assert_allclose(closed_loop_polynomial(Am, Bm, 2, R, S)[:3], np.convolve(Am, S)[:3])


def test_input_errors():
    with pytest.raises(InputError, match="r is not finite at sample 3"):
        simulate_closed_loop((A, B, 0), R, S, [0, 0, 0, np.nan])
    with pytest.raises(InputError, match="p has 2 samples, r has 3"):
        simulate_closed_loop((A, B, 0), R, S, [0, 0, 0], p=[0, 0])
    with pytest.raises(InputError, match="excitation must be"):
        simulate_closed_loop((A, B, 0), R, S, [0, 0], excitation="output")
    with pytest.raises(InputError, match="not well posed"):
        simulate_closed_loop(([1.0], [1.0], 0), [1.0], [-1.0], [1.0])
    with pytest.raises(InputError, match="delay d"):
        simulate_closed_loop((A, B, -1), R, S, [0.0])
