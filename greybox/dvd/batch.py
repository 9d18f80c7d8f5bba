"""Batch S-curve fitting: many CSV files in parallel through any ``concurrent.futures`` executor.

A production line calibrates every pick-up. :func:`fit_files` fits each file independently, writes one JSON per file
(atomically) and returns one summary row per file; a failed file is reported in its row and does not stop the others.
The executor can be swapped: a ``ProcessPoolExecutor`` by default, or, for example, a Dask distributed client's
``client.get_executor()``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Executor
from contextlib import nullcontext
from pathlib import Path

from greybox.errors import ComputationError, InputError
from greybox.inputs import collect_inputs, decode_text, read_bytes
from greybox.outputs import check_outputs, output_stems, write_bytes, write_json, write_rows
from greybox.parallel import SerialExecutor, open_executor, run_tasks
from greybox.results import Result, figure_axes

from .scurve_features import refuse_path
from .scurve_fit import fit_scurve
from .scurve_io import column_roles, read_scurve_csv

__all__ = ["fit_files", "BatchResult", "collect_inputs", "output_stems", "summary_csv", "SUMMARY_FIELDS",
           "SUMMARY_NAME", "SerialExecutor"]

SUMMARY_NAME = "summary.csv"  # reserved in the output folder

SUMMARY_FIELDS = (
    "file", "status", "message", "model", "rms_residual", "r2", "verdict", "rms_over_noise", "free", "zero_crossing",
    "slope_at_zero", "dz_max", "e_max", "dz_min", "e_min", "dz_unit", "iterations", "time_s", "json",
)


class BatchResult(Result, list):
    """The summary rows of :func:`fit_files`: a list of one dict per file, in input order (``file``, ``status`` —
    "ok", "input error" or "failed" —, ``message``, the fit's key numbers and its fitted parameters).

    Parameters
    ----------
    rows : list of dict
        The summary rows.
    out_dir : str or Path, optional
        The folder the JSON files went to.
    """

    def __init__(self, rows: list[dict] = (), out_dir: str | Path | None = None):
        super().__init__(rows)
        self.out_dir = None if out_dir is None else str(out_dir)

    @property
    def counts(self) -> dict[str, int]:
        """How many files ended in each status.

        Returns
        -------
        dict of str to int
        """
        out: dict[str, int] = {}
        for row in self:
            out[row["status"]] = out.get(row["status"], 0) + 1
        return out

    def summary(self) -> str:
        """Files, statuses, the fit-quality verdicts.

        Returns
        -------
        str
        """
        counts = ", ".join(f"{n} {status}" for status, n in self.counts.items())
        floor = sum(1 for r in self if r["status"] == "ok" and r["verdict"] == "at the noise floor")
        ok = self.counts.get("ok", 0)
        where = f"; JSON in {self.out_dir}" if self.out_dir else ""
        return f"{len(self)} files: {counts or 'none'}; {floor} of {ok} fitted at the noise floor{where}"

    def text(self) -> str:
        """One line per file: status, rms residual, R², verdict, and the message of a failed file.

        Returns
        -------
        str
        """
        lines = [self.summary()]
        for r in self:
            if r["status"] == "ok":
                lines.append(f"  {r['file']}: ok, rms {r['rms_residual']:.4g} V, R² {r['r2']:.6f}, {r['verdict']}")
            else:
                lines.append(f"  {r['file']}: {r['status']}: {r['message']}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """``{files, counts, out_dir, rows}``.

        Returns
        -------
        dict
        """
        return {"files": len(self), "counts": self.counts, "out_dir": self.out_dir, "rows": [dict(r) for r in self]}

    def plot(self, ax: object = None):
        """rms residual over the noise estimate of every fitted file (1 = at the noise floor).

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        TypeError
            When ``ax`` is a file name (call ``rows.plot().savefig(name)``).
        """
        refuse_path(ax, "rows")
        ok = [r for r in self if r["status"] == "ok"]
        fig, ax = figure_axes(ax, size=(max(5.0, 0.35 * len(ok) + 2), 3.5))
        names = [Path(r["file"]).name for r in ok]
        ratio = [float(r["rms_over_noise"]) for r in ok]
        ax.bar(range(len(ok)), ratio, color=["C0" if r["verdict"] == "at the noise floor" else "C3" for r in ok])
        ax.axhline(1.0, color="black", lw=0.8)
        ax.set_xticks(range(len(ok)), names, rotation=60, ha="right", fontsize="small")
        ax.set_ylabel("rms residual / noise")
        ax.set_title(f"{len(ok)} of {len(self)} files fitted (red: structured residuals)", fontsize="medium")
        return fig


def _fit_one(path: str, content: bytes, options: dict, stem: str) -> tuple[dict, dict | None, bytes | None]:
    """Worker: parse the file's bytes (sent by the client: the worker need not see its disk), fit, and return the
    summary row, the fit's JSON and, with plots, the PNG bytes. The client writes the files."""
    row = {k: "" for k in SUMMARY_FIELDS}
    row["file"] = path
    try:
        data = read_scurve_csv(path, dz_unit=options.get("dz_unit"), columns=options.get("columns"),
                               text=decode_text(path, content, encoding="utf-8-sig"))
        fit = fit_scurve(data, model=options["model"], free=options.get("free") or "auto", fix=options.get("fix"),
                         starts=options["starts"], hessian=options["hessian"], use_sum=options.get("use_sum", True))
        document = fit.to_dict()
        png = None
        if options.get("plots"):
            import io

            import matplotlib.pyplot as plt

            fig = fit.plot()
            buffer = io.BytesIO()
            fig.savefig(buffer, format="png", dpi=120)
            plt.close(fig)
            png = buffer.getvalue()
        feats = document["features"]
        row.update(status="ok", message="; ".join(fit.warnings), model=fit.kind, rms_residual=fit.rms_residual,
                   r2=fit.r2, dz_unit=data.unit, iterations=fit.iterations, time_s=round(fit.time_s, 4),
                   verdict=fit.verdict, rms_over_noise=fit.fit_quality["rms_over_noise"],
                   free=" ".join(fit.free_names))
        row.update({k: feats[k] for k in ("zero_crossing", "slope_at_zero", "dz_max", "e_max", "dz_min", "e_min")})
        for name in fit.free_names:
            row[name] = fit.parameters[name].value
        return row, document, png
    except InputError as exc:
        row.update(status="input error", message=str(exc))
    except ComputationError as exc:
        row.update(status="failed", message=str(exc))
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the batch
        row.update(status="failed", message=f"internal error: {type(exc).__name__}: {exc}")
    return row, None, None


def fit_files(
    paths: Iterable[str | Path],
    *,
    out_dir: str | Path,
    model: str = "auto",
    free: list[str] | str | None = "auto",
    fix: dict[str, float] | None = None,
    starts: int = 4,
    hessian: str = "gauss-newton",
    use_sum: bool = True,
    dz_unit: str | None = None,
    columns: Mapping[str, str] | None = None,
    plots: bool = False,
    jobs: int = 1,
    executor: Executor | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> BatchResult:
    """Fit every file; returns the summary rows in input order. ``progress(done, total, row)`` is called as each
    file finishes. An ``executor`` given by the caller is used as is and not shut down.

    Parameters
    ----------
    paths : iterable of str or Path
        The CSV files.
    out_dir : str or Path
        An existing folder for ``<file>.json`` (and ``<file>.png``).
    model, free, fix, starts, hessian, use_sum : see :func:`~greybox.dvd.scurve_fit.fit_scurve`
        The fit's options, the same for every file.
    dz_unit : str, optional
        The unit of a plain ``dz`` column.
    columns : mapping, optional
        Role → column name for headers with other names (:func:`~greybox.dvd.scurve_io.read_scurve_csv`).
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
    BatchResult
        A list of one summary row per file, in input order; a failed file's row says why.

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
               "columns": column_roles(columns), "plots": plots, "use_sum": use_sum}
    arguments = []
    for path, stem in zip(paths, stems):
        arguments.append((path, read_bytes(path, what="CSV file"), options, stem))
    rows: list[dict | None] = [None] * len(paths)

    def collect(i: int, result) -> None:  # the client writes every file, as each task finishes
        if isinstance(result, BaseException):  # the worker was lost for good (Dask retries a dead worker's tasks)
            rows[i] = {**{k: "" for k in SUMMARY_FIELDS}, "file": paths[i], "status": "failed",
                       "message": f"{paths[i]}: worker failed: {type(result).__name__}: {result}"}
            return
        row, document, png = result
        if document is not None:
            target = out / (stems[i] + ".json")
            write_json(target, document)
            row["json"] = str(target)
            if png is not None:
                write_bytes(out / (stems[i] + ".png"), png)
        rows[i] = row

    def report(done: int, total: int, i: int) -> None:
        if progress is not None:
            progress(done, total, rows[i])

    with open_executor(jobs=jobs) if executor is None else nullcontext(executor) as pool:
        run_tasks(pool, _fit_one, arguments, on_result=collect, progress=report)
    return BatchResult([r for r in rows if r is not None], out)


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
    write_rows(path, rows, [*SUMMARY_FIELDS, *extra])
