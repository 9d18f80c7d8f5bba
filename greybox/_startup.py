"""The console script's start-up: a Ctrl-C while it imports its modules ends it at once.

Nothing is written yet then, so the handler prints "greybox: interrupted" and exits with 130. Python's own handler
would raise KeyboardInterrupt wherever the import is, and inside an import lock's weakref callback that is only
printed as 'Exception ignored' and the command runs on. Installed only for the console script (``greybox`` as
argv[0]) and only over Python's default handler (an inherited SIG_IGN stays); :func:`greybox.cli.main` puts Python's
handler back once it runs. Importing :mod:`greybox` in a program of one's own changes nothing.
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
