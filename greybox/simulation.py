"""Closed-loop simulation of a SISO plant q⁻ᵈB/A with an RS controller.

Excitation at the reference:   S(q⁻¹)u(t) = R(q⁻¹)(r(t) − y(t))
Excitation at the plant input: S(q⁻¹)u(t) = S(q⁻¹)r(t) − R(q⁻¹)y(t)
and y(t) = q⁻ᵈ B(q⁻¹)/A(q⁻¹) u(t) + p(t), with P = A S + q⁻ᵈ B R the closed-loop characteristic polynomial.

The loop is linear, so each signal is a sum of closed-loop transfer functions applied to r and p, run with
``scipy.signal.lfilter``: no Python per-sample loop. Zero initial conditions.

=====================  ===================  =================
signal                 from r               from p
=====================  ===================  =================
y, reference           q⁻ᵈ B R / P          A S / P  (S_yp)
u, reference           A R / P              −A R / P (S_up)
y, plant input         q⁻ᵈ B S / P          A S / P
u, plant input         A S / P              −A R / P
=====================  ===================  =================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError
from .polynomials import as_poly, poly_mul
from .rs import closed_loop_polynomial, delayed
from .validate import finite_array, whole

__all__ = ["prbs", "ClosedLoopResponse", "simulate_closed_loop"]


@dataclass(frozen=True)
class ClosedLoopResponse:
    """Signals of one closed-loop run: time t = k·Ts, excitation r, control u, output y and the polynomial P.

    Attributes
    ----------
    t : numpy.ndarray
        Time k·Ts in seconds.
    r, u, y : numpy.ndarray
        Excitation, control and output.
    P : numpy.ndarray
        The closed-loop polynomial A S + q⁻ᵈ B R.
    """

    t: np.ndarray
    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    P: np.ndarray

    def to_dict(self) -> dict:
        """The signals and P as lists.

        """
        return {k: getattr(self, k).tolist() for k in ("t", "r", "u", "y", "P")}


def simulate_closed_loop(
    plant: tuple | None,
    R: ArrayLike,
    S: ArrayLike,
    r: ArrayLike,
    *,
    excitation: str = "reference",
    p: ArrayLike = None,
    theta: ArrayLike = None,
    Ts: float | None = None,
) -> ClosedLoopResponse:
    """Simulate the plant in closed loop with the RS controller K = R/S.

    Parameters
    ----------
    plant : ParametricStateSpace or tuple (A, B, d)
        A SISO model (evaluated at ``theta``) or the polynomials A = [1, a1..], B = [b0, b1, ..] (q⁰ term first) and
        the delay d in samples.
    R, S : array_like
        Controller polynomials in q⁻¹, q⁰ term first, fixed parts included.
    r : array_like
        Excitation: the reference (``excitation="reference"``) or the signal added at the plant input
        (``excitation="input"``).
    excitation : {"reference", "input"}
        Where r enters: S u = R (r − y), or S u = S r − R y.
    p : array_like, optional
        Output disturbance p(t) added to y.
    theta : dict or array, optional
        Parameters at which a model plant is evaluated.
    Ts : float, optional
        Sampling period for t; taken from the model when the plant is one, 1.0 otherwise.

    Returns
    -------
    ClosedLoopResponse

    Raises
    ------
    InputError
        When the plant, the polynomials or the signals are not valid, or the loop is not well posed (P(0) = 0).
    """
    if hasattr(plant, "siso_polynomials"):
        A, B = plant.siso_polynomials(theta)
        d = plant.delay
        Ts = plant.Ts if Ts is None else Ts
    else:
        try:
            A, B, d = plant
        except (TypeError, ValueError):
            raise InputError("plant must be a ParametricStateSpace or a tuple (A, B, d)") from None
    A, B = as_poly(A, name="A"), as_poly(B, name="B")
    R, S = as_poly(R, name="R"), as_poly(S, name="S")
    if excitation not in ("reference", "input"):
        raise InputError(f"excitation must be 'reference' or 'input', got {excitation!r}")
    r = finite_array(r, "r", ndim=1, index="sample")
    p = np.zeros_like(r) if p is None else finite_array(p, "p", ndim=1, index="sample")
    if p.shape != r.shape:
        raise InputError(f"p has {p.size} samples, r has {r.size}")

    from scipy.signal import lfilter

    P = closed_loop_polynomial(A, B, d, R, S)
    d = int(d)
    if abs(P[0]) < 1e-14 * max(1.0, np.abs(P).max()):
        raise InputError("the loop is not well posed: P(q⁻¹) has a zero q⁰ coefficient (algebraic loop)")
    qB = delayed(B, d)
    AS, AR = poly_mul(A, S), poly_mul(A, R)
    if excitation == "reference":
        y = lfilter(poly_mul(qB, R), P, r) + lfilter(AS, P, p)
        u = lfilter(AR, P, r) - lfilter(AR, P, p)
    else:
        y = lfilter(poly_mul(qB, S), P, r) + lfilter(AS, P, p)
        u = lfilter(AS, P, r) - lfilter(AR, P, p)
    t = np.arange(r.size) * (1.0 if Ts is None else float(Ts))
    return ClosedLoopResponse(t=t, r=r, u=u, y=y, P=P)


# feedback taps (1-based cells) of maximum-length shift registers, x^n + … + 1
_PRBS_TAPS = {3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7),
              11: (11, 9)}


def prbs(length: int, *, cells: int = 7, divider: int = 1) -> np.ndarray:
    """A maximum-length pseudo-random binary sequence of ±1 (Landau's identification excitation): an n-cell shift
    register with feedback taps of a primitive polynomial (x⁷ + x⁶ + 1 for 7 cells), all cells 1 at the start, each
    bit held ``divider`` samples; the period is (2ⁿ − 1)·divider.

    Parameters
    ----------
    length : int
        Samples.
    cells : int
        Register length n, 3 … 11.
    divider : int
        Samples per bit (≥ 1).

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    InputError
        For an unsupported register length, a divider below 1 or a length beyond the record cap.
    """
    from .limits import MAX_RECORD, check_cap

    if cells not in _PRBS_TAPS:
        raise InputError(f"cells must be one of {sorted(_PRBS_TAPS)}, got {cells!r}")
    divider = whole(divider, "divider", minimum=1)
    length = whole(length, "length", minimum=0)
    check_cap(length, MAX_RECORD, "PRBS length")
    taps = _PRBS_TAPS[cells]
    state = [1] * cells
    bits = []
    while len(bits) * divider < length:
        bits.append(1.0 if state[-1] else -1.0)
        feedback = 0
        for t in taps:
            feedback ^= state[t - 1]
        state = [feedback] + state[:-1]
    return np.repeat(np.array(bits), divider)[:length]
