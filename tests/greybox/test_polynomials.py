"""q⁻¹ polynomial algebra against numpy/scipy/python-control, and Faddeev–LeVerrier against scipy.signal.ss2tf."""

import numpy as np
import pytest
import scipy.signal as ss
from hypothesis import given
from hypothesis import strategies as st

from greybox import InputError
from greybox.interop import polynomials_to_dlti, polynomials_to_tf
from greybox.polynomials import (
    faddeev_leverrier,
    freq_response,
    is_stable,
    poly_add,
    poly_eval,
    poly_mul,
    poly_roots,
    poly_sub,
)

coeffs = st.lists(st.floats(-5, 5, allow_nan=False), min_size=1, max_size=6)


@given(coeffs, coeffs, st.floats(0.1, 3.0))
def test_product_and_sum_evaluate_pointwise(p, q, omega):
    z = np.exp(1j * omega)
    assert poly_eval(poly_mul(p, q), z) == pytest.approx(poly_eval(p, z) * poly_eval(q, z), abs=1e-9)
    assert poly_eval(poly_add(p, q), z) == pytest.approx(poly_eval(p, z) + poly_eval(q, z), abs=1e-12)
    assert poly_eval(poly_sub(p, q), z) == pytest.approx(poly_eval(p, z) - poly_eval(q, z), abs=1e-12)


def test_freq_response_is_on_the_unit_circle():
    # 1 − q⁻¹ at ω: 1 − e^{−jω}
    omega = np.linspace(0, np.pi, 7)
    np.testing.assert_allclose(freq_response([1, -1], omega), 1 - np.exp(-1j * omega), atol=1e-15)


def test_roots_and_stability():
    # (1 − 0.5q⁻¹)(1 + 0.9q⁻¹): poles 0.5 and −0.9
    A = poly_mul([1, -0.5], [1, 0.9])
    np.testing.assert_allclose(np.sort(poly_roots(A).real), [-0.9, 0.5], atol=1e-14)
    assert is_stable(A)
    assert not is_stable(poly_mul(A, [1, -1.0]))  # integrator: on the circle, not inside
    assert not is_stable(A, radius=0.8)
    # a leading zero (b0 = 0) is a delay, not a root; a trailing zero is a root at z = 0
    np.testing.assert_allclose(poly_roots([0, 1, 0.5]), [-0.5], atol=1e-15)
    np.testing.assert_allclose(poly_roots([1, 0.5, 0]), sorted([0, -0.5]), atol=1e-15)


def test_invalid_polynomials():
    with pytest.raises(InputError, match="finite"):
        poly_mul([1, np.nan])
    with pytest.raises(InputError, match="empty"):
        poly_add([], [1])
    with pytest.raises(InputError, match="1-D"):
        poly_mul([[1, 2], [3, 4]])


def test_conversion_to_python_control_and_scipy():
    control = pytest.importorskip("control")
    A, B, d, Ts = [1, -1.5, 0.7], [0, 1.0, 0.5], 2, 0.01
    tf = polynomials_to_tf(A, B, d, Ts)
    sys = polynomials_to_dlti(A, B, d, Ts)
    # reference: the impulse response of q⁻ᵈB/A by direct recursion
    N = 30
    impulse = np.zeros(N)
    impulse[0] = 1
    ref = ss.lfilter(np.concatenate([np.zeros(d), B]), A, impulse)
    _, y_control = control.impulse_response(tf, T=np.arange(N) * Ts)
    _, (y_scipy,) = ss.dimpulse(sys, n=N)
    # python-control's discrete impulse has area 1 (height 1/Ts)
    np.testing.assert_allclose(np.ravel(y_control) * Ts, ref, atol=1e-12)
    y_scipy = y_scipy.ravel()  # scipy 1.17 returns n − 1 samples here
    np.testing.assert_allclose(y_scipy, ref[: y_scipy.size], atol=1e-12)
    assert y_scipy.size >= N - 1
    assert tf.dt == Ts and sys.dt == Ts
    expected = np.sort_complex(np.concatenate([poly_roots(A), [0, 0]]))
    np.testing.assert_allclose(np.sort_complex(control.poles(tf)), expected, atol=1e-12)


def random_discrete(seed, n, nu, ny, radius=0.95):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= radius / max(np.abs(np.linalg.eigvals(A)).max(), 1e-12)
    return A, rng.standard_normal((n, nu)), rng.standard_normal((ny, n))


@given(st.integers(0, 2**32 - 1), st.integers(1, 10), st.integers(1, 3), st.integers(1, 3))
def test_faddeev_leverrier_matches_ss2tf(seed, n, nu, ny):
    A, B, C = random_discrete(seed, n, nu, ny)
    a, b = faddeev_leverrier(A, B, C)
    for j in range(nu):
        num, den = ss.ss2tf(A, B, C, np.zeros((ny, nu)), input=j)
        np.testing.assert_allclose(np.concatenate([[1.0], a]), den, rtol=0, atol=1e-10 * np.abs(den).max())
        ours = np.array([bk[:, j] for bk in b]).T  # (ny, n): b1..bn
        np.testing.assert_allclose(ours, num[:, 1:], rtol=0, atol=1e-10 * (np.abs(num).max() + 1))
        np.testing.assert_allclose(num[:, 0], 0, atol=1e-12)
