"""The symbolic pieces of a CLOE predictor step that the SISO laws and the MIMO law share: the scale-invariant
pseudoinverse step J⁺·v (:func:`pinv_step`), the exact test of the guard F(k)⁻¹ > αF(0)⁻¹ (:func:`exceeds_guard`)
and the projection of θ̂ onto the model file's bounds (:func:`project`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["pinv_step", "exceeds_guard", "project"]


def pinv_step(J, step_gamma, rcond: float):
    """J⁺ · step_gamma in CasADi, J's columns scaled to unit norm first.

    The tiny regularisation δ (rank deficiency → least-norm step) then does not depend on the parameters' units:
    J⁺ ≈ D⁻¹ (JsᵀJs + δI)⁻¹ Jsᵀ, Js = J D⁻¹.

    Parameters
    ----------
    J : casadi.SX or casadi.MX
        Γ'θ, dim Γ × d0.
    step_gamma : casadi.SX or casadi.MX
        The step in Γ, dim Γ × 1.
    rcond : float
        The regularisation δ.

    Returns
    -------
    casadi.SX or casadi.MX
        The step in θ̂, d0 × 1.
    """
    if isinstance(J, ca.SX) and J.is_constant():  # Γ linear in θ: J⁺ is one numeric matrix, a product per sample
        Jn = np.array(ca.DM(J))
        c = np.sqrt(np.sum(Jn * Jn, axis=0)) + 1e-300
        Jsn = Jn / c[None, :]
        plus = np.linalg.solve(Jsn.T @ Jsn + rcond * np.eye(Jn.shape[1]), Jsn.T) / c[:, None]
        return ca.mtimes(ca.DM(plus), step_gamma)
    col = ca.sqrt(ca.sum1(J * J)).T + 1e-300
    Js = J / ca.repmat(col.T, J.shape[0], 1)
    return ca.solve(ca.mtimes(Js.T, Js) + rcond * ca.DM.eye(J.shape[1]), ca.mtimes(Js.T, step_gamma)) / col


def exceeds_guard(entry, m: int, limit: float):
    """Whether λmax(F) ≥ ``limit`` for a symmetric m × m matrix F, symbolically: the guard F(k)⁻¹ > αF(0)⁻¹ of (2.30)
    with F(0) = f0·I is λmax(F(k)) < f0/α, i.e. (f0/α)·I − F(k) positive definite.

    Exact up to round-off and cheap for the small F of a PAA (m = dim Γ): the m pivots of the LDLᵀ factorisation of
    M = limit·I − F without pivoting (Gaussian elimination, about m³/6 multiply-adds) are all positive exactly when M is
    positive definite (Sylvester's criterion). Once a pivot is not positive the answer is known; the later pivots are
    then computed with a divisor of 1 so that no NaN appears.

    Parameters
    ----------
    entry : callable
        ``entry(i, j)`` for i ≤ j: the symbolic (or numeric) upper-triangle element F[i, j].
    m : int
        The size of F.
    limit : float
        f0/α.

    Returns
    -------
    casadi.SX or casadi.MX
        1 where λmax(F) ≥ limit (the guard must act), 0 otherwise.
    """
    M = {(i, j): (limit if i == j else 0.0) - entry(i, j) for j in range(m) for i in range(j + 1)}
    definite = 1
    for k in range(m):
        pivot = M[k, k]
        positive = pivot > 0
        definite = ca.logic_and(definite, positive)
        divisor = ca.if_else(positive, pivot, 1.0)
        for i in range(k + 1, m):
            factor = M[k, i] / divisor
            for j in range(i, m):
                M[i, j] = M[i, j] - factor * M[k, j]
    return ca.logic_not(definite)


def project(theta, lower: np.ndarray, upper: np.ndarray):
    """θ̂ projected onto the box [lower, upper] (the model file's bounds), symbolically, and the indicator of the
    components the projection moved.

    Parameters
    ----------
    theta : casadi.SX or casadi.MX
        θ̂(k+1) before the projection.
    lower, upper : numpy.ndarray
        The free parameters' bounds (±inf where there is none).

    Returns
    -------
    theta, hit : casadi.SX or casadi.MX
    """
    parts, hits = [], []
    for i, (lo, hi) in enumerate(zip(lower, upper)):  # unbounded components cost nothing
        value, hit = theta[i], 0
        if np.isfinite(lo):
            hit = hit + (value < lo)
            value = ca.fmax(value, lo)
        if np.isfinite(hi):
            hit = hit + (value > hi)
            value = ca.fmin(value, hi)
        parts.append(value)
        hits.append(hit)
    return ca.vertcat(*parts), ca.vertcat(*hits)
