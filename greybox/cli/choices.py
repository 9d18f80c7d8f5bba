"""Option values read from the library's registries when they are needed (a parse or a --help), not when the parser
is built: ``greybox --help`` stays fast, and what is registered by then (an adaptation law, say) is listed."""

from __future__ import annotations

import argparse

__all__ = ["Lazy", "law_names", "add_law_option", "jobs_value"]


class Lazy:
    """A value computed each time it is read, for argparse: as ``choices`` (iterated and searched) or as an
    attribute named in a help text's ``%(name)s``. Building the parser then imports nothing (``greybox --help`` stays
    fast); the library is imported when the option is parsed or its help is shown, and what is registered by then
    (an adaptation law, say) is what is listed.

    Parameters
    ----------
    get : callable
        () ↦ the sequence or text.
    """

    def __init__(self, get) -> None:
        self._get = get

    def __iter__(self):
        return iter(self._get())

    def __contains__(self, value) -> bool:
        return value in self._get()

    def __str__(self) -> str:
        return str(self._get())


def law_names() -> tuple[str, ...]:
    """The registered adaptation laws (greybox.fitting.laws.LAWS)."""
    from greybox.fitting.laws import LAWS

    return tuple(LAWS)


def add_law_option(parser: argparse.ArgumentParser, extra: tuple[str, ...] = (), *, help: str) -> None:
    """``--algorithm LAW``, its choices the registered adaptation laws then ``extra``, read when needed (``help``
    may name them as %(choices)s)."""
    parser.add_argument("--algorithm", metavar="LAW", choices=Lazy(lambda: law_names() + extra),
                        default="rls2", help=help)


def jobs_value(text: str) -> int:
    """--jobs checked when parsed (a single-input run does not use it, but a wrong value is still wrong)."""
    from greybox.limits import MAX_JOBS

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= value <= MAX_JOBS:
        raise argparse.ArgumentTypeError(f"{value} is not in 1 to {MAX_JOBS}")
    return value
