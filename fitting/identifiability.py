"""What a record determines: the eigen-directions of the Fisher information in relative (log) parameters.

An estimate's information matrix 𝓘 (d0 × d0, in the parameters' own units: JᵀWJ/σ̂² of an output-error fit, the
inverse of its covariance; or Γ'θᵀ F(N)⁻¹ Γ'θ / σ̂² of a recursive run, F the adaptation gain of RLS-2 (2.29)) is
scaled to relative parameters, 𝓘_rel = D 𝓘 D with D = diag|θ̂| — a step of 1 in a scaled parameter is a relative
change of 100 %, i.e. a step in log θ. Its eigen-decomposition 𝓘_rel = Σ λ_j v_j v_jᵀ gives the directions the record
determines: along v_j the standard error is σ_j = 1/√λ_j, and since the coordinates are log θ, the direction v_j is
the product of powers Π θ_i^{v_ij}. The exponents are shown as small whole numbers when they are close to them
(v ∝ (2, 0, 1) is f0²·sens), and the σ reported for a combination is computed for the exponents shown, c, as
σ² = Σ_j (cᵀv_j)² / λ_j (infinite when c leans on a direction the record does not see).

A parameter is *determined* when its relative σ is at most ``tolerance`` (10 % by default). Above it, parameters that
are correlated (|ρ| ≥ 0.99) are named in pairs, "a and b are not separately determined (ρ = −1.000)"; such a pair, or
a relative σ above ``limit`` (100 %: the record does not tell the parameter's size), makes a parameter *undetermined*,
and a verdict built on the report is not "converged". A parameter in between is named as determined only to its σ (a
note). The simplest products of the imprecise parameters that the record determines to ``tolerance`` are given with
their σ. Correlations come from
the covariance with the unseen directions regularised (λ ≥ 10⁻¹⁶ λ_max): a direction the record does not see at all
makes the parameters along it correlated by ±1, which is the limit of a nearly singular 𝓘.

For a Gaussian record the σ are the Cramér–Rao bound of that record (the information's inverse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Identifiability", "identifiability", "TOLERANCE", "CORRELATED", "combination_text"]

TOLERANCE = 0.10  # a parameter is determined when σ/|θ̂| is at most this
LIMIT = 1.0  # above this σ/|θ̂| the record does not tell the parameter's size: undetermined
CORRELATED = 0.99  # undetermined parameters this correlated are named as a pair
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def combination_text(names, exponents) -> str:
    """Π name^e as text, e.g. ``f0_hz²·sens_mm_per_V`` (exponent 1 omitted, whole exponents as superscripts)."""
    parts = []
    for name, e in zip(names, exponents):
        if e == 0:
            continue
        if float(e).is_integer():
            power = "" if e == 1 else str(int(e)).translate(_SUPERSCRIPT)
        else:
            power = f"^{e:.3g}"
        parts.append(name + power)
    return "·".join(parts) if parts else "1"


def _exponents(v: np.ndarray, spread=None, sigma: float = math.inf) -> np.ndarray:
    """Readable exponents ∝ v: small whole numbers (at most 4, a common denominator up to 4 tried) when their
    combination is determined nearly as well as v's (σ per unit length at most 3 × ``sigma``, by ``spread``); else v
    scaled to its largest entry 1, to 2 decimals. Entries below 5 % of the largest are dropped; the first one kept is
    positive."""
    big = np.max(np.abs(v))
    significant = np.abs(v) >= 0.05 * big
    v = np.where(significant, v, 0.0)
    v = v * np.sign(v[np.argmax(significant)])
    smallest = np.min(np.abs(v[significant]))
    for q in (1, 2, 3, 4):
        e = np.round(v / smallest * q)
        if np.max(np.abs(e)) <= 4 and e @ v / (np.linalg.norm(e) * np.linalg.norm(v)) >= 0.999 and (
                spread is None or spread(e) / np.linalg.norm(e) <= 3 * sigma):
            return e
    return np.round(v / big, 2)


@dataclass(repr=False)
class Identifiability:
    """The identifiability of θ from one record.

    Attributes
    ----------
    names : tuple of str
        The free parameters.
    theta : numpy.ndarray
        θ̂.
    relative_std : numpy.ndarray
        σ(θ_i)/|θ̂_i| (inf where the record does not see θ_i at all).
    correlation : numpy.ndarray
        d0 × d0.
    directions : list of dict
        One per eigen-direction, best determined first: ``eigenvalue`` (of 𝓘_rel), ``vector`` (unit, in log θ),
        ``exponents`` (readable, ∝ vector), ``combination`` (its text), ``relative_std`` (of the combination shown).
    determined : list of str
        The parameters whose relative σ is at most ``tolerance``.
    undetermined : list of str
        The parameters the record does not determine: relative σ above ``limit``, or above ``tolerance`` and correlated
        (|ρ| ≥ 0.99) with another such parameter.
    imprecise : list of str
        The parameters whose relative σ is above ``tolerance`` (the undetermined ones included).
    combinations : list of dict
        The simplest products of powers of imprecise parameters that the record determines: ``combination``,
        ``exponents``, ``relative_std``.
    warnings : list of str
        One line per undetermined pair or parameter, and what the record does determine.
    tolerance : float
        The largest relative σ of a determined parameter.
    source : str
        Where the information came from ("JᵀWJ", "F(N)⁻¹", ...).
    """

    names: tuple
    theta: np.ndarray
    relative_std: np.ndarray
    correlation: np.ndarray
    directions: list
    determined: list
    undetermined: list
    imprecise: list = field(default_factory=list)
    combinations: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    tolerance: float = TOLERANCE
    source: str = "JᵀWJ"

    @property
    def all_determined(self) -> bool:
        """Every parameter is determined."""
        return not self.undetermined

    def summary(self) -> str:
        """The undetermined and imprecise parameters and the combinations the record determines, in one sentence ('' when
        all are determined)."""
        return "; ".join(self.warnings)

    def failures(self) -> str:
        """What fails a verdict, in one sentence ('' when every parameter is determined): the undetermined parameters
        and pairs, and the combinations of undetermined parameters the record does determine (the 'determined only
        to' notes are left to the warnings)."""
        if self.all_determined:
            return ""
        undetermined = set(self.undetermined)
        keep = [w for w in self.warnings if "are not separately determined" in w or " is not determined (" in w]
        for c in self.combinations:
            if any(e != 0 and n in undetermined for n, e in zip(self.names, c["exponents"])):
                keep.append(f"{c['combination']} is, σ {100 * c['relative_std']:.2g} %")
        return "; ".join(keep)

    def notes(self) -> str:
        """The rest of :meth:`summary` once :meth:`failures` is taken out ('' when none)."""
        failing = set(self.failures().split("; "))
        return "; ".join(w for w in self.warnings if w not in failing)

    def text(self) -> str:
        """The report's identifiability lines: σ per parameter, the directions, the warnings."""
        pct = lambda s: "not seen" if not math.isfinite(s) else f"{100 * s:.3g} %"  # noqa: E731
        lines = [f"  identifiability ({self.source}, relative σ; determined when ≤ {100 * self.tolerance:.3g} %): "
                 + ", ".join(f"{n} {pct(s)}" for n, s in zip(self.names, self.relative_std))]
        if self.undetermined or self.imprecise:  # the directions say what the record sees; all determined: σ says it
            for d in self.directions:
                lines.append(f"    direction {d['combination']:<28} σ {pct(d['relative_std'])}")
        for w in self.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The JSON: relative σ per parameter, the correlation, the directions, determined/undetermined, warnings."""
        finite = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
        return {"source": self.source, "tolerance": self.tolerance,
                "relative_std": {n: finite(s) for n, s in zip(self.names, self.relative_std)},
                "correlation": [[finite(v) for v in row] for row in self.correlation],
                "directions": [{"combination": d["combination"],
                                "exponents": dict(zip(self.names, map(float, d["exponents"]))),
                                "relative_std": finite(d["relative_std"]), "eigenvalue": float(d["eigenvalue"]),
                                "vector": [float(v) for v in d["vector"]]} for d in self.directions],
                "determined": list(self.determined), "undetermined": list(self.undetermined),
                "imprecise": list(self.imprecise),
                "combinations": [{"combination": c["combination"], "exponents": dict(zip(self.names, c["exponents"])),
                                  "relative_std": c["relative_std"]} for c in self.combinations],
                "warnings": list(self.warnings)}


def identifiability(information: ArrayLike, theta: ArrayLike, names, *, tolerance: float = TOLERANCE,
                    limit: float = LIMIT, source: str = "JᵀWJ") -> Identifiability:
    """The identifiability of θ from the information matrix of an estimate (see the module's docstring).

    Parameters
    ----------
    information : array_like
        𝓘 (d0 × d0), the inverse covariance of θ̂ in the parameters' own units.
    theta : array_like
        θ̂ (a parameter at 0 is scaled by 1: absolute rather than relative).
    names : sequence of str
        The parameters' names.
    tolerance : float
        The largest relative σ of a determined parameter.
    limit : float
        The relative σ above which a parameter is undetermined on its own.
    source : str
        The information's name for the report.

    Returns
    -------
    Identifiability
    """
    theta = np.asarray(theta, dtype=float).ravel()
    names = tuple(names)
    H = np.asarray(information, dtype=float)
    scale = np.where(np.abs(theta) > 0, np.abs(theta), 1.0)
    Hr = H * np.outer(scale, scale)
    Hr = 0.5 * (Hr + Hr.T)
    if not np.all(np.isfinite(Hr)):
        Hr = np.zeros_like(Hr)
    lam, V = np.linalg.eigh(Hr)
    lam, V = lam[::-1], V[:, ::-1]  # best determined first
    top = max(float(lam[0]), 0.0) if lam.size else 0.0
    seen = lam > 1e-13 * top if top > 0 else np.zeros(lam.size, bool)

    def spread(c: np.ndarray) -> float:
        """σ of cᵀ log θ: Σ (cᵀv_j)²/λ_j, inf when c leans on an unseen direction."""
        proj = V.T @ c
        if np.any(np.abs(proj[~seen]) > 1e-6 * max(1.0, float(np.linalg.norm(c)))):
            return math.inf
        return float(math.sqrt(np.sum(proj[seen] ** 2 / lam[seen])))

    eye = np.eye(theta.size)
    rel = np.array([spread(eye[i]) for i in range(theta.size)])
    floor = max(top, 1e-300) * 1e-16
    cov = (V / np.maximum(lam, floor)) @ V.T
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    directions = []
    for j in range(theta.size):
        e = _exponents(V[:, j], spread, 1 / math.sqrt(lam[j]) if seen[j] else math.inf)
        directions.append({"eigenvalue": float(lam[j]), "vector": V[:, j].copy(), "exponents": e,
                           "combination": combination_text(names, e), "relative_std": spread(e)})
    determined = [n for n, s in zip(names, rel) if s <= tolerance]
    imprecise = [n for n, s in zip(names, rel) if not s <= tolerance]
    pairs = [(i, j) for i in range(theta.size) for j in range(i + 1, theta.size)
             if names[i] in imprecise and names[j] in imprecise and abs(corr[i, j]) >= CORRELATED]
    paired = {k for pair in pairs for k in pair}
    undetermined = [n for i, n in enumerate(names) if n in imprecise and (i in paired or not rel[i] <= limit)]
    combos = [] if not imprecise else [
        {"combination": combination_text(names, c), "exponents": [float(v) for v in c], "relative_std": sigma}
        for c, sigma in _combinations(names, rel, directions, imprecise, tolerance)]
    warnings = _warnings(names, rel, corr, imprecise, pairs, limit, combos)
    return Identifiability(names=names, theta=theta, relative_std=rel, correlation=corr, directions=directions,
                           determined=determined, undetermined=undetermined, imprecise=imprecise, combinations=combos,
                           warnings=warnings, tolerance=tolerance, source=source)


def _warnings(names, rel, corr, imprecise, pairs, limit, combos) -> list[str]:
    if not imprecise:
        return []
    out = []
    for i, j in pairs:
        rho = f"{corr[i, j]:.3f}".replace("-", "−")
        out.append(f"{names[i]} and {names[j]} are not separately determined (ρ = {rho})")
    paired = {k for pair in pairs for k in pair}
    for i, name in enumerate(names):
        if name in imprecise and i not in paired:
            if not math.isfinite(rel[i]):
                out.append(f"{name} is not determined (not seen)")
            elif rel[i] > limit:
                out.append(f"{name} is not determined (σ {100 * rel[i]:.2g} %)")
            else:
                out.append(f"{name} is determined only to σ {100 * rel[i]:.2g} %")
    for c in combos:
        out.append(f"{c['combination']} is, σ {100 * c['relative_std']:.2g} %")
    return out


def _combinations(names, rel, directions, undetermined, tolerance) -> list[tuple[np.ndarray, float]]:
    """The simplest products of powers (whole exponents −2 … 2) of imprecise parameters that the record determines
    (σ ≤ tolerance), independent of each other and of the determined parameters: as many as the determined directions
    allow. Candidates are taken simplest first (fewest parameters, smallest exponents); σ is the combination's own."""
    d0 = len(names)
    good = [d for d in directions if d["relative_std"] <= tolerance]
    rank_target = len(good)
    basis = [np.eye(d0)[i] for i in range(d0) if rel[i] <= tolerance]
    if len(basis) >= rank_target:
        return []
    V = np.array([d["vector"] for d in directions]).T
    lam = np.array([d["eigenvalue"] for d in directions])
    top = max(float(lam.max()), 0.0) if lam.size else 0.0
    seen = lam > 1e-13 * top if top > 0 else np.zeros(lam.size, bool)
    bad = [i for i, n in enumerate(names) if n in undetermined]
    if len(bad) > 8:  # 5^8 candidates at most: beyond, the eigen-directions alone
        cands = [d["exponents"] for d in good]
    else:
        grid = np.array(np.meshgrid(*[np.arange(-2, 3)] * len(bad), indexing="ij")).reshape(len(bad), -1).T
        cands = []
        for g in grid:
            nz = np.flatnonzero(g)
            if nz.size < 2 or g[nz[0]] < 0 or math.gcd(*map(int, np.abs(g[nz]))) != 1:
                continue
            c = np.zeros(d0)
            c[bad] = g
            cands.append(c)
        cands.sort(key=lambda c: (np.count_nonzero(c), np.abs(c).sum(), tuple(-np.abs(c))))
    out = []
    for c in cands:
        proj = V.T @ c
        if np.any(np.abs(proj[~seen]) > 1e-6 * np.linalg.norm(c)):
            continue
        sigma = float(math.sqrt(np.sum(proj[seen] ** 2 / lam[seen])))
        if sigma > tolerance:
            continue
        if np.linalg.matrix_rank(np.array(basis + [c]), tol=1e-9) <= len(basis):
            continue
        basis.append(c)
        out.append((c, sigma))
        if len(basis) >= rank_target:
            break
    return sorted(out, key=lambda item: item[1])
