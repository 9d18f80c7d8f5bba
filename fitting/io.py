"""Closed-loop record I/O: CSV records (r, y, optional u) and state-space controller files for the MIMO law.

RS controller files (TOML ``[controller] R, S`` or design JSON) are read by :func:`greybox.rs.load_controller`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from greybox.errors import InputError
from greybox.inputs import csv_number, read_csv_table, read_toml
from greybox.limits import MAX_DIMENSION, MAX_RECORD, check_cap
from greybox.rs import read_controller

__all__ = ["ClosedLoopData", "read_closed_loop_csv", "read_state_space_controller"]


@dataclass(frozen=True)
class ClosedLoopData:
    """A closed-loop record: excitation r and output y (SISO), optional u; from a CSV file.

    Attributes
    ----------
    r, y : numpy.ndarray
        Excitation and output: 1-D for SISO, m × N and p × N for a MIMO record.
    u : numpy.ndarray or None
        The plant input, when the file has it.
    source : str
        The file.
    """

    r: np.ndarray
    y: np.ndarray
    u: np.ndarray | None
    source: str = "<data>"


def read_closed_loop_csv(path: str | Path, *, min_samples: int = 0, text: str | None = None) -> ClosedLoopData:
    """Columns ``r`` and ``y`` (SISO) or ``r1..rm`` and ``y1..yp`` (MIMO; then r and y are m × N and p × N arrays),
    optional ``u`` (or ``u1..``), ``k``, ``t``. Every problem names the column or line.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    min_samples : int
        The least number of samples accepted (10·d0 for identification).
    text : str, optional
        The file's content, already read; ``path`` then only names it.

    Returns
    -------
    ClosedLoopData

    Raises
    ------
    InputError
        Naming the file, line and column: missing or badly numbered columns, non-numeric or non-finite cells, too few
        samples.
    """
    path = Path(path)
    header, rows = read_csv_table(path, max_rows=MAX_RECORD, text=text)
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
            values[c][j] = csv_number(path, line, c, row[lower.index(c)])
    if len(rows) < max(min_samples, 2):
        raise InputError(f"{path}: {len(rows)} samples; at least {max(min_samples, 2)} (10·d0) are needed")
    stack = lambda key: (np.vstack([values[c] for c in groups[key]]) if mimo else values[key]) if groups.get(key) else None  # noqa: E731,E501
    return ClosedLoopData(stack("r"), stack("y"), stack("u"), str(path))


def read_state_space_controller(path: str | Path, n_outputs: int, n_inputs: int) -> tuple:
    """A controller e ↦ u in state space (A, B, C, D) from TOML ``[controller] A, B, C, D`` (rows of numbers; A, B, C
    may be omitted for a static gain D), or from an RS controller (R, S, SISO) converted to state space.

    Parameters
    ----------
    path : str or Path
        TOML ``[controller] A, B, C, D`` (or R, S for SISO), or a design JSON.
    n_outputs, n_inputs : int
        The model's outputs p and inputs m: the controller maps p errors to m inputs.

    Returns
    -------
    (A, B, C, D) : tuple of numpy.ndarray
        The controller e ↦ u in state space.

    Raises
    ------
    InputError
        When the matrices are not numeric, their shapes do not fit, or an RS controller is given for a MIMO model.
    """
    path = Path(path)
    if path.suffix.lower() != ".json":
        doc = read_toml(path, what="controller file").get("controller", {})
        if not isinstance(doc, dict):
            raise InputError(f"{path}: [controller] must be a table")
        if "D" in doc:
            mats = {}
            for key in ("A", "B", "C", "D"):
                raw = doc.get(key, [] if key != "D" else None)
                try:
                    arr = np.array(raw, dtype=float)
                except (TypeError, ValueError, OverflowError):
                    raise InputError(f"{path}: [controller] {key} must be rows of numbers") from None
                if not np.all(np.isfinite(arr)):
                    raise InputError(f"{path}: [controller] {key} has non-finite entries")
                mats[key] = arr
            nc = mats["A"].shape[0] if mats["A"].size else 0
            check_cap(nc, MAX_DIMENSION, f"{path}: [controller] A rows")
            expected = {"A": (nc, nc), "B": (nc, n_outputs), "C": (n_inputs, nc)}
            for key, shape in expected.items():
                if nc and mats[key].size != shape[0] * shape[1]:
                    raise InputError(f"{path}: [controller] {key} has {mats[key].size} entries, expected "
                                     f"{shape[0]}×{shape[1]} (states × outputs for B, inputs × states for C)")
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
