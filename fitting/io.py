"""CSV readers with validation: measured S-curves.

An S-curve file has a header row, a Δz column named ``dz_um``, ``dz_nm``, ``dz_mm``, ``dz_m``, or ``dz`` together with an
explicit unit, and either an ``e_F`` column or the four quadrant columns ``VA, VB, VC, VD`` (then e_F = (VA + VC) −
(VB + VD) and Σ = VA + VB + VC + VD). Column names are matched without regard to case or surrounding spaces.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from greybox.errors import InputError
from greybox.inputs import read_document, read_text, read_toml

__all__ = ["SCurveData", "read_scurve_csv", "DZ_UNITS", "MIN_POINTS", "ClosedLoopData", "read_closed_loop_csv",
           "read_controller", "read_state_space_controller"]

DZ_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9}
MIN_POINTS = 20


@dataclass(frozen=True)
class SCurveData:
    """A measured S-curve: Δz in metres (sorted, unique), e_F, optional Σ, the file's Δz unit, and warnings."""

    dz: np.ndarray
    e: np.ndarray
    sigma: np.ndarray | None
    unit: str
    source: str = "<data>"
    warnings: tuple[str, ...] = field(default=())

    @property
    def scale(self) -> float:
        """Metres per unit of the file's Δz column."""
        return DZ_UNITS[self.unit]

    def dz_in_unit(self) -> np.ndarray:
        return self.dz / self.scale


def read_scurve_csv(path: str | Path, *, dz_unit: str | None = None) -> SCurveData:
    """Read and validate an S-curve CSV file.

    Raises
    ------
    InputError
        Naming the file and the row or column: unreadable file, no header, missing or ambiguous columns, non-numeric
        cells, NaN or inf, fewer than 20 points, a flat or one-signed curve with no S shape.
    """
    path = Path(path)
    header, data_rows = _read_table(path, example="dz_um, e_F, ...")
    names = [c.lower() for c in header]
    index = {}
    for i, name in enumerate(names):
        if name in index:
            raise InputError(f"{path}: column {header[i].strip()!r} appears twice in the header")
        index[name] = i

    dz_columns = [n for n in ("dz_um", "dz_µm", "dz_nm", "dz_mm", "dz_m", "dz") if n in index]
    if not dz_columns:
        raise InputError(f"{path}: missing Δz column: expected one of dz_um, dz_nm, dz_mm, dz_m, or dz with --dz-unit")
    if len(dz_columns) > 1:
        raise InputError(f"{path}: several Δz columns ({', '.join(dz_columns)}); keep one")
    dz_name = dz_columns[0]
    if dz_name == "dz":
        if dz_unit is None:
            raise InputError(f"{path}: column 'dz' has no unit: name it dz_um, dz_nm or dz_m, or pass --dz-unit")
        unit = dz_unit
    else:
        unit = dz_name[3:]
        if dz_unit is not None and DZ_UNITS.get(dz_unit) != DZ_UNITS[unit.replace("µ", "u")]:
            raise InputError(f"{path}: --dz-unit {dz_unit} contradicts the column name {dz_name!r}")
    unit = unit.replace("µ", "u")
    if unit not in DZ_UNITS:
        raise InputError(f"--dz-unit {unit!r}: expected one of m, mm, um, nm")

    quadrants = ("va", "vb", "vc", "vd")
    if "e_f" in index or "ef" in index:
        signal = ["e_f" if "e_f" in index else "ef"]
    elif all(q in index for q in quadrants):
        signal = list(quadrants)
    else:
        have = [q.upper() for q in quadrants if q in index]
        hint = f" (found only {', '.join(have)})" if have else ""
        raise InputError(f"{path}: missing signal column: expected e_F, or the four columns VA, VB, VC, VD{hint}")
    wanted = [dz_name, *signal]
    values = np.empty((len(data_rows), len(wanted)))
    for r, (number, row) in enumerate(data_rows):
        if len(row) != len(header):
            raise InputError(f"{path}: line {number}: {len(row)} fields, the header has {len(header)}")
        for c, name in enumerate(wanted):
            values[r, c] = _cell(path, number, header[index[name]], row[index[name]])

    warnings: list[str] = []
    dz = values[:, 0] * DZ_UNITS[unit]
    if len(signal) == 1:
        e, sigma = values[:, 1], None
    else:
        va, vb, vc, vd = values[:, 1:].T
        e, sigma = (va + vc) - (vb + vd), va + vb + vc + vd
    if np.any(np.diff(dz) < 0):
        warnings.append(f"{path}: Δz is not sorted; rows were sorted by Δz")
    order = np.argsort(dz, kind="stable")
    dz, e = dz[order], e[order]
    sigma = None if sigma is None else sigma[order]
    unique, inverse, counts = np.unique(dz, return_inverse=True, return_counts=True)
    if unique.size < dz.size:
        warnings.append(f"{path}: {dz.size - unique.size} duplicate Δz rows were averaged")
        e = np.bincount(inverse, weights=e) / counts
        sigma = None if sigma is None else np.bincount(inverse, weights=sigma) / counts
        dz = unique
    if dz.size < MIN_POINTS:
        raise InputError(f"{path}: {dz.size} distinct Δz points; at least {MIN_POINTS} are needed")
    _check_s_shape(path, e)
    return SCurveData(dz=dz, e=e, sigma=sigma, unit=unit, source=str(path), warnings=tuple(warnings))


def _cell(path: Path, line: int, column: str, text: str) -> float:
    """One finite number from a CSV cell; an InputError naming the line and column otherwise."""
    cell = text.strip()
    try:
        value = float(cell)
    except ValueError:
        raise InputError(f"{path}: line {line}, column {column.strip()!r}: {cell!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{path}: line {line}, column {column.strip()!r}: {cell} is not finite")
    return value


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def noise_level(e: np.ndarray) -> float:
    """Robust white-noise estimate from second differences, which cancel the curve's local slope:
    MAD(e[i+1] − 2e[i] + e[i−1]) / 0.6745 / √6."""
    d = np.diff(e, 2)
    return float(np.median(np.abs(d - np.median(d))) / 0.6745 / np.sqrt(6.0))


def _check_s_shape(path: Path, e: np.ndarray) -> None:
    span = float(e.max() - e.min())
    if span <= 1e-12 * max(1.0, float(np.abs(e).max())):
        raise InputError(f"{path}: e_F is flat (all values {e[0]:g}); no S-curve to fit")
    tail = max(2, e.size // 10)
    baseline = float(np.median(np.concatenate([e[:tail], e[-tail:]])))
    threshold = max(4 * noise_level(e), 0.05 * span)
    if not (e.max() - baseline > threshold and baseline - e.min() > threshold):
        side = "positive" if e.max() - baseline > threshold else "negative"
        raise InputError(
            f"{path}: e_F has only a {side} lobe about its baseline {baseline:g}; an S-curve needs a positive and a negative peak"
        )


@dataclass(frozen=True)
class ClosedLoopData:
    """A closed-loop record: excitation r and output y (SISO), optional u; from a CSV file."""

    r: np.ndarray
    y: np.ndarray
    u: np.ndarray | None
    source: str = "<data>"


def _read_table(path: Path, example: str = "r, y, ...") -> tuple[list[str], list[tuple[int, list[str]]]]:
    """The header (stripped) and the non-empty data rows with their line numbers."""
    text = read_text(path, what="CSV file", encoding="utf-8-sig")
    rows = [(i, row) for i, row in enumerate(csv.reader(text.splitlines()), start=1) if any(c.strip() for c in row)]
    if not rows:
        raise InputError(f"{path}: empty file, expected a header row and data")
    header = [c.strip() for c in rows[0][1]]
    if all(_is_number(c) for c in header):
        raise InputError(f"{path}: line {rows[0][0]}: expected a header row ({example}), found numbers")
    return header, rows[1:]


def read_closed_loop_csv(path: str | Path, *, min_samples: int = 0) -> ClosedLoopData:
    """Columns ``r`` and ``y`` (SISO) or ``r1..rm`` and ``y1..yp`` (MIMO; then r and y are m × N and p × N arrays),
    optional ``u`` (or ``u1..``), ``k``, ``t``. Every problem names the column or line."""
    path = Path(path)
    header, rows = _read_table(path)
    lower = [h.lower() for h in header]

    def numbered(prefix):
        found = sorted((int(h[len(prefix):]), h) for h in lower if h.startswith(prefix) and h[len(prefix):].isdigit())
        names = [h for _, h in found]
        if names and [i for i, _ in found] != list(range(1, len(found) + 1)):
            raise InputError(f"{path}: columns {', '.join(names)} must be numbered 1, 2, … without gaps")
        return names

    mimo = "r" not in lower and "y" not in lower and numbered("r") and numbered("y")
    if mimo:
        groups = {"r": numbered("r"), "y": numbered("y"), "u": numbered("u")}
    else:
        for name in ("r", "y"):
            if name not in lower:
                raise InputError(f"{path}: missing column {name!r} (or r1.., y1.. for a MIMO record)")
        groups = {c: [c] for c in ("r", "y", "u") if c in lower}
    wanted = [c for names in groups.values() for c in names]
    values = {c: np.empty(len(rows)) for c in wanted}
    for j, (line, row) in enumerate(rows):
        if len(row) != len(header):
            raise InputError(f"{path}: line {line}: {len(row)} fields, the header has {len(header)}")
        for c in wanted:
            values[c][j] = _cell(path, line, c, row[lower.index(c)])
    if len(rows) < max(min_samples, 2):
        raise InputError(f"{path}: {len(rows)} samples; at least {max(min_samples, 2)} (10·d0) are needed")
    stack = lambda key: (np.vstack([values[c] for c in groups[key]]) if mimo else values[key]) if groups.get(key) else None  # noqa: E731,E501
    return ClosedLoopData(stack("r"), stack("y"), stack("u"), str(path))


def read_state_space_controller(path: str | Path, n_outputs: int, n_inputs: int):
    """A controller e ↦ u in state space (A, B, C, D) from TOML ``[controller] A, B, C, D`` (rows of numbers; A, B, C
    may be omitted for a static gain D), or from an RS controller (R, S, SISO) converted to state space."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        doc = read_toml(path, what="controller file").get("controller", {})
        if "D" in doc:
            mats = {}
            for key in ("A", "B", "C", "D"):
                raw = doc.get(key, [] if key != "D" else None)
                try:
                    arr = np.array(raw, dtype=float)
                except (TypeError, ValueError):
                    raise InputError(f"{path}: [controller] {key} must be rows of numbers") from None
                if not np.all(np.isfinite(arr)):
                    raise InputError(f"{path}: [controller] {key} has non-finite entries")
                mats[key] = arr
            nc = mats["A"].shape[0] if mats["A"].size else 0
            A = mats["A"].reshape(nc, nc)
            B = mats["B"].reshape(nc, n_outputs) if nc else np.zeros((0, n_outputs))
            C = mats["C"].reshape(n_inputs, nc) if nc else np.zeros((n_inputs, 0))
            D = np.atleast_2d(mats["D"])
            if D.shape != (n_inputs, n_outputs):
                raise InputError(f"{path}: [controller] D is {D.shape[0]}×{D.shape[1]}, expected "
                                 f"{n_inputs}×{n_outputs} (inputs × outputs)")
            return A, B, C, D
    R, S = read_controller(path)
    if n_outputs != 1 or n_inputs != 1:
        raise InputError(f"{path}: an RS controller is SISO; give [controller] A, B, C, D for this MIMO model")
    import scipy.signal as ss

    n = max(R.size, S.size)
    return ss.tf2ss(np.pad(R, (0, n - R.size)), np.pad(S, (0, n - S.size)))


def read_controller(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """R and S (q⁰ term first, fixed parts included) from TOML ``[controller] R = [...], S = [...]`` or the JSON that
    ``greybox design`` writes."""
    path = Path(path)
    doc = read_document(path, what="controller file")
    if path.suffix.lower() != ".json":
        if "controller" not in doc:
            raise InputError(f"{path}: missing [controller] table with R and S")
        doc = doc["controller"]
    out = []
    for key in ("R", "S"):
        if key not in doc:
            raise InputError(f"{path}: missing {key}")
        value = doc[key]
        if not isinstance(value, list) or not value or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
            raise InputError(f"{path}: {key} must be a non-empty list of finite numbers")
        out.append(np.array(value, dtype=float))
    if out[1][0] == 0:
        raise InputError(f"{path}: S must start with a non-zero s0")
    return out[0], out[1]
