r"""A scalar wave-optics reference for the astigmatic S-curve: the return beam as a field, not as rays.

What it computes
----------------
The pick-up of :mod:`greybox.dvd.optics` (the same parameters and conventions), with what the ray and Gaussian
models leave out: a laser beam of finite size truncated by the objective's pupil, wavefront aberrations, a dead gap
between the quadrants and a lateral spot offset.

- **Pupil field** just after the objective on the way back: U0(r, θ) = exp(−r²/w_p²) (a Gaussian amplitude of 1/e²
  intensity radius w_p = ``fill``·a, a = NA·f_o the pupil radius; ``fill = inf`` is a uniformly filled pupil), cut at
  r = a (``truncate``), times exp(i k W(r, θ)) with W the aberrations (Zernike terms in waves rms, Noll's
  normalisation: ``spherical`` Z₁₁ = √5 (6ρ⁴ − 6ρ² + 1), ``coma_x``/``coma_y`` Z₈/Z₇ = √8 (3ρ³ − 2ρ) cos/sin θ,
  ``astig_0``/``astig_45`` Z₆/Z₅ = √6 ρ² cos/sin 2θ) and the disc's defocus. A disc displaced by Δz moves the virtual
  source of the return beam to s = f_o + 2Δz; ``defocus = "paraxial"`` gives the beam the vergence
  P = 1/f_o − 1/s (phase −k P r²/2, the models' geometry), ``defocus = "exact"`` the double-pass optical path of an
  aplanatic objective, −2kΔz (1 − √(1 − (r/f_o)²)) (r = f_o sin θ), which adds the spherical aberration a high NA
  gives a defocused reflection (0.25 waves at the rim for Δz = 5 µm, NA 0.6).
- **Propagation** over the gap g, the astigmatic servo lens (f_s ∓ Δ_a/2 in the xz/yz planes) and the distance L
  to the detector, per plane the ray matrix [[A, B], [C, D]] = [[1 − L/f, g (1 − L/f) + L], [−1/f, 1 − g/f]], so the
  detector field is the Collins (generalised Fresnel) integral

      U(x, y) ∝ ∫∫ U0(ξ, η) exp(iπ/λ · (A_x ξ²/B_x + A_y η²/B_y − 2xξ/B_x − 2yη/B_y)) dξ dη.

  The quadrant lines are at 45° to the astigmatism axes (x' = (x − y)/√2, y' = (x + y)/√2: the x axis runs along
  the diagonal of quadrants A and C). In the pupil variables p = (ξ/B_x − η/B_y)/√2, q = (ξ/B_x + η/B_y)/√2 the
  kernel's linear part is x'p + y'q, so the integral is separable on the detector's own axes: two dense Fourier
  matrices (a matrix Fourier transform), the field at Gauss–Legendre nodes of each quadrant.
- **Detector**: the square |x'|, |y'| ≤ h minus a dead cross of width ``gap_um`` along the split lines; the spot's
  centre at ``spot_offset_um`` (x', y'). Each quadrant's power is the Gauss–Legendre integral of |U|² over its
  rectangle (composite panels of at most ``panel_um``), as a fraction of the beam's power leaving the pupil
  (Parseval: a detector large enough collects all of it, tested).
- **Signals**: e_F = gain·[(1 + κ)(P_A + P_C) − (1 − κ)(P_B + P_D)] + offset at Δz − Δz0, Σ = |gain|·[(1 + κ)(P_A + P_C)
  + (1 − κ)(P_B + P_D)], and the four quadrant voltages (A and C with gain(1 + κ)/2 each, B and D with gain(1 − κ)/2:
  the pair sums are what e_F and Σ see), as in :mod:`greybox.dvd.optics`.

Checked against
---------------
Without truncation or aberration and with paraxial defocus the beam stays Gaussian: each plane's 1/e² radius at the
detector is exact from the complex beam parameter, w² = (A w_p)² + (λB/(π w_p))² with the defocus in A, so the
quadrant powers are :func:`~greybox.dvd.optics.gaussian_quadrant_fraction` of those radii (tested to 1e-6 of the
beam power), and for a large detector e_F/Σ = (4/π) atan(w_x/w_y) − 1. The Gaussian S-curve model uses one waist
λL/(πa) for both planes, where the exact beam has λB_x/(πa) and λB_y/(πa): the difference between the two curves is
that approximation (0.11 % of the peak, tested). Sampling: ``pupil_samples`` Gauss–Legendre nodes along each of as
many chords of the pupil (so the hard edge is exact; :func:`pupil_nodes` chooses them from the Δz range) and the
detector panels; doubling both changes e_F by less than 1e-4 of its peak at the defaults (tested; measured 2e-10).

numpy only: the integral is a tensor contraction and a matrix product per Δz. LightPipes, diffractio and hcipy
propagate on regular grids: the quadrants at 45° to the astigmatism axes would need resampling, and a regular grid's
hard pupil edge converges only to first order (measured: 1e-3 of the peak at 160 samples).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import InputError
from greybox.limits import MAX_REFERENCE_POINTS, MAX_WAVE_WORK
from greybox.results import Result, figure_axes

__all__ = ["WaveOptics", "WaveCurve", "wave_scurve", "gaussian_radii", "pupil_nodes", "ReferenceConfig",
           "load_reference", "reference_curve", "ZERNIKE_TERMS"]

ZERNIKE_TERMS = ("defocus", "astig_0", "astig_45", "coma_x", "coma_y", "spherical")
DEFOCUS_MODELS = ("paraxial", "exact")


@dataclass(frozen=True)
class WaveOptics:
    """The pick-up for the wave-optics reference: :mod:`greybox.dvd.optics`'s parameters (same names and units) plus
    the beam, the aberrations, the detector's gap and offset, and the sampling.

    Attributes
    ----------
    wavelength_nm, NA, f_objective_mm, f_servo_mm, gap_mm, astigmatism_mm, detector_half_um, detector_shift_um :
        As in :data:`greybox.dvd.optics.PICKUP_PARAMETERS`.
    gain, offset, dz0_um, imbalance :
        The electrical output, as there.
    fill : float
        The beam's 1/e² intensity radius at the pupil over the pupil radius a (``inf``: uniform illumination).
    truncate : bool
        Cut the beam at the pupil radius.
    zernike : dict
        Aberration coefficients in waves rms (:data:`ZERNIKE_TERMS`).
    gap_um : float
        Width of the dead cross between the quadrants.
    spot_offset_um : (float, float)
        The spot centre in detector coordinates (x', y'), µm.
    defocus : {"paraxial", "exact"}
        How the disc's displacement enters the pupil (module docstring).
    pupil_samples : int or None
        Quadrature nodes across the pupil in each pupil variable; None: enough for the Δz range
        (:func:`pupil_nodes`).
    panel_um : float
        Longest Gauss–Legendre panel on the detector (8 nodes each).
    """
    wavelength_nm: float = 650.0
    NA: float = 0.6
    f_objective_mm: float = 3.0
    f_servo_mm: float = 20.0
    gap_mm: float = 20.0
    astigmatism_mm: float = 1.0
    detector_half_um: float = 50.0
    detector_shift_um: float = 0.0
    gain: float = 1.0
    offset: float = 0.0
    dz0_um: float = 0.0
    imbalance: float = 0.0
    fill: float = 1.0
    truncate: bool = True
    zernike: dict = field(default_factory=dict)
    gap_um: float = 0.0
    spot_offset_um: tuple = (0.0, 0.0)
    defocus: str = "exact"
    pupil_samples: int | None = None
    panel_um: float = 2.0

    def __post_init__(self):
        positive = ("wavelength_nm", "NA", "f_objective_mm", "f_servo_mm", "astigmatism_mm", "detector_half_um",
                    "fill", "panel_um")
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and value > 0 and not math.isnan(value)):
                raise InputError(f"wave optics: {name} must be a positive number, got {value!r}")
        for name in ("gap_mm", "detector_shift_um", "gain", "offset", "dz0_um", "imbalance", "gap_um"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise InputError(f"wave optics: {name} must be a finite number, got {value!r}")
        if not self.NA < 1:
            raise InputError(f"wave optics: NA must be below 1, got {self.NA!r}")
        if not 0 <= self.gap_um < 2 * self.detector_half_um:
            raise InputError(f"wave optics: gap_um must be in [0, 2·detector_half_um), got {self.gap_um!r}")
        if not abs(self.imbalance) < 1:
            raise InputError(f"wave optics: imbalance must be in (−1, 1), got {self.imbalance!r}")
        unknown = sorted(set(self.zernike) - set(ZERNIKE_TERMS))
        if unknown:
            raise InputError(f"wave optics: unknown Zernike term {unknown[0]!r} (known: {', '.join(ZERNIKE_TERMS)})")
        for name, value in self.zernike.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise InputError(f"wave optics: zernike.{name} must be a finite number of waves, got {value!r}")
        if self.defocus not in DEFOCUS_MODELS:
            raise InputError(f"wave optics: defocus must be one of {', '.join(DEFOCUS_MODELS)}, got {self.defocus!r}")
        if self.pupil_samples is not None and not (isinstance(self.pupil_samples, int)
                                                   and 16 <= self.pupil_samples <= 1024):
            raise InputError(f"wave optics: pupil_samples must be an integer in 16..1024, got {self.pupil_samples!r}")
        if len(self.spot_offset_um) != 2 or not all(math.isfinite(v) for v in self.spot_offset_um):
            raise InputError(f"wave optics: spot_offset_um must be two finite numbers, got {self.spot_offset_um!r}")

    @classmethod
    def from_mapping(cls, doc: Mapping, where: str = "wave optics") -> WaveOptics:
        """Build from a mapping (a TOML table), naming an unknown key.

        Parameters
        ----------
        doc : mapping
            Keys as the attributes.
        where : str
            The file and table, for messages.

        Returns
        -------
        WaveOptics

        Raises
        ------
        InputError
            On an unknown key or a bad value.
        """
        known = [f.name for f in fields(cls)]
        for key in doc:
            if key not in known:
                raise InputError(f"{where}: unknown key {key!r} (known: {', '.join(known)})")
        values = dict(doc)
        if "truncate" in values and not isinstance(values["truncate"], bool):
            raise InputError(f"{where}: truncate must be true or false, got {values['truncate']!r}")
        if "spot_offset_um" in values:
            v = values["spot_offset_um"]
            if (not isinstance(v, (list, tuple)) or len(v) != 2
                    or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)):
                raise InputError(f"{where}: spot_offset_um must be two numbers [x', y'] in µm, got {v!r}")
            values["spot_offset_um"] = tuple(float(c) for c in v)
        if "zernike" in values and not isinstance(values["zernike"], Mapping):
            raise InputError(f"{where}: zernike must be a table of coefficients in waves rms, e.g. "
                             "{ spherical = 0.05 }")
        for name in ("pupil_samples",):
            if name in values and (isinstance(values[name], bool) or not isinstance(values[name], int)):
                raise InputError(f"{where}: {name} must be a whole number, got {values[name]!r}")
        try:
            return cls(**values)
        except InputError as exc:
            raise InputError(f"{where}: {str(exc).removeprefix('wave optics: ')}") from None

    @property
    def pupil_radius_m(self) -> float:
        """a = NA·f_o in metres."""
        return self.NA * self.f_objective_mm * 1e-3

    def planes(self) -> tuple[tuple[float, float], tuple[float, float], float]:
        """(A_x, B_x), (A_y, B_y) of the pupil-to-detector ray matrix per plane, and L (metres)."""
        fs, da, g = self.f_servo_mm * 1e-3, self.astigmatism_mm * 1e-3, self.gap_mm * 1e-3
        fx, fy = fs - da / 2, fs + da / 2
        L = 2 * fx * fy / (fx + fy) + self.detector_shift_um * 1e-6
        return tuple((1 - L / f, g * (1 - L / f) + L) for f in (fx, fy)) + (L,)


def gaussian_radii(optics: WaveOptics, dz_um: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The exact 1/e² radii (µm) of the untruncated, unaberrated Gaussian beam at the detector, per plane, with the
    paraxial defocus: the complex beam parameter through the defocus lens and the ray matrix of each plane.

    Parameters
    ----------
    optics : WaveOptics
        The pick-up (``fill`` finite).
    dz_um : array_like
        Disc displacements Δz − Δz0 in µm.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        w_x and w_y in µm.
    """
    lam = optics.wavelength_nm * 1e-9
    a, fo = optics.pupil_radius_m, optics.f_objective_mm * 1e-3
    wp = optics.fill * a
    dz = np.asarray(dz_um, float) * 1e-6
    P = 1 / fo - 1 / (fo + 2 * dz)
    out = []
    for A, B in optics.planes()[:2]:
        A_eff = A - B * P  # the defocus lens [[1, 0], [−P, 1]] first
        out.append(np.sqrt((A_eff * wp) ** 2 + (lam * B / (math.pi * wp)) ** 2) * 1e6)
    return out[0], out[1]


def pupil_nodes(optics: WaveOptics, dz_max_um: float) -> int:
    """Quadrature nodes per pupil variable that resolve the pupil phase up to |Δz| = ``dz_max_um``: the phase range
    Φ across the pupil (the defocus at the rim, the servo lens' astigmatic term, the Zernike terms' peaks) in
    radians, n = 1.25 Φ + 24 (at least 48; truncated: Gauss–Legendre, converged to 1e-9 of the peak at the default
    optics and |Δz| ≤ 15 µm with 96 nodes — measured — where Φ ≈ 78 rad gives n = 122), tripled for an untruncated
    Gaussian (trapezoid
    rule on three radii); and at least enough for the detector's extent not to alias (the spacing of the nodes in q
    below λ over the detector's width, with 10 % to spare). ``optics.pupil_samples`` when it is set.

    Parameters
    ----------
    optics : WaveOptics
    dz_max_um : float
        The largest |Δz − Δz0| in µm.

    Returns
    -------
    int
    """
    if optics.pupil_samples is not None:
        return optics.pupil_samples
    lam, a, fo = optics.wavelength_nm * 1e-9, optics.pupil_radius_m, optics.f_objective_mm * 1e-3
    k = 2 * math.pi / lam
    dz = dz_max_um * 1e-6
    defocus = 2 * k * dz * (1 - math.sqrt(max(0.0, 1 - (a / fo) ** 2)))
    (Ax, Bx), (Ay, By), _ = optics.planes()
    servo = math.pi / lam * a * a * max(abs(Ax / Bx), abs(Ay / By))
    aberration = 2 * math.pi * sum(abs(c) * 3.0 for c in optics.zernike.values())  # |Z| ≤ √8 on the pupil
    n = max(48, math.ceil(1.25 * (defocus + servo + aberration) + 24))
    truncated = optics.truncate or not math.isfinite(optics.fill)
    if not truncated:
        n = max(3 * n, math.ceil(100 * optics.fill))
    # the field of view: a node spacing dq images the detector's extent without aliasing when λ/dq exceeds it
    R = a if truncated else 3 * optics.fill * a
    q_span = 2 * R * math.hypot(1 / Bx, 1 / By) / math.sqrt(2)
    reach = 2 * (optics.detector_half_um + max(map(abs, optics.spot_offset_um))) * 1e-6
    n = max(n, math.ceil((math.pi / 2 if truncated else 1.1) * q_span * reach / lam))
    return min(n, 1024)


def _zernike(rho: np.ndarray, theta: np.ndarray, terms: Mapping) -> np.ndarray:
    """W in waves from Noll-normalised Zernike coefficients (waves rms)."""
    w = np.zeros_like(rho)
    basis = {"defocus": lambda: math.sqrt(3) * (2 * rho**2 - 1),
             "astig_0": lambda: math.sqrt(6) * rho**2 * np.cos(2 * theta),
             "astig_45": lambda: math.sqrt(6) * rho**2 * np.sin(2 * theta),
             "coma_x": lambda: math.sqrt(8) * (3 * rho**3 - 2 * rho) * np.cos(theta),
             "coma_y": lambda: math.sqrt(8) * (3 * rho**3 - 2 * rho) * np.sin(theta),
             "spherical": lambda: math.sqrt(5) * (6 * rho**4 - 6 * rho**2 + 1)}
    for name, c in terms.items():
        if c:
            w = w + c * basis[name]()
    return w


def _nodes(lo: float, hi: float, panel: float) -> tuple[np.ndarray, np.ndarray]:
    """Composite 8-point Gauss–Legendre nodes and weights on [lo, hi], panels of at most ``panel``."""
    x, wts = np.polynomial.legendre.leggauss(8)
    n = max(1, math.ceil((hi - lo) / panel))
    edges = np.linspace(lo, hi, n + 1)
    mid, half = (edges[:-1] + edges[1:]) / 2, (edges[1:] - edges[:-1]) / 2
    return (mid[:, None] + half[:, None] * x).ravel(), (half[:, None] * wts).ravel()


class _Pupil:
    """The pupil as quadrature nodes in (p, q), and the detector-side Fourier factors, for every Δz.

    The pupil disc of radius a is an ellipse in (p, q): q runs over Gauss–Legendre nodes in φ with q = q_max sin φ
    (the chord length's square-root ends are smooth in φ), and each chord over its own Gauss–Legendre nodes in p, so
    the hard edge is integrated exactly and the error falls exponentially with the nodes once they resolve the
    defocus fringes. An untruncated Gaussian (smooth, vanishing at three radii) is summed on a uniform grid, the
    trapezoid rule, exponentially accurate for it."""

    def __init__(self, optics: WaveOptics, xs: np.ndarray, ys: np.ndarray, n: int):
        (Ax, Bx), (Ay, By), _ = optics.planes()
        self.lam = lam = optics.wavelength_nm * 1e-9
        a = optics.pupil_radius_m
        # an untruncated Gaussian is integrated to 3 radii (the power beyond: 1.5e-8)
        R = a if optics.truncate or not math.isfinite(optics.fill) else 3 * optics.fill * a
        s2, d2 = Bx * Bx + By * By, Bx * Bx - By * By
        q_max = R * math.sqrt(s2 / 2) / abs(Bx * By)
        if optics.truncate or not math.isfinite(optics.fill):
            t, wt = np.polynomial.legendre.leggauss(n)
            phi = t * math.pi / 2
            q = q_max * np.sin(phi)
            wq = q_max * np.cos(phi) * wt * math.pi / 2
            root = np.sqrt(np.clip(d2 * d2 * q * q - s2 * (s2 * q * q - 2 * R * R), 0.0, None))
            lo, hi = (-d2 * q - root) / s2, (-d2 * q + root) / s2
            P = (lo + hi)[:, None] / 2 + (hi - lo)[:, None] / 2 * t[None, :]  # (rows j, nodes i)
            wp = (hi - lo)[:, None] / 2 * wt[None, :]
        else:  # a smooth beam that vanishes at the edge: the trapezoid rule, exponentially accurate
            q = np.linspace(-q_max, q_max, n)
            wq = np.full(n, q[1] - q[0])
            P = np.broadcast_to(q[None, :], (n, n)).copy()
            wp = np.full((n, n), q[1] - q[0])
        Q = np.broadcast_to(q[:, None], P.shape)
        xi, eta = Bx * (P + Q) / math.sqrt(2), By * (Q - P) / math.sqrt(2)
        r = np.hypot(xi, eta)
        amp = np.exp(-(r / (optics.fill * a)) ** 2) if math.isfinite(optics.fill) else np.ones_like(r)
        amp = np.where(r <= R * (1 + 1e-12), amp, 0.0)
        wave = _zernike(np.minimum(r / a, 1.0) if optics.truncate else r / a, np.arctan2(eta, xi), optics.zernike)
        self.base = wp * wq[:, None] * amp * np.exp(
            1j * (2 * math.pi * wave + math.pi / lam * (Ax * xi**2 / Bx + Ay * eta**2 / By)))
        self.r2 = r**2
        self.jac = abs(Bx * By)  # dξ dη = |Bx By| dp dq
        self.power = float(np.sum(wp * wq[:, None] * amp**2) * self.jac)  # ∫|U0|² dξ dη over the pupil
        self.Ex = np.exp(-2j * math.pi / lam * xs[None, :, None] * P[:, None, :])  # (j, x', i)
        self.Ey = np.exp(-2j * math.pi / lam * np.outer(q, ys))  # (j, y')
        self.fo = optics.f_objective_mm * 1e-3
        self.defocus = optics.defocus

    def intensity(self, dz_m: float) -> np.ndarray:
        """|U(x', y')|² on the detector nodes, per unit area, as a fraction of the pupil's power."""
        k = 2 * math.pi / self.lam
        if self.defocus == "paraxial":
            P = 1 / self.fo - 1 / (self.fo + 2 * dz_m)
            phase = -0.5 * k * P * self.r2
        else:
            phase = -2 * k * dz_m * (1 - np.sqrt(np.clip(1 - self.r2 / self.fo**2, 0.0, None)))
        V = np.einsum("jxi,ji->jx", self.Ex, self.base * np.exp(1j * phase))
        U = V.T @ self.Ey
        return np.abs(U) ** 2 * (self.jac / self.lam**2 / self.power)


@dataclass(frozen=True, repr=False)
class WaveCurve(Result):
    """A wave-optics S-curve: e_F, Σ and the four quadrant voltages against Δz.

    Attributes
    ----------
    dz_um : numpy.ndarray
        Disc displacement, µm.
    focus_error : numpy.ndarray
        e_F in volts.
    sum : numpy.ndarray
        Σ = VA + VB + VC + VD in volts.
    quadrants : numpy.ndarray
        (n, 4): the power fractions of quadrants A, B, C, D.
    optics : WaveOptics
        What was computed.
    noise_v : float
        The rms of the white noise added to e_F and Σ (0: the noise-free curve; the quadrants stay noise-free).
    """
    dz_um: np.ndarray
    focus_error: np.ndarray
    sum: np.ndarray
    quadrants: np.ndarray
    optics: WaveOptics
    noise_v: float = 0.0

    def summary(self) -> str:
        """Points, range, the peaks and the zero crossing.

        Returns
        -------
        str
        """
        e = self.focus_error
        i_max, i_min = int(np.argmax(e)), int(np.argmin(e))
        return (f"{self.dz_um.size} points on [{self.dz_um[0]:g}, {self.dz_um[-1]:g}] µm, peaks {e[i_max]:+.4f} V at "
                f"{self.dz_um[i_max]:+.3f} µm and {e[i_min]:+.4f} V at {self.dz_um[i_min]:+.3f} µm, "
                f"defocus {self.optics.defocus}" + (f", noise {1e3 * self.noise_v:g} mV rms" if self.noise_v else ""))

    def to_dict(self) -> dict:
        """dz_um, focus_error, sum, the quadrant fractions and the optics, JSON-ready.

        Returns
        -------
        dict
        """
        o = self.optics
        return {"dz_um": self.dz_um.tolist(), "focus_error": self.focus_error.tolist(), "sum": self.sum.tolist(),
                "quadrants": self.quadrants.tolist(), "noise_v": self.noise_v,
                "optics": {f.name: (list(getattr(o, f.name)) if f.name == "spot_offset_um"
                                    else dict(o.zernike) if f.name == "zernike"
                                    else getattr(o, f.name) if not (isinstance(getattr(o, f.name), float)
                                                                    and math.isinf(getattr(o, f.name))) else "inf")
                           for f in fields(o)}}

    def voltages(self) -> np.ndarray:
        """(n, 4) quadrant voltages VA, VB, VC, VD: gain(1 ± κ)/2 per quadrant power (A, C with +κ).

        Returns
        -------
        numpy.ndarray
        """
        o = self.optics
        g = np.array([1 + o.imbalance, 1 - o.imbalance, 1 + o.imbalance, 1 - o.imbalance]) * abs(o.gain)
        return self.quadrants * g

    def rows(self) -> list[dict]:
        """The curve as CSV rows: dz_um, e_F and sum, what ``greybox fit-scurve`` reads (the quadrant powers, noise-free,
        are in :meth:`to_dict`).

        Returns
        -------
        list of dict
        """
        return [{"dz_um": f"{z:.6g}", "e_F": f"{e:.9g}", "sum": f"{t:.9g}"}
                for z, e, t in zip(self.dz_um, self.focus_error, self.sum)]

    def plot(self, ax: object = None):
        """e_F and Σ against Δz.

        Parameters
        ----------
        ax : matplotlib Axes, optional

        Returns
        -------
        matplotlib.figure.Figure
        """
        fig, ax = figure_axes(ax)
        ax.plot(self.dz_um, self.focus_error, label="e_F (wave optics)")
        ax.plot(self.dz_um, self.sum, "--", label="Σ")
        ax.set_xlabel("Δz (µm)")
        ax.set_ylabel("V")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
        return fig


def wave_scurve(dz_um: ArrayLike, optics: WaveOptics | None = None, *, progress=None) -> WaveCurve:
    """The S-curve of the pick-up by scalar wave optics (module docstring).

    Parameters
    ----------
    dz_um : array_like
        Disc displacements in µm (Δz0 is subtracted).
    optics : WaveOptics, optional
        The pick-up (defaults: the typical DVD values of :mod:`greybox.dvd.optics`, a beam filling the pupil to its
        1/e² radius, exact defocus).
    progress : callable, optional
        ``progress(done, total)`` after each point.

    Returns
    -------
    WaveCurve

    Raises
    ------
    InputError
        When Δz is not a finite 1-D array or the work exceeds :data:`greybox.limits.MAX_WAVE_WORK`.
    """
    optics = optics or WaveOptics()
    dz = np.asarray(dz_um, float)
    if dz.ndim != 1 or dz.size == 0 or not np.all(np.isfinite(dz)):
        raise InputError("wave S-curve: Δz must be a non-empty 1-D array of finite numbers (µm)")
    h, g2 = optics.detector_half_um, optics.gap_um / 2
    xn, xw = _nodes(g2, h, optics.panel_um)
    n_nodes, n_p = 2 * xn.size, pupil_nodes(optics, float(np.max(np.abs(dz - optics.dz0_um))))
    work = dz.size * (n_p**2 * n_nodes + n_p * n_nodes**2)
    if work > MAX_WAVE_WORK:
        raise InputError(f"wave S-curve: Δz points × (pupil nodes² × detector nodes + pupil nodes × detector nodes²) = "
                         f"{dz.size} × ({n_p}² × {n_nodes} + {n_p} × {n_nodes}²) = {work:.3g} exceeds the cap of "
                         f"{MAX_WAVE_WORK:.3g} (MAX_WAVE_WORK; the pupil nodes follow the phase across the pupil: the "
                         "Δz range, the aberrations, the detector's size; fewer points, a narrower range, smaller "
                         "aberrations or a longer panel_um); see greybox.limits")
    # detector nodes on each axis (the negative half, then the positive one), relative to the spot centre
    nodes = np.concatenate([-xn[::-1], xn]) * 1e-6
    weights = np.concatenate([xw[::-1], xw]) * 1e-6
    cx, cy = (v * 1e-6 for v in optics.spot_offset_um)
    pupil = _Pupil(optics, nodes - cx, nodes - cy, n_p)
    area = weights[:, None] * weights[None, :]
    half = xn.size
    neg, pos = slice(0, half), slice(half, None)
    quads = np.empty((dz.size, 4))
    for i, d in enumerate(dz - optics.dz0_um):  # tens of ms a point: Ctrl-C is taken between points
        W = pupil.intensity(d * 1e-6) * area
        # A: x' > 0, y' > 0; B: x' < 0, y' > 0; C: x' < 0, y' < 0; D: x' > 0, y' < 0
        quads[i] = [W[pos, pos].sum(), W[neg, pos].sum(), W[neg, neg].sum(), W[pos, neg].sum()]
        if progress is not None:
            progress(i + 1, dz.size)
    k = optics.imbalance
    ac, bd = quads[:, 0] + quads[:, 2], quads[:, 1] + quads[:, 3]
    e_f = optics.gain * ((1 + k) * ac - (1 - k) * bd) + optics.offset
    total = abs(optics.gain) * ((1 + k) * ac + (1 - k) * bd)
    return WaveCurve(dz, e_f, total, quads, optics)


def with_sampling(optics: WaveOptics, factor: float, dz_max_um: float) -> WaveOptics:
    """The same pick-up with ``factor`` times the pupil nodes and the detector panels ``factor`` times shorter (a
    convergence check).

    Parameters
    ----------
    optics : WaveOptics
    factor : float
    dz_max_um : float
        The Δz range the nodes are chosen for (:func:`pupil_nodes`).

    Returns
    -------
    WaveOptics
    """
    return replace(optics, pupil_samples=int(round(pupil_nodes(optics, dz_max_um) * factor)),
                   panel_um=optics.panel_um / factor)


@dataclass(frozen=True)
class ReferenceConfig:
    """A reference curve to compute: the pick-up, the Δz scan and the noise.

    Attributes
    ----------
    optics : WaveOptics
        ``[optics]``: any :class:`WaveOptics` key.
    dz_um : numpy.ndarray
        ``[scan]``: ``dz_min_um``, ``dz_max_um``, ``points`` (at most :data:`greybox.limits.MAX_REFERENCE_POINTS`).
    noise_v : float
        ``[scan] noise_mv`` / 1000: white noise on e_F and Σ (default 0).
    seed : int
        ``[scan] seed`` of the noise (default 0).
    source : str
        The file.
    """
    optics: WaveOptics
    dz_um: np.ndarray
    noise_v: float = 0.0
    seed: int = 0
    source: str = ""


def load_reference(path) -> ReferenceConfig:
    """Read a reference configuration (TOML: ``[optics]`` and ``[scan]``), naming the file and key of any error.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    ReferenceConfig

    Raises
    ------
    InputError
        On an unreadable file, an unknown table or key, or a bad value.
    """
    from greybox.inputs import read_toml
    from greybox.validate import whole

    doc = read_toml(path, what="reference configuration")
    for key in doc:
        if key not in ("optics", "scan"):
            raise InputError(f"{path}: unknown table [{key}] (a reference configuration has [optics] and [scan])")
    optics_doc = doc.get("optics", {})
    if not isinstance(optics_doc, Mapping):
        raise InputError(f"{path}: [optics] must be a table")
    optics = WaveOptics.from_mapping(optics_doc, where=f"{path}: [optics]")
    scan = doc.get("scan", {})
    if not isinstance(scan, Mapping):
        raise InputError(f"{path}: [scan] must be a table")
    known = {"dz_min_um", "dz_max_um", "points", "noise_mv", "seed"}
    for key in scan:
        if key not in known:
            raise InputError(f"{path}: [scan] unknown key {key!r} (known: {', '.join(sorted(known))})")
    lo, hi = scan.get("dz_min_um", -20.0), scan.get("dz_max_um", 20.0)
    for name, value in (("dz_min_um", lo), ("dz_max_um", hi)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{path}: [scan] {name} must be a finite number of µm, got {value!r}")
    if not lo < hi:
        raise InputError(f"{path}: [scan] dz_min_um {lo!r} must be below dz_max_um {hi!r}")
    points = whole(scan.get("points", 401), f"{path}: [scan] points", minimum=2, maximum=MAX_REFERENCE_POINTS)
    noise = scan.get("noise_mv", 0.0)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not (math.isfinite(noise) and noise >= 0):
        raise InputError(f"{path}: [scan] noise_mv must be a number ≥ 0, got {noise!r}")
    seed = whole(scan.get("seed", 0), f"{path}: [scan] seed", minimum=0)
    return ReferenceConfig(optics, np.linspace(lo, hi, points), noise / 1000.0, seed, str(path))


def reference_curve(config: ReferenceConfig, *, progress=None) -> WaveCurve:
    """The configuration's curve (:func:`wave_scurve`), with its white noise added to e_F and Σ.

    Parameters
    ----------
    config : ReferenceConfig
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    WaveCurve
    """
    curve = wave_scurve(config.dz_um, config.optics, progress=progress)
    if not config.noise_v:
        return curve
    rng = np.random.default_rng(config.seed)
    return replace(curve, focus_error=curve.focus_error + config.noise_v * rng.standard_normal(curve.dz_um.size),
                   sum=curve.sum + config.noise_v * rng.standard_normal(curve.dz_um.size), noise_v=config.noise_v)
