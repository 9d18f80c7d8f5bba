"""Pole specifications → the desired closed-loop characteristic polynomial P(q⁻¹).

- A pair from a continuous natural frequency f (Hz) and damping ζ, mapped by z = e^{sTs}:
  P_pair = 1 − 2e^{−ζωTs}cos(ωTs√(1−ζ²)) q⁻¹ + e^{−2ζωTs} q⁻² (two real poles when ζ ≥ 1).
- A real pole z with a multiplicity: (1 − z q⁻¹)^m.
- The plant's own poles, kept with at least a given damping (same natural frequency).

P is the product of all of them (q⁰ term first).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import InputError
from greybox.limits import MAX_COEFFICIENTS, MAX_MULTIPLICITY, check_cap
from greybox.polynomials import poly_mul, poly_roots
from greybox.validate import real, whole

__all__ = ["pole_pair", "real_pole", "plant_poles", "desired_polynomial"]


def pole_pair(frequency_hz: float, damping: float, Ts: float) -> np.ndarray:
    """Second-order factor for a continuous pair (natural frequency in Hz, damping ζ > 0) sampled at Ts.

    Parameters
    ----------
    frequency_hz : float
        Natural frequency in Hz.
    damping : float
        Damping ζ > 0 (ζ > 1 gives two real poles).
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    numpy.ndarray
        [1, p1, p2], the discrete pair e^{s Ts} of s² + 2ζω s + ω².

    Raises
    ------
    InputError
        When the frequency or damping is not positive, or the frequency is at or above Nyquist.
    """
    frequency_hz = real(frequency_hz, "pole frequency_hz", positive=True)
    damping = real(damping, "pole damping", positive=True)
    if frequency_hz >= 0.5 / Ts:
        raise InputError(f"pole frequency_hz = {frequency_hz:g} is at or above the Nyquist frequency {0.5 / Ts:g} Hz "
                         "(it would alias)")
    w = 2 * math.pi * frequency_hz
    if damping < 1:
        s = complex(-damping * w, w * math.sqrt(1 - damping**2))
        z = np.exp(s * Ts)
        return np.array([1.0, -2 * z.real, abs(z) ** 2])
    r = math.sqrt(damping**2 - 1)
    z1, z2 = math.exp(-w * (damping - r) * Ts), math.exp(-w * (damping + r) * Ts)
    return poly_mul([1, -z1], [1, -z2])


def real_pole(z: float, multiplicity: int = 1) -> np.ndarray:
    """(1 − z q⁻¹)^multiplicity.

    Parameters
    ----------
    z : float
        The pole, −1 < z < 1.
    multiplicity : int
        A positive whole number.

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    InputError
        When z is outside the unit circle or the multiplicity is not a whole number from 1 to
        :data:`greybox.limits.MAX_MULTIPLICITY`.
    """
    z = real(z, "pole z")
    if not -1 < z < 1:
        raise InputError(f"a real pole must lie inside the unit circle, got z = {z!r}")
    multiplicity = whole(multiplicity, "pole multiplicity", minimum=1, maximum=MAX_MULTIPLICITY)
    return poly_mul(*([[1.0, -z]] * multiplicity))


def plant_poles(A: ArrayLike, Ts: float, min_damping: float = 0.0) -> np.ndarray:
    """The plant's poles, each complex pair with its damping raised to at least ``min_damping`` at the same natural
    frequency; unstable real poles are reflected into the unit circle (1/z).

    Parameters
    ----------
    A : array_like
        The plant's denominator, q⁰ term first.
    Ts : float
        Sampling period in seconds.
    min_damping : float
        The least damping of every complex pair.

    Returns
    -------
    numpy.ndarray
        The polynomial of the (damped) plant poles, q⁰ term first.
    """
    factors = []
    roots = poly_roots(A)
    for z in roots[np.imag(roots) >= -1e-12]:
        if abs(z.imag) <= 1e-12:
            x = z.real
            factors.append([1.0, -(1 / x if abs(x) >= 1 else x)])
            continue
        s = np.log(z) / Ts
        wn = abs(s)
        zeta = max(-s.real / wn, min_damping)
        factors.append(pole_pair(wn / (2 * math.pi), zeta, Ts) if zeta > 0 else [1.0, -2 * z.real, abs(z) ** 2])
    return poly_mul(*factors) if factors else np.array([1.0])


def desired_polynomial(specs: Sequence[Mapping], Ts: float, A: ArrayLike = None, *, where: str = "[design] poles") -> np.ndarray:
    """P from a list of specifications: ``{frequency_hz, damping}``, ``{z, multiplicity}`` or
    ``{plant = true, min_damping}``.

    Parameters
    ----------
    specs : sequence of mappings
        The pole specifications, as in a design spec's ``[design] poles``.
    Ts : float
        Sampling period in seconds.
    A : array_like, optional
        The plant's denominator, for ``{plant = true}``.
    where : str
        The spec's location, the start of error messages.

    Returns
    -------
    numpy.ndarray
        P, q⁰ term first.

    Raises
    ------
    InputError
        Naming the entry that is not a valid pole specification.
    """
    factors = [np.array([1.0])]
    check_cap(len(specs), MAX_COEFFICIENTS, f"{where}: number of entries")
    for k, spec in enumerate(specs):
        at = f"{where}[{k}]"
        if not isinstance(spec, Mapping):
            raise InputError(f"{at}: expected a table such as {{ frequency_hz = 2.0, damping = 0.8 }}")
        keys = set(spec)
        try:
            if keys == {"frequency_hz", "damping"}:
                factors.append(pole_pair(spec["frequency_hz"], spec["damping"], Ts))
            elif keys in ({"z"}, {"z", "multiplicity"}):
                factors.append(real_pole(spec["z"], spec.get("multiplicity", 1)))
            elif "plant" in keys and keys <= {"plant", "min_damping"}:
                if spec["plant"] is not True:
                    raise InputError("plant must be true")
                if A is None:
                    raise InputError("plant poles need the plant's A polynomial")
                factors.append(plant_poles(A, Ts, real(spec.get("min_damping", 0.0), "min_damping", nonnegative=True)))
            else:
                raise InputError(
                    f"unknown keys {sorted(keys)}; expected {{frequency_hz, damping}}, {{z, multiplicity}} or "
                    "{plant = true, min_damping}"
                )
        except (TypeError, ValueError) as exc:
            raise InputError(f"{at}: {exc}") from None
        except InputError as exc:
            raise InputError(f"{at}: {exc}") from None
    P = poly_mul(*factors)
    check_cap(P.size, MAX_COEFFICIENTS, f"{where}: coefficients of P")
    return P
