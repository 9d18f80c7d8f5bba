"""CSV files as people write them (issue #24): the core reader sniffs the delimiter (comma, semicolon, tab, runs of
whitespace, Excel's ``sep=`` line), reads decimal commas when the delimiter is not a comma, splits header units
(``dz [um]``, ``dz (µm)``, ``dz/µm``) from the names, and accepts a byte-order mark and CRLF; anything else is refused
with one line naming the header found. Every reader built on it (S-curves, identification records) gets the same.

The reference is the plain comma file, read by numpy's own parser, and, for the hypothesis test, the generated values
themselves."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from greybox import InputError
from greybox.fitting.io import read_closed_loop_csv
from greybox.inputs import CsvHeader, read_csv_table, read_numeric_csv, split_unit

DATA = Path(__file__).resolve().parents[2] / "data"


def rewrite(path: Path, delimiter: str, header: list[str] | None = None, *, decimal_comma: bool = False,
            bom: bool = False, crlf: bool = False) -> str:
    """The comma file ``path`` in another dialect (cells copied as text, so the numbers are the same)."""
    lines = path.read_text().splitlines()
    names = header or lines[0].split(",")
    rows = [line.split(",") for line in lines[1:] if line.strip()]
    if decimal_comma:
        rows = [[c.replace(".", ",") for c in row] for row in rows]
    text = "\n".join([delimiter.join(names)] + [delimiter.join(row) for row in rows]) + "\n"
    if crlf:
        text = text.replace("\n", "\r\n")
    return ("\ufeff" if bom else "") + text


def test_split_unit():
    assert split_unit("dz [um]") == ("dz", "um")
    assert split_unit(" dz (µm) ") == ("dz", "µm")
    assert split_unit("dz/µm") == ("dz", "µm")
    assert split_unit("e_F [V]") == ("e_F", "V")
    assert split_unit("dz_um") == ("dz_um", None)
    assert split_unit("[V]") == ("[V]", None)  # a unit alone is not a name


RECORD_DIALECTS = [
    (";", None, False), (";", None, True), ("\t", None, True), ("\t", None, False), (" ", None, False),
    ("   ", None, False), (",", ["k", "r [V]", "y [V]"], False), (",", ["k", "r (V)", "y/V"], False),
    (";", ["k", "r [V]", "y [V]"], True),
]


@pytest.mark.parametrize("delimiter, header, decimal_comma", RECORD_DIALECTS)
def test_identification_record_in_every_dialect(delimiter, header, decimal_comma):
    """data/seed_record.csv rewritten: the same r and y arrays as the comma file (and as numpy's parser)."""
    path = DATA / "seed_record.csv"
    reference = read_closed_loop_csv(path)
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(reference.r, table[:, 1])
    for bom, crlf in ((False, False), (True, True)):
        text = rewrite(path, delimiter, header, decimal_comma=decimal_comma, bom=bom, crlf=crlf)
        record = read_closed_loop_csv("record.csv", text=text)
        np.testing.assert_array_equal(record.r, reference.r)
        np.testing.assert_array_equal(record.y, reference.y)
        assert record.u is None


def test_misleading_messages_now_name_the_header_found():
    """Before: a file whose delimiter the reader did not know said "missing column 'r'" about a header holding r."""
    with pytest.raises(InputError) as info:
        read_closed_loop_csv("rec.csv", text="k|r|y\n0|1|2\n1|3|4\n")
    message = str(info.value)
    assert "missing column 'r'" in message and "'k|r|y'" in message and "1 column" in message
    assert "\n" not in message
    with pytest.raises(InputError) as info:
        read_closed_loop_csv("rec.csv", text="k;x;y\n0;1;2\n1;3;4\n")
    assert "semicolon-separated" in str(info.value) and "'k', 'x', 'y'" in str(info.value)


def test_decimal_comma_with_a_point_is_refused_naming_the_cell(tmp_path):
    """1.234,5 or a stray 1.5 in a decimal-comma file is not silently read as 1.2345 or 1.5."""
    with pytest.raises(InputError, match=r"line 3, column 'y': '1\.5' has a point in a file with decimal commas"):
        read_numeric_csv(tmp_path / "a.csv", text="r;y\n1;2,5\n3;1.5\n")
    with pytest.raises(InputError, match=r"line 2, column 'y': '1\.234,5'"):
        read_numeric_csv(tmp_path / "a.csv", text="r;y\n1;1.234,5\n3;2,5\n")


def test_dot_decimals_with_semicolons_and_a_text_column():
    """A comma inside a free-text column does not turn the file into a decimal-comma one."""
    header, values = read_numeric_csv("a.csv", text="r;y;note\n1.5;0.25;fine, thanks\n2;3.5;x\n",
                                      select=lambda h: ["r", "y"])
    assert header.decimal == "." and header.delimiter == ";"
    assert values.tolist() == [[1.5, 0.25], [2.0, 3.5]]


def test_excel_sep_line_and_line_numbers_in_messages(tmp_path):
    header, values = read_numeric_csv(tmp_path / "a.csv", text="sep=;\nr;y\n1,5;2\n3;4,25\n")
    assert list(header) == ["r", "y"] and values.tolist() == [[1.5, 2.0], [3.0, 4.25]]
    with pytest.raises(InputError, match="line 4, column 'y': 'x' is not a number"):  # the file's own line numbers
        read_numeric_csv(tmp_path / "a.csv", text="sep=;\nr;y\n1;2\n3;x\n")
    with pytest.raises(InputError, match="line 3, column 'y': 'x' is not a number"):
        read_numeric_csv(tmp_path / "a.csv", text="r\ty\n1\t2\n3\tx\n")
    with pytest.raises(InputError, match="line 3: 1 fields, the header has 2"):
        read_numeric_csv(tmp_path / "a.csv", text="r y\n1 2\n3\n")


def test_header_object_keeps_what_was_written():
    header, _ = read_csv_table("a.csv", text="\ufeffdz [um]\te_F (V)\r\n1\t2\r\n")
    assert isinstance(header, CsvHeader) and list(header) == ["dz", "e_F"]
    assert header.raw == ["dz [um]", "e_F (V)"] and header.units == ["um", "V"]
    assert header.delimiter == "\t" and header.decimal == "." and header.line == 1
    header, _ = read_csv_table("a.csv", text="dz [um]   e_F [V]\n1 2\n")  # whitespace, a unit written apart
    assert list(header) == ["dz", "e_F"] and header.units == ["um", "V"]


names = st.sampled_from(["r", "y", "u", "dz_um", "e_F", "k", "sum"])
units = st.sampled_from([None, "V", "um", "µm", "mm"])


@settings(max_examples=60, deadline=None)
@given(
    table=st.integers(2, 6).flatmap(lambda n: st.lists(
        st.lists(st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False), min_size=n, max_size=n),
        min_size=1, max_size=8)),
    delimiter=st.sampled_from([",", ";", "\t", " ", "  ", " \t"]),
    unit_style=st.sampled_from(["[{}]", "({})", "/{}", " [{}]", " ({})"]),
    unit_choice=st.data(),
    decimal_comma=st.booleans(),
    bom=st.booleans(),
    crlf=st.booleans(),
    blank_lines=st.booleans(),
)
def test_dialects_round_trip(table, delimiter, unit_style, unit_choice, decimal_comma, bom, crlf, blank_lines):
    """Any table of two or more columns (the delimiter is sniffed from the header) written in any accepted dialect
    reads back to the very numbers written (repr round-trips a float)."""
    width = len(table[0])
    header_names = [f"c{j}" for j in range(width)]
    header_units = [unit_choice.draw(units) for _ in range(width)]
    if delimiter.strip() == "" and unit_style.startswith(" "):
        unit_style = unit_style.strip()  # whitespace-separated: the unit joined to its name or in brackets
    cells = [n if u is None else n + unit_style.format(u) for n, u in zip(header_names, header_units)]
    comma = decimal_comma and delimiter != ","
    rows = [[repr(v).replace(".", ",") if comma else repr(v) for v in row] for row in table]
    lines = [delimiter.join(cells)] + [delimiter.join(row) for row in rows]
    if blank_lines:
        lines.insert(1, "")
        lines.append("")
    text = "\n".join(lines) + "\n"
    if crlf:
        text = text.replace("\n", "\r\n")
    if bom:
        text = "\ufeff" + text
    header, values = read_numeric_csv("t.csv", text=text)
    assert list(header) == header_names and header.units == header_units
    np.testing.assert_array_equal(values, np.array(table, dtype=float))


pieces = st.sampled_from(["dz_um", "dz", "e_F", "r", "y", "u", "VA", "VB", "VC", "VD", "sum", "[um]", "(µm)", "/µm",
                          "[V]", "[", "(", "/", "1", "-2,5", "0.5", "1.234,5", "nan", "x", "", '"', "sep=;", "\ufeff"])
separators = st.sampled_from([",", ";", "\t", " ", "  ", "\r\n", "\n", ""])


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(pieces, separators), max_size=40))
def test_any_dialect_like_text_is_read_or_refused_as_input(parts):
    """Whatever mixture of delimiters, units, quotes and decimal marks, the readers return or raise InputError."""
    from greybox.dvd.scurve_io import read_scurve_csv

    text = "".join(a + b for a, b in parts)
    for reader in (read_scurve_csv, read_closed_loop_csv, lambda p, text: read_numeric_csv(p, text=text)):
        try:
            reader("fuzz.csv", text=text)
        except InputError as exc:
            assert str(exc).startswith(("fuzz.csv", "dz_unit")), str(exc)


def test_records_repr_is_one_line(tmp_path):
    """A record of thousands of samples prints as one line (the arrays are in its attributes), as results do."""
    from greybox.fitting.io import read_open_loop_record
    from greybox.results import REPR_MAX

    text = repr(read_closed_loop_csv(DATA / "seed_record.csv"))
    assert text == "<ClosedLoopData: 3000 samples of seed_record.csv (1 r, 1 y)>"
    rng = np.random.default_rng(0)
    rows = ["u1,u2,y1", *(",".join(f"{v:.4f}" for v in rng.standard_normal(3)) for _ in range(50))]
    (tmp_path / "ol.csv").write_text("\n".join(rows) + "\n")
    text = repr(read_open_loop_record(tmp_path / "ol.csv", 2, 1))
    assert text == "<OpenLoopData: 50 samples of ol.csv (2 u, 1 y)>" and len(text) <= REPR_MAX


def test_records_with_other_names_read_through_columns(tmp_path):
    """A logger's export (time [s], setpoint, position [um], an unrelated column named r): with the roles given it
    reads as the standard file; the errors name the column and the header."""
    from greybox.fitting.io import read_open_loop_record

    ref = read_closed_loop_csv(DATA / "seed_record.csv")
    N = ref.y.size
    rows = ["time [s],setpoint,position [um],r", *(f"{k * 1.0},{float(a)!r},{float(b)!r},9" for k, (a, b) in
                                                    enumerate(zip(ref.r, ref.y)))]
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    data = read_closed_loop_csv(tmp_path / "log.csv", columns={"t": "time", "r": "setpoint", "Y": "position [um]"},
                                Ts=1.0)
    np.testing.assert_array_equal(data.r, ref.r)
    np.testing.assert_array_equal(data.y, ref.y)
    assert data.u is None and data.y.size == N
    ol = read_open_loop_record(tmp_path / "log.csv", 1, 1, columns={"u": "setpoint", "y": "position"})
    np.testing.assert_array_equal(ol.u[0], ref.r)
    with pytest.raises(InputError, match=r"the column given for y, 'pos', is not in the header; the header .*"
                                         r"'position \[um\]'"):
        read_closed_loop_csv(tmp_path / "log.csv", columns={"r": "setpoint", "y": "pos"})
    with pytest.raises(InputError, match="unknown role 'q': expected one of r, y, u, k, t, r1, r2, …"):
        read_closed_loop_csv(tmp_path / "log.csv", columns={"q": "setpoint"})
    with pytest.raises(InputError, match="missing column 'y': .*say which column is which"):
        read_closed_loop_csv(tmp_path / "log.csv", columns={"r": "setpoint"})
    with pytest.raises(InputError, match="a .dat file has no header"):
        read_open_loop_record(tmp_path / "x.dat", 1, 1, columns={"u": "a"})
