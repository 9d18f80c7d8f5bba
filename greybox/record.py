"""A measured record in the manner of MATLAB's ``iddata``: named signals of equal length, their units and the sampling
period Ts.

:class:`Record` is what :func:`greybox.fitting.identify` and the validation functions of :mod:`greybox.fitting`
(``compare``, ``predict``, ``resid``, the ARX/N4SID baselines) take. Build one from numpy arrays
(``Record({"r": r, "y": y}, Ts=1e-3)`` or :meth:`Record.from_arrays`), from a pandas DataFrame
(:meth:`Record.from_dataframe`; pandas is imported only there) or from a CSV file (:meth:`Record.from_csv`, read by
:func:`greybox.inputs.read_numeric_csv`). Every signal is checked once, here: the same length, finite values, unique
names, Ts > 0. A header cell may carry its unit, ``y [um]``, ``y (µm)`` or ``y/µm``; a column ``t`` gives Ts (uniform
spacing required) and a column ``k`` (the sample index) is dropped.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError
from .inputs import split_unit
from .results import Result, figure_axes

__all__ = ["Record", "check_unique_columns", "check_sample_index", "check_time_column"]

TIME_COLUMNS = ("t", "time")  # a column giving the sample times (Ts from its spacing)
INDEX_COLUMNS = ("k", "sample")  # a sample-index column (dropped)


def _sampling_period(t: np.ndarray, where: str) -> float:
    """Ts from uniformly spaced sample times (relative spread ≤ 1e-6), else InputError."""
    if t.size < 2:
        raise InputError(f"{where}: the time column needs at least 2 samples to give Ts")
    steps = np.diff(t)
    Ts = float(np.mean(steps))
    if not Ts > 0 or np.max(np.abs(steps - Ts)) > 1e-6 * Ts:
        raise InputError(f"{where}: the time column is not uniformly spaced and increasing (steps from "
                         f"{np.min(steps):.6g} to {np.max(steps):.6g}); give Ts instead")
    return Ts


def check_unique_columns(names: Sequence[str], where: object) -> None:
    """Every column name once (without regard to case or unit); else InputError naming the repeated one.

    Parameters
    ----------
    names : sequence of str
        The header's names, units taken out.
    where : object
        The file, the start of the error message.

    Raises
    ------
    InputError
    """
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        key = name.strip().lower()
        if key in seen:
            raise InputError(f"{where}: column {name!r} appears twice (columns {seen[key] + 1} and {i + 1}); which one "
                             "is the signal?")
        seen[key] = i


def check_sample_index(k: np.ndarray, where: str) -> None:
    """A sample-index column counts the samples: it rises by exactly 1 from each row to the next (any start).

    Parameters
    ----------
    k : numpy.ndarray
        The column.
    where : str
        The file and column, the start of the error message.

    Raises
    ------
    InputError
        Naming the first sample where k does not rise by 1 (rows out of order, repeated or missing).
    """
    steps = np.diff(np.asarray(k, dtype=float))
    bad = np.flatnonzero(steps != 1)
    if bad.size:
        i = int(bad[0])
        raise InputError(f"{where} must count the samples (rise by 1 each row): it goes from {k[i]:g} to {k[i + 1]:g} "
                         f"at sample {i + 1} ({bad.size} such step{'s' if bad.size > 1 else ''}); rows out of order, "
                         "repeated or missing")


def check_time_column(t: np.ndarray, where: str, Ts: float | None = None) -> float:
    """The sampling period that a time column gives, checked: every t(k) within 1 % of a step of the uniform grid
    t(0) + k·Ts_t (Ts_t from the first and last times, so rounding of the printed times does not count), and Ts_t
    within 0.1 % of ``Ts`` when given.

    Parameters
    ----------
    t : numpy.ndarray
        The column.
    where : str
        The file and column, the start of the error message.
    Ts : float, optional
        The sampling period the caller runs at (the model's).

    Returns
    -------
    float
        Ts_t.

    Raises
    ------
    InputError
        When t is not increasing uniformly, or its step contradicts ``Ts``.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return float("nan") if Ts is None else float(Ts)
    step = (t[-1] - t[0]) / (t.size - 1)
    if not step > 0:
        raise InputError(f"{where} must increase (it goes from {t[0]:g} to {t[-1]:g})")
    off = np.abs(t - (t[0] + step * np.arange(t.size)))
    if np.max(off) > 0.01 * step:
        i = int(np.argmax(off > 0.01 * step))
        raise InputError(f"{where} is not uniformly spaced: t = {t[i]:g} at sample {i} is {off[i] / step:.3g} of a step "
                         f"off the grid t0 + k·{step:.6g}; resample the record")
    if Ts is not None and abs(step - Ts) > 1e-3 * Ts:
        raise InputError(f"{where} steps by {step:.6g} s, but the model samples at Ts = {Ts:.6g} s")
    return float(step)


class Record(Result):
    """Named signals of equal length sampled every Ts seconds (MATLAB's ``iddata``, python-control's time series).

    Parameters
    ----------
    signals : mapping of str to array_like
        Signal name → samples (1-D, all the same length, finite). The order is kept.
    Ts : float, optional
        Sampling period in seconds (> 0); None when not known (the record is then indexed by sample).
    units : mapping of str to str, optional
        Signal name → unit (for labels and reports).
    source : str
        Where the record came from (a file name), for messages and reports.

    Raises
    ------
    InputError
        When there is no signal, a name is empty or repeated, a signal is not 1-D numeric, has a non-finite sample
        (the first is named) or another length than the first, a unit names no signal, or Ts is not positive.

    Examples
    --------
    >>> rec = Record({"r": [0.0, 1.0, 1.0], "y": [0.0, 0.5, 0.8]}, Ts=0.001, units={"y": "V"})
    >>> rec
    <Record: 2 signals (r, y [V]), 3 samples, Ts 0.001 s>
    >>> rec["y"]
    array([0. , 0.5, 0.8])
    """

    def __init__(self, signals: Mapping[str, ArrayLike], *, Ts: float | None = None,
                 units: Mapping[str, str] | None = None, source: str = "<arrays>"):
        if not isinstance(signals, Mapping) or not signals:
            raise InputError(f"{source}: a record needs at least one signal, given as a mapping name → samples")
        data: dict[str, np.ndarray] = {}
        folded: dict[str, str] = {}
        length = None
        for name, values in signals.items():
            if not isinstance(name, str) or not name.strip():
                raise InputError(f"{source}: signal names must be non-empty strings, got {name!r}")
            name = name.strip()
            if name.lower() in folded:
                raise InputError(f"{source}: duplicate signal name {name!r} (also {folded[name.lower()]!r}; names are "
                                 "case-insensitive)")
            folded[name.lower()] = name
            try:
                arr = np.array(values, dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"{source}: signal {name!r} is not numeric") from None
            if arr.ndim != 1:
                raise InputError(f"{source}: signal {name!r} must be 1-D, got shape {arr.shape}")
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise InputError(f"{source}: signal {name!r} has a non-finite value {float(arr[bad[0]])!r} at sample "
                                 f"{int(bad[0])} ({bad.size} in all)")
            if length is None:
                length = arr.size
            elif arr.size != length:
                first = next(iter(data))
                raise InputError(f"{source}: signal {name!r} has {arr.size} samples, {first!r} has {length}; "
                                 "all signals need the same length")
            arr.setflags(write=False)
            data[name] = arr
        if Ts is not None:
            if isinstance(Ts, bool) or not isinstance(Ts, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(Ts) or Ts <= 0:
                raise InputError(f"{source}: Ts must be a positive number of seconds, got {Ts!r}")
            Ts = float(Ts)
        unit_map = {}
        for name, unit in (units or {}).items():
            if name not in data:
                raise InputError(f"{source}: units given for {name!r}, which is not a signal "
                                 f"({', '.join(data)})")
            unit_map[name] = str(unit)
        self._signals = data
        self._units = {name: unit_map.get(name, "") for name in data}
        self.Ts = Ts
        self.source = str(source)

    # -- constructors -----------------------------------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, *arrays: ArrayLike, names: Sequence[str], Ts: float | None = None,
                    units: Mapping[str, str] | Sequence[str] | None = None, source: str = "<arrays>") -> Record:
        """A record from 1-D arrays (one per name) or one N × k array (a column per name).

        Parameters
        ----------
        *arrays : array_like
            The signals in the order of ``names``, or a single 2-D array whose columns are the signals.
        names : sequence of str
            The signal names.
        Ts : float, optional
            Sampling period in seconds.
        units : mapping or sequence of str, optional
            Units by name, or one per name in order.
        source : str
            A label for messages.

        Returns
        -------
        Record

        Raises
        ------
        InputError
            When the number of arrays (or columns) and names differ, and as :class:`Record`.
        """
        names = [names] if isinstance(names, str) else list(names)
        if len(arrays) == 1 and np.ndim(arrays[0]) == 2:
            table = np.asarray(arrays[0], dtype=float)
            if table.shape[1] != len(names) and table.shape[0] == len(names):
                table = table.T  # k × N given
            columns = [table[:, j] for j in range(table.shape[1])]
        else:
            columns = list(arrays)
        if len(columns) != len(names):
            raise InputError(f"{source}: {len(columns)} signals for {len(names)} names ({', '.join(map(str, names))})")
        if units is not None and not isinstance(units, Mapping):
            units = list(units)
            if len(units) != len(names):
                raise InputError(f"{source}: {len(units)} units for {len(names)} names")
            units = dict(zip(names, units))
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise InputError(f"{source}: duplicate signal name {repeated[0]!r}")
        return cls(dict(zip(names, columns)), Ts=Ts, units=units, source=source)

    @classmethod
    def from_dataframe(cls, frame: object, *, Ts: float | None = None, columns: Sequence[str] | None = None,
                       units: Mapping[str, str] | None = None, source: str = "<DataFrame>") -> Record:
        """A record from a pandas DataFrame: one signal per (selected) column; units may sit in the column names
        (``"y [um]"``). Ts from the argument, else from a column ``t``/``time`` or a numeric or datetime index when
        uniformly spaced.

        Parameters
        ----------
        frame : pandas.DataFrame
            The data, one row per sample.
        Ts : float, optional
            Sampling period in seconds.
        columns : sequence of str, optional
            The columns to take (all but the time and sample-index columns by default).
        units : mapping of str to str, optional
            Units by signal name (override those in the column names).
        source : str
            A label for messages.

        Returns
        -------
        Record

        Raises
        ------
        InputError
            When ``frame`` is not a DataFrame, a column is missing or not numeric, the time base is not uniform, and
            as :class:`Record`.
        ImportError
            When pandas is not installed.
        """
        import pandas as pd

        if not isinstance(frame, pd.DataFrame):
            raise InputError(f"{source}: expected a pandas DataFrame, got {type(frame).__name__}")
        headers = [str(c) for c in frame.columns]
        if columns is not None:
            missing = [c for c in columns if c not in headers]
            if missing:
                raise InputError(f"{source}: no column {missing[0]!r}; the columns are {', '.join(headers)}")
        signals, found_units, time = {}, {}, None
        for header, col in zip(headers, frame.columns):
            name, unit = split_unit(str(header))
            if columns is None and name.lower() in TIME_COLUMNS:
                time = np.asarray(frame[col], dtype=float)
                continue
            if columns is None and name.lower() in INDEX_COLUMNS:
                continue
            if columns is not None and header not in columns:
                continue
            try:
                signals[name] = np.asarray(frame[col], dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"{source}: column {header!r} is not numeric") from None
            if unit:
                found_units[name] = unit
        if Ts is None and time is not None:
            Ts = _sampling_period(time, f"{source}: column t")
        elif Ts is None and len(frame.index) > 1 and not isinstance(frame.index, pd.RangeIndex):
            index = frame.index
            if isinstance(index, pd.DatetimeIndex):
                Ts = _sampling_period((index - index[0]).total_seconds().to_numpy(), f"{source}: the index")
            elif np.issubdtype(index.dtype, np.number):
                Ts = _sampling_period(np.asarray(index, dtype=float), f"{source}: the index")
        return cls(signals, Ts=Ts, units={**found_units, **(units or {})}, source=source)

    @classmethod
    def from_csv(cls, path: str | Path, *, Ts: float | None = None,
                 columns: Sequence[str] | Mapping[str, str] | None = None,
                 units: Mapping[str, str] | None = None) -> Record:
        """A record from a CSV file with a header row (read by :func:`greybox.inputs.read_numeric_csv`, which names
        the line and column of a bad cell). Units may sit in the header (``y [um]``); Ts from the argument or a column
        ``t``/``time`` (uniform spacing); a column ``k``/``sample`` is dropped.

        Parameters
        ----------
        path : str or Path
            The CSV file.
        Ts : float, optional
            Sampling period in seconds (overrides the time column).
        columns : sequence of str, or mapping, optional
            The signals to read, by name without the unit (every column by default); a mapping reads and renames
            them, signal → the column's name in the file (``{"r": "setpoint", "y": "position"}``: a logger's header
            read as the record an identification takes).
        units : mapping of str to str, optional
            Units by signal name (override those of the header).

        Returns
        -------
        Record

        Raises
        ------
        InputError
            When the file cannot be read, a selected column is missing (the header found is named), a cell is not a
            finite number, the time column is not uniform, and as :class:`Record`.
        """
        from .inputs import read_numeric_csv
        from .limits import MAX_RECORD

        path = Path(path)
        parsed = {}

        def select(header):
            # the core reader has taken the units out of the names already (CsvHeader.units)
            units_found = getattr(header, "units", None) or [None] * len(header)
            split = [split_unit(h) if u is None else (h, u) for h, u in zip(header, units_found)]
            names = [n for n, _ in split]
            lower = [n.lower() for n in names]
            check_unique_columns(names, path)
            wanted = (list(columns.values()) if isinstance(columns, Mapping) else list(columns)) if columns is not None \
                else [n for n in names if n.lower() not in INDEX_COLUMNS]
            raw = [str(c).strip().lower() for c in getattr(header, "raw", header)]
            chosen = []
            for want in wanted:  # a name as written (with its unit) or without the unit
                key = want.strip().lower()
                if key not in raw and key not in lower:
                    raise InputError(f"{path}: no column {want!r}; the header is {', '.join(getattr(header, 'raw', header))}")
                chosen.append(raw.index(key) if key in raw else lower.index(key))
            time = next((i for i, n in enumerate(lower) if n in TIME_COLUMNS), None)
            if columns is not None and time is not None and time not in chosen:
                chosen.append(time)
            index = next((i for i, n in enumerate(lower) if n in INDEX_COLUMNS), None)
            parsed.update(chosen=chosen, split=split, time=time, index=index)
            return [header[i] for i in chosen] + ([] if index is None else [header[index]])

        _, table = read_numeric_csv(path, select=select, max_rows=MAX_RECORD)
        if parsed.get("index") is not None:
            check_sample_index(table[:, -1], f"{path}: column {parsed['split'][parsed['index']][0]}")
            table = table[:, :-1]
        signals, found_units, time = {}, {}, None
        renamed = list(columns) if isinstance(columns, Mapping) else None
        for j, i in enumerate(parsed["chosen"]):
            name, unit = parsed["split"][i]
            if i == parsed["time"] and (renamed is None or j >= len(renamed)):
                time = table[:, j]
                continue
            name = renamed[j] if renamed is not None else name
            signals[name] = table[:, j]
            if unit:
                found_units[name] = unit
        if Ts is None and time is not None:
            Ts = _sampling_period(time, f"{path}: column {parsed['split'][parsed['time']][0]}")
        return cls(signals, Ts=Ts, units={**found_units, **(units or {})}, source=str(path))

    # -- access -----------------------------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """The signal names, in order."""
        return tuple(self._signals)

    @property
    def units(self) -> dict[str, str]:
        """Signal name → unit ("" when not given)."""
        return dict(self._units)

    @property
    def samples(self) -> int:
        """N, the number of samples of every signal."""
        return next(iter(self._signals.values())).size

    @property
    def t(self) -> np.ndarray:
        """The sample times k·Ts (the sample index k when Ts is not known)."""
        return np.arange(self.samples) * (1.0 if self.Ts is None else self.Ts)

    def __len__(self) -> int:
        return self.samples

    def __iter__(self) -> Iterator[str]:
        return iter(self._signals)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._find(name) is not None

    def _find(self, name: str) -> str | None:
        if name in self._signals:
            return name
        return next((n for n in self._signals if n.lower() == name.lower()), None)

    def __getitem__(self, key):
        """``rec["y"]`` → the samples (read-only); ``rec[a:b]`` → the record of samples a … b − 1."""
        if isinstance(key, slice):
            if key.step not in (None, 1):
                raise InputError(f"{self.source}: a record is sliced with step 1 (resample it explicitly)")
            return Record({n: v[key] for n, v in self._signals.items()}, Ts=self.Ts, units=self._units,
                          source=f"{self.source}[{key.start or 0}:{'' if key.stop is None else key.stop}]")
        found = self._find(key) if isinstance(key, str) else None
        if found is None:
            raise InputError(f"{self.source}: no signal {key!r}; the record has {', '.join(self.names)}")
        return self._signals[found]

    def signal(self, name: str) -> np.ndarray:
        """The samples of one signal (read-only; names are matched without regard to case).

        Parameters
        ----------
        name : str
            The signal's name.

        Returns
        -------
        numpy.ndarray

        Raises
        ------
        InputError
            When the record has no such signal (its signals are named).
        """
        found = self._find(name)
        if found is None:
            raise InputError(f"{self.source}: no signal {name!r}; the record has {', '.join(self.names)}")
        return self._signals[found]

    # -- the Result protocol ----------------------------------------------------------------------------------------
    def _label(self, name: str) -> str:
        return f"{name} [{self._units[name]}]" if self._units.get(name) else name

    def summary(self) -> str:
        """Signals with units, samples and Ts on one line.

        Returns
        -------
        str
        """
        names = ", ".join(self._label(n) for n in self.names[:8]) + (", …" if len(self.names) > 8 else "")
        Ts = f"Ts {self.Ts:.6g} s" if self.Ts is not None else "Ts not given"
        src = "" if self.source in ("<arrays>",) else f", from {self.source}"
        return f"{len(self.names)} signal{'s' if len(self.names) != 1 else ''} ({names}), {self.samples} samples, {Ts}{src}"

    def text(self) -> str:
        """One line per signal: unit, mean, standard deviation, min and max.

        Returns
        -------
        str
        """
        lines = [self.summary()]
        for name, v in self._signals.items():
            lines.append(f"  {name:<12} {self._units[name] or '-':<6} mean {v.mean(): .5g}  std {v.std(): .5g}  "
                         f"min {v.min(): .5g}  max {v.max(): .5g}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """``{"source", "Ts", "samples", "names", "units", "signals": {name: list}}`` (JSON-ready).

        Returns
        -------
        dict
        """
        return {"source": self.source, "Ts": self.Ts, "samples": self.samples, "names": list(self.names),
                "units": dict(self._units), "signals": {n: v.tolist() for n, v in self._signals.items()}}

    def to_dataframe(self) -> object:
        """The signals as a pandas DataFrame (a column per signal, the time k·Ts as index when Ts is known).

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        index = pd.Index(self.t, name="t") if self.Ts is not None else None
        return pd.DataFrame({n: np.array(v) for n, v in self._signals.items()}, index=index)

    def plot(self, ax: object = None) -> object:
        """One panel per signal against time (or sample), sharing the time axis.

        Parameters
        ----------
        ax : matplotlib Axes or array of Axes, optional
            One Axes per signal; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        count = len(self.names)
        fig, axes = figure_axes(ax, size=(8.0, 1.8 + 1.4 * count), nrows=count, sharex=True, squeeze=False)
        axes = np.ravel(axes)
        for a, name in zip(axes, self.names):
            a.plot(self.t, self._signals[name], lw=0.7)
            a.set_ylabel(self._label(name))
            a.grid(alpha=0.3)
        axes[-1].set_xlabel("t [s]" if self.Ts is not None else "sample k")
        axes[0].set_title(self.source, fontsize="small")
        if ax is None:
            fig.tight_layout()
        return fig

