"""``greybox design SPEC.toml``: a digital RS controller from a spec file (pole placement, Youla shaping)."""

from __future__ import annotations

import argparse
from contextlib import nullcontext

from .common import LazyProgress, add_outputs, add_parallel, guard, say, warn

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``design`` subcommand."""
    p = sub.add_parser("design", help="design a digital RS controller from a spec file (pole placement, Youla shaping)",
                       description="Pole placement with fixed parts, sensitivity shaping by a convex Youla–Kučera "
                       "program (clarabel), optional reduction, and verification on a fine grid.")
    p.add_argument("spec", metavar="SPEC.toml", help="design spec")
    add_outputs(p, json_help="write R, S, P, margins, templates, checks and the Youla report",
                plot_help="plot |S_yp|, |S_up| (and |S_yr| with a delay-margin template) with their templates")
    add_parallel(p, "the robustness analysis")
    order = p.add_mutually_exclusive_group()
    order.add_argument("--order", type=int, metavar="N", help="refine to the best controller of order nS = N for "
                       "every template on every plant (replaces the spec's order and reduce_to)")
    order.add_argument("--orders", metavar="A..B", help="the order-versus-performance curve: the best controller of "
                       "every order from A to B (table, --json, --plot), the lowest order meeting everything marked, "
                       "and the LTI bound next to it")
    p.add_argument("--bound-order", type=int, default=64, metavar="M", help="with --orders: the basis order of the "
                   "Youla parameter in the LTI bound, even, 2 to 256 (0: no bound; default 64)")
    p.set_defaults(func=run)


def _orders(text: str) -> range:
    from greybox.errors import InputError
    from greybox.limits import MAX_ORDER

    lo, sep, hi = text.partition("..")
    try:
        a, b = int(lo), int(hi)
    except ValueError:
        a = b = -1
    if not sep or not 1 <= a <= b <= MAX_ORDER:
        raise InputError(f"--orders must be A..B with 1 ≤ A ≤ B ≤ {MAX_ORDER}, got {text!r}")
    return range(a, b + 1)


def run(args: argparse.Namespace) -> int:
    """Design, print, write JSON and the plot."""
    from greybox.control_design.design import design
    from greybox.control_design.spec import load_spec
    from greybox.errors import InputError
    from greybox.limits import MAX_JOBS
    from greybox.outputs import commit_together, save_figure, write_json

    if not 1 <= args.jobs <= MAX_JOBS:  # checked even when the design has no robustness study to spread
        raise InputError(f"--jobs must be 1 to {MAX_JOBS}, got {args.jobs}")
    guard([args.spec], {"--json": args.json, "--plot": args.plot}, ["--plot"])
    orders = _orders(args.orders) if args.orders is not None else None
    if args.bound_order != 64 and orders is None:
        raise InputError("--bound-order goes with --orders (the LTI bound is reported next to the curve)")
    spec = load_spec(args.spec)
    if args.order is not None or orders is not None:
        import dataclasses

        from greybox.limits import MAX_ORDER, check_order_work
        from greybox.validate import whole

        flag, values = ("--order", [args.order]) if args.order is not None else ("--orders", orders)
        for value in (values[0], values[-1]):  # the spec's own bounds on [design] order (deg H_S … MAX_ORDER)
            whole(value, flag, minimum=max(1, spec.HS.size - 1), maximum=MAX_ORDER)
        check_order_work(flag, values, 1 + len(spec.checks), len(spec.templates))
        if orders is not None and args.bound_order:
            from greybox.limits import MAX_BOUND_ORDER, MAX_BOUND_WORK, check_product

            if args.bound_order < 0 or args.bound_order % 2 or args.bound_order > MAX_BOUND_ORDER:
                raise InputError(f"--bound-order must be 0 (no bound) or an even number from 2 to {MAX_BOUND_ORDER} "
                                 f"(the bound is also solved at M/2), got {args.bound_order}")
            check_product({"plants": 1 + len(spec.checks), "--bound-order²": args.bound_order**2}, MAX_BOUND_WORK,
                          "--bound-order: plants × M²")
        spec = dataclasses.replace(spec, order=args.order, reduce_to=None)
    models = [p.model.source for p in [spec.plant, *spec.checks] if p.model is not None]
    guard([args.spec, *models], {"--json": args.json, "--plot": args.plot})
    from greybox.parallel import open_executor

    parallel = spec.robustness is not None and (args.scheduler is not None or args.jobs > 1)
    with open_executor(args.scheduler, jobs=args.jobs) if parallel else nullcontext(None) as executor:
        result = design(spec, executor=executor, progress=LazyProgress() if spec.robustness is not None else None)
    warn(result.warnings)
    if orders is not None:
        from greybox.control_design.order_design import order_curve, pole_placement
        from greybox.errors import ComputationError

        others = [("pole placement", *pole_placement(spec))] if spec.youla_order > 0 else []
        result = order_curve(spec, orders, result.R, result.S, others=others, progress=LazyProgress("orders"))
        if args.bound_order:
            import dataclasses

            from greybox.control_design.lti_bound import spec_bound

            best = max(result.rows, key=lambda r: r.objective_db)  # stabilises every plant: the central controller
            result = dataclasses.replace(result, bound=spec_bound(spec, best.R, best.S, order=args.bound_order))
    say(result.text())
    with commit_together():  # both outputs or neither
        if args.json:
            write_json(args.json, result.to_dict())
        if args.plot:
            save_figure(result.plot(), args.plot)
    if orders is not None and result.lowest_met is None:
        best = max(result.rows, key=lambda r: r.objective_db)
        raise ComputationError(f"{args.spec}: no order in {orders.start}..{orders.stop - 1} meets every template on "
                               f"every plant: best smallest margin {best.objective_db:+.3f} dB at order {best.order}, "
                               f"binding: {best.binding}")
    return 0
