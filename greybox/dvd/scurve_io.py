"""CSV readers with validation: measured S-curves.

An S-curve file has a header row, a Δz column named ``dz_um``, ``dz_nm``, ``dz_mm``, ``dz_m``, or ``dz`` together with an
explicit unit, and either an ``e_F`` column (with an optional ``sum`` column, a separately amplified sum signal Σ) or the
four quadrant columns ``VA, VB, VC, VD`` (then e_F = (VA + VC) − (VB + VD) and Σ = VA + VB + VC + VD). Column names are
matched without regard to case or surrounding spaces; a unit in the header (``dz [um]``, ``dz (µm)``, ``dz/µm``,
``e_F [V]``) is read, and the CSV dialect (comma, semicolon, tab, whitespace, decimal commas, BOM, CRLF) is sniffed by
:func:`greybox.inputs.read_numeric_csv`.

:class:`SCurveData` holds Δz in metres and validates on construction (:func:`check_curve`: the one home of the checks
a curve passes before a fit); :meth:`SCurveData.from_arrays` takes Δz in a named unit.

:func:`noise_level` estimates white noise from a local-polynomial residual variance.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from greybox.columns import check_roles, rename
from greybox.errors import InputError
from greybox.inputs import describe_header, read_numeric_csv
from greybox.limits import MAX_SCURVE_POINTS

__all__ = ["SCurveData", "read_scurve_csv", "COLUMN_ROLES", "column_roles", "noise_level", "check_curve", "dz_unit",
           "DZ_UNITS", "MIN_POINTS", "MIN_SPAN", "MAX_SPAN"]

DZ_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9}


def unit_label(unit: str) -> str:
    """A Δz unit as printed (``"um"`` → ``"µm"``; the others as they are).

    Parameters
    ----------
    unit : str
        A key of DZ_UNITS.

    Returns
    -------
    str
    """
    return "µm" if unit in ("um", "μm") else unit


MIN_POINTS = 20
MIN_SPAN = 0.1e-6  # the plausible Δz span of a focus sweep, metres: 0.1 µm …
MAX_SPAN = 10e-3  # … 10 mm
VOLTS = ("v", "volt", "volts")


def dz_unit(unit: object) -> str:
    """The canonical Δz unit name (``"m"``, ``"mm"``, ``"um"``, ``"nm"``) of ``unit`` (µm and μm read as um).

    Parameters
    ----------
    unit : str
        A unit name.

    Returns
    -------
    str

    Raises
    ------
    InputError
        When the unit is not one of m, mm, um (µm), nm.
    """
    name = str(unit).strip().replace("µ", "u").replace("μ", "u") if isinstance(unit, str) else None
    if name not in DZ_UNITS:
        raise InputError(f"Δz unit {unit!r}: expected one of m, mm, um (µm), nm")
    return name


@dataclass(frozen=True)
class SCurveData:
    """A measured S-curve, validated on construction.

    ``dz`` is in **metres** whatever ``unit`` says (``unit`` is only how reports show Δz): to give Δz in another unit
    use :meth:`from_arrays` (or ``fit_scurve(dz, e, unit=...)``). Construction refuses what is not a focus sweep: Δz
    not 1-D, increasing and finite, a span outside 0.1 µm … 10 mm, e_F (Σ, quadrants) of another length or not finite,
    fewer than 20 points, a flat or one-signed e_F (no positive and negative peak about its baseline).

    Attributes
    ----------
    dz : numpy.ndarray
        Δz in metres, increasing (sorted and unique).
    e : numpy.ndarray
        e_F in volts.
    sigma : numpy.ndarray or None
        The Σ signal in volts, when the file gives the quadrants or a ``sum`` column.
    unit : str
        The unit Δz is reported in (m, mm, um, nm): the file's.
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
    sigma: np.ndarray | None = None
    unit: str = "m"
    source: str = "<data>"
    warnings: tuple[str, ...] = field(default=())
    quadrants: np.ndarray | None = None
    sum_kind: str | None = None

    def __repr__(self) -> str:
        k = self.scale
        signals = "e_F" + ("" if self.sigma is None else f" and Σ ({self.sum_kind})")
        return (f"<SCurveData: {self.dz.size} points of {Path(self.source).name}, Δz {self.dz[0] / k:g} … "
                f"{self.dz[-1] / k:g} {self.unit_label}, {signals}>")

    def __post_init__(self):
        unit = dz_unit(self.unit)
        object.__setattr__(self, "unit", unit)
        shown = unit if unit != "m" else "um"  # metres given as metres: the usual mistake is a µm column
        hint = (": SCurveData(dz=...) takes metres" + (f" whatever unit={unit!r} says" if unit != "m" else "")
                + f"; for Δz in {unit_label(shown)} use SCurveData.from_arrays(dz, e, unit={shown!r}) or "
                f"fit_scurve(dz, e, unit={shown!r})")
        dz = _vector(self.source, "Δz", self.dz)
        e = _vector(self.source, "e_F", self.e, size=dz.size)
        sigma = None if self.sigma is None else _vector(self.source, "Σ", self.sigma, size=dz.size)
        quadrants = None
        if self.quadrants is not None:
            quadrants = np.asarray(self.quadrants, dtype=float)
            if quadrants.shape != (dz.size, 4) or not np.all(np.isfinite(quadrants)):
                raise InputError(f"{self.source}: quadrants must be a finite {dz.size} × 4 array (VA, VB, VC, VD), got "
                                 f"shape {quadrants.shape}")
        if np.any(np.diff(dz) <= 0):
            raise InputError(f"{self.source}: Δz must be increasing without repeats (SCurveData.from_arrays sorts and "
                             "averages repeated Δz)")
        check_curve(self.source, dz, e, "m", hint)
        object.__setattr__(self, "dz", dz)
        object.__setattr__(self, "e", e)
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "quadrants", quadrants)
        if self.sum_kind not in (None, "quadrants", "column"):
            raise InputError(f"{self.source}: sum_kind must be None, 'quadrants' or 'column', got {self.sum_kind!r}")
        if sigma is None:
            object.__setattr__(self, "sum_kind", None)
        elif self.sum_kind is None:
            object.__setattr__(self, "sum_kind", "quadrants" if quadrants is not None else "column")

    @classmethod
    def from_arrays(cls, dz: ArrayLike, e: ArrayLike | None, *, unit: str = "um", sum: ArrayLike | None = None,
                    quadrants: ArrayLike | None = None, source: str = "<arrays>") -> SCurveData:
        """An S-curve from arrays, Δz in ``unit``: sorted by Δz (repeated Δz averaged, both noted in ``warnings``) and
        validated.

        Parameters
        ----------
        dz : array_like
            Δz in ``unit``.
        e : array_like
            e_F in volts (with ``quadrants``: None, then e_F = (VA + VC) − (VB + VD)).
        unit : {"um", "nm", "mm", "m"}
            The unit of ``dz`` (µm by default).
        sum : array_like, optional
            A separately amplified sum signal Σ in volts (fitted with its own gain and offset).
        quadrants : array_like, optional
            N × 4 quadrant signals VA, VB, VC, VD in volts; then Σ is their sum (the same channel gains as e_F).
        source : str
            A name for messages and reports.

        Returns
        -------
        SCurveData

        Raises
        ------
        InputError
            Naming the unit: Δz span outside 0.1 µm … 10 mm, arrays of different lengths or not finite, fewer than 20
            distinct points, a flat or one-signed e_F; or ``e`` and ``quadrants`` both given or both missing, or
            ``sum`` with ``quadrants``.
        """
        unit = dz_unit(unit)
        raw = _vector(source, f"Δz ({unit})", dz)
        warnings: list[str] = []
        quad = kind = None
        if quadrants is not None:
            if e is not None or sum is not None:
                raise InputError(f"{source}: give the quadrants VA..VD (e_F and Σ come from them) or e_F (and sum), "
                                 "not both")
            quad = np.asarray(quadrants, dtype=float)
            if quad.ndim != 2 or quad.shape != (raw.size, 4):
                raise InputError(f"{source}: quadrants must be an N × 4 array (VA, VB, VC, VD) with N = {raw.size} "
                                 f"rows like Δz, got shape {quad.shape}")
            if not np.all(np.isfinite(quad)):
                raise InputError(f"{source}: the quadrant signals have non-finite values (NaN or inf)")
            va, vb, vc, vd = quad.T
            signal, sigma, kind = (va + vc) - (vb + vd), va + vb + vc + vd, "quadrants"
        elif e is None:
            raise InputError(f"{source}: give e_F (or the quadrants VA..VD)")
        else:
            signal = _vector(source, "e_F", e, size=raw.size)
            sigma = None if sum is None else _vector(source, "Σ (sum)", sum, size=raw.size)
            kind = None if sigma is None else "column"
        metres = raw * DZ_UNITS[unit]
        _check_span(source, metres, unit, f"; is the unit right (unit={unit!r})?")
        if np.any(np.diff(metres) < 0):
            warnings.append(f"{source}: Δz is not sorted; rows were sorted by Δz")
        order = np.argsort(metres, kind="stable")
        metres, signal = metres[order], signal[order]
        sigma = None if sigma is None else sigma[order]
        quad = None if quad is None else quad[order]
        unique, inverse, counts = np.unique(metres, return_inverse=True, return_counts=True)
        if unique.size < metres.size:
            warnings.append(f"{source}: {metres.size - unique.size} duplicate Δz rows were averaged")
            signal = np.bincount(inverse, weights=signal) / counts
            sigma = None if sigma is None else np.bincount(inverse, weights=sigma) / counts
            if quad is not None:
                quad = np.stack([np.bincount(inverse, weights=q) / counts for q in quad.T], axis=1)
            metres = unique
        return cls(dz=metres, e=signal, sigma=sigma, unit=unit, source=str(source), warnings=tuple(warnings),
                   quadrants=quad, sum_kind=kind)

    @property
    def scale(self) -> float:
        """Metres per unit of the file's Δz column."""
        return DZ_UNITS[self.unit]

    @property
    def unit_label(self) -> str:
        """The Δz unit as printed on axes and in reports (µm for um)."""
        return unit_label(self.unit)


def _vector(source: str, what: str, values: object, size: int | None = None) -> np.ndarray:
    """A 1-D finite float array (a copy when the input was not already one), of ``size`` entries when given."""
    try:
        out = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{source}: {what} must be an array of numbers, got {type(values).__name__}") from None
    if out.ndim != 1:
        raise InputError(f"{source}: {what} must be 1-D, got shape {out.shape}")
    if size is not None and out.size != size:
        raise InputError(f"{source}: {what} has {out.size} values, Δz has {size}")
    bad = ~np.isfinite(out)
    if bad.any():
        raise InputError(f"{source}: {what} has {int(bad.sum())} non-finite values (NaN or inf), the first at index "
                         f"{int(np.argmax(bad))}")
    return out


def _check_span(source: str, dz: np.ndarray, unit: str, hint: str) -> None:
    """Δz (metres) must span 0.1 µm … 10 mm, a focus sweep; the message gives the span in ``unit`` and in metres."""
    if dz.size < 2:
        return  # too few points, refused as such
    span = float(np.ptp(dz))
    if not MIN_SPAN <= span <= MAX_SPAN:
        scale = DZ_UNITS[unit]
        shown = unit_label(unit)
        metres = "" if unit == "m" else f", {span:.3g} m"
        raise InputError(f"{source}: Δz spans {span / scale:.4g} {shown} ({float(dz.min()) / scale:.4g} … "
                         f"{float(dz.max()) / scale:.4g} {shown}{metres}); a focus sweep spans 0.1 µm to 10 mm{hint}")


def check_curve(source: str, dz: np.ndarray, e: np.ndarray, unit: str, hint: str = "") -> None:
    """The checks every S-curve passes before a fit (one home: the reader, :meth:`SCurveData.from_arrays` and the
    constructor): a Δz span of 0.1 µm … 10 mm, at least :data:`MIN_POINTS` points, and an e_F with a positive and a
    negative peak about its baseline.

    Parameters
    ----------
    source : str
        The file or data name, for messages.
    dz : numpy.ndarray
        Δz in metres, increasing.
    e : numpy.ndarray
        e_F in volts.
    unit : str
        The unit Δz is shown in.
    hint : str
        Appended to the span message.

    Raises
    ------
    InputError
        Naming the source (and the unit for the span).
    """
    if dz.size < MIN_POINTS:
        raise InputError(f"{source}: {dz.size} distinct Δz points; at least {MIN_POINTS} are needed")
    _check_span(source, dz, unit, hint)
    _check_s_shape(source, e, dz)


COLUMN_ROLES = ("dz", "e_F", "sum", "VA", "VB", "VC", "VD")
_ROLE_FAMILY = {"dz": ("dz", "dz_um", "dz_nm", "dz_mm", "dz_m"), "e_f": ("e_f", "ef")}


def column_roles(columns: Mapping[str, str] | None) -> dict[str, str]:
    """Checked ``columns`` of :func:`read_scurve_csv` (:func:`greybox.columns.check_roles` over
    :data:`COLUMN_ROLES`): role in lower case → the header's name for it.

    Parameters
    ----------
    columns : mapping, optional
        Role (one of :data:`COLUMN_ROLES`, any case) → column name.

    Returns
    -------
    dict
    """
    return check_roles(columns, COLUMN_ROLES)


def read_scurve_csv(path: str | Path, *, dz_unit: str | None = None, text: str | None = None,
                    columns: Mapping[str, str] | None = None) -> SCurveData:
    """Read and validate an S-curve CSV file.

    The dialect is sniffed (:func:`greybox.inputs.read_numeric_csv`: comma, semicolon, tab or whitespace separated,
    decimal commas, a byte-order mark, CRLF) and header units are read from the names: ``dz [um]``, ``dz (µm)``,
    ``dz/µm`` are ``dz_um``; ``e_F [V]`` is ``e_F``.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    dz_unit : {"m", "mm", "um", "nm"}, optional
        The unit of a plain ``dz`` column.
    text : str, optional
        The file's content, already read; ``path`` then only names it.
    columns : mapping, optional
        For a file whose header uses other names: role → the column's name as written (with or without its unit),
        e.g. ``{"dz": "Defocus [um]", "e_F": "FE"}``; roles ``dz``, ``e_F``, ``sum``, ``VA`` … ``VD``. A unit in the
        named column's header is read as usual (``Defocus [um]`` is in µm; without one, give ``dz_unit``); other
        columns that the default names would take for the same role are ignored.

    Returns
    -------
    SCurveData

    Raises
    ------
    InputError
        Naming the file and the row or column: unreadable file, no header, missing or ambiguous columns (with the
        header found and the accepted names), non-numeric cells, NaN or inf, fewer than 20 points, a Δz span outside
        0.1 µm … 10 mm, a flat or one-signed curve with no S shape.
    """
    path = Path(path)
    layout: dict = {}
    given = None if dz_unit is None else _unit_option(dz_unit)
    roles = column_roles(columns)

    def select(header) -> list[str]:
        names = rename(header, roles, path, families=_ROLE_FAMILY, label={r.lower(): r for r in COLUMN_ROLES})
        units = list(getattr(header, "units", [None] * len(header)))
        found = describe_header(header)
        index = {}
        for i, name in enumerate(names):
            if not name:
                continue
            if units[i] is not None and name == "dz":  # dz [um], dz (µm), dz/µm: the unit in the name
                try:
                    name = "dz_" + _unit_option(units[i])
                except InputError:
                    raise InputError(f"{path}: column {header.raw[i]!r}: Δz unit {units[i]!r} is not one of m, mm, "
                                     "um (µm), nm") from None
                units[i] = None
            name = name.replace("µ", "u").replace("μ", "u")
            if name in index:
                raise InputError(f"{path}: column {header[i].strip()!r} appears twice in the header ({found})")
            index[name] = i

        dz_columns = [n for n in ("dz_um", "dz_nm", "dz_mm", "dz_m", "dz") if n in index]
        if not dz_columns:
            raise InputError(f"{path}: missing Δz column: expected one of dz_um, dz_nm, dz_mm, dz_m, dz [um] (or "
                             f"dz (µm), dz/µm), or dz with its unit (dz_unit), or say which column it is "
                             f"(columns); {found}")
        if len(dz_columns) > 1:
            raise InputError(f"{path}: several Δz columns ({', '.join(dz_columns)}); keep one")
        dz_name = dz_columns[0]
        if dz_name == "dz":
            if given is None:
                raise InputError(f"{path}: column 'dz' has no unit: name it dz_um, dz_nm or dz_m (or dz [um]), or "
                                 "give its unit (dz_unit)")
            unit = given
        else:
            unit = dz_name[3:]
            if given is not None and DZ_UNITS[given] != DZ_UNITS[unit]:
                raise InputError(f"{path}: dz_unit {dz_unit} contradicts the column {header.raw[index[dz_name]]!r} "
                                 f"(in {unit_label(unit)})" if hasattr(header, "raw") else
                                 f"{path}: dz_unit {dz_unit} contradicts the column name {header[index[dz_name]]!r}")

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
            raise InputError(f"{path}: missing signal column: expected e_F, or the four columns VA, VB, VC, VD{hint}, "
                             f"or say which column it is (columns); {found}")
        for name in signal:
            unit_of = units[index[name]]
            if unit_of is not None and unit_of.strip().lower() not in VOLTS:
                raise InputError(f"{path}: column {header.raw[index[name]]!r}: {name if name != 'e_f' else 'e_F'} must "
                                 f"be in volts (V), the header says {unit_of!r}")
        layout.update(unit=unit, signal=signal)
        return [header[index[name]] for name in (dz_name, *signal)]

    # numpy's parser on the common path, the cell-by-cell reader (naming line and column) for a bad file
    _, values = read_numeric_csv(path, select=select, example="dz_um, e_F, ...", max_rows=MAX_SCURVE_POINTS, text=text)
    unit, signal = layout["unit"], layout["signal"]
    if len(signal) == 4:
        return SCurveData.from_arrays(values[:, 0], None, unit=unit, quadrants=values[:, 1:], source=str(path))
    return SCurveData.from_arrays(values[:, 0], values[:, 1], unit=unit,
                                  sum=values[:, 2] if len(signal) == 2 else None, source=str(path))


def _unit_option(unit: str) -> str:
    try:
        return dz_unit(unit)
    except InputError:
        raise InputError(f"dz_unit {unit!r}: expected one of m, mm, um, nm") from None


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


def _check_s_shape(path: str | Path, e: np.ndarray, dz: np.ndarray) -> None:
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
