"""``greybox identify NONLINEAR.toml DATA --algorithm oe``: the offline output-error fit of a nonlinear model file
(``[dynamics]``), open loop (``--controller none``) or in closed loop with a known controller as it runs (R, S, T,
u_max, delay or A, B, C, D), by ``--shooting single`` or ``multiple`` (``--segments K``; a linear model file takes
``--shooting multiple`` too, in :mod:`.identify_oe`)."""

from __future__ import annotations

import argparse

from .common import DelayedProgress, guard, say, warn

__all__ = ["add_arguments", "route"]


def add_arguments(group) -> None:
    """The shooting options of the output-error group."""
    group.add_argument("--shooting", choices=("single", "multiple"), default="single",
                       help="the output-error NLP: single shooting over the record, or multiple shooting over "
                       "--segments segments, one start (default single)")
    group.add_argument("--segments", type=int, default=None, metavar="K", help="segments of --shooting multiple "
                       "(default one per 500 samples, at least 2)")


def route(args: argparse.Namespace, theta0, outcome) -> int | None:
    """Run the nonlinear fit when the model file is nonlinear (its exit code); None for a linear model file, after
    refusing the options only the nonlinear fit has. ``theta0(args, model)`` reads --theta0 and ``outcome(data,
    status)`` turns the status into the exit code, as for the linear fits."""
    from greybox.errors import InputError
    from greybox.inputs import read_toml
    from greybox.nonlinear import is_nonlinear_file

    if args.segments is not None and args.shooting != "multiple":
        raise InputError("--segments is for --shooting multiple")
    if not is_nonlinear_file(read_toml(args.model, what="model file")):
        if args.shooting == "multiple" and args.algorithm != "oe":
            raise InputError("--shooting multiple is an --algorithm oe fit with one start (from the model file's "
                             "values or --theta0)")  # the oe route refuses --starts/--strategy with it
        return None
    return _run(args, theta0, outcome)


def _refuse(args: argparse.Namespace) -> None:
    from greybox.errors import InputError
    from greybox.fitting.nonlinear_fit import RECURSIVE_REFUSAL

    from .identify_analyses import wanted

    if args.algorithm != "oe":
        raise InputError(f"{args.model}: a nonlinear model (it has [dynamics]): {RECURSIVE_REFUSAL}")
    if len(args.data) > 1:
        raise InputError(f"{args.model}: a nonlinear model is fitted one record at a time")
    for flag, given in (("--starts", args.starts is not None), ("--strategy", args.strategy is not None),
                        ("--time-budget", args.time_budget is not None), ("--remove-means", args.remove_means),
                        ("--compare/--resid/--baseline/--horizon", wanted(args)), ("--out-dir", bool(args.out_dir)),
                        ("--passes", args.passes != 1)):
        if given:
            raise InputError(f"{flag} is not available for a nonlinear model (one start from the file's values or "
                             "--theta0; the loop's means are part of the model)")


def _run(args: argparse.Namespace, theta0, outcome) -> int:
    import dataclasses

    from greybox.fitting.nonlinear_fit import fit_nonlinear, validate_nonlinear
    from greybox.fitting.nonlinear_loop import read_known_controller
    from greybox.fitting.oe_report import OEReport, split_record, training_source
    from greybox.nonlinear import load_nonlinear
    from greybox.outputs import commit_together, save_figure, write_json

    from .identify_oe import record, record_columns

    _refuse(args)
    args.data = args.data[0]
    closed = args.controller.lower() != "none"
    inputs = [args.model, args.data] + ([args.controller] if closed else [])
    guard(inputs + ([args.validation] if args.validation else []), {"--json": args.json, "--plot": args.plot},
          ["--plot"])
    model = load_nonlinear(args.model)
    start = theta0(args, model)
    if start is not None:
        model = dataclasses.replace(model, parameters=model.parameters.with_theta(start))
    controller = read_known_controller(args.controller, model) if closed else None
    columns = record_columns(args, controller)
    w, y = record(args.data, model, controller, 10, columns=columns)
    other = record(args.validation, model, controller, 10, columns=columns) if args.validation else None
    w, y, wv, yv = split_record(w, y, fraction=args.validate, validation=other)
    result = fit_nonlinear(model, w, y, controller=controller, excitation=args.excitation, shooting=args.shooting,
                           segments=args.segments, estimate_x0=args.estimate_x0, weights=args.weights,
                           max_iter=args.max_iter, progress=DelayedProgress("fitting (IPOPT iterations)"))
    if wv is not None:
        source = args.validation or f"{args.data} (last {args.validate:g})"
        x0 = None  # the validation record starts from the model file's x0 (its own x0 is not estimated)
    else:
        source, wv, yv, x0 = training_source(args.data), w, y, result.x0
    validation = validate_nonlinear(model, result.theta, wv, yv, controller=controller, excitation=args.excitation,
                                    x0=x0, source=source)
    how = "single shooting" if args.shooting == "single" else f"multiple shooting ({args.segments or 'default'} segments)"
    loop = "open loop" if controller is None else f"closed loop with the {controller.describe()}"
    report = OEReport(model=str(args.model), data=str(args.data), names=model.parameters.free_names, result=result,
                      loop=f"{loop}, {how}", validation=validation)
    say(report.text())
    warn(result.warnings)
    with commit_together():  # both outputs or neither
        if args.json:
            write_json(args.json, report.to_dict())
        if args.plot:
            save_figure(report.plot(), args.plot)
    return outcome(args.data, report.status)
