"""Closed-loop record I/O: CSV records (r, y, optional u) and state-space controller files for the MIMO law.

RS controller files (TOML ``[controller] R, S`` or design JSON) are read by :func:`greybox.rs.load_controller`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from greybox.columns import check_roles, rename
from greybox.errors import InputError
from greybox.inputs import describe_header, read_numeric_csv, read_toml, read_whitespace_table
from greybox.limits import MAX_DIMENSION, MAX_RECORD, check_cap
from greybox.record import check_sample_index, check_time_column, check_unique_columns
from greybox.rs import read_controller

from .forms import rs_state_space

__all__ = ["ClosedLoopData", "OpenLoopData", "RECORD_ROLES", "read_closed_loop_csv", "read_open_loop_record",
           "read_state_space_controller"]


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

    def __repr__(self) -> str:
        y = np.atleast_2d(self.y)
        signals = f"{np.atleast_2d(self.r).shape[0]} r, {y.shape[0]} y" + ("" if self.u is None else ", u")
        return f"<ClosedLoopData: {y.shape[1]} samples of {Path(self.source).name} ({signals})>"


RECORD_ROLES = ("r", "y", "u", "k", "t")


def read_closed_loop_csv(path: str | Path, *, min_samples: int = 0, text: str | None = None,
                         Ts: float | None = None, columns: Mapping[str, str] | None = None) -> ClosedLoopData:
    """Columns ``r`` and ``y`` (SISO) or ``r1..rm`` and ``y1..yp`` (MIMO; then r and y are m × N and p × N arrays),
    optional ``u`` (or ``u1..``), ``k``, ``t``. Every problem names the column or line.

    Any common CSV dialect is read (:func:`greybox.inputs.read_numeric_csv`: comma, semicolon, tab or whitespace
    separated, decimal commas, a byte-order mark, CRLF); a unit in a name (``y [V]``, ``y (V)``, ``y/V``) is ignored.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    min_samples : int
        The least number of samples accepted (10·d0 for identification).
    text : str, optional
        The file's content, already read; ``path`` then only names it.
    Ts : float, optional
        The model's sampling period: a time column ``t`` that steps by another is refused.
    columns : mapping, optional
        For a header with other names: role (``r``, ``y``, ``u``, ``k``, ``t``, or ``r1``, ``y2``, …) → the column's
        name as written, e.g. ``{"r": "setpoint", "y": "position [um]"}`` (:mod:`greybox.columns`).

    Returns
    -------
    ClosedLoopData

    Raises
    ------
    InputError
        Naming the file, line and column: missing, repeated or badly numbered columns, non-numeric or non-finite
        cells, too few samples, a ``k`` column that does not count the samples 0, 1, 2, … (step 1), a ``t`` column
        that is not uniform (:func:`greybox.record.check_time_column`) or steps by another period than ``Ts``.
    """
    path = Path(path)
    layout = {}
    roles = check_roles(columns, RECORD_ROLES, numbered=("r", "y", "u"))

    def select(header):
        check_unique_columns(list(header), path)
        lower = rename(header, roles, path)
        mimo = "r" not in lower and "y" not in lower and _numbered(path, lower, "r") and _numbered(path, lower, "y")
        if mimo:
            groups = {"r": _numbered(path, lower, "r"), "y": _numbered(path, lower, "y"),
                      "u": _numbered(path, lower, "u")}
        else:
            for name in ("r", "y"):
                if name not in lower:
                    raise InputError(f"{path}: missing column {name!r}: expected columns r and y (optional u, k, t), "
                                     f"or r1.., y1.. for a MIMO record, or say which column is which (columns); "
                                     f"{describe_header(header)}")
            groups = {c: [c] for c in ("r", "y", "u") if c in lower}
        layout.update(mimo=bool(mimo), groups=groups, names=[c for names in groups.values() for c in names])
        extra = [c for c in ("k", "t") if c in lower]  # checked, not returned
        layout["extra"] = extra
        return [header[lower.index(c)] for c in layout["names"] + extra]

    header, table = read_numeric_csv(path, select=select, max_rows=MAX_RECORD, text=text)
    for j, name in enumerate(layout["extra"]):
        column = table[:, len(layout["names"]) + j]
        if name == "k":
            check_sample_index(column, f"{path}: column k")
        else:
            check_time_column(column, f"{path}: column t", Ts)
    if table.shape[0] < max(min_samples, 2):
        raise InputError(f"{path}: {table.shape[0]} samples; at least {max(min_samples, 2)} (10·d0) are needed")

    def stack(key):
        names = layout["groups"].get(key)
        if not names:
            return None
        rows = np.vstack([table[:, layout["names"].index(c)] for c in names])
        return rows if layout["mimo"] else rows[0]

    return ClosedLoopData(stack("r"), stack("y"), stack("u"), str(path))


def _numbered(path: Path, lower: list[str], prefix: str) -> list[str]:
    """Columns prefix1, prefix2, … (in order), refused when numbered with gaps."""
    found = sorted((int(h[len(prefix):]), h) for h in lower if h.startswith(prefix) and h[len(prefix):].isdigit())
    names = [h for _, h in found]
    if names and [i for i, _ in found] != list(range(1, len(found) + 1)):
        raise InputError(f"{path}: columns {', '.join(names)} must be numbered 1, 2, … without gaps")
    return names


@dataclass(frozen=True)
class OpenLoopData:
    """An input–output record: u (m × N) and y (p × N).

    Attributes
    ----------
    u, y : numpy.ndarray
        Inputs and outputs, one row per channel.
    source : str
        The file.
    """

    u: np.ndarray
    y: np.ndarray
    source: str = "<data>"

    def __repr__(self) -> str:
        u, y = np.atleast_2d(self.u), np.atleast_2d(self.y)
        return f"<OpenLoopData: {y.shape[1]} samples of {Path(self.source).name} ({u.shape[0]} u, {y.shape[0]} y)>"


def read_open_loop_record(path: str | Path, n_inputs: int, n_outputs: int, *, min_samples: int = 2,
                          text: str | None = None, columns: Mapping[str, str] | None = None) -> OpenLoopData:
    """An open-loop record for output-error fitting: a CSV file with columns ``u``/``u1..um`` and ``y``/``y1..yp``
    (others ignored), or a whitespace ``.dat`` file (DaISy) whose first m columns are the inputs and next p the
    outputs.

    Parameters
    ----------
    path : str or Path
        The file.
    n_inputs, n_outputs : int
        The model's m and p.
    min_samples : int
        The least number of samples accepted.
    text : str, optional
        A CSV file's content, already read.
    columns : mapping, optional
        A CSV file's roles (``u``, ``y``, ``u1``, ``y2``, …) → the columns' names as written
        (:func:`read_closed_loop_csv`).

    Returns
    -------
    OpenLoopData

    Raises
    ------
    InputError
        Naming the file (and line, column): missing or surplus channels, bad cells, too few samples.
    """
    path = Path(path)
    roles = check_roles(columns, ("u", "y"), numbered=("u", "y"))
    if roles and path.suffix.lower() == ".dat":
        raise InputError(f"{path}: a .dat file has no header: its columns are the inputs, then the outputs (columns "
                         "are for CSV files)")
    if path.suffix.lower() == ".dat":
        table = read_whitespace_table(path, max_rows=MAX_RECORD)
        if table.shape[1] != n_inputs + n_outputs:
            raise InputError(f"{path}: {table.shape[1]} columns, the model needs {n_inputs} inputs then {n_outputs} "
                             f"outputs ({n_inputs + n_outputs} columns)")
        u, y = table[:, :n_inputs].T, table[:, n_inputs:].T
    else:
        chosen: dict = {}

        def select(header):
            check_unique_columns(list(header), path)
            lower = rename(header, roles, path)
            for prefix, count in (("u", n_inputs), ("y", n_outputs)):
                names = [prefix] if count == 1 and prefix in lower else _numbered(path, lower, prefix)
                if len(names) != count:
                    want = prefix if count == 1 else f"{prefix}1..{prefix}{count}"
                    kind = "inputs" if prefix == "u" else "outputs"
                    kind = kind[:-1] if count == 1 else kind  # "1 input"
                    raise InputError(f"{path}: the model has {count} {kind}: expected column{'s' if count > 1 else ''} "
                                     f"{want}, found {', '.join(names) or 'none'}, or say which column is which "
                                     f"(columns) ({describe_header(header)})")
                chosen[prefix] = [header[lower.index(c)] for c in names]
            return chosen["u"] + chosen["y"]

        _, table = read_numeric_csv(path, select=select, example="u, y, ...", max_rows=MAX_RECORD, text=text)
        columns = {"u": table[:, :n_inputs].T, "y": table[:, n_inputs:].T}
        u, y = columns["u"], columns["y"]
    if u.shape[1] < max(min_samples, 2):
        raise InputError(f"{path}: {u.shape[1]} samples; at least {max(min_samples, 2)} are needed")
    return OpenLoopData(np.ascontiguousarray(u), np.ascontiguousarray(y), str(path))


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
    return rs_state_space(R, S)
