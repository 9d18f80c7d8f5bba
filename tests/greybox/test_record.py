"""greybox.Record, the iddata-like record: constructors from numpy arrays, a pandas DataFrame and a CSV file (checked
against numpy's own parsing of the same file), the validation of every signal, and the result protocol."""

import json

import numpy as np
import pytest

from greybox import InputError, Record
from greybox.results import REPR_MAX


def signals(n=50, seed=0):
    rng = np.random.default_rng(seed)
    return {"r": rng.standard_normal(n), "y": rng.standard_normal(n), "u": rng.standard_normal(n)}


def test_arrays_names_units_ts_and_the_protocol():
    data = signals()
    kept = {k: v.copy() for k, v in data.items()}
    rec = Record(data, Ts=1e-3, units={"y": "µm"}, source="bench")
    assert rec.names == ("r", "y", "u") and rec.samples == 50 and len(rec) == 50 and rec.Ts == 1e-3
    assert rec.units == {"r": "", "y": "µm", "u": ""}
    np.testing.assert_array_equal(rec["y"], data["y"])
    np.testing.assert_array_equal(rec.signal("Y"), data["y"])  # names match without regard to case
    np.testing.assert_allclose(rec.t, np.arange(50) * 1e-3)
    line = repr(rec)
    assert "\n" not in line and len(line) <= REPR_MAX and "y [µm]" in line and "50 samples" in line
    assert str(rec) == rec.text() and str(rec) != repr(rec) and "mean" in str(rec)
    doc = json.loads(json.dumps(rec.to_dict()))
    assert doc["signals"]["r"] == data["r"].tolist() and doc["units"]["y"] == "µm" and doc["Ts"] == 1e-3
    # the inputs are never modified, and the record's arrays are read-only copies
    for k in data:
        np.testing.assert_array_equal(data[k], kept[k])
    data["y"][0] = 99.0
    assert rec["y"][0] != 99.0
    with pytest.raises(ValueError):
        rec["y"][0] = 1.0
    part = rec[10:20]
    assert part.samples == 10 and part.Ts == 1e-3 and part.units["y"] == "µm"
    np.testing.assert_array_equal(part["u"], data["u"][10:20])


def test_from_arrays_columns_and_separate_arrays_agree():
    data = signals(30)
    table = np.column_stack([data["r"], data["y"]])
    a = Record.from_arrays(table, names=["r", "y"], Ts=0.5, units=["V", "m"])
    b = Record.from_arrays(data["r"], data["y"], names=("r", "y"), Ts=0.5)
    np.testing.assert_array_equal(a["y"], b["y"])
    assert a.units == {"r": "V", "y": "m"}
    with pytest.raises(InputError, match="2 signals for 3 names"):
        Record.from_arrays(data["r"], data["y"], names=("r", "y", "u"))
    with pytest.raises(InputError, match="duplicate signal name 'y'"):
        Record.from_arrays(data["r"], data["y"], names=("y", "y"))


@pytest.mark.parametrize("signals_, kwargs, message", [
    ({"r": [1.0, 2.0, 3.0], "y": [1.0, 2.0]}, {}, r"signal 'y' has 2 samples, 'r' has 3"),
    ({"r": [1.0, np.nan, 3.0]}, {}, r"signal 'r' has a non-finite value nan at sample 1"),
    ({"r": [1.0, 2.0], "R": [3.0, 4.0]}, {}, r"duplicate signal name 'R' \(also 'r'"),
    ({"r": [1.0, 2.0]}, {"Ts": 0.0}, r"Ts must be a positive number of seconds, got 0.0"),
    ({"r": [1.0, 2.0]}, {"Ts": -1e-3}, r"Ts must be a positive"),
    ({"r": [1.0, 2.0]}, {"units": {"y": "V"}}, r"units given for 'y', which is not a signal"),
    ({"r": [[1.0, 2.0]]}, {}, r"signal 'r' must be 1-D"),
    ({"r": ["a", "b"]}, {}, r"signal 'r' is not numeric"),
    ({}, {}, r"at least one signal"),
])
def test_bad_records_are_refused_with_the_signal_named(signals_, kwargs, message):
    with pytest.raises(InputError, match=message):
        Record(signals_, **kwargs)


def test_missing_signal_names_the_signals_there_are():
    rec = Record(signals(5))
    with pytest.raises(InputError, match=r"no signal 'w'; the record has r, y, u"):
        rec["w"]


def test_from_dataframe_units_in_headers_and_ts_from_time():
    pd = pytest.importorskip("pandas")
    data = signals(40)
    t = np.arange(40) * 2e-4
    frame = pd.DataFrame({"t": t, "r": data["r"], "y [um]": data["y"], "k": np.arange(40)})
    kept = frame.copy()
    rec = Record.from_dataframe(frame)
    assert rec.names == ("r", "y") and rec.units["y"] == "um" and rec.Ts == pytest.approx(2e-4, rel=1e-12)
    np.testing.assert_array_equal(rec["y"], data["y"])
    pd.testing.assert_frame_equal(frame, kept)
    indexed = Record.from_dataframe(pd.DataFrame({"y": data["y"]}, index=t))
    assert indexed.Ts == pytest.approx(2e-4, rel=1e-12)
    chosen = Record.from_dataframe(frame, columns=["r"], Ts=1.0)
    assert chosen.names == ("r",) and chosen.Ts == 1.0
    back = rec.to_dataframe()
    np.testing.assert_array_equal(back["y"].to_numpy(), data["y"])
    with pytest.raises(InputError, match="no column 'w'"):
        Record.from_dataframe(frame, columns=["w"])
    with pytest.raises(InputError, match="expected a pandas DataFrame"):
        Record.from_dataframe({"y": [1.0]})


def test_from_csv_matches_numpy_parsing_and_takes_ts_and_units_from_the_header(tmp_path):
    data = signals(25)
    t = np.arange(25) * 1e-3
    path = tmp_path / "rec.csv"
    rows = np.column_stack([t, data["r"], data["y"], data["u"]])
    lines = ["k,t,r,y (µm),u/V"] + [",".join([str(i)] + [repr(float(v)) for v in row]) for i, row in enumerate(rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    reference = np.loadtxt(path, delimiter=",", skiprows=1)
    rec = Record.from_csv(path)
    assert rec.names == ("r", "y", "u") and rec.units == {"r": "", "y": "µm", "u": "V"}
    assert rec.Ts == pytest.approx(1e-3, rel=1e-9) and rec.source == str(path)
    for j, name in zip((2, 3, 4), ("r", "y", "u")):
        np.testing.assert_array_equal(rec[name], reference[:, j])
    only = Record.from_csv(path, columns=["y"], Ts=0.01)
    assert only.names == ("y",) and only.Ts == 0.01
    with pytest.raises(InputError, match=r"no column 'w'; the header is k, t, r, y \(µm\), u/V"):
        Record.from_csv(path, columns=["w"])
    uneven = tmp_path / "uneven.csv"
    uneven.write_text("t,y\n0,1\n0.001,2\n0.003,3\n")
    with pytest.raises(InputError, match="not uniformly spaced"):
        Record.from_csv(uneven)
    bad = tmp_path / "bad.csv"
    bad.write_text("r,y\n1,2\n3,x\n")
    with pytest.raises(InputError, match="line 3"):
        Record.from_csv(bad)


def test_plot_returns_a_figure_with_a_panel_per_signal():
    rec = Record(signals(20), Ts=0.1, units={"y": "V"})
    fig = rec.plot()
    assert len(fig.axes) == 3 and fig.axes[1].get_ylabel() == "y [V]" and fig.axes[-1].get_xlabel() == "t [s]"


def test_from_csv_with_a_mapping_reads_and_renames(tmp_path):
    """columns={signal: column}: a logger's names become the record's, units and Ts from the header kept, and an
    unrelated column that happens to be called r is not read."""
    t = np.arange(40) * 1e-3
    r, y = np.sin(t * 300), np.cos(t * 300)
    rows = ["time [s],setpoint,position [um],r", *(f"{a:.17g},{b:.17g},{c:.17g},9" for a, b, c in zip(t, r, y))]
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    rec = Record.from_csv(tmp_path / "log.csv", columns={"r": "setpoint", "y": "position"})
    assert rec.names == ("r", "y") and rec.Ts == pytest.approx(1e-3) and rec.units["y"] == "um"
    np.testing.assert_array_equal(rec["r"], r)
    np.testing.assert_array_equal(rec["y"], y)
    same = Record.from_csv(tmp_path / "log.csv", columns={"r": "setpoint", "y": "Position [um]"})  # as written
    np.testing.assert_array_equal(same["y"], y)
    assert same.units["y"] == "um"
    with pytest.raises(InputError, match="no column 'pos'"):
        Record.from_csv(tmp_path / "log.csv", columns={"y": "pos"})
