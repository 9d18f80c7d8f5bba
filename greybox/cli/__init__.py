"""The console script ``greybox``: one module per subcommand, each parsing its options, calling the library, printing
and writing files. No numerics here: library results are dataclasses with ``to_dict()``, ``text()`` and ``plot()``.

Subcommands import what they need when they run, so ``greybox --help`` stays fast.

The options follow one convention (docs/cli.md): ``--out-dir DIR``, ``--json FILE``, ``--plot FILE``, every output
path checked before any work.

Exit codes: 0 success; 2 bad input (one line on stderr, no traceback); 1 the computation failed; 130 interrupted.
``--debug`` adds the traceback.
"""

from __future__ import annotations

import sys

from . import codegen, design, fit_scurve, focus, identify, model, reduce, scurve_reference
from .common import Parser, check_output_options, interrupted, quiet_streams, run
from .wakeup import watch_sigint

__all__ = ["main", "build_parser"]

SUBCOMMANDS = (model, fit_scurve, scurve_reference, identify, design, reduce, codegen, focus)


def build_parser() -> Parser:
    """The argument parser of ``greybox`` with every subcommand."""
    from greybox import __version__

    parser = Parser(prog="greybox", description="Grey-box models, closed-loop identification and digital RS control "
                    "design.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for module in SUBCOMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``greybox`` with ``argv`` (``sys.argv[1:]`` by default) and return the exit code.

    A closed stdout or stderr pipe only silences the rest of the output (:class:`~greybox.cli.common.quiet_streams`);
    a Ctrl-C anywhere in here, the subcommand's imports included, is "greybox: interrupted" and exit 130."""
    entry = argv is None  # the console script: this process ends when main returns
    import signal

    from greybox._startup import command_interrupt, startup_interrupt

    if signal.getsignal(signal.SIGINT) is startup_interrupt:  # the imports are done: KeyboardInterrupt from here on
        signal.signal(signal.SIGINT, command_interrupt)  # (Python's, but never inside an import: _startup)
    if entry:
        watch_sigint()
    try:
        argv = sys.argv[1:] if argv is None else list(argv)

        def command() -> int:
            args = build_parser().parse_args(argv)
            check_output_options(args)  # every output path, before the subcommand imports or reads anything
            return args.func(args)

        with quiet_streams():
            try:
                code = run(command, "--debug" in argv)
            except KeyboardInterrupt:  # outside run()'s own handler: its imports, argparse
                if entry:
                    _ignore_sigint()
                interrupted()
                return 130
            if entry:  # done, files written: a Ctrl-C now would only kill the interpreter's shutdown (exit -2)
                _ignore_sigint()
            return code
    except KeyboardInterrupt:
        if entry:  # a second Ctrl-C while the line is printed is ignored
            _ignore_sigint()
        interrupted()
        return 130


def _ignore_sigint() -> None:
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
