"""A Ctrl-C seen through the interpreter's signal wake-up pipe: for errors a library raised in its place."""

from __future__ import annotations

__all__ = ["watch_sigint", "sigint_seen"]

_WAKE = {"fd": None, "seen": False}  # the read end of the signal wake-up pipe, and whether a SIGINT came through it


def watch_sigint() -> None:
    """Have every signal the interpreter handles written to a pipe (``signal.set_wakeup_fd``), so that an error
    raised because a Ctrl-C landed inside a library call (CasADi's argument conversion reports a KeyboardInterrupt
    as "Wrong number or type of arguments") is still reported as the interruption it is. The handlers themselves
    are not touched. Console script only (the main thread; one wake-up fd per process)."""
    import os
    import signal

    try:
        r, w = os.pipe()
        os.set_blocking(r, False)
        os.set_blocking(w, False)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except (ValueError, OSError):  # not the main thread, or no pipe: errors are reported as they are
        return
    _WAKE["fd"] = r


def sigint_seen() -> bool:
    """Whether a SIGINT reached the interpreter since :func:`watch_sigint`."""
    import os
    import signal

    fd = _WAKE["fd"]
    while fd is not None and not _WAKE["seen"]:
        try:
            data = os.read(fd, 4096)
        except (BlockingIOError, OSError):
            break
        if not data:
            break
        _WAKE["seen"] = int(signal.SIGINT) in data
    return _WAKE["seen"]
