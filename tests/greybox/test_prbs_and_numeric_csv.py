"""greybox.simulation.prbs against the defining properties of a maximum-length sequence, and the fast CSV path of
greybox.inputs.read_numeric_csv against its cell-by-cell path."""

import numpy as np
import pytest

from greybox import InputError
from greybox.inputs import read_numeric_csv
from greybox.simulation import prbs


@pytest.mark.parametrize("cells", range(3, 12))
def test_prbs_is_a_maximum_length_sequence(cells):
    """Period 2ⁿ − 1, 2ⁿ⁻¹ ones per period, and the two-valued autocorrelation (P at lag 0, −1 elsewhere)."""
    P = 2**cells - 1
    x = prbs(2 * P, cells=cells)
    assert np.array_equal(x[:P], x[P:]) and int((x[:P] > 0).sum()) == 2 ** (cells - 1)
    assert {int(round(x[:P] @ np.roll(x[:P], k))) for k in range(1, P)} == {-1}
    held = prbs(3 * P, cells=cells, divider=3)
    assert np.array_equal(held[::3], x[:P])


def test_prbs_refuses_what_it_cannot_make():
    with pytest.raises(InputError, match="cells"):
        prbs(10, cells=2)
    with pytest.raises(InputError, match="divider"):
        prbs(10, divider=0)


def slow(path, text, select=None):
    """The cell-by-cell path, forced by a quoted header (which the fast path leaves to it)."""
    first, _, body = text.partition("\n")
    quoted = ",".join(f'"{c}"' for c in first.split(",")) + "\n" + body
    return read_numeric_csv(path, text=quoted, select=select)


def test_fast_and_slow_paths_agree(tmp_path):
    rng = np.random.default_rng(0)
    values = rng.standard_normal((500, 3)) * 10.0 ** rng.integers(-8, 8, (500, 3))
    text = "k,r,y\n" + "\n".join(",".join(f"{v:.17g}" for v in row) for row in values) + "\n\n"
    header, fast = read_numeric_csv(tmp_path / "a.csv", text=text)
    header2, ref = slow(tmp_path / "a.csv", text)
    assert header == header2 == ["k", "r", "y"]
    assert np.array_equal(fast, ref) and np.array_equal(fast, values)
    _, picked = read_numeric_csv(tmp_path / "a.csv", text=text, select=lambda h: ["y", "r"])
    assert np.array_equal(picked, values[:, [2, 1]])


@pytest.mark.parametrize("body, fragment", [
    ("1,2\n3,nan\n", "line 3, column 'y': nan is not finite"),
    ("1,2\n3,1_0\n", "line 3, column 'y': '1_0' is not a number"),
    ("1,2\n3\n", "line 3: 1 fields, the header has 2"),
    ("1,2\n3,4,5\n", "line 3: 3 fields, the header has 2"),
    ("1,2\n0x10,4\n", "line 3, column 'r': '0x10' is not a number"),
])
def test_bad_cells_are_named_by_line_and_column(tmp_path, body, fragment):
    with pytest.raises(InputError, match=fragment.replace("(", r"\(")):
        read_numeric_csv(tmp_path / "b.csv", text="r,y\n" + body)


def test_unselected_columns_may_hold_text(tmp_path):
    text = "when,r,y\nmonday,1,2\ntuesday,3,4\n"
    _, values = read_numeric_csv(tmp_path / "c.csv", text=text, select=lambda h: ["r", "y"])
    assert values.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    with pytest.raises(InputError, match="more than 1 data rows"):
        read_numeric_csv(tmp_path / "c.csv", text=text, max_rows=1)


def test_row_cap_on_the_fast_path(tmp_path):
    with pytest.raises(InputError, match="more than 2 data rows"):
        read_numeric_csv(tmp_path / "d.csv", text="r,y\n1,2\n3,4\n5,6\n", max_rows=2)
    header, values = read_numeric_csv(tmp_path / "d.csv", text="r,y\r\n1,2\r\n3,4\r\n")  # CRLF
    assert header == ["r", "y"] and values.tolist() == [[1, 2], [3, 4]]
