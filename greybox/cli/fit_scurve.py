"""``greybox fit-scurve DATA.csv ...``: fit the astigmatic pick-up model to measured S-curves (one file, or a batch)."""

from __future__ import annotations

import argparse

from .columns import add_columns_option, named_columns
from .common import (
    ProgressBar,
    add_outputs,
    add_parallel,
    batch_interrupt,
    batch_interrupted,
    batch_outcome,
    create_dir,
    flag_errors,
    folder_outputs,
    guard,
    is_batch,
    named_values,
    out_dir,
    renamed,
    say,
    warn,
)

__all__ = ["register"]

FLAGS = {"starts": "--candidates", "dz_unit": "--dz-unit", "hessian": "--hessian", "jobs": "--jobs",
         "(columns)": "(--columns ROLE=NAME)"}


def register(sub) -> None:
    """Add the ``fit-scurve`` subcommand."""
    p = sub.add_parser("fit-scurve",
                       help="fit the astigmatic pick-up model to measured S-curves (IPOPT with exact derivatives)",
                       description="Fit the focus-error S-curve model to a CSV file (or, in batch mode, to many files "
                       "in parallel). Start values come from the curve; no initial values are needed.")
    p.add_argument("inputs", nargs="+", metavar="DATA.csv", help="CSV file(s), folder(s) or glob pattern(s)")
    p.add_argument("--model", choices=("auto", "gaussian", "pupil", "analytical"), default="auto",
                   help="auto (default): the core fit with the Gaussian beam and with the pupil model (a truncated "
                   "beam, the aplanatic defocus, per-plane diffraction floors), the smaller cost goes on; or one of "
                   "them, or the uniform ellipse (closed form)")
    p.add_argument("--free", metavar="auto|P1,P2", default="auto",
                   help="'auto' (default): the identifiable core set, plus each of beam_quality, imbalance, gap_mm and "
                   "detector_shift_um kept only when an F-test of the nested fits says so; or a comma-separated list "
                   "of the parameters to fit (no selection)")
    p.add_argument("--no-sum", action="store_true",
                   help="fit e_F alone even when the file gives VA..VD or a sum column (default: e_F and Σ jointly)")
    p.add_argument("--fix", nargs="+", action="extend", metavar="NAME=VALUE", help="fix parameters at values")
    p.add_argument("--candidates", dest="starts", type=int, default=4, metavar="N",
                   help="start values tried, 1 to 7: the first N of the candidates built from the curve's shape "
                   "(default 4)")
    renamed(p, "--starts", "--candidates (the start values built from the curve, 1 to 7)")
    p.add_argument("--hessian", choices=("gauss-newton", "exact"), default="gauss-newton",
                   help="IPOPT Hessian: gauss-newton (JᵀJ) or exact (default gauss-newton)")
    p.add_argument("--dz-unit", choices=("m", "mm", "um", "nm"), help="unit of a column named plain 'dz' (no default: "
                   "such a column needs it)")
    add_columns_option(p, "dz, e_F, sum or VA..VD (a unit in the named column's header is read)",
                       "'dz=Defocus [um]' e_F=FE")
    add_outputs(p, json_help="write the fit report as JSON",
                plot_help="plot data, fit, residuals, linear gain and lock-on range")
    p.add_argument("--sensitivity-plot", metavar="FILE", help="plot the feature sensitivities")
    p.add_argument("--out-dir", metavar="DIR", help="batch mode: folder for <file>.json and summary.csv, created if "
                   "missing (default scurve_fits)")
    p.add_argument("--plots", action="store_true", help="batch mode: also write one <file>.png per input")
    add_parallel(p, "batch mode")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fit one file (text, --json, --plot) or a batch (<file>.json per input and summary.csv)."""
    with flag_errors(FLAGS):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from greybox.dvd.batch import SUMMARY_NAME, collect_inputs, fit_files, summary_csv
    from greybox.dvd.scurve_features import plot_sensitivities
    from greybox.dvd.scurve_fit import fit_scurve
    from greybox.dvd.scurve_io import column_roles, read_scurve_csv
    from greybox.errors import InputError
    from greybox.outputs import commit_together, output_stems, save_figure, write_json
    from greybox.parallel import open_executor

    free = "auto" if args.free.strip() == "auto" else [n.strip() for n in args.free.split(",") if n.strip()]
    if not free:
        raise InputError("--free: give 'auto' or at least one parameter name")
    fix = named_values(args.fix, "--fix")
    both = [n for n in (free if free != "auto" else []) if n in (fix or {})]
    if both:
        raise InputError(f"--fix {both[0]}=… and --free {both[0]}: a parameter is either fixed or free, not both")
    options = dict(model=args.model, free=free, fix=fix or None, starts=args.starts, hessian=args.hessian,
                   use_sum=not args.no_sum)
    columns = named_columns(args.columns)
    try:
        columns = column_roles(columns)
    except InputError as exc:
        raise InputError(f"--{exc}") from None  # the library names its argument "columns"
    if not is_batch(args.inputs):
        if args.plots or args.out_dir:
            raise InputError("--plots and --out-dir are for batch mode (several files, a folder or a pattern)")
        guard(args.inputs, {"--json": args.json, "--plot": args.plot, "--sensitivity-plot": args.sensitivity_plot},
              ["--plot", "--sensitivity-plot"])
        fit = fit_scurve(read_scurve_csv(args.inputs[0], dz_unit=args.dz_unit, columns=columns), **options)
        warn(fit.warnings)
        say(fit.text())
        with commit_together():  # all three outputs or none
            if args.json:
                write_json(args.json, fit.to_dict())
            if args.plot:
                save_figure(fit.plot(), args.plot)
            if args.sensitivity_plot:
                save_figure(plot_sensitivities(fit.relative_sensitivities), args.sensitivity_plot)
        return 0

    if args.json or args.plot or args.sensitivity_plot:
        raise InputError("in batch mode use --out-dir (one JSON per file and summary.csv) and --plots, not --json/--plot")
    paths = collect_inputs(args.inputs)
    folder = out_dir(args.out_dir, "scurve_fits")
    names = [f"{stem}{ext}" for stem in output_stems(paths) for ext in (".json", ".png")[:1 + args.plots]]
    guard(paths, folder_outputs(folder, [*names, SUMMARY_NAME]), folders={"--out-dir": folder})
    done: list = [None] * len(paths)
    index = {str(path): i for i, path in enumerate(paths)}
    bar = ProgressBar(len(paths), "fitting")

    def progress(count: int, total: int, row: dict) -> None:  # the rows of the files written so far
        if interrupt.requested and row["status"] != "ok":  # a fit the Ctrl-C broke (inside CasADi) did not fail:
            raise KeyboardInterrupt                           # it is "interrupted", like every file not run
        done[index[row["file"]]] = row
        bar(count, total, row)
        interrupt.check()

    try:
        with batch_interrupt() as interrupt, open_executor(args.scheduler, jobs=args.jobs) as executor:
            create_dir(folder)
            rows = fit_files(paths, out_dir=folder, executor=executor, dz_unit=args.dz_unit, columns=columns,
                             plots=args.plots,
                             progress=progress, **options)
    except KeyboardInterrupt:
        create_dir(folder)  # Ctrl-C may come while the executor starts (a Dask cluster takes seconds), before the folder
        return batch_interrupted(done, paths, "file", lambda r: summary_csv(r, folder / SUMMARY_NAME),
                                 folder / SUMMARY_NAME, "files fitted")
    summary_csv(rows, folder / SUMMARY_NAME)
    return batch_outcome(rows, folder / SUMMARY_NAME, "files fitted")

