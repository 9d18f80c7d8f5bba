"""Batch S-curve fitting: many CSV files in parallel through any ``concurrent.futures`` executor.

A production line calibrates every pick-up. :func:`fit_files` fits each file independently, writes one JSON per file
(atomically) and returns one summary row per file; a failed file is reported in its row and does not stop the others.
The executor can be swapped: a ``ProcessPoolExecutor`` by default, or, for example, a Dask distributed client's
``client.get_executor()``.
"""

from __future__ import annotations

import csv
import glob
import io
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from pathlib import Path

from greybox.errors import ComputationError, InputError
from greybox.outputs import check_outputs, write_json, write_text

from .scurve_fit import fit_scurve
from .scurve_io import read_scurve_csv

__all__ = ["fit_files", "collect_inputs", "output_stems", "summary_csv", "SUMMARY_FIELDS", "SUMMARY_NAME", "SerialExecutor"]

SUMMARY_NAME = "summary.csv"  # reserved in the output folder

SUMMARY_FIELDS = (
    "file", "status", "message", "model", "rms_residual", "r2", "zero_crossing", "slope_at_zero", "dz_max", "e_max",
    "dz_min", "e_min", "dz_unit", "iterations", "time_s", "json",
)


class SerialExecutor(Executor):
    """Runs each task at submission, in this process (for one job, and for tests)."""

    def submit(self, fn, /, *args, **kwargs):
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            future.set_exception(exc)
        return future


def collect_inputs(items: Iterable[str]) -> list[Path]:
    """CSV files from paths, directories (their *.csv, sorted) and glob patterns, without duplicates.

    Parameters
    ----------
    items : iterable of str
        Files, folders and glob patterns.

    Returns
    -------
    list of Path

    Raises
    ------
    InputError
        When a file is missing, a pattern matches nothing or a folder holds no CSV file.
    """
    out: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_file():  # an existing literal path wins over a glob reading of it (data[1].csv)
            out.append(path)
        elif any(ch in item for ch in "*?["):
            matches = sorted(Path(m) for m in glob.glob(item))
            if not matches:
                raise InputError(f"{item}: no file matches this pattern")
            out += [m for m in matches if m.is_file()]
        elif path.is_dir():
            found = sorted(path.glob("*.csv"))
            if not found:
                raise InputError(f"{item}: directory holds no .csv file")
            out += found
        elif path.exists():
            out.append(path)
        else:
            raise InputError(f"{item}: file not found")
    unique = list(dict.fromkeys(p.resolve() for p in out))
    return [Path(p) for p in unique]


def output_stems(paths: list[str | Path]) -> list[str]:
    """One output name per input, unique within the batch: the file's stem, prefixed by as many parent folder names
    as it takes to tell files of the same name apart (``a/x.csv``, ``b/x.csv`` → ``a_x``, ``b_x``).

    Parameters
    ----------
    paths : list of str or Path
        The inputs.

    Returns
    -------
    list of str
        The stems, in input order.
    """
    resolved = [Path(p).resolve() for p in paths]
    depth = {i: 0 for i in range(len(paths))}
    while True:
        names = ["_".join([*r.parent.parts[len(r.parent.parts) - depth[i]:], r.stem]) if depth[i] else r.stem
                 for i, r in enumerate(resolved)]
        clashes = {n for n in names if names.count(n) > 1}
        if not clashes:
            return names
        grown = False
        for i, name in enumerate(names):
            if name in clashes and depth[i] < len(resolved[i].parent.parts) - 1:
                depth[i] += 1
                grown = True
        if not grown:  # the same names all the way up: number them
            seen: dict[str, int] = {}
            out = []
            for name in names:
                seen[name] = seen.get(name, 0) + 1
                out.append(name if names.count(name) == 1 else f"{name}_{seen[name]}")
            return out


def _fit_one(path: str, out_dir: str, options: dict, stem: str) -> dict:
    """Worker: read, fit, write ``<stem>.json`` (and ``<stem>.png``); always returns a summary row."""
    row = {k: "" for k in SUMMARY_FIELDS}
    row["file"] = path
    try:
        data = read_scurve_csv(path, dz_unit=options.get("dz_unit"))
        fit = fit_scurve(data, model=options["model"], free=options.get("free"), fix=options.get("fix"),
                         starts=options["starts"], hessian=options["hessian"])
        target = Path(out_dir) / (stem + ".json")
        write_json(target, fit.to_dict())
        if options.get("plots"):
            import matplotlib.pyplot as plt

            from greybox.outputs import save_figure

            fig = fit.plot()
            save_figure(fig, Path(out_dir) / (stem + ".png"))
            plt.close(fig)
        feats = fit.to_dict()["features"]
        row.update(status="ok", message="; ".join(fit.warnings), model=fit.kind, rms_residual=fit.rms_residual,
                   r2=fit.r2, dz_unit=data.unit, iterations=fit.iterations, time_s=round(fit.time_s, 4), json=str(target))
        row.update({k: feats[k] for k in ("zero_crossing", "slope_at_zero", "dz_max", "e_max", "dz_min", "e_min")})
        for name in fit.free_names:
            row[name] = fit.parameters[name].value
    except InputError as exc:
        row.update(status="input error", message=str(exc))
    except ComputationError as exc:
        row.update(status="failed", message=str(exc))
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the batch
        row.update(status="failed", message=f"internal error: {type(exc).__name__}: {exc}")
    return row


def fit_files(
    paths: Iterable[str | Path],
    *,
    out_dir: str | Path,
    model: str = "gaussian",
    free: list[str] | None = None,
    fix: dict[str, float] | None = None,
    starts: int = 4,
    hessian: str = "gauss-newton",
    dz_unit: str | None = None,
    plots: bool = False,
    jobs: int = 1,
    executor: Executor | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> list[dict]:
    """Fit every file; returns the summary rows in input order. ``progress(done, total, row)`` is called as each
    file finishes. An ``executor`` given by the caller is used as is and not shut down.

    Parameters
    ----------
    paths : iterable of str or Path
        The CSV files.
    out_dir : str or Path
        An existing folder for ``<file>.json`` (and ``<file>.png``).
    model, free, fix, starts, hessian : see :func:`~greybox.dvd.scurve_fit.fit_scurve`
        The fit's options, the same for every file.
    dz_unit : str, optional
        The unit of a plain ``dz`` column.
    plots : bool
        Also write ``<file>.png``.
    jobs : int
        Processes of the default pool (ignored when ``executor`` is given).
    executor : concurrent.futures.Executor, optional
        Any executor (a Dask client's ``get_executor()`` too); used as is, not shut down.
    progress : callable, optional
        ``progress(done, total, row)`` as each file finishes.

    Returns
    -------
    list of dict
        One summary row per file, in input order; a failed file's row says why.

    Raises
    ------
    InputError
        When the output folder does not exist, or an output (a ``<stem>.json``, ``<stem>.png`` or ``summary.csv``)
        would overwrite an input.

    Notes
    -----
    Output names come from :func:`output_stems`; ``summary.csv`` is reserved in the output folder.
    """
    paths = [str(p) for p in paths]
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"{out}: output folder does not exist")
    stems = output_stems(paths)
    planned = {f"{out / (s + '.json')}": out / (s + ".json") for s in stems}
    if plots:
        planned.update({f"{out / (s + '.png')}": out / (s + ".png") for s in stems})
    planned[str(out / SUMMARY_NAME)] = out / SUMMARY_NAME
    check_outputs({f"output {label}": path for label, path in planned.items()}, paths)
    options = {"model": model, "free": free, "fix": fix, "starts": starts, "hessian": hessian, "dz_unit": dz_unit,
               "plots": plots}
    own = executor is None
    if own:
        executor = SerialExecutor() if jobs <= 1 else ProcessPoolExecutor(max_workers=jobs)
    try:
        futures = {executor.submit(_fit_one, p, str(out), options, stems[i]): i for i, p in enumerate(paths)}
        rows: list[dict | None] = [None] * len(paths)
        for done, future in enumerate(as_completed(futures), start=1):
            i = futures[future]
            try:
                rows[i] = future.result()
            except Exception as exc:  # noqa: BLE001 - a worker that died
                rows[i] = {**{k: "" for k in SUMMARY_FIELDS}, "file": paths[i], "status": "failed",
                           "message": f"worker failed: {type(exc).__name__}: {exc}"}
            if progress is not None:
                progress(done, len(paths), rows[i])
    finally:
        if own:
            executor.shutdown()
    return [r for r in rows if r is not None]


def summary_csv(rows: list[dict], path: str | Path) -> None:
    """Write the summary rows as CSV (the fixed columns, then the fitted parameters), atomically.

    Parameters
    ----------
    rows : list of dict
        From :func:`fit_files`.
    path : str or Path
        The summary file.
    """
    extra = sorted({k for r in rows for k in r} - set(SUMMARY_FIELDS))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*SUMMARY_FIELDS, *extra], extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in writer.fieldnames})
    write_text(path, buffer.getvalue())
