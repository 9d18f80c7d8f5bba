"""The console script's start-up: a Ctrl-C while it imports its modules ends it at once.

Nothing is written yet then, so the handler prints "greybox: interrupted" and exits with 130. Python's own handler
would raise KeyboardInterrupt wherever the import is, and inside an import lock's weakref callback that is only
printed as 'Exception ignored' and the command runs on. Installed only for the console script (``greybox`` as
argv[0]) and only over Python's default handler (an inherited SIG_IGN stays); :func:`greybox.cli.main` replaces it by
:func:`command_interrupt` once it runs (Python's KeyboardInterrupt, deferred out of the import machinery). Importing
:mod:`greybox` in a program of one's own changes nothing.
"""

import os
import signal
import sys


def startup_interrupt(signum, frame):  # pragma: no cover - runs in the console script's first ~0.3 s
    """End the console script: one line, exit 130."""
    os.write(2, b"greybox: interrupted\n")
    os._exit(130)


if (os.path.basename(sys.argv[0] if sys.argv else "") == "greybox"
        and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
    signal.signal(signal.SIGINT, startup_interrupt)


_pending = [False]


def _in_import(frame) -> bool:
    """The interrupted frame is importlib's own code (its lock callbacks run there; a module's body is not)."""
    return frame is not None and frame.f_code.co_filename.startswith("<frozen importlib")


def _defer() -> None:
    _pending[0] = True
    signal.signal(signal.SIGALRM, _retry)
    signal.setitimer(signal.ITIMER_REAL, 0.005)


def _retry(signum, frame):
    if not _pending[0]:
        return
    if _in_import(frame):
        _defer()
        return
    _pending[0] = False
    raise KeyboardInterrupt


def command_interrupt(signum, frame):
    """The console script's Ctrl-C once its own imports are done: KeyboardInterrupt, as Python's handler raises, but
    never inside the import machinery. A command's lazy import (a subcommand imports its modules when it runs) may be
    interrupted inside an import lock's weakref callback, where a KeyboardInterrupt is only printed as 'Exception
    ignored' and the command runs on; the interrupt is then raised 5 ms later, outside the import (SIGALRM)."""
    if _in_import(frame):
        _defer()
        return
    raise KeyboardInterrupt
