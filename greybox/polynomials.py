"""Polynomials in q⁻¹ and the transfer-function coefficients Γ(θ).

Convention: a polynomial is a 1-D float array of coefficients, the q⁰ term first, so A = [1, a1, ..., an] means
A(q⁻¹) = 1 + a1 q⁻¹ + ... + an q⁻ⁿ. A numerator B keeps its q⁰ term too (B = [b0, b1, ..., bn], b0 = 0 for a strictly
proper plant); the input delay d is kept apart, so the plant is q⁻ᵈ B(q⁻¹)/A(q⁻¹).

:func:`faddeev_leverrier` computes A(q⁻¹) = det(I − q⁻¹A0) and the numerators q⁻¹ C0 adj(I − q⁻¹A0) B0 (2.13–2.16)
without a symbolic determinant or adjugate: n matrix products, on CasADi SX, MX or numpy alike.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError
from .validate import as_poly

__all__ = [
    "as_poly",
    "poly_mul",
    "poly_add",
    "poly_sub",
    "poly_eval",
    "freq_response",
    "poly_roots",
    "is_stable",
    "STABILITY_TOLERANCE",
    "faddeev_leverrier",
    "z_coefficients",
]


def z_coefficients(A: ArrayLike, B: ArrayLike, d: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator in descending powers of z of q⁻ᵈ B(q⁻¹)/A(q⁻¹), one length (the numerator's
    leading zeros trimmed), as python-control and scipy.signal take them.

    Parameters
    ----------
    A, B : array_like
        Polynomials in q⁻¹, q⁰ term first.
    d : int
        Delay in samples.

    Returns
    -------
    num, den : numpy.ndarray

    Raises
    ------
    InputError
        When a polynomial or the delay is not valid.
    """
    A, B = as_poly(A, name="A"), as_poly(B, name="B")
    if isinstance(d, bool) or int(d) != d or d < 0:
        raise InputError(f"delay d must be a non-negative whole number of samples, got {d!r}")
    length = max(A.size, B.size + int(d))
    den = np.zeros(length)
    den[: A.size] = A
    num = np.zeros(length)
    num[int(d): int(d) + B.size] = B
    num = np.trim_zeros(num, "f")  # leading zeros are higher powers of z with zero weight
    return (num if num.size else np.zeros(1)), den


def poly_mul(*polys) -> np.ndarray:
    """Product of polynomials in q⁻¹.

    Returns
    -------
    numpy.ndarray
        The product's coefficients, q⁰ term first ([1.0] for no factors).
    """
    out = np.array([1.0])
    for p in polys:
        out = np.convolve(out, as_poly(p))
    return out


def poly_add(p: ArrayLike, q: ArrayLike) -> np.ndarray:
    """Sum of two polynomials in q⁻¹ (the shorter one is padded with higher-order zeros).

    Parameters
    ----------
    p, q : array_like
        Polynomials in q⁻¹, q⁰ term first.

    Returns
    -------
    numpy.ndarray
    """
    p, q = as_poly(p), as_poly(q)
    out = np.zeros(max(p.size, q.size))
    out[: p.size] += p
    out[: q.size] += q
    return out


def poly_sub(p: ArrayLike, q: ArrayLike) -> np.ndarray:
    """Difference p − q of two polynomials in q⁻¹.

    Parameters
    ----------
    p, q : array_like
        Polynomials in q⁻¹, q⁰ term first.

    Returns
    -------
    numpy.ndarray
    """
    return poly_add(p, -as_poly(q))


def poly_eval(p: ArrayLike, z: ArrayLike) -> np.ndarray:
    """Evaluate p(q⁻¹) at q = z, that is Σ p_k z⁻ᵏ, for scalar or array z (z ≠ 0).

    Parameters
    ----------
    p : array_like
        Polynomial in q⁻¹, q⁰ term first.
    z : complex or array_like
        Points in z (non-zero).

    Returns
    -------
    numpy.ndarray
        Complex values, the shape of ``z``.
    """
    p = as_poly(p)
    zinv = 1.0 / np.asarray(z, dtype=complex)
    return np.polyval(p[::-1], zinv)


def freq_response(p: ArrayLike, omega: ArrayLike) -> np.ndarray:
    """p(e^{-jω}) on the unit circle, ω in rad/sample.

    Parameters
    ----------
    p : array_like
        Polynomial in q⁻¹, q⁰ term first.
    omega : array_like
        Frequencies in rad/sample.

    Returns
    -------
    numpy.ndarray
        Complex values p(e^{-jω}).
    """
    omega = np.asarray(omega, dtype=float)
    return poly_eval(p, np.exp(1j * omega))


def poly_roots(p: ArrayLike) -> np.ndarray:
    """Roots in z of p(z⁻¹) = 0: the poles (for A) or zeros (for B) of the discrete system.
    Leading zero coefficients (b0 = 0) are a delay, not a root; trailing zeros give roots at z = 0.

    Parameters
    ----------
    p : array_like
        Polynomial in q⁻¹, q⁰ term first.

    Returns
    -------
    numpy.ndarray
        Complex roots in z.
    """
    p = np.trim_zeros(as_poly(p), "f")
    if p.size <= 1:
        return np.zeros(0, dtype=complex)
    return np.roots(p).astype(complex)


STABILITY_TOLERANCE = 1e-12


def is_stable(p: ArrayLike, *, radius: float = 1.0) -> bool:
    """True when every root of p(z⁻¹) lies inside the circle |z| < radius − 1e-12: the project's one stability test
    (of A, of P = A S + q⁻ᵈ B R, of the estimated closed loop in D_s).

    Parameters
    ----------
    p : array_like
        Polynomial in q⁻¹, q⁰ term first.
    radius : float
        Radius of the stability circle (1 for the unit circle).

    Returns
    -------
    bool
    """
    roots = poly_roots(p)
    return bool(roots.size == 0 or np.max(np.abs(roots)) < radius - STABILITY_TOLERANCE)


def faddeev_leverrier(A0: ArrayLike, B0: ArrayLike | None = None, C0: ArrayLike | None = None) -> tuple[list, list | None]:
    """Denominator and numerators of C0 (zI − A0)⁻¹ B0 in q⁻¹ by the Faddeev–LeVerrier recursion.

    With M_1 = I, c_k = −tr(A0 M_k)/k and M_{k+1} = A0 M_k + c_k I:
    det(I − q⁻¹A0) = 1 + c_1 q⁻¹ + ... + c_n q⁻ⁿ and q⁻¹ adj(I − q⁻¹A0) = Σ_k M_k q⁻ᵏ.

    Parameters
    ----------
    A0 : n×n casadi SX/MX/DM or numpy array
    B0, C0 : n×m and p×n, optional
        When given, the numerator coefficient matrices C0 M_k B0 (p×m each) are returned too.

    Returns
    -------
    a : list of n scalars
        a1..an of A(q⁻¹) (same type as the input entries).
    b : list of n p×m matrices, or None
        b_k, the coefficient of q⁻ᵏ in q⁻¹ C0 adj(I − q⁻¹A0) B0, k = 1..n.

    Notes
    -----
    O(n⁴) operations, no division but by k. The recursion loses accuracy for large n with widely spread eigenvalues,
    as every characteristic-polynomial method does; for the model sizes of grey-box identification (n ≤ 16) it agrees
    with ``scipy.signal.ss2tf`` to about 1e-10 relative on random stable systems (see the tests).
    """
    import casadi as ca

    n = A0.shape[0]
    numeric = isinstance(A0, np.ndarray)
    mul = (lambda x, y: x @ y) if numeric else ca.mtimes
    trace = np.trace if numeric else ca.trace
    eye = np.eye(n) if numeric else ca.DM.eye(n)
    a, b = [], []
    M = eye
    for k in range(1, n + 1):
        if B0 is not None:
            b.append(mul(C0, mul(M, B0)))
        AM = mul(A0, M)
        c = -trace(AM) / k
        a.append(c)
        M = AM + c * eye
    return a, (b if B0 is not None else None)
