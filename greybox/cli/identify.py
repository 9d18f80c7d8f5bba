"""``greybox identify MODEL.toml DATA.csv --controller CTRL``: closed-loop output-error identification."""

from __future__ import annotations

import argparse

from .choices import Lazy, add_law_option
from .columns import add_columns_option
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
    say,
    warn,
)
from .identify_analyses import add_arguments, wanted
from .identify_nonlinear import add_arguments as add_shooting
from .identify_nonlinear import route
from .identify_oe import add_strategy_arguments

__all__ = ["register"]

FLAGS = {"passes": "--passes", "algorithm": "--algorithm", "schedule": "--schedule", "f0": "--f0", "lambda1": "--lambda1",
         "lambda0": "--lambda0", "lambda2": "--lambda2", "alpha": "--alpha", "alpha1": "--alpha1", "alpha2": "--alpha2",
         "guard": "--guard", "jobs": "--jobs", "max_iter": "--max-iter", "starts": "--starts",
         "validate": "--validate", "time_budget": "--time-budget",
         "(columns)": "(--columns ROLE=NAME)"}
# the adaptation laws' settings that have a flag: each flag's help names the laws that take it and their defaults
GAINS = {"schedule": "gain schedule, one of %(choices)s", "lambda1": "forgetting factor λ1 (initial, for variable)",
         "lambda0": "variable-forgetting rate λ0", "lambda2": "λ2 in [0, 2)", "f0": "F(0) = f0·I",
         "guard": "α of the guard F(k)⁻¹ > αF(0)⁻¹", "alpha": "the gain α", "alpha1": "the gain α1",
         "alpha2": "the gain α2"}


def _takers(gain: str) -> str:
    """The registered laws that take ``gain``, with their defaults (the RLS-2 ones also set the MIMO law)."""
    from greybox.fitting.laws import DEFAULT_LAW, LAWS

    takers = [f"{name} (default {law.settings()[gain]})" for name, law in LAWS.items() if gain in law.settings()]
    return ", ".join(takers) + (" and mimo" if gain in LAWS[DEFAULT_LAW].settings() else "")


def register(sub) -> None:
    """Add the ``identify`` subcommand."""
    p = sub.add_parser("identify", help="closed-loop output-error identification (RLS-2, IGM-1, IGM-2, GM-2, GM-2N, "
                       "MIMO) or an offline output-error fit (oe)",
                       description="Estimate θ of a grey-box model from closed-loop data (r, y) with a known RS "
                       "controller; θ̂(0) is the model file's values. The status is 'converged' only when θ̂ is in D_s, "
                       "has settled and passes the uncorrelation test; otherwise it names the failed checks and the "
                       "exit code is 1 (JSON and plot are still written).")
    p.add_argument("model", metavar="MODEL.toml")
    p.add_argument("data", metavar="DATA.csv", nargs="+", help="columns r and y (optional u, k, t); several files, a "
                   "folder or a pattern identify one record each (batch mode, SISO)")
    add_columns_option(p, "r, y, u, t or k (r1, y2, … for MIMO; u and y in open loop)", "r=setpoint 'y=position [um]'")
    p.add_argument("--controller", required=True, metavar="CTRL", help="TOML [controller] R, S or design JSON; "
                   "'none' for an open-loop record (--algorithm oe, columns u/u1.. and y/y1.., or a DaISy .dat)")
    add_law_option(p, ("mimo", "oe"), help="one of %(choices)s (default rls2): the seed's laws (2.26)-(2.29); gm2n: "
                   "GM-2 normalised like IGM-2 (not in the seed); mimo: the multivariable RLS (2.30), with a state-space "
                   "controller [controller] A, B, C, D; oe: offline output-error fit with IPOPT over the whole record "
                   "(SISO or MIMO, feedthrough allowed)")
    p.add_argument("--excitation", choices=("reference", "input"), default=None,
                   help="where r enters the loop (default reference; open loop: the input)")
    p.add_argument("--theta0", nargs="+", action="extend", metavar="NAME=VALUE", help="override θ̂(0)")
    for gain, text in GAINS.items():
        kind = dict(metavar="NAME", choices=Lazy(_schedules)) if gain == "schedule" else dict(type=float)
        action = p.add_argument(f"--{gain}", default=None, help=f"{text}: %(takers)s", **kind)
        action.takers = Lazy(lambda gain=gain: _takers(gain))
    p.add_argument("--passes", type=int, default=1, metavar="N", help="passes over the data")
    p.add_argument("--settle-tol", type=float, default=0.01, metavar="TOL", help="θ̂ has settled when it moves less "
                   "than TOL relative over the last quarter of the last pass (default 0.01)")
    oe = p.add_argument_group("output-error fit (--algorithm oe) and validation")
    add_strategy_arguments(oe)
    oe.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    oe.add_argument("--estimate-x0", action="store_true", help="estimate the initial state (on validation data too)")
    oe.add_argument("--weights", choices=("variance", "equal"), default="variance",
                    help="output weights: variance, 1/var(y_i), or equal, 1 (default variance)")
    oe.add_argument("--max-iter", type=int, default=200, metavar="N", help="IPOPT iterations per start (default 200)")
    oe.add_argument("--remove-means", action="store_true", help="subtract the training data's means (of the "
                    "excitation and the outputs) from training and validation data")
    split = oe.add_mutually_exclusive_group()
    split.add_argument("--validation", metavar="DATA2", help="validation record (same columns): fit %% by simulation")
    split.add_argument("--validate", type=float, metavar="FRACTION", help="hold out the last FRACTION (in (0, 1)) of "
                       "the record for validation, or the last FRACTION samples when it is a whole number ≥ 1")
    add_shooting(oe)
    add_arguments(p)
    add_outputs(p, json_help="write θ̂, Γ(θ̂), the validation, the status (and the --compare/--resid results) as JSON",
                plot_help="the recursive laws: θ̂ and ε° evolution; oe: measured and simulated outputs and the "
                "residuals (and the --compare/--resid panels)")
    p.add_argument("--out-dir", metavar="DIR", help="batch mode: folder for <record>.json and summary.csv, created "
                   "if missing (default identify_runs)")
    add_parallel(p, "batch mode")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Identify, print the estimate and its validation, write JSON and the plot."""
    with flag_errors(FLAGS):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from greybox.errors import InputError

    if args.controller.lower() == "none" and args.excitation == "reference":
        raise InputError("--controller none (open loop) needs the excitation at the input (--excitation input)")
    args.excitation = args.excitation or ("input" if args.controller.lower() == "none" else "reference")
    if (code := route(args, _theta0, _outcome)) is not None:  # a nonlinear model file
        return code
    if is_batch(args.data):
        return _run_batch(args)
    if args.out_dir:
        raise InputError("--out-dir is for batch mode (several records, a folder or a pattern)")
    args.data = args.data[0]
    return _run_one(args)


def _theta0(args: argparse.Namespace, model):
    """θ̂(0) from --theta0 NAME=VALUE (None: the model file's values)."""
    from greybox.errors import InputError

    theta0 = named_values(args.theta0, "--theta0")
    for name in theta0:
        if name not in model.parameters:
            raise InputError(f"--theta0 {name}: {args.model} has no parameter {name!r}")
    return model.parameters.with_values(theta0).theta() if theta0 else None


def _schedules() -> tuple[str, ...]:
    from greybox.fitting.laws import SCHEDULES

    return SCHEDULES


def _settings(args: argparse.Namespace):
    from greybox.errors import InputError
    from greybox.fitting.paa import PAASettings

    if not (args.settle_tol > 0 and args.settle_tol < 1):
        raise InputError(f"--settle-tol must be in (0, 1), got {args.settle_tol!r}")
    algorithm = "rls2" if args.algorithm == "mimo" else args.algorithm
    return PAASettings(algorithm=algorithm, **{gain: getattr(args, gain) for gain in GAINS})


def _run_batch(args: argparse.Namespace) -> int:

    from greybox.errors import InputError
    from greybox.fitting.identify import RECORD_FIELDS, identify_records, record_row
    from greybox.inputs import collect_inputs
    from greybox.modelfile import load_model
    from greybox.outputs import output_stems, write_json, write_rows
    from greybox.parallel import open_executor
    from greybox.rs import load_controller

    from .identify_oe import closed_loop_record, record_columns

    if args.json or args.plot:
        raise InputError("in batch mode use --out-dir (one JSON per record and summary.csv), not --json/--plot")
    if wanted(args):
        raise InputError("--compare, --resid and --baseline analyse one record: run them one record at a time")
    if args.algorithm in ("mimo", "oe") or args.controller.lower() == "none" or args.validation or args.validate:
        raise InputError("batch mode runs the recursive SISO laws on closed-loop records; run --algorithm mimo or oe, "
                         "--controller none and --validation/--validate one record at a time")
    records = collect_inputs(args.data)
    columns = record_columns(args, None)
    out = out_dir(args.out_dir, "identify_runs")
    stems = output_stems(records)
    planned = folder_outputs(out, [*(s + ".json" for s in stems), "summary.csv"])
    guard([args.model, args.controller, *records], planned, folders={"--out-dir": out})
    model = load_model(args.model)
    controller = load_controller(args.controller, Ts=model.Ts)
    start = _theta0(args, model)
    settings = _settings(args)
    create_dir(out)
    rows: list = [None] * len(records)

    def collect(i: int, result) -> None:  # the row is kept once its JSON is complete
        if interrupt.requested and isinstance(result, BaseException):  # a run the Ctrl-C broke is "interrupted"
            raise KeyboardInterrupt
        row = record_row(str(records[i]), result)
        if not isinstance(result, BaseException):
            write_json(out / (stems[i] + ".json"), result)
            row["json"] = str(out / (stems[i] + ".json"))
        rows[i] = row

    bar = ProgressBar(len(records), "identifying")

    def summary(rows: list) -> None:
        write_rows(out / "summary.csv", rows, [*RECORD_FIELDS, *sorted({k for r in rows for k in r} - set(RECORD_FIELDS))])

    def progress(count: int, total: int, i: int) -> None:
        bar(count, total)
        interrupt.check()

    loaded = []  # (index, Record): the files are read here, a record that cannot be read is its row's error
    try:
        for i, path in enumerate(records):
            try:
                loaded.append((i, closed_loop_record(path, model, min_samples=10 * model.d0, columns=columns)))
            except InputError as exc:
                rows[i] = record_row(str(path), exc)
        unread = len(records) - len(loaded)
        with batch_interrupt() as interrupt, open_executor(args.scheduler, jobs=args.jobs) as executor:
            identify_records(model, [rec for _, rec in loaded], controller, settings=settings,
                             excitation=args.excitation, theta0=start, passes=args.passes, executor=executor,
                             on_result=lambda j, result: collect(loaded[j][0], result),
                             progress=lambda count, total, j: progress(unread + count, len(records), loaded[j][0]),
                             settle_tolerance=args.settle_tol, model_source=str(args.model))
    except KeyboardInterrupt:
        return batch_interrupted(rows, records, "data", summary, out / "summary.csv", "records identified")
    summary(rows)
    return batch_outcome(rows, out / "summary.csv", "records identified")


def _run_one(args: argparse.Namespace) -> int:
    from greybox.errors import InputError
    from greybox.fitting.identify import identify
    from greybox.fitting.oe import json_validation, split_record, validate_simulation
    from greybox.modelfile import load_model
    from greybox.outputs import commit_together, save_figure, write_json

    from . import identify_analyses as analyses
    from .identify_oe import loop_of, record, record_columns

    inputs = [args.model, args.data] + ([args.controller] if args.controller.lower() != "none" else [])
    guard(inputs + ([args.validation] if args.validation else []), {"--json": args.json, "--plot": args.plot}, ["--plot"])
    model = load_model(args.model)
    analyses.check(args, model)
    start = _theta0(args, model)
    if args.algorithm == "oe":
        from .identify_oe import run_oe

        return _outcome(args.data, run_oe(args, model, start))
    if args.controller.lower() == "none":
        raise InputError("--controller none (open loop) is for --algorithm oe; the recursive laws identify in closed "
                         "loop")
    settings = _settings(args)
    controller = loop_of(args, model, state_space=args.algorithm == "mimo") if args.algorithm == "mimo" or model.is_siso \
        else None
    if args.algorithm != "mimo" and not model.is_siso:
        raise InputError(f"{args.model} has several inputs or outputs: use --algorithm mimo (or oe)")
    columns = record_columns(args, controller)
    r, y, u = record(args.data, model, controller, min_samples=10 * model.d0, with_u=True, columns=columns)
    other = record(args.validation, model, controller, 10, columns=columns) if args.validation else None
    r, y, rv, yv = split_record(r, y, fraction=args.validate, validation=other, remove_means=args.remove_means)
    total = y.shape[1] * args.passes
    bar = ProgressBar(total, "identifying") if total > 200_000 else None
    common = dict(excitation=args.excitation, theta0=start, passes=args.passes, model_source=str(args.model),
                  data_source=str(args.data), history=bool(args.plot), progress=bar, settle_tolerance=args.settle_tol)
    if args.algorithm == "mimo":
        report = identify(model, (r, y), controller, algorithm="mimo", settings=settings, **common)
    else:
        signals = {"r": r[0], "y": y[0]} if u is None else {"r": r[0], "y": y[0], "u": u[: r.shape[1]]}
        report = identify(model, signals, controller, settings=settings, **common)
    say(report.text())
    warn(report.warnings)
    document = report.to_dict()
    if rv is not None:
        check = validate_simulation(model, report.result.theta, rv, yv, controller=controller,
                                    excitation=args.excitation, source=args.validation or f"{args.data} (held out)")
        say("  validation fit by simulation: " + ", ".join(f"{v:.1f} %" for v in check["fit_percent"]))
        document["simulation_validation"] = json_validation(check)
    held = (rv, yv, args.validation or f"{args.data} (held out)") if rv is not None else (r, y, str(args.data))
    extra, drawn = analyses.run(args, model, report, held, (r, y, str(args.data)), controller, args.excitation)
    document.update(extra)
    with commit_together():  # both outputs or neither
        if args.json:
            write_json(args.json, document)
        if args.plot:
            save_figure(analyses.figure(report.plot, 2, drawn) if drawn else report.plot(), args.plot)
    return _outcome(args.data, report.status)


def _outcome(data, status: str) -> int:
    """Exit 0 when converged, else one error line and 1 (the outputs are written by then)."""
    import sys

    if status == "converged":
        return 0
    if status.startswith("interrupted"):  # Ctrl-C in the oe strategy: the best so far was reported and written
        print(f"greybox: interrupted: {data}: {status}", file=sys.stderr)
        return 130
    print(f"greybox: error: {data}: {status}", file=sys.stderr)
    return 1
