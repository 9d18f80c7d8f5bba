"""Sampling of continuous-time models: exact zero-order hold (2.4) and the first-order approximation (2.5).

Exact ZOH uses the Van Loan block matrix M = [[F, G], [0, 0]]·Ts, whose exponential is [[A0, B0], [0, I]].
``casadi.expm`` needs a plugin that the pip wheel does not ship, so the exponential is written here in CasADi MX:
the [13/13] Padé approximant with scaling and squaring (Higham 2005, the algorithm behind MATLAB's expm).

The number of squarings s must follow the norm of M, which depends on θ. Rather than fixing s when the graph is built
(and losing accuracy when θ moves), the graph holds one branch per s = 0..S_MAX behind a CasADi switch, and picks the
branch from ‖M‖₁ at evaluation time. The switch index has no derivative; AD flows through the chosen branch, so the
result is an ordinary differentiable CasADi expression of θ that can be used inside larger graphs (mapaccum, nlpsol).
"""

from __future__ import annotations

import math
from functools import cache

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .errors import ComputationError, InputError

__all__ = ["expm", "zoh", "euler", "zoh_numeric", "S_MAX", "THETA13"]

# Padé [13/13] numerator coefficients b0..b13 and the 1-norm below which it is accurate to unit roundoff (Higham 2005).
_B13 = (
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
)
THETA13 = 5.371920351148152
S_MAX = 40  # covers ‖M‖₁ up to THETA13·2^40 ≈ 5.9e12


def _pade13_squared(M: ca.MX, s: int) -> ca.MX:
    b = _B13
    n = M.shape[0]
    A = M / (2.0**s)
    eye = ca.DM.eye(n)
    A2 = ca.mtimes(A, A)
    A4 = ca.mtimes(A2, A2)
    A6 = ca.mtimes(A4, A2)
    U = ca.mtimes(A, ca.mtimes(A6, b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = ca.mtimes(A6, b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    X = ca.solve(V - U, V + U)
    for _ in range(s):
        X = ca.mtimes(X, X)
    return X


@cache
def _expm_function(n: int) -> ca.Function:
    M = ca.MX.sym("M", n, n)
    branches = [ca.Function(f"expm{n}_s{s}", [M], [_pade13_squared(M, s)]) for s in range(S_MAX + 1)]
    switch = ca.Function.conditional(f"expm{n}_switch", branches[:-1], branches[-1])
    norm1 = ca.mmax(ca.sum1(ca.fabs(M)))
    # s = ceil(log2(‖M‖₁ / θ13)), clipped to [0, S_MAX]; log of 0 is -inf, which clips to 0.
    s = ca.fmin(ca.fmax(ca.ceil(ca.log(norm1 / THETA13) / math.log(2.0)), 0.0), float(S_MAX))
    return ca.Function(f"expm{n}", [M], [switch(s, M)])


def expm(M: ca.MX | ca.DM | np.ndarray) -> ca.MX | ca.DM:
    """Matrix exponential of a square CasADi matrix (MX, or numeric), differentiable by CasADi AD.
    Accurate to about unit roundoff times the condition of the problem for ‖M‖₁ up to about 5.9e12.

    Parameters
    ----------
    M : casadi.MX, casadi.DM or numpy.ndarray
        A square matrix.

    Returns
    -------
    casadi.MX or casadi.DM
        e^M (Padé 13 with scaling and squaring), differentiable by CasADi AD.

    Raises
    ------
    InputError
        When M is not square.
    """
    n, m = M.shape
    if n != m:
        raise InputError(f"expm needs a square matrix, got {n}×{m}")
    if n == 0:
        return ca.DM(0, 0)
    return _expm_function(n)(M)


def zoh(F: ArrayLike, G: ArrayLike, Ts: float) -> tuple:
    """Exact zero-order-hold sampling (2.4): A0 = e^{F Ts}, B0 = ∫₀^Ts e^{F τ} dτ G.

    Parameters
    ----------
    F, G : casadi.MX or array_like
        Continuous-time state and input matrices, n×n and n×m.
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    (A0, B0)
        CasADi expressions (or DM for numeric input), from the Van Loan block exponential.
    """
    n, m = F.shape[0], G.shape[1]
    M = ca.vertcat(ca.horzcat(F, G), ca.MX.zeros(m, n + m) if isinstance(F, ca.MX) else ca.DM.zeros(m, n + m)) * Ts
    E = expm(M)
    return E[:n, :n], E[:n, n:]


def euler(F: ArrayLike, G: ArrayLike, Ts: float) -> tuple:
    """First-order (forward Euler) approximation (2.5): A0 = I + Ts F, B0 = Ts G.

    Parameters
    ----------
    F, G : casadi.SX, casadi.MX or array_like
        Continuous-time state and input matrices, n×n and n×m.
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    (A0, B0)
        Same type as the inputs.
    """
    n = F.shape[0]
    return ca.DM.eye(n) + Ts * F, Ts * G


def zoh_numeric(F: np.ndarray, G: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of numeric matrices with the same algorithm as :func:`zoh`; returns numpy arrays."""
    F = np.atleast_2d(np.asarray(F, dtype=float))
    G = np.asarray(G, dtype=float).reshape(F.shape[0], -1)
    A0, B0 = zoh(ca.DM(F), ca.DM(G), float(Ts))
    A0, B0 = np.array(A0, dtype=float), np.array(B0, dtype=float)
    if not (np.all(np.isfinite(A0)) and np.all(np.isfinite(B0))):
        raise ComputationError("zero-order-hold sampling gave non-finite matrices (‖F·Ts‖ too large?)")
    return A0, B0
