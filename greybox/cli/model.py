"""``greybox model FILE.toml``: evaluate a model file at θ (sampled matrices, Γ(θ), Γ'θ, poles, zeros, DC gain); a
nonlinear model file is linearised at an operating point first."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_outputs, guard, named_values, say

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``model`` subcommand."""
    p = sub.add_parser("model", help="evaluate a model file: sampled matrices, Γ(θ), Γ'θ, poles, zeros, DC gain",
                       description="Evaluate a TOML model file at θ and print its summary.")
    p.add_argument("file", metavar="FILE.toml", help="model file")
    p.add_argument("--theta", nargs="+", metavar="NAME=VALUE", action="extend",
                   help="override parameter values (any parameter, free or fixed)")
    p.add_argument("--at", nargs="+", metavar="NAME=VALUE", action="extend",
                   help="nonlinear models: the operating point (states and inputs; default: x0 and zero inputs)")
    p.add_argument("--linear-out", metavar="FILE.toml", help="nonlinear models: write the linearised model file")
    add_outputs(p, json_help="write the summary as JSON", plot_help="write a Bode magnitude and phase plot")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate the model and print, write and plot its summary."""
    from greybox.errors import InputError
    from greybox.inputs import read_toml
    from greybox.modelfile import model_from_dict
    from greybox.nonlinear import is_nonlinear_file
    from greybox.outputs import commit_together, save_figure, write_json
    from greybox.report import describe_model, plot_bode

    guard([args.file], {"--json": args.json, "--plot": args.plot, "--linear-out": args.linear_out}, ["--plot"])
    doc = read_toml(args.file, what="model file")
    theta = named_values(args.theta, "--theta")
    if is_nonlinear_file(doc):
        return _nonlinear(args, doc, theta)
    if args.at or args.linear_out:
        raise InputError(f"--at and --linear-out are for nonlinear model files ([dynamics]); {args.file} is linear")
    model = model_from_dict(doc, source=str(Path(args.file)))  # the document already read (a FIFO reads once)
    _check_theta(theta, model.parameters, args.file)
    report = describe_model(model, theta or None)
    say(report.text())
    with commit_together():  # both outputs or neither
        if args.json:
            write_json(args.json, report.to_dict())
        if args.plot:
            save_figure(plot_bode(report), args.plot)
    return 0


def _nonlinear(args: argparse.Namespace, doc: dict, theta: dict) -> int:
    """Linearise at the operating point, then describe the linear model like any other."""
    from greybox.errors import InputError
    from greybox.modelfile import model_from_dict, model_to_toml
    from greybox.nonlinear import nonlinear_from_dict
    from greybox.outputs import commit_together, save_figure, write_json, write_text
    from greybox.report import describe_model, plot_bode

    model = nonlinear_from_dict(doc, source=args.file)
    values = _check_theta(theta, model.parameters, args.file).values()
    point = named_values(args.at, "--at")
    for name in point:
        if name not in model.states and name not in model.inputs:
            raise InputError(f"--at {name}: {args.file} has no state or input {name!r} (states: "
                             f"{', '.join(model.states)}; inputs: {', '.join(model.inputs)})")
    x = [point.get(n, float(v)) for n, v in zip(model.states, model.x0)]
    u = [point.get(n, 0.0) for n in model.inputs]
    linear = model.linearize(x, u, values)
    report = describe_model(model_from_dict(linear, source=f"{args.file} linearised"))
    say(model.summary())
    say(f"linearised at {', '.join(f'{n} = {v:g}' for n, v in zip(model.states + model.inputs, x + u))}: "
        f"{linear['model']['description'].split('(')[-1].rstrip(')')}")
    say(report.text())
    with commit_together():  # every output or none
        if args.linear_out:
            write_text(args.linear_out, model_to_toml(linear))
        if args.json:
            write_json(args.json, {"nonlinear": model.to_dict(), "operating_point": {"x": x, "u": u},
                                   "linear": report.to_dict()})
        if args.plot:
            save_figure(plot_bode(report), args.plot)
    return 0


def _check_theta(theta: dict, parameters, path: str):
    """The parameters with the ``--theta`` values: an unknown name or an out-of-range value is an input error naming
    it (the same for linear and nonlinear files)."""
    from greybox.errors import InputError

    for name in theta:
        if name not in parameters:
            raise InputError(f"--theta {name}: {path} has no parameter {name!r} "
                             f"(parameters: {', '.join(parameters.names) or 'none'})")
    return parameters.with_values(theta)
