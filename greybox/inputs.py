"""Reading input files: one place that turns file-system and parse failures into InputErrors naming the file."""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import re
import stat
import tomllib
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .errors import InputError
from .limits import MAX_ARCHIVE_BYTES, MAX_CELL, MAX_CSV_BYTES, MAX_TOML_BYTES
from .validate import shorten

__all__ = ["read_bytes", "byte_cap", "decode_text", "read_text", "read_toml", "read_json", "read_document", "read_csv_table",
           "CsvHeader", "describe_header", "split_unit", "csv_number", "read_numeric_csv", "read_whitespace_table",
           "read_state_space", "collect_inputs"]


def read_bytes(path: str | Path, *, what: str = "file", cap: int | None = None) -> bytes:
    """The file's bytes, read in a bounded way: at most ``cap`` + 1 bytes are ever read, from any kind of file (a
    regular file, a FIFO, ``/dev/zero``, a pipe), so an endless or huge input is refused without being held in memory.

    Missing, a directory, unreadable or above the cap is an InputError naming the path (and the cap).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file should be, for messages.
    cap : int, optional
        The most bytes accepted; by default the cap for the kind of file :func:`byte_cap` gives for ``what`` and the
        suffix (:data:`greybox.limits.MAX_TOML_BYTES` for TOML and JSON documents,
        :data:`greybox.limits.MAX_CSV_BYTES` for CSV and data tables).

    Returns
    -------
    bytes

    Raises
    ------
    InputError
        When the file is missing, a directory, unreadable or larger than the cap.
    """
    path = Path(path)
    cap = byte_cap(path, what) if cap is None else int(cap)
    try:
        with open(path, "rb", buffering=0) as fh:
            if stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                size = os.fstat(fh.fileno()).st_size
                if size > cap:
                    raise _too_large(path, what, cap, size)
                first = fh.read(size + 1) or b""  # one read of the size found (read(n) allocates n bytes)
                if len(first) <= size:
                    return first
                buffer = bytearray(first)  # it grew since the stat: read on, bounded
            else:  # a FIFO, a device, a pipe: read in chunks, never more than cap + 1 bytes
                buffer = bytearray()
            while len(buffer) <= cap:
                chunk = fh.read(min(_CHUNK, cap + 1 - len(buffer)))
                if not chunk:
                    break
                buffer += chunk
            if len(buffer) > cap:
                raise _too_large(path, what, cap, None)
            return bytes(buffer)
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a {what}") from None
    except MemoryError:
        raise InputError(f"{path}: not enough memory to read it (the cap is {_bytes_text(cap)}); see "
                         "greybox.limits") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None


_CHUNK = 1 << 20
_DOCUMENT_SUFFIXES = (".toml", ".json")
_DOCUMENT_WORDS = ("toml", "json")


def byte_cap(path: str | Path, what: str = "file") -> int:
    """The byte cap of an input file: :data:`greybox.limits.MAX_TOML_BYTES` for a TOML or JSON document (by its
    suffix, or ``what`` naming TOML/JSON), :data:`greybox.limits.MAX_CSV_BYTES` for anything else (CSV records,
    S-curves, data tables, state-space archives).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file should be.

    Returns
    -------
    int
    """
    if Path(path).suffix.lower() in _DOCUMENT_SUFFIXES or any(w in what.lower() for w in _DOCUMENT_WORDS):
        return MAX_TOML_BYTES
    return MAX_CSV_BYTES


def _bytes_text(n: int) -> str:
    for unit, size in (("GB", 10**9), ("MB", 10**6), ("kB", 10**3)):
        if n >= size and n % size == 0:
            return f"{n // size} {unit}"
    return f"{n} bytes"


def _too_large(path: Path, what: str, cap: int, size: int | None) -> InputError:
    kind = {MAX_TOML_BYTES: "MAX_TOML_BYTES", MAX_CSV_BYTES: "MAX_CSV_BYTES", MAX_ARCHIVE_BYTES: "MAX_ARCHIVE_BYTES"
            }.get(cap, "a cap")
    got = f"{size} bytes, more than" if size is not None else "more bytes than"
    return InputError(f"{path}: {got} the cap of {_bytes_text(cap)} for a {what} ({kind}); see greybox.limits")


def decode_text(path: str | Path, content: bytes, *, encoding: str = "utf-8") -> str:
    """Bytes of a text file as text; not valid in ``encoding`` is an InputError naming the path.

    Parameters
    ----------
    path : str or Path
        The file, for the message.
    content : bytes
        Its bytes.
    encoding : str
        ``utf-8``, or ``utf-8-sig`` to accept a byte-order mark.

    Returns
    -------
    str

    Raises
    ------
    InputError
        When the bytes are not valid text.
    """
    try:
        return content.decode(encoding)
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text") from None


def read_text(path: str | Path, *, what: str = "file", encoding: str = "utf-8", cap: int | None = None) -> str:
    """The file's text (at most ``cap`` bytes, :func:`read_bytes`); missing, a directory, unreadable, too large or not
    UTF-8 is an InputError naming the path."""
    return decode_text(path, read_bytes(path, what=what, cap=cap), encoding=encoding)


def read_toml(path: str | Path, *, what: str = "TOML file") -> dict:
    """A TOML file as a dict (a UTF-8 byte-order mark is accepted, as in CSV files).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file should be, for messages.

    Returns
    -------
    dict

    Raises
    ------
    InputError
        When the file cannot be read, is not TOML, or is nested too deeply.
    """
    text = read_text(path, what=what, encoding="utf-8-sig", cap=MAX_TOML_BYTES)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"{path}: invalid TOML: nested too deeply") from None


def read_json(path: str | Path, *, what: str = "JSON file") -> object:
    """A JSON file's value (a UTF-8 byte-order mark is accepted; NaN, Infinity and huge integers are refused).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file should be, for messages.

    Returns
    -------
    object

    Raises
    ------
    InputError
        When the file cannot be read, is not strict JSON, or is nested too deeply.
    """
    text = read_text(path, what=what, encoding="utf-8-sig", cap=MAX_TOML_BYTES)

    def refuse(token: str):
        raise ValueError(f"{token} is not a JSON number")

    try:
        return json.loads(text, parse_constant=refuse)
    except (json.JSONDecodeError, ValueError) as exc:  # ValueError: NaN/Infinity, or an integer of > 4300 digits
        raise InputError(f"{path}: invalid JSON: {shorten(str(exc), 120)}") from None
    except RecursionError:
        raise InputError(f"{path}: invalid JSON: nested too deeply") from None


def read_document(path: str | Path, *, what: str = "file"):
    """JSON for a .json file, TOML otherwise."""
    return read_json(path, what=what) if Path(path).suffix.lower() == ".json" else read_toml(path, what=what)


class CsvHeader(list):
    """A CSV header: the column names (a list of str, units taken out) with what the reader found.

    ``dz [um]``, ``dz (µm)`` and ``dz/µm`` are the name ``dz`` with the unit ``um``/``µm``; a name without such a
    suffix has the unit None. Readers match the names and decide what a unit means for their columns.

    Parameters
    ----------
    raw : list of str
        The header cells as written (stripped).
    delimiter : str
        ``","``, ``";"``, ``"\t"``, or ``" "`` for runs of whitespace.
    decimal : str
        ``"."``, or ``","`` for decimal commas.
    line : int
        The header's line number (1-based).

    Attributes
    ----------
    raw : list of str
        The header cells as written.
    units : list of (str or None)
        The unit of each column, from the header.
    delimiter, decimal : str
        The dialect found.
    line : int
        The header's line number.
    """

    def __init__(self, raw: list[str], delimiter: str = ",", decimal: str = ".", line: int = 1):
        pairs = [split_unit(c) for c in raw]
        super().__init__(name for name, _ in pairs)
        self.raw = list(raw)
        self.units = [unit for _, unit in pairs]
        self.delimiter, self.decimal, self.line = delimiter, decimal, line

    def describe(self) -> str:
        """One line naming the header found and its dialect, for messages.

        Returns
        -------
        str
        """
        cells = ", ".join(shorten(c, 40) for c in self.raw[:12]) + (", ..." if len(self.raw) > 12 else "")
        kind = _DELIMITER_NAMES[self.delimiter] + ("; decimal commas" if self.decimal == "," else "")
        count = f"{len(self.raw)} column{'s' if len(self.raw) != 1 else ''}"
        return f"the header (line {self.line}, {kind}) has {count}: {cells}"


def describe_header(header) -> str:
    """The header found, for a message: :meth:`CsvHeader.describe` (with its dialect), or the names of a plain list.

    Parameters
    ----------
    header : CsvHeader or list of str

    Returns
    -------
    str
    """
    if hasattr(header, "describe"):
        return header.describe()
    return "the header has " + ", ".join(map(repr, getattr(header, "raw", header)))


_DELIMITER_NAMES = {",": "comma-separated", ";": "semicolon-separated", "\t": "tab-separated",
                    " ": "whitespace-separated"}
_UNIT_SUFFIX = re.compile(r"^(?P<name>[^\[\]()/]*?)\s*(?:\[\s*(?P<b>[^\[\]]+?)\s*\]|\(\s*(?P<p>[^()]+?)\s*\)"
                          r"|/\s*(?P<s>[^\s/\[\]()]+))$")


def split_unit(cell: str) -> tuple[str, str | None]:
    """A header cell's name and unit: ``"dz [um]"``, ``"dz (µm)"`` and ``"dz/µm"`` → ``("dz", "um"/"µm")``; a cell
    without a unit suffix → ``(cell, None)``.

    Parameters
    ----------
    cell : str
        The header cell.

    Returns
    -------
    name : str
    unit : str or None
    """
    text = cell.strip()
    match = _UNIT_SUFFIX.match(text)
    if not match or not match["name"].strip():
        return text, None
    return match["name"].strip(), match["b"] or match["p"] or match["s"]


def _dialect(first: str) -> str:
    """The delimiter from the header line (outside quotes): a tab, else a semicolon, else a comma, else runs of
    whitespace between two or more names."""
    bare = re.sub(r'"[^"]*"', "", first)
    if "\t" in bare:
        delimiter = "\t"
    elif ";" in bare:
        delimiter = ";"
    elif "," in bare or len(_whitespace_cells(first)) < 2:
        delimiter = ","
    else:
        delimiter = " "
    return delimiter


def _whitespace_cells(line: str) -> list[str]:
    """A whitespace-separated header's cells, a unit written apart (``dz [um]``, ``dz (µm)``, ``dz / µm``) kept with
    its name."""
    cells: list[str] = []
    for token in line.split():
        if cells and (token[0] in "[(/" or cells[-1].endswith("/")):
            cells[-1] += ("" if token[0] == "/" or cells[-1].endswith("/") else " ") + token
        else:
            cells.append(token)
    return cells


def _sniff(text: str) -> tuple[str, str, str, int]:
    """(text, delimiter, decimal, lines skipped): a byte-order mark and an Excel ``sep=;`` first line taken off, the
    delimiter that line names or :func:`_dialect`'s from the first non-blank line, and decimal commas when the
    delimiter is not a comma and a cell below the header is a number written with one (no copy of a large text on
    the common path)."""
    if text.startswith("\ufeff"):
        text = text[1:]
    end = text.find("\n")
    match = re.fullmatch(r"\s*sep=(.)\s*", text[: end if end >= 0 else len(text)].rstrip("\r"))
    skipped = 0
    if match and match[1] in _DELIMITER_NAMES:
        text, skipped = (text[end + 1:] if end >= 0 else ""), 1
    head = text[:4096]
    start = len(head) - len(head.lstrip("\r\n"))
    end = text.find("\n", start)
    end = len(text) if end < 0 else end
    first = text[start:end]
    delimiter = match[1] if skipped else _dialect(first)
    decimal = "," if delimiter != "," and _DECIMAL_COMMA.search(text, end) else "."
    return text, delimiter, decimal, skipped


# a cell that is a number with a decimal comma (1,5  -0,25  ,5  2,0e-3), between delimiters or line ends
_DECIMAL_COMMA = re.compile(r"(?:^|[;\t ])[+-]?\d*,\d+(?:[eE][+-]?\d+)?[ \t]*(?=[;\t\r\n]|$)", re.MULTILINE)


def read_csv_table(path: str | Path, *, example: str = "r, y, ...", max_rows: int | None = None,
                   text: str | None = None) -> tuple[CsvHeader, list[tuple[int, list[str]]]]:
    """The header and the non-empty data rows, with their line numbers, of a CSV file in any common dialect.

    The delimiter is sniffed from the header line (a tab, a semicolon, a comma, or runs of whitespace; an Excel
    ``sep=;`` first line is obeyed), decimal commas are recognised when the delimiter is not a comma, a byte-order mark
    and CRLF line ends are accepted, and header units (``dz [um]``, ``dz (µm)``, ``dz/µm``) are split from the names
    (:class:`CsvHeader`).

    Parameters
    ----------
    path : str or Path
        The CSV file (UTF-8, an optional byte-order mark).
    example : str
        The header the caller expects, for the message when the first row holds numbers.
    max_rows : int, optional
        The most data rows accepted (reading stops, with an error, at the first row past it).
    text : str, optional
        The file's content, already read (a worker gets it as bytes from the client); ``path`` then only names it.

    Returns
    -------
    header : CsvHeader
        The column names (units split off), with ``raw``, ``units``, ``delimiter``, ``decimal`` and ``line``.
    rows : list of (int, list of str)
        (line number, cells) of every non-empty data row.

    Raises
    ------
    InputError
        When the file cannot be read, is empty, or its first row is not a header.
    """
    path = Path(path)
    if text is None:
        text = read_text(path, what="CSV file", encoding="utf-8-sig")
    text, delimiter, decimal, skipped = _sniff(text)
    rows = []
    if delimiter == " ":  # (line number, cells); the header keeps a unit written apart with its name
        reader = None
        numbered = ((n, _whitespace_cells(line) if not rows else line.split())  # lazy: rows is the list filled below
                    for n, line in enumerate(text.splitlines(), start=1))
    else:
        reader = csv.reader(text.splitlines(), delimiter=delimiter)
        numbered = ((reader.line_num, row) for row in reader)
    try:
        for number, row in numbered:
            if any(c.strip() for c in row):
                rows.append((number + skipped, row))
                if max_rows is not None and len(rows) > max_rows + 1:
                    raise InputError(f"{path}: more than {max_rows} data rows (the cap for this file); see "
                                     "greybox.limits")
    except csv.Error as exc:
        raise InputError(f"{path}: line {reader.line_num + skipped}: not valid CSV ({exc})") from None
    if not rows:
        raise InputError(f"{path}: empty file, expected a header row and data")
    header = CsvHeader([c.strip() for c in rows[0][1]], delimiter, decimal, rows[0][0])
    if all(_is_number(c, decimal) for c in header.raw):
        raise InputError(f"{path}: line {rows[0][0]}: expected a header row ({example}), found numbers")
    return header, rows[1:]


def read_numeric_csv(path: str | Path, *, select=None, example: str = "r, y, ...", max_rows: int | None = None,
                     text: str | None = None) -> tuple[CsvHeader, np.ndarray]:
    """A CSV file of a header row and numbers: the header and a rows × columns array, every cell a finite number.

    Any common dialect is read (:func:`read_csv_table`: comma, semicolon, tab or whitespace separated, decimal commas
    with a non-comma delimiter, a byte-order mark, CRLF, header units split from the names). The common path is
    numpy's C parser over every column (2·10⁶ rows × 3 columns of a comma file in under a second); when it refuses the
    file (a non-numeric cell anywhere, a row of another width) or a selected cell is not finite, the file is read again
    cell by cell, which checks only the selected columns and names the line and column of a bad cell
    (:func:`csv_number`'s rules).

    Parameters
    ----------
    path : str or Path
        The CSV file (UTF-8, an optional byte-order mark).
    select : callable, optional
        ``select(header) → list of column names`` to read (the others may hold anything); all columns by default.
        ``header`` is a :class:`CsvHeader` (a list of the names, units split off, with ``units``, ``raw`` and
        ``describe()`` for messages). It may raise InputError (a missing column).
    example : str
        The header the caller expects, for the message when the first row holds numbers.
    max_rows : int, optional
        The most data rows accepted, checked on the line count before parsing.
    text : str, optional
        The file's content, already read; ``path`` then only names it.

    Returns
    -------
    header : CsvHeader
    values : numpy.ndarray
        rows × selected columns, float, in the order ``select`` gave.

    Raises
    ------
    InputError
        Naming the file, line and column.
    """
    import io

    path = Path(path)
    if text is None:
        text = read_text(path, what="CSV file", encoding="utf-8-sig")
    original = text
    text, delimiter, decimal, skipped = _sniff(text)
    if max_rows is not None and text.count("\n") > max_rows + 64:  # blank lines aside, before any allocation
        if _nonblank_lines(text) > max_rows + 1:
            raise InputError(f"{path}: more than {max_rows} data rows (the cap for this file); see greybox.limits")
    stripped = text.lstrip("\r\n")
    first, _, body = stripped.partition("\n")
    cells = _whitespace_cells(first) if delimiter == " " else next(csv.reader([first], delimiter=delimiter), [])
    line = 1 + skipped + text[: len(text) - len(stripped)].count("\n")
    header = CsvHeader([c.strip() for c in cells], delimiter, decimal, line)
    # the fast path: numpy's parser; decimal commas only when no cell also holds a point (1.234,5 is refused below)
    if header and not all(_is_number(c, decimal) for c in header.raw) and '"' not in first and (
            decimal == "." or "." not in body):
        names = header if select is None else select(header)
        index = [header.index(c) for c in names]
        if decimal == ",":
            body = body.replace(",", ".")
        try:  # every column, so that a row of another width is refused by the parser itself
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": a header alone, refused below
                values = np.loadtxt(io.StringIO(body), delimiter=None if delimiter == " " else delimiter, ndmin=2,
                                    comments=None, quotechar='"', dtype=float)
        except ValueError:
            values = None
        if values is not None and max_rows is not None and values.shape[0] > max_rows:
            raise InputError(f"{path}: more than {max_rows} data rows (the cap for this file); see greybox.limits")
        if values is not None and values.size and values.shape[1] == len(header):
            values = values[:, index]
            if np.all(np.isfinite(values)):
                return header, np.ascontiguousarray(values)
    header, rows = read_csv_table(path, example=example, max_rows=max_rows, text=original)
    names = header if select is None else select(header)
    index = [header.index(c) for c in names]
    values = np.empty((len(rows), len(index)))
    for j, (line, row) in enumerate(rows):
        if len(row) != len(header):
            raise InputError(f"{path}: line {line}: {len(row)} fields, the header has {len(header)}")
        for k, c in enumerate(index):
            values[j, k] = csv_number(path, line, header.raw[c], row[c], decimal=header.decimal)
    return header, values


def read_whitespace_table(path: str | Path, *, max_rows: int | None = None) -> np.ndarray:
    """A whitespace-separated table of numbers without a header (DaISy ``.dat`` files, MATLAB ``-ascii``): rows ×
    columns, every row the same number of finite values.

    Parameters
    ----------
    path : str or Path
        The file.
    max_rows : int, optional
        The most rows accepted.

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    InputError
        Naming the file and line: a non-numeric or non-finite value, a ragged row, too many rows, no rows.
    """
    import io

    path = Path(path)
    text = read_text(path, what="data file", encoding="utf-8-sig")
    if max_rows is not None and text.count("\n") > max_rows + 64:  # before any list of rows is built
        if _nonblank_lines(text) > max_rows:
            raise InputError(f"{path}: more than {max_rows} rows (the cap for this file); see greybox.limits")
    try:  # the common path: numpy's parser (every row the same width, every cell a number)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            fast = np.loadtxt(io.StringIO(text), ndmin=2, comments=None, dtype=float)
        if fast.size and np.all(np.isfinite(fast)) and _PLAIN_TABLE.fullmatch(text):
            if max_rows is not None and fast.shape[0] > max_rows:
                raise InputError(f"{path}: more than {max_rows} rows (the cap for this file); see greybox.limits")
            return fast
    except ValueError:
        pass
    lines = [(k + 1, line.split()) for k, line in enumerate(text.splitlines()) if line.strip()]
    if not lines:
        raise InputError(f"{path}: no data rows")
    if max_rows is not None and len(lines) > max_rows:
        raise InputError(f"{path}: more than {max_rows} rows (the cap for this file); see greybox.limits")
    width = len(lines[0][1])
    values = np.empty((len(lines), width))
    for j, (number, cells) in enumerate(lines):
        if len(cells) != width:
            raise InputError(f"{path}: line {number}: {len(cells)} values, the first row has {width}")
        for c, cell in enumerate(cells):
            values[j, c] = csv_number(path, number, str(c + 1), cell)
    return values


# the start of a table numpy may parse alone: digits, signs, points, exponents and whitespace (no 0x, _, inf, nan)
_PLAIN_TABLE = re.compile(r"[0-9eE+\-.\s]*")


_BLANK_LINE = re.compile(r"^[ \t\r\f\v]*\n", re.MULTILINE)


def _nonblank_lines(text: str) -> int:
    """Lines holding more than whitespace, counted without a list of the lines (a file of 10⁷ rows would need GBs)."""
    lines = text.count("\n") + (1 if text and not text.endswith("\n") else 0)
    blank = sum(1 for _ in _BLANK_LINE.finditer(text))
    if text and not text.endswith("\n") and not text[text.rfind("\n") + 1:].strip():
        blank += 1
    return lines - blank


def csv_number(path: str | Path, line: int, column: str, text: str, *, decimal: str = ".") -> float:
    """One finite number from a CSV cell.

    Parameters
    ----------
    path : str or Path
        The file, for the message.
    line : int
        The cell's line number (1-based).
    column : str
        The column's header name.
    text : str
        The cell.
    decimal : {".", ","}
        The decimal separator (with ``","`` a point in the cell is refused: ``1.234,5`` is not read as a number).

    Returns
    -------
    float

    Raises
    ------
    InputError
        Naming the file, line and column, when the cell is not a finite number.
    """
    cell = text.strip()
    where = f"{path}: line {line}, column {column.strip()!r}"
    if len(cell) > MAX_CELL:
        raise InputError(f"{where}: a cell of {len(cell)} characters is not a number (at most {MAX_CELL})")
    number = cell
    if decimal == ",":
        if "." in cell:
            raise InputError(f"{where}: {shorten(cell)} has a point in a file with decimal commas")
        number = cell.replace(",", ".")
    if not _NUMBER.fullmatch(number):  # float() would also take "1_0", "infinity" and surrounding text
        if cell.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise InputError(f"{where}: {cell} is not finite")
        raise InputError(f"{where}: {shorten(cell)} is not a number")
    value = float(number)
    if not math.isfinite(value):
        raise InputError(f"{where}: {cell} is not finite")
    return value


_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


def _is_number(cell: str, decimal: str = ".") -> bool:
    cell = cell.strip()
    return bool(_NUMBER.fullmatch(cell.replace(",", ".") if decimal == "," and "." not in cell else cell))


def read_state_space(path: str | Path) -> tuple:
    """A, B, C, optional D and the sampling period of a state-space ``.mat`` or ``.npz`` file.

    Parameters
    ----------
    path : str or Path
        The file; it holds matrices ``A``, ``B``, ``C``, optionally ``D``, and ``dt`` or ``Ts`` (absent or 0 for
        continuous time).

    Returns
    -------
    A, B, C : numpy.ndarray
    D : numpy.ndarray or None
    dt : float or None
        None for continuous time.

    Raises
    ------
    InputError
        When the file cannot be read, a matrix is missing or not numeric.
    """
    import io

    import numpy as np

    path = Path(path)
    content = io.BytesIO(read_bytes(path, what="state-space file", cap=MAX_ARCHIVE_BYTES))
    try:
        if path.suffix.lower() == ".mat":
            from scipy.io import loadmat, whosmat

            _check_array_sizes(path, {name: shape for name, shape, _ in whosmat(content)})
            content.seek(0)
            raw = loadmat(content)
        else:
            archive = np.load(content, allow_pickle=False)
            if hasattr(archive, "zip"):
                _check_array_sizes(path, _npz_shapes(archive))
            raw = dict(archive) if hasattr(archive, "zip") else {}
    except InputError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc):  # numpy's message for anything that is not an .npy/.npz archive
            raise InputError(f"{path}: not a numpy .npz archive of arrays") from None
        raise InputError(f"{path}: cannot read ({shorten(str(exc), 120)})") from None
    except Exception as exc:  # noqa: BLE001 - any other reader failure is bad input
        raise InputError(f"{path}: cannot read ({type(exc).__name__}: {shorten(str(exc), 120)})") from None
    mats = {}
    for key in ("A", "B", "C", "D"):
        if key not in raw:
            if key == "D":
                continue
            raise InputError(f"{path}: missing matrix {key}")
        value = raw[key]
        value = value.toarray() if hasattr(value, "toarray") else np.asarray(value)
        if np.iscomplexobj(value):
            raise InputError(f"{path}: {key} is complex; a real state-space system is expected")
        if not np.issubdtype(value.dtype, np.number) or value.dtype == bool:
            raise InputError(f"{path}: {key} is not numeric")
        if value.ndim > 2:
            raise InputError(f"{path}: {key} has {value.ndim} dimensions, expected a matrix")
        mats[key] = np.atleast_2d(value.astype(float))
        if not np.all(np.isfinite(mats[key])):
            raise InputError(f"{path}: {key} has non-finite entries")
    dt = None
    for key in ("dt", "Ts"):
        if key in raw:
            value = np.asarray(raw[key])
            if value.size != 1 or not np.issubdtype(value.dtype, np.number) or np.iscomplexobj(value):
                raise InputError(f"{path}: {key} must be one real number (0 or absent for continuous time)")
            value = float(value.ravel()[0])
            if not np.isfinite(value) or value < 0:
                raise InputError(f"{path}: {key} = {value} must be a positive sampling period, or 0 for continuous time")
            dt = value if value > 0 else None
    return mats["A"], mats["B"], mats["C"], mats.get("D"), dt


def _npz_shapes(archive) -> dict:
    """The shape of every array of an .npz archive, from the .npy headers (nothing is decompressed beyond them)."""
    shapes = {}
    for name in archive.files:
        with archive.zip.open(name + ".npy") as member:
            version = np.lib.format.read_magic(member)
            header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                      np.lib.format.read_array_header_2_0)(member)
            shapes[name] = header[0]
    return shapes


def _check_array_sizes(path: Path, shapes: dict) -> None:
    """Refuse, before it is loaded, an array of a state-space file larger than a system of
    :data:`greybox.limits.MAX_STATE_SPACE` states can need (a small compressed file can hold a huge array)."""
    from .limits import MAX_DIMENSION, MAX_STATE_SPACE

    cap = (MAX_STATE_SPACE + MAX_DIMENSION) ** 2
    for name, shape in shapes.items():
        size = math.prod(int(n) for n in shape)
        if size > cap:
            shown = "×".join(str(int(n)) for n in shape)
            raise InputError(f"{path}: {name} is {shown} ({size} entries), more than the {cap} a system of at most "
                             f"MAX_STATE_SPACE = {MAX_STATE_SPACE} states needs; see greybox.limits")


def collect_inputs(items: Iterable[str]) -> list[Path]:
    """CSV files from paths, directories (their *.csv, sorted) and glob patterns, without duplicates; an existing
    file name wins over a glob reading of it.

    Parameters
    ----------
    items : iterable of str
        Files, folders and glob patterns.

    Returns
    -------
    list of Path

    Raises
    ------
    InputError
        When a file is missing, a pattern matches nothing or a folder holds no CSV file.
    """
    out: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_file():  # an existing literal path wins over a glob reading of it (data[1].csv)
            out.append(path)
        elif any(ch in item for ch in "*?["):
            matches = sorted(Path(m) for m in glob.glob(item))
            if not matches:
                raise InputError(f"{item}: no file matches this pattern")
            out += [m for m in matches if m.is_file()]
        elif path.is_dir():
            found = sorted(path.glob("*.csv"))
            if not found:
                raise InputError(f"{item}: directory holds no .csv file")
            out += found
        elif path.exists():
            out.append(path)
        else:
            raise InputError(f"{item}: file not found")
    unique = list(dict.fromkeys(p.resolve() for p in out))
    return [Path(p) for p in unique]
