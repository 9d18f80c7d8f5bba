"""The S-curve CSV reader: every malformed file is an InputError that names the file and the row or column."""

import numpy as np
import pytest

from greybox import InputError
from greybox.dvd.optics import SCurveModel
from greybox.dvd.scurve_io import noise_level, read_scurve_csv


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


def test_sum_column_and_quadrants_are_kept(tmp_path):
    dz, e = curve()
    data = read_scurve_csv(write(tmp_path, "dz_um,e_F,sum", zip(dz, e, 1 + 0 * dz)))
    assert data.sum_kind == "column" and data.quadrants is None
    np.testing.assert_allclose(data.sigma, 1.0)
    va, vb, vc, vd = 0.3 + e / 4, 0.31 - e / 4, 0.29 + e / 4, 0.3 - e / 4
    rows = list(zip(dz, va, vb, vc, vd))[::-1] + [(dz[3], va[3] + 0.02, vb[3], vc[3], vd[3])]
    data = read_scurve_csv(write(tmp_path, "dz_um,VA,VB,VC,VD", rows))
    assert data.sum_kind == "quadrants"
    quad = np.column_stack([va, vb, vc, vd])
    quad[3, 0] += 0.01  # the duplicate row is averaged in every channel
    np.testing.assert_allclose(data.quadrants, quad, atol=1e-12)
    np.testing.assert_allclose(data.sigma, quad.sum(axis=1), atol=1e-12)
    with pytest.raises(InputError, match="both VA..VD and a sum column"):
        read_scurve_csv(write(tmp_path, "dz_um,VA,VB,VC,VD,sum", zip(dz, va, vb, vc, vd, va)))


@pytest.mark.parametrize("n, tolerance", [(400, 0.02), (2000, 0.01)])
def test_noise_level_against_known_noise(n, tolerance):
    """The local-polynomial estimate against the noise put on S-curves (three shapes, 40 draws): unbiased within
    tolerance on average, and with about half the spread of the MAD of second differences it replaces."""
    from independent_scurve import independent_scurve

    rng = np.random.default_rng(5)
    dz = np.linspace(-20, 20, n)
    for kwargs in ({}, {"w0": 8.0, "slope": 6.0}, {"w0": 1.0, "slope": 12.0, "z_a": 3.0}):
        clean = independent_scurve(dz, **kwargs, grid=60)
        sigma = 0.01
        ratios, mad = [], []
        for _ in range(40):
            noise = sigma * rng.standard_normal(n)
            ratios.append(noise_level(clean + noise, dz * 1e-6) / sigma)
            d = np.diff(clean + noise, 2)
            mad.append(np.median(np.abs(d - np.median(d))) / 0.6745 / np.sqrt(6) / sigma)
        assert np.mean(ratios) == pytest.approx(1.0, abs=tolerance), kwargs
        assert np.std(ratios) < 0.75 * np.std(mad), kwargs


def test_noise_level_on_uneven_spacing_and_small_inputs():
    rng = np.random.default_rng(2)
    x = np.sort(rng.uniform(-20, 20, 3000))
    y = np.sin(x / 3) + 0.02 * rng.standard_normal(x.size)
    assert noise_level(y, x) == pytest.approx(0.02, rel=0.05)
    assert noise_level(np.arange(9.0)) == 0.0  # fewer than 2m + 2 points
    assert noise_level(3 * np.arange(50.0) ** 3 - np.arange(50.0)) == pytest.approx(0.0, abs=1e-6)  # a cubic: no noise


def test_columns_name_the_roles_of_a_header_with_other_names(tmp_path):
    """An instrument's export ('Defocus [um]', 'FE (V)', quadrant names of its own): the roles are given, the unit in
    the named column's header is read, and a column the default names would take for the same role is ignored."""
    dz, e = curve()
    path = write(tmp_path, "Defocus [um],FE (V),dz_um", zip(dz, e, dz * 0 + 5))
    data = read_scurve_csv(path, columns={"dz": "Defocus [um]", "e_F": "FE"})
    np.testing.assert_allclose(data.dz, dz * 1e-6, rtol=1e-12)
    np.testing.assert_allclose(data.e, e)
    nm = read_scurve_csv(write(tmp_path, "pos,FE", zip(dz * 1e3, e), "nm.csv"), columns={"DZ": "pos", "e_f": "fe"}, dz_unit="nm")
    np.testing.assert_allclose(nm.dz, dz * 1e-6, rtol=1e-12)
    va = 0.3 + e / 4
    quad = write(tmp_path, "z_um,A,B,C,D", zip(dz, va, 0.6 - va, va, 0.6 - va), "quad.csv")
    q = read_scurve_csv(quad, columns={"dz": "z_um", "VA": "A", "VB": "B", "VC": "C", "VD": "D"}, dz_unit="um")
    np.testing.assert_allclose(q.e, e, atol=1e-15)
    np.testing.assert_allclose(q.sigma, 1.2)
    with pytest.raises(InputError, match=r"column given for dz, 'Def', is not in the header; the header .* 'Defocus"):
        read_scurve_csv(path, columns={"dz": "Def", "e_F": "FE"})
    with pytest.raises(InputError, match="unknown role 'z': expected one of dz, e_F, sum, VA"):
        read_scurve_csv(path, columns={"z": "Defocus"})
    with pytest.raises(InputError, match="'fe' is given two roles"):
        read_scurve_csv(path, columns={"dz": "FE", "e_F": "fe"})
    with pytest.raises(InputError, match="missing Δz column: .*say which column it is"):
        read_scurve_csv(write(tmp_path, "pos,e_F", zip(dz, e), "pos.csv"))


def test_repr_is_one_line():
    from greybox.results import REPR_MAX

    dz, e = curve(401)
    text = repr(read_scurve_csv.__globals__["SCurveData"].from_arrays(dz, e, unit="um", source="/x/line3.csv"))
    assert text == "<SCurveData: 401 points of line3.csv, Δz -20 … 20 µm, e_F>" and len(text) <= REPR_MAX


def test_constructor_defaults_to_metres_and_its_hint_names_the_likely_unit():
    """SCurveData(dz=..., e=...) with a µm column: refused, pointing at from_arrays(unit='um') (not at 'm')."""
    from greybox.dvd.scurve_io import SCurveData

    dz, e = curve(100)
    with pytest.raises(InputError, match=r"takes metres; for Δz in µm use SCurveData.from_arrays\(dz, e, unit='um'\)"):
        SCurveData(dz=dz, e=e)
    assert SCurveData(dz=dz * 1e-6, e=e).unit == "m"
