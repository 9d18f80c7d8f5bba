"""``--columns ROLE=NAME …``: the one option that maps a CSV header's own names to a reader's roles
(:mod:`greybox.columns`), for ``fit-scurve`` and ``identify``."""

from __future__ import annotations

import argparse

from greybox.errors import InputError

__all__ = ["add_columns_option", "named_columns"]


def add_columns_option(p: argparse.ArgumentParser, roles: str, example: str) -> None:
    """``--columns ROLE=NAME …``: which column of a CSV header with other names plays which role."""
    p.add_argument("--columns", nargs="+", action="extend", metavar="ROLE=NAME",
                   help=f"for a CSV header with other names: which column is {roles}, e.g. --columns {example} (the "
                   "name as written, with or without its unit; default: the standard names)")


def named_columns(items: list[str] | None, option: str = "--columns") -> dict[str, str]:
    """``--columns ROLE=NAME`` items as a dict (the roles are checked by the reader, :mod:`greybox.columns`)."""
    out: dict[str, str] = {}
    for item in items or []:
        role, sep, name = item.partition("=")
        if not sep or not role.strip() or not name.strip():
            raise InputError(f"{option} {item!r}: expected ROLE=NAME, e.g. 'dz=Defocus [um]'")
        if role.strip().lower() in {k.lower() for k in out}:
            raise InputError(f"{option}: the role {role.strip()!r} is given twice")
        out[role.strip()] = name.strip()
    return out
