"""Checks on parsed input values: numbers, keys, tables, shapes and polynomials, one copy each.

Every check raises :class:`~greybox.errors.InputError` whose message starts with ``where`` (the file, section and key,
for example ``"spec.toml: [design].youla_order"``) and says what was expected and what was found. A TOML or JSON bool
is never taken for a number.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from .errors import InputError

__all__ = ["is_real", "real", "whole", "flag", "table", "check_keys", "real_list", "polynomial", "as_poly",
           "finite_array", "shorten", "c_identifier"]


def shorten(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to about ``limit`` characters, for messages (a 400-digit number or a 10⁵-entry list is
    named, not printed).

    Parameters
    ----------
    value : object
        Anything.
    limit : int
        The most characters kept.

    Returns
    -------
    str
    """
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value) if not isinstance(value, (int, float)) or isinstance(value, bool) else str(value)
    if len(text) <= limit:
        return text
    return f"{text[: limit - 20]}… ({len(text)} characters)"


def is_real(value: object) -> bool:
    """True for a finite int or float (numpy scalars included) that is not a bool.

    Parameters
    ----------
    value : object
        Any parsed value.

    Returns
    -------
    bool
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:  # a 400-digit TOML integer
        return False


def real(value: object, where: str, *, positive: bool = False, nonnegative: bool = False,
         minimum: float | None = None, maximum: float | None = None) -> float:
    """A finite real number, optionally positive, non-negative or within [minimum, maximum].

    Parameters
    ----------
    value : object
        The parsed value.
    where : str
        What the value is (file, section, key), the start of the error message.
    positive, nonnegative : bool
        Require value > 0 or value ≥ 0.
    minimum, maximum : float, optional
        Inclusive bounds.

    Returns
    -------
    float

    Raises
    ------
    InputError
        When the value is not a finite number (a bool included) or breaks a bound.
    """
    if not is_real(value):
        raise InputError(f"{where} must be a finite number, got {shorten(value)}")
    x = float(value)  # type: ignore[arg-type]
    if positive and x <= 0:
        raise InputError(f"{where} must be positive, got {shorten(value)}")
    if nonnegative and x < 0:
        raise InputError(f"{where} must be non-negative, got {shorten(value)}")
    if minimum is not None and x < minimum:
        raise InputError(f"{where} must be at least {minimum:g}, got {shorten(value)}")
    if maximum is not None and x > maximum:
        raise InputError(f"{where} must be at most {maximum:g}, got {shorten(value)}")
    return x


def whole(value: object, where: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """A whole number (an int, or a float with no fractional part), optionally within [minimum, maximum].

    Parameters
    ----------
    value : object
        The parsed value.
    where : str
        What the value is, the start of the error message.
    minimum, maximum : int, optional
        Inclusive bounds.

    Returns
    -------
    int

    Raises
    ------
    InputError
        When the value is not a whole number or breaks a bound.
    """
    x = real(value, where)
    if x != int(x):
        raise InputError(f"{where} must be a whole number, got {shorten(value)}")
    if minimum is not None and x < minimum:
        raise InputError(f"{where} must be at least {minimum}, got {shorten(value)}")
    if maximum is not None and x > maximum:
        raise InputError(f"{where} must be at most {maximum}, got {shorten(value)}")
    return int(x)


def flag(value: object, where: str) -> bool:
    """A bool (TOML ``true`` / ``false``), never a number or a string.

    Parameters
    ----------
    value : object
        The parsed value.
    where : str
        What the value is, the start of the error message.

    Returns
    -------
    bool

    Raises
    ------
    InputError
        When the value is not a bool.
    """
    if not isinstance(value, bool):
        raise InputError(f"{where} must be true or false, got {shorten(value)}")
    return value


def table(value: object, where: str) -> Mapping:
    """A TOML table or JSON object.

    Parameters
    ----------
    value : object
        The parsed value.
    where : str
        What the value is, the start of the error message.

    Returns
    -------
    Mapping

    Raises
    ------
    InputError
        When the value is not a mapping.
    """
    if not isinstance(value, Mapping):
        raise InputError(f"{where} must be a table")
    return value


def check_keys(value: object, allowed: Iterable[str], where: str, *, kind: str = "key") -> Mapping:
    """A table whose keys all belong to ``allowed``; the first unknown key is named with the allowed ones.

    Parameters
    ----------
    value : object
        The parsed table.
    allowed : iterable of str
        The keys it may hold.
    where : str
        What the table is, the start of the error message.
    kind : str
        What a key is called in the message ("key", "section", ...).

    Returns
    -------
    Mapping
        ``value`` itself.

    Raises
    ------
    InputError
        When the value is not a table or holds an unknown key.
    """
    mapping = table(value, where)
    allowed = list(allowed)
    unknown = sorted(set(mapping) - set(allowed))
    if unknown:
        raise InputError(f"{where} has unknown {kind} {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
    return mapping


def real_list(value: object, where: str, *, length: int | None = None, max_length: int | None = None) -> list[float]:
    """A non-empty list of finite numbers, optionally of a given length.

    Parameters
    ----------
    value : object
        The parsed value.
    where : str
        What the value is, the start of the error message; an entry is named ``where[i]``.
    length : int, optional
        The required number of entries.
    max_length : int, optional
        The most entries accepted (checked before any entry is converted).

    Returns
    -------
    list of float

    Raises
    ------
    InputError
        When the value is not a list, is empty, has the wrong length or holds a non-number.
    """
    if not isinstance(value, (list, tuple)) or not value or (length is not None and len(value) != length):
        size = f"{length} " if length is not None else "a non-empty list of "
        raise InputError(f"{where} must be {size}{'numbers' if length is None else 'numbers in a list'}, "
                         f"got {shorten(value)}")
    if max_length is not None and len(value) > max_length:
        raise InputError(f"{where} has {len(value)} entries, more than the cap of {max_length}; see greybox.limits")
    return [real(v, f"{where}[{i}]") for i, v in enumerate(value)]


def polynomial(value: object, where: str, *, monic: bool = False, max_length: int | None = None) -> np.ndarray:
    """A polynomial in q⁻¹ from a parsed list (q⁰ term first), optionally monic.

    Parameters
    ----------
    value : object
        The parsed list of coefficients.
    where : str
        What the value is, the start of the error message.
    monic : bool
        Require the q⁰ coefficient to be 1.
    max_length : int, optional
        The most coefficients accepted.

    Returns
    -------
    numpy.ndarray
        The coefficients as a 1-D float array.

    Raises
    ------
    InputError
        When the value is not a non-empty list of finite numbers, or not monic when asked.
    """
    coefficients = np.array(real_list(value, where, max_length=max_length))
    if monic and abs(coefficients[0] - 1) > 1e-12:
        raise InputError(f"{where} must start with 1 (a0 = 1), got {coefficients[0]:g}")
    return coefficients


def as_poly(p: object, *, name: str = "polynomial") -> np.ndarray:
    """Validate and copy a coefficient array of a polynomial in q⁻¹ (q⁰ term first).

    Parameters
    ----------
    p : array_like
        1-D coefficients.
    name : str
        The polynomial's name in error messages.

    Returns
    -------
    numpy.ndarray
        A new 1-D float array.

    Raises
    ------
    InputError
        When ``p`` is not 1-D, empty, or has a non-finite coefficient.
    """
    if np.ndim(p) > 1:
        raise InputError(f"{name}: expected a 1-D coefficient array, got shape {np.shape(p)}")
    try:
        arr = np.array(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected numbers, got {shorten(p)}") from None
    if arr.size == 0:
        raise InputError(f"{name}: empty coefficient array")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: coefficients must be finite, got {shorten(arr.tolist())}")
    return arr


def finite_array(x: object, where: str, *, ndim: int | None = None, shape: tuple[int, ...] | None = None,
                 index: str = "index") -> np.ndarray:
    """A float array with finite entries, optionally of a given number of dimensions or shape.

    Parameters
    ----------
    x : array_like
        The values.
    where : str
        What the array is, the start of the error message.
    ndim : int, optional
        Required number of dimensions.
    shape : tuple of int, optional
        Required shape.
    index : str
        What an index is called in the message ("sample" for a signal).

    Returns
    -------
    numpy.ndarray
        A new float array.

    Raises
    ------
    InputError
        When the values are not numeric, have the wrong dimensions or shape, or are not all finite (the first bad
        index is named).
    """
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where} must be numeric") from None
    if ndim is not None and arr.ndim != ndim:
        raise InputError(f"{where} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise InputError(f"{where} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.unravel_index(int(np.argmax(~np.isfinite(arr))), arr.shape) if arr.ndim else ()
        at = bad[0] if len(bad) == 1 else bad
        raise InputError(f"{where} is not finite at {index} {at} ({arr[bad]})")
    return arr


def c_identifier(value: object, where: str = "name", *, max_length: int = 40) -> str:
    """A prefix for generated C symbols and files: letters, digits and _, not starting with a digit.

    Parameters
    ----------
    value : object
        The candidate.
    where : str
        What to name in the error.
    max_length : int
        The longest accepted.

    Returns
    -------
    str

    Raises
    ------
    InputError
        When ``value`` is not such a string.

    Examples
    --------
    >>> c_identifier("focus_rs3")
    'focus_rs3'
    """
    text = value if isinstance(value, str) else ""
    if not text or not (text[0].isascii() and (text[0].isalpha() or text[0] == "_")) or not all(
            c.isascii() and (c.isalnum() or c == "_") for c in text):
        raise InputError(f"{where} must be a C identifier (letters, digits, _; not starting with a digit), got "
                         f"{shorten(value)}")
    if len(text) > max_length:
        raise InputError(f"{where} must be at most {max_length} characters, got {len(text)}")
    return text
