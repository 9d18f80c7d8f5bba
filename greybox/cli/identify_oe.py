"""``greybox identify --algorithm oe``: the offline output-error fit, and the validation by simulation that any
identify run can ask for (``--validation``, ``--validate``)."""

from __future__ import annotations

import argparse

from .common import DelayedProgress, say, warn

__all__ = ["run_oe", "record", "record_columns", "closed_loop_record", "loop_of", "add_strategy_arguments",
           "strategy_of"]


def add_strategy_arguments(group) -> None:
    """``--strategy``, ``--starts`` and ``--time-budget`` of the output-error fit."""
    from greybox.fitting.oe_strategy import DEFAULT_TIME_BUDGET_S

    group.add_argument("--strategy", choices=("auto", "single"), default=None,
                       help="auto (the default): θ̂(0), a black-box start (open loop) and a Sobol design in the "
                       "bounds, each a fast local descent, the best by training cost polished by IPOPT, within "
                       "--time-budget; single: one IPOPT start from θ̂(0)")
    group.add_argument("--starts", type=int, default=None, metavar="N", help="N IPOPT starts instead of the "
                       "strategy: θ̂(0), then random ones (at most 100)")
    group.add_argument("--time-budget", type=float, default=None, metavar="S", help="seconds of CPU time for --strategy "
                       f"auto (default {DEFAULT_TIME_BUDGET_S:g})")


def strategy_of(args: argparse.Namespace) -> dict:
    """fit_output_error's strategy keywords from the flags: ``--starts N`` overrides the default ``auto``."""
    from greybox.errors import InputError

    if args.starts is not None and args.strategy == "auto":
        raise InputError("--starts N and --strategy auto exclude each other: give one of them")
    if args.time_budget is not None and (args.starts is not None or args.strategy == "single"):
        raise InputError("--time-budget is for --strategy auto")
    if args.starts is not None or args.strategy == "single":
        return {"strategy": "single", "starts": 1 if args.starts is None else args.starts}
    return {"strategy": "auto", "time_budget": args.time_budget}


def loop_of(args: argparse.Namespace, model, *, state_space: bool = False):
    """The controller of the loop: None (open loop, ``--controller none``), (R, S) or (A_c, B_c, C_c, D_c) (always
    for a MIMO model or with ``state_space``)."""
    from greybox.fitting.io import read_state_space_controller
    from greybox.rs import load_controller

    if args.controller.lower() == "none":
        return None
    if model.is_siso and not state_space:
        controller = load_controller(args.controller, Ts=model.Ts)
        return controller.R, controller.S
    return read_state_space_controller(args.controller, model.n_outputs, model.n_inputs)


def record_columns(args: argparse.Namespace, controller) -> dict:
    """``--columns`` checked against the record's roles (u, y in open loop; r, y, u, k, t in closed loop)."""
    from greybox.columns import check_roles
    from greybox.errors import InputError
    from greybox.fitting.io import RECORD_ROLES

    from .columns import named_columns

    columns = named_columns(getattr(args, "columns", None))
    open_loop = getattr(args, "controller", "").lower() == "none"
    try:
        return check_roles(columns, ("u", "y") if open_loop else RECORD_ROLES, numbered=("r", "y", "u"))
    except InputError as exc:
        raise InputError(f"--{exc}" + (" (an open-loop record has u and y)" if open_loop else "")) from None


def record(path, model, controller, min_samples: int, *, with_u: bool = False, columns=None):
    """(w, y) of a record: the inputs u in open loop, the excitation r in closed loop; (r, y, u or None) in closed
    loop ``with_u``. ``columns``: role → name for a header with other names."""
    import numpy as np

    from greybox.fitting.io import read_closed_loop_csv, read_open_loop_record

    if controller is None:
        data = read_open_loop_record(path, model.n_inputs, model.n_outputs, min_samples=min_samples, columns=columns)
        return data.u, data.y
    data = read_closed_loop_csv(path, min_samples=min_samples, Ts=model.Ts, columns=columns)
    if with_u:
        return np.atleast_2d(data.r), np.atleast_2d(data.y), data.u
    return np.atleast_2d(data.r), np.atleast_2d(data.y)


def closed_loop_record(path, model, min_samples: int, *, columns=None):
    """A SISO closed-loop CSV record (r, y, optional u) as a :class:`greybox.record.Record` at the model's Ts."""
    from greybox.fitting.io import read_closed_loop_csv
    from greybox.record import Record

    data = read_closed_loop_csv(path, min_samples=min_samples, Ts=model.Ts, columns=columns)
    signals = {"r": data.r, "y": data.y} if data.u is None else {"r": data.r, "y": data.y, "u": data.u}
    return Record(signals, Ts=model.Ts, source=str(path))


def run_oe(args: argparse.Namespace, model, start) -> str:
    """Fit, validate, print, write; returns the status."""
    from greybox.fitting.oe import OEReport, fit_output_error, split_record, start_landscape, validate_simulation
    from greybox.fitting.oe_report import training_source
    from greybox.outputs import commit_together, save_figure, write_json

    from . import identify_analyses as analyses

    if start is not None:
        model = model.with_parameters(model.parameters.with_theta(start))
    controller = loop_of(args, model)
    excitation = args.excitation
    columns = record_columns(args, controller)
    w, y = record(args.data, model, controller, min_samples=10, columns=columns)
    other = record(args.validation, model, controller, 10, columns=columns) if args.validation else None
    w, y, wv, yv = split_record(w, y, fraction=args.validate, validation=other, remove_means=args.remove_means)
    if args.shooting == "multiple":  # the generic shooting NLP (greybox.fitting.shooting), one start
        from greybox.errors import InputError
        from greybox.fitting.oe_shooting import fit_output_error_shooting

        if args.strategy is not None or args.starts is not None or args.time_budget is not None:
            raise InputError("--shooting multiple fits from one start (θ̂(0) or --theta0): --strategy, --starts and "
                             "--time-budget are for single shooting")
        bar = DelayedProgress("fitting (IPOPT iterations)")
        result = fit_output_error_shooting(model, w, y, controller=controller, excitation=excitation,
                                           segments=args.segments, estimate_x0=args.estimate_x0,
                                           weights=args.weights, max_iter=args.max_iter, progress=bar)
    else:
        strategy = strategy_of(args)
        bar = DelayedProgress("fitting (starts of the strategy)" if strategy["strategy"] == "auto" else
                              "fitting (IPOPT iterations over all starts)")
        result = fit_output_error(model, w, y, controller=controller, excitation=excitation,
                                  estimate_x0=args.estimate_x0, seed=args.seed, weights=args.weights,
                                  max_iter=args.max_iter, progress=bar, **strategy)
    if wv is not None:
        source = args.validation or f"{args.data} (last {args.validate:g})"
        validation = validate_simulation(model, result.theta, wv, yv, controller=controller, excitation=excitation,
                                         estimate_x0=args.estimate_x0, source=source)
    else:
        validation = validate_simulation(model, result.theta, w, y, controller=controller, excitation=excitation,
                                         estimate_x0=args.estimate_x0, source=training_source(args.data))
    loop = "open loop" if controller is None else f"closed loop with {args.controller}, excitation at the {excitation}"
    landscape = None
    if result.strategy is not None:
        landscape = start_landscape(model, result, wv, yv, controller=controller, excitation=excitation,
                                    estimate_x0=args.estimate_x0)
    report = OEReport(model=str(args.model), data=str(args.data), names=model.parameters.free_names, result=result,
                      loop=loop, validation=validation, landscape=landscape)
    say(report.text())
    warn(result.warnings)
    document = report.to_dict()
    held = (wv, yv, source) if wv is not None else (w, y, str(args.data))
    extra, drawn = analyses.run(args, model, result, held, (w, y, str(args.data)), controller, excitation)
    document.update(extra)
    with commit_together():  # both outputs or neither
        if args.json:
            write_json(args.json, document)
        if args.plot:
            panels = model.n_outputs + 1
            save_figure(analyses.figure(report.plot, panels, drawn) if drawn else report.plot(), args.plot)
    return report.status
