"""What every subcommand shares: the parser class (every default in --help, renamed options refused), the
--json/--plot/--debug options, the check of every output path before any work (:func:`guard`), printing, warnings,
progress bars, NAME=VALUE options, batch outcomes (Ctrl-C included) and the exit codes (0 success, 2 bad input, 1 the
computation failed, 130 interrupted). The convention is documented in docs/cli.md."""

from __future__ import annotations

import argparse
import math
import re
import sys
import traceback
from collections.abc import Iterable, Mapping

from greybox.errors import ComputationError, InputError

from .choices import jobs_value
from .parser import DefaultsFormatter, Parser
from .progress import DelayedProgress, LazyProgress, ProgressBar
from .streams import quiet_streams
from .wakeup import sigint_seen

__all__ = ["Parser", "DefaultsFormatter", "renamed", "say", "warn", "ProgressBar", "DelayedProgress", "LazyProgress",
           "add_outputs", "add_parallel", "batch_outcome", "batch_interrupt", "batch_interrupted", "is_batch", "out_dir",
           "create_dir", "named_values", "flag_errors", "check_output_options",
           "guard", "run", "quiet_streams", "interrupted", "folder_outputs"]


class _Renamed(argparse.Action):
    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        super().__init__(option_strings, dest=argparse.SUPPRESS, nargs="?", default=argparse.SUPPRESS,
                         help=argparse.SUPPRESS)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} was renamed {self.new}")


def renamed(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    """Refuse the old option name ``old`` with one line naming ``new`` (exit 2); hidden from --help."""
    parser.add_argument(old, action=_Renamed, new=new)


_TEXT = {"stream": "stdout"}  # where say() prints: stderr while an output option is "-" (stdout holds that output)


def say(*parts) -> None:
    """print() to stdout, or to stderr when an output is written to stdout (``--json -``: stdout is then that output
    alone, for ``| jq``); a closed pipe (``greybox ... | head``) drops the rest (:class:`quiet_streams`), and the
    command still writes its files and returns its exit code."""
    print(*parts, file=getattr(sys, _TEXT["stream"]))


def warn(messages: Iterable[str]) -> None:
    """One ``greybox: warning:`` line on stderr per message."""
    for message in messages:
        print(f"greybox: warning: {message}", file=sys.stderr)


def add_outputs(parser: argparse.ArgumentParser, *, json_help: str = "write the results as JSON",
                plot_help: str | None = None) -> None:
    """The options every subcommand has: --json FILE, --plot FILE (when ``plot_help`` is given) and --debug."""
    parser.add_argument("--json", metavar="FILE", help=json_help)
    if plot_help is not None:
        parser.add_argument("--plot", metavar="FILE", help=f"{plot_help} (png, or the format of the extension)")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")


def add_parallel(parser: argparse.ArgumentParser, what: str) -> None:
    """--jobs N (local processes) and --scheduler ADDRESS (a Dask scheduler, or local:N for a LocalCluster)."""
    parser.add_argument("--jobs", type=jobs_value, default=1, metavar="N",
                        help=f"parallel local processes for {what}, 1 to 256 (default 1)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help=f"run {what} on Dask: tcp://host:8786, or local:N for a "
                        "LocalCluster of N workers started here (needs greybox-control[distributed])")


def is_batch(items: list[str]) -> bool:
    """Several inputs, a folder, or a pattern (an existing file is itself, even when its name holds [ ] * ?)."""
    from pathlib import Path

    def pattern(item: str) -> bool:
        return not Path(item).is_file() and any(ch in item for ch in "*?[")

    return len(items) > 1 or any(pattern(item) or Path(item).is_dir() for item in items)


def out_dir(value: str | None, default: str):
    """The --out-dir folder (``default`` when not given); :func:`guard` checks it."""
    from pathlib import Path

    return Path(value or default)


def folder_outputs(folder, names: Iterable[str], label: str = "--out-dir") -> dict:
    """Every file a folder output will write, each under its own label (``--out-dir o/K_act.toml``), for
    :func:`guard`: each name is checked against every input and every other output, through symlinks."""
    return {f"{label} {folder / name}": folder / name for name in names}


def create_dir(folder, label: str = "--out-dir") -> None:
    """mkdir -p, a failure an input error naming the folder; inside :class:`greybox.outputs.commit_together` the
    folders created are removed again when the command fails."""
    from greybox.outputs import make_folder

    try:
        make_folder(folder)
    except OSError as exc:
        raise InputError(f"{label} {folder}: cannot create the folder ({exc.strerror})") from None


def batch_outcome(rows: list[dict], summary, done: str) -> int:
    """Print one error line per failed row and the summary line; the exit code of a batch: 1 if a computation
    failed (an identification that did not converge included: its JSON is written), 2 if an input was bad, else 0.
    A row's ``status`` is "failed", "input error", "not converged: …" or anything else (done)."""
    failed = [r for r in rows if r["status"] in ("failed", "input error")]
    unconverged = [r for r in rows if str(r["status"]).startswith("not converged")]
    for row in failed:
        print(f"greybox: error: {row['message']}", file=sys.stderr)
    for row in unconverged:
        print(f"greybox: error: {row['data']}: {row['status']}", file=sys.stderr)
    say(f"{len(rows) - len(failed) - len(unconverged)} of {len(rows)} {done}; summary in {summary}")
    if unconverged or any(r["status"] == "failed" for r in failed):
        return 1
    return 2 if failed else 0


class batch_interrupt:
    """Context manager around a batch loop: SIGINT raises KeyboardInterrupt as usual and also sets a flag that
    :meth:`check` (called between tasks) turns into KeyboardInterrupt, since Python code run from inside CasADi can
    swallow the first one (a SWIG conversion clears it) and the batch would then run on to the end."""

    def __enter__(self):
        import signal

        from greybox.interrupt import catches_sigint

        self.requested, self._previous = False, None
        if catches_sigint():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        self.requested = True
        raise KeyboardInterrupt

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(self, kind, exc, tb):
        if self._previous is not None:
            import signal

            signal.signal(signal.SIGINT, self._previous)
        return False


def batch_interrupted(rows: list, inputs: list, key: str, write_summary, summary, done: str) -> int:
    """After Ctrl-C in a batch: every input without a row gets status "interrupted"; writes the summary with
    ``write_summary(rows)``, says how many ran and returns 130. ``key`` is the rows' input column ("file", "data")."""
    ran = [r for r in rows if r is not None]
    filled = [r if r is not None else {key: str(p), "status": "interrupted", "message": "not run: interrupted (Ctrl-C)"}
              for r, p in zip(rows, inputs)]
    write_summary(filled)
    say(f"interrupted: {len(ran)} of {len(inputs)} {done} before Ctrl-C (each of their files is complete, the others "
        f"have none); summary in {summary}")
    print("greybox: interrupted", file=sys.stderr)
    return 130


def named_values(items: list[str] | None, option: str) -> dict[str, float]:
    """NAME=VALUE options (``--theta``, ``--fix``, ``--theta0``) as a dict of finite floats."""
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"{option} {item!r}: expected name=value")
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"{option} {item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError(f"{option} {item!r}: value must be finite")
        out[name] = value
    return out


FILE_OPTIONS = ("json", "plot", "sensitivity_plot", "npz", "report", "out", "linear_out")  # every output file option
FOLDER_OPTIONS = ("out_dir",)  # every output folder option


def check_output_options(args: argparse.Namespace) -> None:
    """Right after parsing, before a subcommand imports anything: every output option can be written (the rules of
    :func:`greybox.outputs.check_writable`). :func:`guard` adds the checks that need the inputs."""
    from greybox.outputs import check_writable

    def given(names):
        return {f"--{n.replace('_', '-')}": getattr(args, n) for n in names if getattr(args, n, None) is not None}

    files = given(FILE_OPTIONS)
    to_stdout = [label for label, value in files.items() if str(value) == "-"]
    if len(to_stdout) > 1:
        raise InputError(f"{' and '.join(to_stdout)} are both '-' (stdout): give all but one of them a file name")
    _TEXT["stream"] = "stderr" if to_stdout else "stdout"  # the text report moves aside for the output on stdout
    check_writable(files, given(FOLDER_OPTIONS))


def guard(inputs: Iterable, outputs: Mapping[str, object], figures: Iterable[str] = (),
          folders: Mapping[str, object] | None = None) -> None:
    """Every output path checked before any work, the one place the subcommands do it: every figure output has a
    supported format, no output resolves to an input or to another output (:func:`greybox.outputs.check_outputs`),
    and each can be written (:func:`greybox.outputs.check_writable`): a file's folder exists and is writable, except a
    file in one of ``folders`` (label → folder, an ``--out-dir``), which is created when missing."""
    from greybox.outputs import check_outputs, check_writable, figure_format

    for label in figures:
        if outputs.get(label) is not None:
            try:
                figure_format(outputs[label])
            except InputError as exc:
                raise InputError(f"{label} {exc}") from None
    check_outputs(outputs, [p for p in inputs if p is not None])
    check_writable(outputs, folders)


class flag_errors:
    """Context manager: in an InputError's message, every setting name of ``flags`` (a whole word) becomes the
    option's flag (library messages name keys and values; the command line adds flag names), except where the word
    is a file's key or a noun: after ``[section] `` (a model file's ``[model] name``) or before a quoted value
    ("undefined name 'x'")."""

    def __init__(self, flags: Mapping[str, str]):
        self.flags = flags

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, InputError):
            message = str(exc)
            for key, option in self.flags.items():
                message = re.sub(rf"(?<![\w-])(?<!\] ){re.escape(key)}(?![\w-])(?! ')", option, message)
            if message != str(exc):
                raise InputError(message) from None
        return False


def run(command, debug: bool) -> int:
    """Call ``command()`` and turn its outcome into an exit code, with one line on stderr for a failure.

    numpy's floating-point warnings are silenced: the checks behind every result report what went wrong in one line
    (``--debug`` shows them)."""
    import warnings

    import numpy as np

    if not debug:
        np.seterr(all="ignore")
        warnings.simplefilter("ignore", RuntimeWarning)
    try:
        return int(command())
    except InputError as exc:
        _report(exc, debug)
        return 2
    except ComputationError as exc:
        _report(exc, debug)
        return 1
    except KeyboardInterrupt:
        interrupted()
        return 130
    except Exception as exc:  # a bug: still one line unless --debug
        if sigint_seen():  # a Ctrl-C that a library turned into another exception
            interrupted()
            return 130
        _report(exc, debug, prefix="internal error: ")
        return 1


def interrupted() -> None:
    """The one line of a Ctrl-C."""
    print("greybox: interrupted", file=sys.stderr)


MAX_MESSAGE = 400  # characters of the one-line error; longer ones are cut (the file and key come first)


def _report(exc: BaseException, debug: bool, prefix: str = "") -> None:
    if debug:
        traceback.print_exc()
    message = " ".join(str(exc).split()) or type(exc).__name__
    if len(message) > MAX_MESSAGE:
        message = f"{message[:MAX_MESSAGE]}… ({len(message)} characters)"
    print(f"greybox: error: {prefix}{message}", file=sys.stderr)
