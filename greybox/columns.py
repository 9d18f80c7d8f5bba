"""Column roles: reading a CSV file whose header uses other names than a reader's own.

A reader knows its columns by names (``dz_um``, ``e_F``; ``r``, ``y``, ``u``); an instrument's export has its own
(``Defocus [um]``, ``FE``; ``setpoint``, ``position``). ``columns`` maps a role — one of the reader's names — to the
name as written in the file, with or without its unit suffix (``Defocus [um]`` or ``Defocus``), matched without
regard to case or surrounding spaces. :func:`check_roles` checks such a mapping against the reader's roles;
:func:`rename` gives the header's names with the mapped columns renamed to their roles (the unit kept, so that
``Defocus [um]`` given for ``dz`` reads as ``dz [um]``) and the other columns that would read as a mapped role
blanked, so that the user's choice wins over a coincidence of names. The command line's form is
``--columns ROLE=NAME …``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence

from .errors import InputError
from .inputs import describe_header

__all__ = ["check_roles", "rename"]


def check_roles(columns: Mapping[str, str] | None, roles: Sequence[str], *, numbered: Sequence[str] = ()
                ) -> dict[str, str]:
    """A checked role → name mapping, keyed by the roles in lower case.

    Parameters
    ----------
    columns : mapping, optional
        Role → the column's name in the file.
    roles : sequence of str
        The reader's roles, as they are written in messages (``"e_F"``).
    numbered : sequence of str
        Prefixes of numbered roles (``"r"`` accepts ``r1``, ``r2``, …).

    Returns
    -------
    dict

    Raises
    ------
    InputError
        For an unknown role, an empty name, a role given twice or one column given two roles.
    """
    known = {r.lower() for r in roles}
    pattern = re.compile(rf"^(?:{'|'.join(map(re.escape, numbered))})[1-9][0-9]*$") if numbered else None
    out: dict[str, str] = {}
    for role, name in (columns or {}).items():
        key = str(role).strip().lower()
        if key not in known and not (pattern and pattern.match(key)):
            listed = ", ".join([*roles, *(f"{p}1, {p}2, …" for p in numbered)])
            raise InputError(f"columns: unknown role {role!r}: expected one of {listed}")
        if key in out:
            raise InputError(f"columns: the role {role!r} is given twice")
        if not isinstance(name, str) or not name.strip():
            raise InputError(f"columns: {role}: give the column's name as written in the header")
        if name.strip().lower() in {v.lower() for v in out.values()}:
            raise InputError(f"columns: {name.strip()!r} is given two roles")
        out[key] = name.strip()
    return out


def rename(header, columns: Mapping[str, str], path, *, families: Mapping[str, Iterable[str]] | None = None,
           label: Mapping[str, str] | None = None) -> list[str]:
    """The header's names in lower case (units taken out), the mapped columns renamed to their roles.

    Parameters
    ----------
    header : CsvHeader or list of str
        The header (:class:`greybox.inputs.CsvHeader`: names without units, ``raw`` as written).
    columns : mapping
        :func:`check_roles`' result.
    path : str or Path
        The file, for messages.
    families : mapping, optional
        Role → the other names a reader takes for it (``dz`` → ``dz_um``, ``dz_nm``, …): unmapped columns of those
        names are blanked (``""``) when the role is mapped.
    label : mapping, optional
        Role in lower case → as written in messages.

    Returns
    -------
    list of str

    Raises
    ------
    InputError
        When a given name is not in the header, or names several columns.
    """
    names = [str(c).lower() for c in header]
    raw = list(getattr(header, "raw", header))
    found = describe_header(header)
    mapped: dict[int, str] = {}
    for role, wanted in columns.items():
        hits = [i for i, c in enumerate(raw) if wanted.lower() in (str(c).strip().lower(), names[i])]
        if len(hits) != 1:
            what = "is not in the header" if not hits else "names several columns"
            raise InputError(f"{path}: the column given for {(label or {}).get(role, role)}, {wanted!r}, {what}; "
                             f"{found}")
        mapped[hits[0]] = role
    taken = {name for role in columns for name in (families or {}).get(role, (role,))}
    for i, name in enumerate(names):
        if i in mapped:
            names[i] = mapped[i]
        elif name.replace("µ", "u").replace("μ", "u") in taken or name in columns:
            names[i] = ""  # a column the reader's own names would take for a role given explicitly: ignored
    return names

