"""The console script ``greybox``: parse arguments, call the library, print, write files. No numerics here.

This is the composition root: the only module that may import greybox, fitting and control_design together
(subcommands import what they need when they run, so ``import greybox`` stays free of the other packages).

Exit codes: 0 success; 2 bad input (one line on stderr, no traceback); 1 the computation failed. ``--debug`` adds the
traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
import traceback

from .errors import ComputationError, InputError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every other bad input
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _theta_assignments(items: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"--theta {item!r}: expected name=value")
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"--theta {item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError(f"--theta {item!r}: value must be finite")
        out[name] = value
    return out


def _cmd_model(args: argparse.Namespace) -> int:
    from .modelfile import load_model
    from .outputs import save_figure, write_json
    from .report import describe_model, plot_bode

    model = load_model(args.file)
    theta = _theta_assignments(args.theta)
    for name in theta:
        if name not in model.parameters:
            raise InputError(f"--theta {name}: {args.file} has no parameter {name!r} "
                             f"(parameters: {', '.join(model.parameters.names) or 'none'})")
    # Validate bounds through the parameter set, so that an out-of-range value is an input error naming it.
    model.parameters.with_values(theta)
    report = describe_model(model, theta or None)
    print(report.text())
    if args.json:
        write_json(args.json, report.to_dict())
    if args.plot:
        save_figure(plot_bode(report), args.plot)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="greybox", description="Grey-box models, closed-loop identification and digital RS control design.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    model = sub.add_parser("model", help="evaluate a model file: sampled matrices, Γ(θ), Γ'θ, poles, zeros, DC gain",
                           description="Evaluate a TOML model file at θ and print its summary.")
    model.add_argument("file", metavar="FILE.toml", help="model file")
    model.add_argument("--theta", nargs="+", metavar="NAME=VALUE", action="extend",
                       help="override parameter values (any parameter, free or fixed)")
    model.add_argument("--json", metavar="OUT", help="write the summary as JSON")
    model.add_argument("--plot", metavar="OUT.png", help="write a Bode magnitude and phase plot")
    model.add_argument("--debug", action="store_true", help="show tracebacks")
    model.set_defaults(func=_cmd_model)
    return parser


def _version() -> str:
    from . import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except InputError as exc:
        _report(exc, debug)
        return 2
    except ComputationError as exc:
        _report(exc, debug)
        return 1
    except KeyboardInterrupt:
        print("greybox: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line unless --debug
        _report(exc, debug, prefix="internal error: ")
        return 1


def _report(exc: BaseException, debug: bool, prefix: str = "") -> None:
    if debug:
        traceback.print_exc()
    message = " ".join(str(exc).split()) or type(exc).__name__
    print(f"greybox: error: {prefix}{message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
