"""CSV readers with validation: measured S-curves.

An S-curve file has a header row, a Δz column named ``dz_um``, ``dz_nm``, ``dz_mm``, ``dz_m``, or ``dz`` together with an
explicit unit, and either an ``e_F`` column (with an optional ``sum`` column, a separately amplified sum signal Σ) or the
four quadrant columns ``VA, VB, VC, VD`` (then e_F = (VA + VC) − (VB + VD) and Σ = VA + VB + VC + VD). Column names are
matched without regard to case or surrounding spaces.

:func:`noise_level` estimates white noise from a local-polynomial residual variance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from greybox.errors import InputError
from greybox.inputs import read_numeric_csv
from greybox.limits import MAX_SCURVE_POINTS

__all__ = ["SCurveData", "read_scurve_csv", "noise_level", "DZ_UNITS", "MIN_POINTS"]

DZ_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9}
MIN_POINTS = 20


@dataclass(frozen=True)
class SCurveData:
    """A measured S-curve.

    Attributes
    ----------
    dz : numpy.ndarray
        Δz in metres, sorted and unique.
    e : numpy.ndarray
        e_F in volts.
    sigma : numpy.ndarray or None
        The Σ signal in volts, when the file gives the quadrants or a ``sum`` column.
    unit : str
        The file's Δz unit.
    source : str
        The file.
    warnings : tuple of str
        Sorting and averaging notes.
    quadrants : numpy.ndarray or None
        N × 4 array of VA, VB, VC, VD when the file gives them.
    sum_kind : {None, "quadrants", "column"}
        Where Σ comes from: the quadrant sum (the same channel gains as e_F) or a separate ``sum`` column.
    """

    dz: np.ndarray
    e: np.ndarray
    sigma: np.ndarray | None
    unit: str
    source: str = "<data>"
    warnings: tuple[str, ...] = field(default=())
    quadrants: np.ndarray | None = None
    sum_kind: str | None = None

    def __post_init__(self):
        if self.sigma is not None and self.sum_kind is None:
            object.__setattr__(self, "sum_kind", "quadrants" if self.quadrants is not None else "column")

    @property
    def scale(self) -> float:
        """Metres per unit of the file's Δz column."""
        return DZ_UNITS[self.unit]

    def dz_in_unit(self) -> np.ndarray:
        """Δz in the file's unit.

        """
        return self.dz / self.scale


def read_scurve_csv(path: str | Path, *, dz_unit: str | None = None, text: str | None = None) -> SCurveData:
    """Read and validate an S-curve CSV file.
    Raises
    ------
    InputError
        Naming the file and the row or column: unreadable file, no header, missing or ambiguous columns, non-numeric
        cells, NaN or inf, fewer than 20 points, a flat or one-signed curve with no S shape.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    dz_unit : {"m", "mm", "um", "nm"}, optional
        The unit of a plain ``dz`` column.
    text : str, optional
        The file's content, already read; ``path`` then only names it.

    Returns
    -------
    SCurveData
    """
    path = Path(path)
    layout: dict = {}

    def select(header: list[str]) -> list[str]:
        names = [c.lower() for c in header]
        index = {}
        for i, name in enumerate(names):
            if name in index:
                raise InputError(f"{path}: column {header[i].strip()!r} appears twice in the header")
            index[name] = i

        dz_columns = [n for n in ("dz_um", "dz_µm", "dz_nm", "dz_mm", "dz_m", "dz") if n in index]
        if not dz_columns:
            raise InputError(f"{path}: missing Δz column: expected one of dz_um, dz_nm, dz_mm, dz_m, or dz with its unit "
                             "(dz_unit)")
        if len(dz_columns) > 1:
            raise InputError(f"{path}: several Δz columns ({', '.join(dz_columns)}); keep one")
        dz_name = dz_columns[0]
        if dz_name == "dz":
            if dz_unit is None:
                raise InputError(f"{path}: column 'dz' has no unit: name it dz_um, dz_nm or dz_m, or give its unit "
                                 "(dz_unit)")
            unit = dz_unit
        else:
            unit = dz_name[3:]
            if dz_unit is not None and DZ_UNITS.get(dz_unit) != DZ_UNITS[unit.replace("µ", "u")]:
                raise InputError(f"{path}: dz_unit {dz_unit} contradicts the column name {dz_name!r}")
        unit = unit.replace("µ", "u")
        if unit not in DZ_UNITS:
            raise InputError(f"dz_unit {unit!r}: expected one of m, mm, um, nm")

        quadrants = ("va", "vb", "vc", "vd")
        if "e_f" in index or "ef" in index:
            signal = ["e_f" if "e_f" in index else "ef"] + (["sum"] if "sum" in index else [])
        elif all(q in index for q in quadrants):
            if "sum" in index:
                raise InputError(f"{path}: both VA..VD and a sum column: give the quadrants (Σ is their sum) or e_F "
                                 "and sum")
            signal = list(quadrants)
        else:
            have = [q.upper() for q in quadrants if q in index]
            hint = f" (found only {', '.join(have)})" if have else ""
            raise InputError(f"{path}: missing signal column: expected e_F, or the four columns VA, VB, VC, VD{hint}")
        layout.update(unit=unit, signal=signal)
        return [header[index[name]] for name in (dz_name, *signal)]

    # numpy's parser on the common path, the cell-by-cell reader (naming line and column) for a bad file
    _, values = read_numeric_csv(path, select=select, example="dz_um, e_F, ...", max_rows=MAX_SCURVE_POINTS, text=text)
    unit, signal = layout["unit"], layout["signal"]

    warnings: list[str] = []
    dz = values[:, 0] * DZ_UNITS[unit]
    quad = None
    if len(signal) == 4:
        quad = values[:, 1:]
        va, vb, vc, vd = quad.T
        e, sigma, kind = (va + vc) - (vb + vd), va + vb + vc + vd, "quadrants"
    else:
        e = values[:, 1]
        sigma, kind = (values[:, 2], "column") if len(signal) == 2 else (None, None)
    if np.any(np.diff(dz) < 0):
        warnings.append(f"{path}: Δz is not sorted; rows were sorted by Δz")
    order = np.argsort(dz, kind="stable")
    dz, e = dz[order], e[order]
    sigma = None if sigma is None else sigma[order]
    quad = None if quad is None else quad[order]
    unique, inverse, counts = np.unique(dz, return_inverse=True, return_counts=True)
    if unique.size < dz.size:
        warnings.append(f"{path}: {dz.size - unique.size} duplicate Δz rows were averaged")
        e = np.bincount(inverse, weights=e) / counts
        sigma = None if sigma is None else np.bincount(inverse, weights=sigma) / counts
        if quad is not None:
            quad = np.stack([np.bincount(inverse, weights=q) / counts for q in quad.T], axis=1)
        dz = unique
    if dz.size < MIN_POINTS:
        raise InputError(f"{path}: {dz.size} distinct Δz points; at least {MIN_POINTS} are needed")
    _check_s_shape(path, e, dz)
    return SCurveData(dz=dz, e=e, sigma=sigma, unit=unit, source=str(path), warnings=tuple(warnings), quadrants=quad,
                      sum_kind=kind)


NOISE_HALF_WINDOW = 4
NOISE_DEGREE = 3
NOISE_MAX_WINDOWS = 20_000


def noise_level(e: np.ndarray, x: np.ndarray | None = None) -> float:
    """White-noise standard deviation of ``e`` sampled at ``x`` (uniform when None): a local-polynomial residual
    variance.

    At every interior point i a cubic is fitted by least squares to the 2m + 1 = 9 points around it; the residual at
    the centre, r_i = e_i − ê_i, has variance σ²(1 − H_ii) for white noise (H the window's hat matrix, a projection),
    so σ̂² = mean(r_i² / (1 − H_ii)). A smooth curve that a cubic follows over 9 points adds nothing; a curve sampled
    too coarsely for that biases σ̂ upwards (on S-curves, by under 2 % when the peak spacing spans 50 points or more —
    tested). Against the MAD of second differences it uses every residual, not their median: the spread of σ̂/σ is
    0.037 against 0.074 on 400 points. At most 20 000 evenly spread windows are used (linear cost). Returns 0 for
    fewer than 2m + 2 points.
    """
    e = np.asarray(e, dtype=float).ravel()
    n, m = e.size, NOISE_HALF_WINDOW
    if n < 2 * m + 2:
        return 0.0
    x = np.arange(n, dtype=float) if x is None else np.asarray(x, dtype=float).ravel()
    centres = np.arange(m, n - m)
    if centres.size > NOISE_MAX_WINDOWS:
        centres = centres[np.linspace(0, centres.size - 1, NOISE_MAX_WINDOWS).round().astype(int)]
    index = centres[:, None] + np.arange(-m, m + 1)[None, :]
    local = x[index] - x[centres][:, None]
    local = local / np.maximum(np.abs(local).max(axis=1, keepdims=True), 1e-300)
    Q, _ = np.linalg.qr(local[..., None] ** np.arange(NOISE_DEGREE + 1))  # K × (2m+1) × (degree+1), orthonormal
    window = e[index]
    smooth = np.einsum("kwd,kd->kw", Q[:, m : m + 1, :], np.einsum("kwd,kw->kd", Q, window))[:, 0]
    leverage = np.einsum("kd,kd->k", Q[:, m, :], Q[:, m, :])
    return float(np.sqrt(np.mean((window[:, m] - smooth) ** 2 / (1.0 - leverage))))


def _check_s_shape(path: Path, e: np.ndarray, dz: np.ndarray) -> None:
    span = float(e.max() - e.min())
    if span <= 1e-12 * max(1.0, float(np.abs(e).max())):
        raise InputError(f"{path}: e_F is flat (all values {e[0]:g}); no S-curve to fit")
    tail = max(2, e.size // 10)
    baseline = float(np.median(np.concatenate([e[:tail], e[-tail:]])))
    threshold = max(4 * noise_level(e, dz), 0.05 * span)
    if not (e.max() - baseline > threshold and baseline - e.min() > threshold):
        side = "positive" if e.max() - baseline > threshold else "negative"
        raise InputError(
            f"{path}: e_F has only a {side} lobe about its baseline {baseline:g}; an S-curve needs a positive and a negative peak"
        )
