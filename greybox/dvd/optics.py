r"""Astigmatic focus detection in an optical pick-up: the focus-error S-curve e_F(Δz), in CasADi.

Geometry (paraxial, thin lenses)
--------------------------------
The returning beam comes from the laser spot on the disc. A disc displacement Δz (away from the objective) moves the
mirror image of the spot, the virtual source of the return beam, by 2Δz (double pass): it sits at s = f_o + 2Δz in front
of the objective (focal length f_o). The path is split into the xz and yz planes. Each is a centred system of two thin
lenses: the objective, then, a distance g behind it, the servo lens, which the cylindrical lens makes astigmatic. Its
focal lengths are f_x = f_s − Δ_a/2 (xz) and f_y = f_s + Δ_a/2 (yz), so a collimated beam has two focal lines a
distance Δ_a (the astigmatic distance) apart. The detector sits at L = 2 f_x f_y / (f_x + f_y) + δ_L behind the servo
lens: δ_L = 0 is the circle of least confusion, where the in-focus spot is round.

The pupil is the objective aperture, radius a = NA·f_o. Tracing the marginal ray (height a at the objective) gives the
spot's signed half-width in each plane,

    u1 = a (1/s − 1/f_o),      y(Δz) = a (1 − L/f) + u1 (g (1 − L/f) + L),      f = f_x or f_y,

which is exact in paraxial optics (rational in Δz). Near focus, the focal lines move by about 2Δz (f_s/f_o)² and the
S-curve peaks where one of them reaches the detector, at Δz ≈ ±Δ_a f_o² / (4 f_s²) (±5.6 µm for the DVD values below).

The spot is an ellipse with semi-axes w_x = |y_x|, w_y = |y_y| along the astigmatism axes, which lie at 45° to the
quadrant split lines: the x axis runs along the diagonal of quadrants A and C. A finite square detector of half-size h
is split into quadrants A (x' > 0, y' > 0), B, C, D counter-clockwise. The focus error is e_F = (V_A + V_C) − (V_B + V_D);
point symmetry gives P_A = P_C and P_B = P_D, and quadrant B sees the ellipse with its axes swapped.

Analytical model: uniform intensity over the ellipse (closed form)
------------------------------------------------------------------
The affine map (u, v) ↦ (u/w_x, v/w_y) takes the ellipse to the unit disc and quadrant A (a square with a corner at the
centre) to a quadrilateral O, P1, P2, P3 with P1 = (h/√2)(1/w_x, −1/w_y), P2 = (√2 h/w_x, 0), P3 = (h/√2)(1/w_x, 1/w_y).
Areas scale by the same factor for the disc and the quadrilateral, so the power fraction in A is

    F_A = area(unit disc ∩ OP1P2P3) / π = 2·T(P1, P2) / π        (P1, P3 are mirror images),

where T(p, q) = area(unit disc ∩ triangle O p q) is closed form: the segment p→q meets the circle at the clamped roots
t1 ≤ t2 of |p + t(q − p)|² = 1; T = ½∠(p, P(t1)) + ½ (P(t1) × P(t2)) + ½∠(P(t2), q), two circular sectors and a
triangle (angles by atan2). It is exact, with no approximation, and smooth except where a vertex crosses the circle.
For h → ∞ it gives F_A + F_C = (2/π) atan(w_x/w_y), so e_F/Σ = (4/π) atan(w_x/w_y) − 1 (tested). A diffraction floor
w = √(y² + w0²) keeps the ellipse from degenerating to a line.

Numerical model: Gaussian intensity
-----------------------------------
I ∝ exp(−2u²/W_x² − 2v²/W_y²) with 1/e² radii W = √(y² + w0²), w0 = M²·λ L/(π a) the diffraction-limited waist at the
detector (M² the beam-quality factor). This is a model choice, not the textbook beam: one waist for both planes, from
the convergence angle a/L. The Gaussian beam of each plane, w(z) = w0_p √(1 + ((z − z_p)/z_R)²) around its own focal
line z_p, is W_p = √(y_p² + w0_p²) with w0_p = M²λ/(π θ_p), θ_p = |dy_p/dL| that plane's convergence angle (y_p is linear
in the distance behind the servo lens). The two differ only in w0, and most where a focal line is on the detector
(y_p = 0): at the typical values below, w0 = 2.298 µm against w0_x = 2.240 µm (+2.57 %, Δz = −5.75 µm) and
w0_y = 2.355 µm (−2.44 %, Δz = +5.51 µm); the other plane's radius (about 90 µm there) differs by 0.002 %. The fit's
M² absorbs a common scale of w0, not this ±2.5 % split between the planes.

In detector coordinates the exponent is k²(y' + c x')² + m x'² with
k² = α + β, c = (α − β)/(α + β), m = 4αβ/(α + β), α = 1/W_x², β = 1/W_y², so the integral over y' ∈ [0, h] is a
difference of erf terms and the one over x' ∈ [0, h] is composite Gauss–Legendre on geometrically shrinking panels
towards 0, where the erf steps (6 nodes on each of 10 panels; error below 5e-8 of the beam power for radii from 0.02 h to
5 h, tested
against scipy's dblquad).

Pupil model
-----------
``kind="pupil"`` (:mod:`greybox.dvd.optics_pupil`): the beam cut by the pupil at its 1/e² radius, as rings of
uniform ellipses (the closed form above), each imaged with the aplanatic defocus slope of its radius, floored by each
plane's own λB_p M²/(π a); the same parameters. What it adds against wave optics is measured in docs/scurve_fit.md.

Output
------
e_F(Δz) = gain·[(1 + κ)P_AC − (1 − κ)P_BD](Δz − Δz0) + offset, with κ (``imbalance``) the gain mismatch of the A+C and
B+D channels; the fraction of the beam on the detector P_AC + P_BD; the normalised FES e_F/Σ; and the sum signal in
volts, Σ = sum_gain·|gain|·[(1 + κ)P_AC + (1 − κ)P_BD] + sum_offset, which is VA + VB + VC + VD when the quadrants are
measured (sum_gain = 1: the same channel gains as e_F) or a separately amplified sum (sum_gain free). Per-quadrant gains
enter e_F and Σ only through the pair sums A+C and B+D (P_A = P_C and P_B = P_D by point symmetry), that is through
gain and κ; the split inside a pair shows only in the single channels.

Parameters (typical DVD values) and identifiability
---------------------------------------------------
``wavelength_nm`` 650, ``NA`` 0.6, ``f_objective_mm`` 3, ``f_servo_mm`` 20, ``gap_mm`` 20 (objective to servo lens),
``astigmatism_mm`` 1 (Δ_a), ``detector_half_um`` 50 (h; a 100 µm detector), ``detector_shift_um`` 0 (δ_L),
``beam_quality`` 1 (M²), ``gain`` 1 (V), ``offset`` 0 (V), ``dz0_um`` 0 (Δz0), ``imbalance`` 0 (κ), ``sum_gain`` 1,
``sum_offset`` 0 (V).

e_F(Δz) alone cannot tell these apart. To first order the curve depends on the Δz scale Δ_a f_o²/f_s², on the ratio of
the spot to the detector, NA f_o Δ_a/(f_s h), on the waist ratio w0/h, on the imbalance, and on gain, offset and Δz0;
δ_L is almost a shift of Δz0. (f_o, f_s, g and NA enter the exact formula also through small nonlinear terms that noise
hides.) The identifiable core set is therefore ``astigmatism_mm``, ``detector_half_um``, ``gain``, ``offset`` and
``dz0_um`` — one parameter per combination that every curve shows — with the optics held at their nominal values, for
both models (with Σ: also ``sum_offset``, and ``sum_gain`` for a separately amplified sum). The waist ratio
(``beam_quality``), the detector shift and the imbalance are optional: whether a curve resolves them depends on the
curve (the waist only rounds the peaks and is correlated with the detector size and the gain, |ρ| ≈ 0.7–0.9; on some
curves the cost has a nearly flat valley towards large M² and small h). ``greybox.dvd.scurve_fit`` therefore chooses
them from the data, as nested models kept by an F-test (``free="auto"``, the default). Any parameter can be freed or
fixed explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import casadi as ca
import numpy as np

from greybox.compiled import compiled
from greybox.errors import InputError
from greybox.parameters import Parameter, ParameterSet

__all__ = [
    "PICKUP_PARAMETERS",
    "N_PARAMETERS",
    "SCurveModel",
    "default_parameters",
    "spot_half_widths",
    "uniform_quadrant_fraction",
    "gaussian_quadrant_fraction",
]

# name, value, min, max, unit, description, free in the analytical / Gaussian model by default
PICKUP_PARAMETERS = (
    ("wavelength_nm", 650.0, 300.0, 1100.0, "nm", "laser wavelength λ", False, False),
    ("NA", 0.6, 0.05, 0.95, "", "numerical aperture of the objective (pupil radius a = NA·f_o)", False, False),
    ("f_objective_mm", 3.0, 0.5, 20.0, "mm", "objective focal length f_o", False, False),
    ("f_servo_mm", 20.0, 2.0, 200.0, "mm", "servo lens focal length f_s (mean of the two planes)", False, False),
    ("gap_mm", 20.0, 0.0, 500.0, "mm", "distance g from the objective to the servo lens", False, False),
    ("astigmatism_mm", 1.0, 0.01, 20.0, "mm", "astigmatic distance Δ_a between the focal lines", True, True),
    ("detector_half_um", 50.0, 2.0, 2000.0, "µm", "half-size h of the square quadrant detector", True, True),
    ("detector_shift_um", 0.0, -2000.0, 2000.0, "µm", "detector position δ_L from the circle of least confusion", False, False),
    ("beam_quality", 1.0, 0.2, 20.0, "", "M² factor of the diffraction-limited waist (Gaussian model)", False, False),
    ("gain", 1.0, -1e6, 1e6, "V", "gain from the power difference to e_F", True, True),
    ("offset", 0.0, -1e6, 1e6, "V", "electrical offset of e_F", True, True),
    ("dz0_um", 0.0, -1000.0, 1000.0, "µm", "offset Δz0 of the disc position", True, True),
    ("imbalance", 0.0, -0.5, 0.5, "", "gain mismatch κ of the A+C and B+D channels: gain·(1 ± κ)", False, False),
    ("sum_gain", 1.0, 1e-3, 1e3, "", "gain of the Σ channel relative to |gain| (1 when Σ = VA + VB + VC + VD)",
     False, False),
    ("sum_offset", 0.0, -1e6, 1e6, "V", "electrical offset of the Σ signal", False, False),
)
N_PARAMETERS = len(PICKUP_PARAMETERS)
MODELS = ("analytical", "gaussian", "pupil")  # "pupil": greybox.dvd.optics_pupil

# Gauss–Legendre panels on [0, 1], shrinking geometrically towards both ends, where the erf terms step at every spot
# size: [0, 2^-5], [2^-5, 2^-4], ..., [1/4, 1/2], [1/2, 3/4], ..., [1 − 2^-5, 1]: 60 nodes, error below 5e-8 of the
# beam power for 1/e² radii from 0.02 h to 5 h against scipy's dblquad.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_HALF = 2.0 ** np.arange(-5, 0)
_EDGES = np.concatenate([[0.0], _HALF, 1 - _HALF[::-1][1:], [1.0]])
_NODES = np.concatenate([(a + b) / 2 + (b - a) / 2 * _GL_X for a, b in zip(_EDGES[:-1], _EDGES[1:])])
_WEIGHTS = np.concatenate([(b - a) / 2 * _GL_W for a, b in zip(_EDGES[:-1], _EDGES[1:])])


def default_parameters(model: str = "gaussian") -> ParameterSet:
    """The pick-up parameters with typical DVD values; the default free set of ``model`` is free.

    Parameters
    ----------
    model : {"gaussian", "analytical", "pupil"}
        The S-curve model whose default free set is freed (the pupil model's is the Gaussian one's).

    Returns
    -------
    ParameterSet

    Raises
    ------
    InputError
        When the model is unknown.
    """
    if model not in MODELS:
        raise InputError(f"S-curve model must be one of {', '.join(MODELS)}, got {model!r}")
    column = 6 if model == "analytical" else 7
    return ParameterSet(
        Parameter(row[0], row[1], min=row[2], max=row[3], unit=row[4], description=row[5], fixed=not row[column])
        for row in PICKUP_PARAMETERS
    )


def _si(p: dict) -> dict:
    """Parameter symbols or values in SI units."""
    return {
        "lam": p["wavelength_nm"] * 1e-9,
        "NA": p["NA"],
        "fo": p["f_objective_mm"] * 1e-3,
        "fs": p["f_servo_mm"] * 1e-3,
        "g": p["gap_mm"] * 1e-3,
        "da": p["astigmatism_mm"] * 1e-3,
        "h": p["detector_half_um"] * 1e-6,
        "dL": p["detector_shift_um"] * 1e-6,
        "M2": p["beam_quality"],
    }


def spot_half_widths(dz, p: dict):
    """Signed geometric half-widths (y_x, y_y) of the spot at the detector, in metres, for a disc displacement dz (m).

    ``p`` maps parameter names to CasADi expressions or numbers (the units of :data:`PICKUP_PARAMETERS`).
    Also returns L (detector distance) and a (pupil radius), for the waist.
    """
    q = _si(p)
    fx, fy = q["fs"] - q["da"] / 2, q["fs"] + q["da"] / 2
    L = 2 * fx * fy / (fx + fy) + q["dL"]
    a = q["NA"] * q["fo"]
    s = q["fo"] + 2 * dz
    u1 = a * (1 / s - 1 / q["fo"])
    widths = [a * (1 - L / f) + u1 * (q["g"] * (1 - L / f) + L) for f in (fx, fy)]
    return widths[0], widths[1], L, a


def _sector(p, q):
    """Signed area of the unit-disc sector between the directions of p and q (½·angle)."""
    return 0.5 * ca.atan2(p[0] * q[1] - p[1] * q[0], p[0] * q[0] + p[1] * q[1])


def _disc_triangle(p, q):
    """area(unit disc ∩ triangle O p q), signed by orientation; closed form (two sectors and a triangle)."""
    d = (q[0] - p[0], q[1] - p[1])
    A = d[0] ** 2 + d[1] ** 2
    B = 2 * (p[0] * d[0] + p[1] * d[1])
    C = p[0] ** 2 + p[1] ** 2 - 1
    disc = B**2 - 4 * A * C
    root = ca.sqrt(ca.fmax(disc, 1e-300))
    hit = disc > 0
    t_mid = ca.fmin(ca.fmax(-B / (2 * A), 0), 1)
    t1 = ca.if_else(hit, ca.fmin(ca.fmax((-B - root) / (2 * A), 0), 1), t_mid)
    t2 = ca.if_else(hit, ca.fmin(ca.fmax((-B + root) / (2 * A), 0), 1), t_mid)
    P1 = (p[0] + t1 * d[0], p[1] + t1 * d[1])
    P2 = (p[0] + t2 * d[0], p[1] + t2 * d[1])
    chord = 0.5 * (P1[0] * P2[1] - P1[1] * P2[0])
    return _sector(p, P1) + chord + _sector(P2, q)


def uniform_quadrant_fraction(wu, wv, h):
    """Fraction of a uniform ellipse's power (semi-axes wu along the diagonal of the quadrant, wv across it) that falls
    on one quadrant [0, h]² of a square detector centred on the ellipse. Closed form; CasADi or numbers."""
    r = h / np.sqrt(2.0)
    P1 = (r / wu, -r / wv)
    P2 = (2 * r / wu, 0 * wv)
    return 2 * _disc_triangle(P1, P2) / np.pi


def gaussian_quadrant_fraction(Wu, Wv, h):
    """Fraction of a Gaussian spot's power (1/e² radii Wu along the quadrant's diagonal, Wv across it) on one quadrant
    [0, h]²: erf in one direction, composite Gauss–Legendre in the other."""
    alpha, beta = 1 / Wu**2, 1 / Wv**2
    k = ca.sqrt(alpha + beta)
    c = (alpha - beta) / (alpha + beta)
    m = 4 * alpha * beta / (alpha + beta)
    x = h * _NODES
    integrand = ca.exp(-m * x**2) * (ca.erf(k * (h + c * x)) - ca.erf(k * c * x))
    total = h * ca.dot(ca.DM(_WEIGHTS), integrand)
    return (2 / (np.pi * Wu * Wv)) * (np.sqrt(np.pi) / (2 * k)) * total


@cache
def _fast(kind: str, what: str) -> ca.Function:
    graph = SCurveModel(kind)._graph
    if what == "values":
        f = ca.Function(f"scurve_{kind}", [graph.dz, graph.p], [graph.e, graph.sigma], ["dz", "p"], ["e", "sigma"])
        return compiled(f, with_jacobian=True)
    if what == "signals":
        f = ca.Function(f"scurve_{kind}_signals", [graph.dz, graph.p], [graph.e, graph.s], ["dz", "p"], ["e", "s"])
        return compiled(f, with_jacobian=True)
    if what == "gradient":
        f = ca.Function(f"scurve_{kind}_gradient", [graph.dz, graph.p], [graph.e, ca.gradient(graph.e, graph.p)],
                        ["dz", "p"], ["e", "e_p"])
        return compiled(f)
    if what in ("knots", "knot_values"):  # e_F, ∂e_F/∂Δz, Σ signal, ∂Σ/∂Δz (and their ∂/∂p): a Hermite knot
        v = ca.vertcat(graph.e, ca.jacobian(graph.e, graph.dz), graph.s, ca.jacobian(graph.s, graph.dz))
        if what == "knot_values":
            return compiled(ca.Function(f"scurve_{kind}_knot_values", [graph.dz, graph.p], [v], ["dz", "p"], ["v"]))
        return compiled(ca.Function(f"scurve_{kind}_knots", [graph.dz, graph.p], [v, ca.densify(ca.jacobian(v, graph.p))],
                                    ["dz", "p"], ["v", "v_p"]))
    f = ca.Function(f"scurve_{kind}_gradients", [graph.dz, graph.p],
                    [graph.e, graph.s, ca.gradient(graph.e, graph.p), ca.gradient(graph.s, graph.p)],
                    ["dz", "p"], ["e", "s", "e_p", "s_p"])
    return compiled(f)


@dataclass(frozen=True)
class _Graph:
    dz: ca.SX
    p: ca.SX
    e: ca.SX
    sigma: ca.SX
    s: ca.SX


class SCurveModel:
    """The S-curve of an astigmatic pick-up, analytical (uniform ellipse) or numerical (Gaussian).

    Parameters
    ----------
    kind : {"analytical", "gaussian", "pupil"}
        Uniform ellipse (closed form), Gaussian beam (quadrature), or the truncated beam with the aplanatic defocus
        and per-plane diffraction floors (:mod:`greybox.dvd.optics_pupil`).
    parameters : ParameterSet, optional
        Values, bounds and the free set; :func:`default_parameters` when None.

    Raises
    ------
    InputError
        When the kind is unknown or the parameters are not exactly the pick-up's.

    Examples
    --------
    >>> m = SCurveModel("analytical")
    >>> e = m.evaluate(np.array([-5.6e-6, 0.0, 5.6e-6]))
    >>> bool(e[0] < 0 < e[2]) and abs(e[1]) < 1e-12
    True
    """

    def __init__(self, kind: str = "gaussian", parameters: ParameterSet | None = None):
        if kind not in MODELS:
            raise InputError(f"S-curve model must be one of {', '.join(MODELS)}, got {kind!r}")
        self.kind = kind
        self.parameters = default_parameters(kind) if parameters is None else parameters
        missing = [row[0] for row in PICKUP_PARAMETERS if row[0] not in self.parameters]
        if missing or len(self.parameters) != len(PICKUP_PARAMETERS):
            raise InputError(f"S-curve parameters must be exactly {', '.join(r[0] for r in PICKUP_PARAMETERS)}")

    def with_parameters(self, parameters: ParameterSet) -> SCurveModel:
        """The same model with other parameter values, bounds or free set.

        """
        return SCurveModel(self.kind, parameters)

    @cached_property
    def _graph(self) -> _Graph:
        dz = ca.SX.sym("dz")
        p = ca.SX.sym("p", len(PICKUP_PARAMETERS))
        named = {row[0]: p[i] for i, row in enumerate(PICKUP_PARAMETERS)}
        shifted = dz - named["dz0_um"] * 1e-6
        yx, yy, L, a = spot_half_widths(shifted, named)
        h = named["detector_half_um"] * 1e-6
        w0 = named["beam_quality"] * named["wavelength_nm"] * 1e-9 * L / (np.pi * a)
        wx, wy = ca.sqrt(yx**2 + w0**2), ca.sqrt(yy**2 + w0**2)
        if self.kind == "pupil":
            from .optics_pupil import pupil_pair_fractions

            f_ac, f_bd = pupil_pair_fractions(shifted, named, uniform_quadrant_fraction)
        else:
            fraction = uniform_quadrant_fraction if self.kind == "analytical" else gaussian_quadrant_fraction
            f_ac, f_bd = 2 * fraction(wx, wy, h), 2 * fraction(wy, wx, h)
        kappa = named["imbalance"]
        e = named["gain"] * ((1 + kappa) * f_ac - (1 - kappa) * f_bd) + named["offset"]
        s = named["sum_gain"] * ca.fabs(named["gain"]) * ((1 + kappa) * f_ac + (1 - kappa) * f_bd) + named["sum_offset"]
        return _Graph(dz=dz, p=p, e=e, sigma=f_ac + f_bd, s=s)

    @cached_property
    def function(self) -> ca.Function:
        """CasADi Function (dz [m], p) ↦ (e_F, Σ) for one point; ``.map(N)`` for many."""
        g = self._graph
        return ca.Function(f"scurve_{self.kind}", [g.dz, g.p], [g.e, g.sigma], ["dz", "p"], ["e", "sigma"])

    @cached_property
    def signals(self) -> ca.Function:
        """CasADi Function (dz [m], p) ↦ (e_F, Σ signal): Σ = sum_gain·|gain|·[(1 + κ)P_AC + (1 − κ)P_BD] + sum_offset,
        the signal VA + VB + VC + VD (or a measured sum) in volts, for one point."""
        g = self._graph
        return ca.Function(f"scurve_{self.kind}_signals", [g.dz, g.p], [g.e, g.s], ["dz", "p"], ["e", "s"])

    @cached_property
    def fast_signals(self) -> ca.Function:
        """:attr:`signals`, natively compiled when possible; numeric only."""
        return _fast(self.kind, "signals")

    @cached_property
    def fast_function(self) -> ca.Function:
        """:attr:`function`, natively compiled when a C compiler is available (:mod:`greybox.compiled`); numeric only."""
        return _fast(self.kind, "values")

    @cached_property
    def fast_gradient(self) -> ca.Function:
        """(dz, p) ↦ (e_F, ∂e_F/∂p) for one point, natively compiled when possible; numeric only."""
        return _fast(self.kind, "gradient")

    @cached_property
    def fast_gradients(self) -> ca.Function:
        """(dz, p) ↦ (e_F, Σ signal, ∂e_F/∂p, ∂Σ/∂p) for one point, natively compiled when possible; numeric only."""
        return _fast(self.kind, "gradients")

    @cached_property
    def fast_knots(self) -> ca.Function:
        """(dz, p) ↦ (v, ∂v/∂p) with v = (e_F, ∂e_F/∂Δz, Σ signal, ∂Σ/∂Δz) at one point: the values and slopes a
        cubic Hermite knot holds, and their parameter Jacobian (4 × N_PARAMETERS); natively compiled when possible."""
        return _fast(self.kind, "knots")

    @cached_property
    def fast_knot_values(self) -> ca.Function:
        """(dz, p) ↦ v of :attr:`fast_knots` alone, natively compiled when possible."""
        return _fast(self.kind, "knot_values")

    @cached_property
    def _mapped_cache(self) -> dict:
        return {}

    def mapped(self, n: int) -> ca.Function:
        """:attr:`fast_function` mapped over n points (cached): (dz 1×n, p N_PARAMETERS×n) ↦ (e 1×n, Σ 1×n)."""
        if n not in self._mapped_cache:
            self._mapped_cache[n] = self.fast_function.map(n, "serial")
        return self._mapped_cache[n]

    def full_parameters(self, values=None) -> np.ndarray:
        """The full parameter vector for ``values``: a dict by name, a free vector, a full vector, or None."""
        if values is not None and not isinstance(values, dict) and np.size(values) == len(self.parameters) != self.parameters.d0:
            return np.asarray(values, dtype=float).reshape(-1).copy()
        return self.parameters.full_vector(values)

    def evaluate(self, dz, values=None) -> np.ndarray:
        """e_F at the displacements dz (metres), for parameter ``values`` (a dict by name, a free vector, or None)."""
        return self.evaluate_all(dz, values)[0]

    def evaluate_signals(self, dz, values=None) -> tuple[np.ndarray, np.ndarray]:
        """(e_F, Σ signal) in volts at dz (metres): what a CSV's e_F and VA + VB + VC + VD columns hold."""
        dz = np.atleast_1d(np.asarray(dz, dtype=float))
        p = self.full_parameters(values)
        e, s = self.fast_signals.map(dz.size, "serial")(dz[None, :], np.repeat(p[:, None], dz.size, axis=1))
        return np.array(e).ravel(), np.array(s).ravel()

    def evaluate_all(self, dz, values=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(e_F, Σ, e_F/Σ) at dz (metres), Σ = P_AC + P_BD the fraction of the beam on the detector; e_F/Σ uses the
        offset-free difference (1 + κ)P_AC − (1 − κ)P_BD."""
        dz = np.atleast_1d(np.asarray(dz, dtype=float))
        p = self.full_parameters(values)
        e, sigma = self.mapped(dz.size)(dz[None, :], np.repeat(p[:, None], dz.size, axis=1))
        e, sigma = np.array(e).ravel(), np.array(sigma).ravel()
        offset = p[self.parameters.names.index("offset")]
        gain = p[self.parameters.names.index("gain")]
        with np.errstate(divide="ignore", invalid="ignore"):
            normalised = (e - offset) / gain / sigma
        return e, sigma, normalised
