r"""The pupil S-curve model: a truncated beam, the aplanatic defocus and each plane's own diffraction floor, in CasADi.

What the Gaussian model of :mod:`greybox.dvd.optics` misses against the wave-optics reference (:mod:`greybox.dvd.wave`,
measured in docs/scurve_fit.md), and how this model puts it back, with no new free parameter:

- **The defocus of a high-NA objective.** A disc displaced by Δz changes the double-pass path by 2Δz(1 − cos θ)
  (aplanatic objective, r = f_o sin θ), so a ray leaving the pupil at height r has the slope
  (2Δz/f_o²)·r·g(r), g(r) = 1/√(1 − (r/f_o)²): 25 % more than the paraxial vergence at the rim of an NA 0.6 pupil.
  The Gaussian model's paraxial slope makes the curve about 9 % too wide in Δz, which its fit puts into the
  astigmatism (0.92 mm for 1 mm, and worse with the other terms free).
- **The truncated beam.** The pupil passes a Gaussian beam of 1/e² radius ``fill``·a cut at a = NA·f_o (``fill`` 1:
  the edge at 13.5 % of the centre's intensity). Its geometric image at the detector is not a Gaussian: it has an
  edge, which sets how the power leaves a finite detector.
- **The diffraction floor of each plane.** The width of a focal line is λB_p/(π·fill·a) with B_p that plane's
  pupil-to-detector ray-matrix element (the exact waist of the untruncated Gaussian beam of the same fill), times
  ``beam_quality``: M² = 1 is a diffraction-limited beam, not a fitted constant.

Construction: the pupil is cut into ``ANNULI`` rings of equal width in r. Each ring keeps its share of the beam's
power and is imaged with the slope of its own mean radius, as a uniform elliptical annulus of semi-axes
t·|y_p| (y_p = a[A_p − B_p(2Δz/f_o²)g(r_k)] the image of the rim ray) floored by w0_p in quadrature, between its
inner and outer radius t; its quadrant fraction is the difference of the closed-form uniform-ellipse fractions
(:func:`greybox.dvd.optics.uniform_quadrant_fraction`) weighted by area. Ten rings reach 0.3 % of the peak against
the wave reference of an ideal fill-1 pick-up, with the astigmatism within 0.6 %, the detector within 1 %, M² 0.98
(tests/dvd/test_scurve_pupil.py); the ring count changes the fit by less than 0.05 % of the peak beyond ten.

The electrical output (gain, offset, κ, Σ) is the Gaussian model's.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["ANNULI", "PUPIL_FILL", "pupil_pair_fractions", "annulus_weights"]

ANNULI = 10
PUPIL_FILL = 1.0  # the beam's 1/e² radius over the pupil radius, the wave reference's default


def annulus_weights(fill: float = PUPIL_FILL, annuli: int = ANNULI) -> tuple[np.ndarray, np.ndarray]:
    """The ring edges (r/a) and each ring's share of the power of a Gaussian beam of 1/e² radius ``fill``·a cut at a
    (``fill = inf``: a uniform pupil).

    Parameters
    ----------
    fill : float
    annuli : int

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``annuli + 1`` edges and ``annuli`` weights summing to 1.
    """
    edges = np.linspace(0.0, 1.0, annuli + 1)
    cumulative = (1 - np.exp(-2 * edges**2 / fill**2)) if np.isfinite(fill) else edges**2
    weights = np.diff(cumulative)
    return edges, weights / weights.sum()


def pupil_pair_fractions(shifted_dz, named: dict, uniform_quadrant_fraction, fill: float = PUPIL_FILL,
                         annuli: int = ANNULI):
    """(P_AC, P_BD): the beam power on the quadrant pairs A+C and B+D, for disc displacements Δz − Δz0 (m).

    Parameters
    ----------
    shifted_dz : casadi.SX or float
        Δz − Δz0 in metres.
    named : dict
        Parameter name → CasADi expression or number (units of :data:`greybox.dvd.optics.PICKUP_PARAMETERS`).
    uniform_quadrant_fraction : callable
        :func:`greybox.dvd.optics.uniform_quadrant_fraction` (passed in: :mod:`greybox.dvd.optics` imports this
        module).
    fill : float
        The beam's 1/e² radius over the pupil radius.
    annuli : int

    Returns
    -------
    tuple
        The two fractions of the beam power leaving the pupil.
    """
    lam = named["wavelength_nm"] * 1e-9
    fo, fs, g = named["f_objective_mm"] * 1e-3, named["f_servo_mm"] * 1e-3, named["gap_mm"] * 1e-3
    da, h = named["astigmatism_mm"] * 1e-3, named["detector_half_um"] * 1e-6
    fx, fy = fs - da / 2, fs + da / 2
    L = 2 * fx * fy / (fx + fy) + named["detector_shift_um"] * 1e-6
    a = named["NA"] * fo
    planes = [(1 - L / f, g * (1 - L / f) + L) for f in (fx, fy)]
    slope = 2 * shifted_dz / fo**2
    effective_fill = fill if np.isfinite(fill) else 1.0
    floors = [named["beam_quality"] * lam * B / (np.pi * effective_fill * a) for _, B in planes]
    edges, weights = annulus_weights(fill, annuli)
    f_ac = f_bd = 0
    for k in range(annuli):
        lo, hi = float(edges[k]), float(edges[k + 1])
        r_mean = np.sqrt((lo**2 + hi**2) / 2)
        g_k = 1 / ca.sqrt(1 - (named["NA"] * r_mean) ** 2)
        rim = [a * (A - B * slope * g_k) for A, B in planes]

        def disc(t, swap, rim=rim):
            wx, wy = (ca.sqrt((t * y) ** 2 + w0**2) for y, w0 in zip(rim, floors))
            return uniform_quadrant_fraction(wy, wx, h) if swap else uniform_quadrant_fraction(wx, wy, h)

        for swap in (False, True):
            ring = (hi**2 * disc(hi, swap) - (lo**2 * disc(lo, swap) if lo > 0 else 0)) / (hi**2 - lo**2)
            if swap:
                f_bd = f_bd + 2 * float(weights[k]) * ring
            else:
                f_ac = f_ac + 2 * float(weights[k]) * ring
    return f_ac, f_bd
