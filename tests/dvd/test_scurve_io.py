"""The S-curve CSV reader: every malformed file is an InputError that names the file and the row or column."""

import numpy as np
import pytest

from greybox import InputError
from greybox.dvd.optics import SCurveModel
from greybox.dvd.scurve_io import read_scurve_csv


def curve(n=60):
    dz = np.linspace(-20, 20, n)
    return dz, SCurveModel("analytical").evaluate(dz * 1e-6)


def write(tmp_path, header, rows, name="c.csv"):
    path = tmp_path / name
    path.write_text("\n".join([header] + [",".join(str(v) for v in r) for r in rows]) + "\n")
    return path


def test_reads_and_converts_units(tmp_path):
    dz, e = curve()
    for header, factor, unit in (("dz_um,e_F", 1, "um"), ("dz_nm,e_F", 1e3, "nm"), ("dz_m,e_F", 1e-6, "m")):
        data = read_scurve_csv(write(tmp_path, header, zip(dz * factor, e)))
        np.testing.assert_allclose(data.dz, dz * 1e-6, rtol=1e-12)
        np.testing.assert_allclose(data.e, e)
        assert data.unit == unit and data.warnings == ()
    data = read_scurve_csv(write(tmp_path, " DZ , E_F ", zip(dz * 1e3, e)), dz_unit="nm")  # names: any case, spaces
    np.testing.assert_allclose(data.dz, dz * 1e-6, rtol=1e-12)


def test_quadrant_columns(tmp_path):
    dz, e = curve()
    va, vc = 0.3 + e / 4, 0.3 + e / 4
    vb, vd = 0.3 - e / 4, 0.3 - e / 4
    data = read_scurve_csv(write(tmp_path, "dz_um,VA,VB,VC,VD,temperature", zip(dz, va, vb, vc, vd, dz * 0)))
    np.testing.assert_allclose(data.e, e, atol=1e-15)
    np.testing.assert_allclose(data.sigma, 1.2)


def test_unsorted_and_duplicates(tmp_path):
    dz, e = curve()
    rows = list(zip(dz, e))[::-1] + [(dz[5], e[5] + 0.2)]
    data = read_scurve_csv(write(tmp_path, "dz_um,e_F", rows))
    assert any("not sorted" in w for w in data.warnings)
    assert any("1 duplicate" in w for w in data.warnings)
    np.testing.assert_allclose(data.dz, dz * 1e-6)
    assert data.e[5] == pytest.approx(e[5] + 0.1)


@pytest.mark.parametrize(
    "header, mutate, message",
    [
        ("dz_um,e_F", lambda r: r.__setitem__(7, (r[7][0], "nan")), "line 9, column 'e_F': nan is not finite"),
        ("dz_um,e_F", lambda r: r.__setitem__(3, (r[3][0], "inf")), "line 5, column 'e_F': inf is not finite"),
        ("dz_um,e_F", lambda r: r.__setitem__(2, ("abc", r[2][1])), "line 4, column 'dz_um': 'abc' is not a number"),
        ("dz_um,e_F", lambda r: r.__setitem__(2, (r[2][0],)), "line 4: 1 fields, the header has 2"),
        ("dz_um,signal", None, "missing signal column: expected e_F, or the four columns VA, VB, VC, VD"),
        ("z,e_F", None, "missing Δz column"),
        ("dz,e_F", None, "column 'dz' has no unit"),
        ("dz_um,dz_nm", None, "several Δz columns"),
        ("dz_um,e_F,e_F", None, "appears twice"),
    ],
)
def test_malformed_files(tmp_path, header, mutate, message):
    dz, e = curve()
    rows = [tuple(v for v in r) for r in zip(dz, e)]
    if header.count(",") == 2:
        rows = [(a, b, b) for a, b in rows]
    if mutate:
        mutate(rows)
    path = write(tmp_path, header, rows)
    with pytest.raises(InputError) as info:
        read_scurve_csv(path)
    assert str(info.value).startswith(str(path)) or str(info.value).startswith("--dz-unit")
    assert message in str(info.value)


def test_too_few_points_flat_and_one_signed(tmp_path):
    dz, e = curve(19)
    with pytest.raises(InputError, match="19 distinct Δz points; at least 20"):
        read_scurve_csv(write(tmp_path, "dz_um,e_F", zip(dz, e)))
    dz, e = curve(80)
    with pytest.raises(InputError, match="flat"):
        read_scurve_csv(write(tmp_path, "dz_um,e_F", zip(dz, 0 * e + 0.5)))
    with pytest.raises(InputError, match="only a positive lobe"):
        read_scurve_csv(write(tmp_path, "dz_um,e_F", zip(dz, np.maximum(e, 0))))
    with pytest.raises(InputError, match="only a negative lobe"):
        read_scurve_csv(write(tmp_path, "dz_um,e_F", zip(dz, np.minimum(e, 0) + 3.0)))


def test_header_and_file_problems(tmp_path):
    dz, e = curve()
    with pytest.raises(InputError, match="expected a header row"):
        read_scurve_csv(write(tmp_path, "1.0,2.0", zip(dz, e)))
    with pytest.raises(InputError, match="file not found"):
        read_scurve_csv(tmp_path / "none.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty file"):
        read_scurve_csv(tmp_path / "empty.csv")
    with pytest.raises(InputError, match="contradicts"):
        read_scurve_csv(write(tmp_path, "dz_um,e_F", zip(dz, e)), dz_unit="nm")


def test_input_file_is_not_modified(tmp_path):
    dz, e = curve()
    path = write(tmp_path, "dz_um,e_F", list(zip(dz, e))[::-1])
    before = path.read_bytes()
    read_scurve_csv(path)
    assert path.read_bytes() == before
