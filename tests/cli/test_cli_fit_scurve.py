"""`greybox fit-scurve` through the real console script: the shipped example, bad input, and batch mode."""

import csv
import json

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run
from conftest import DATA

from greybox.dvd.optics import SCurveModel, default_parameters

EXAMPLE = DATA / "scurve_example.csv"


def write_curve(path, seed=0, **values):
    model = SCurveModel("gaussian", default_parameters().with_values(values))
    dz = np.linspace(-20, 20, 200)
    e = model.evaluate(dz * 1e-6) + 0.005 * np.random.default_rng(seed).standard_normal(dz.size)
    path.write_text("dz_um,e_F\n" + "\n".join(f"{z:.5f},{v:.6g}" for z, v in zip(dz, e)) + "\n")
    return path


def test_shipped_example(tmp_path):
    proc = run("fit-scurve", EXAMPLE, "--json", "fit.json", "--plot", "fit.png", "--sensitivity-plot", "sens.png",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "rms residual" in proc.stdout and "zero crossing" in proc.stdout
    data = json.loads((tmp_path / "fit.json").read_text())
    for key in ("model", "parameters", "std_errors", "rms_residual", "r2", "features", "solver"):
        assert key in data
    f = data["features"]
    for key in ("zero_crossing", "slope_at_zero", "dz_max", "e_max", "dz_min", "e_min"):
        assert isinstance(f[key], float)
    assert data["solver"]["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    # the generator's truth (data/make_scurve_example.py): astigmatic distance 1.1 mm, h = 45 µm, a 4 % channel
    # mismatch, 8 mV noise; the automatic free set finds the mismatch and the fit reaches the noise
    assert data["parameters"]["astigmatism_mm"] == pytest.approx(1.1, rel=0.03)
    assert data["parameters"]["detector_half_um"] == pytest.approx(45.0, rel=0.05)
    assert "imbalance" in data["free"] and data["parameters"]["imbalance"] == pytest.approx(0.04, abs=0.006)
    assert 0.008 * 0.9 < data["rms_residual"] < 0.008 * 1.1
    assert data["fit_quality"]["verdict"] == "at the noise floor"
    assert "at the noise floor" in proc.stdout and "structured residuals" not in proc.stderr
    kept = {d["parameter"]: d["kept"] for d in data["structure"]}
    assert kept == {"beam_quality": False, "imbalance": True, "gap_mm": False, "detector_shift_um": False}
    assert 5.0 < f["dz_max"] < 7.0 and -7.0 < f["dz_min"] < -5.0  # µm, the CSV's unit
    for name in ("fit.png", "sens.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_readme_excerpt_is_the_shipped_example_output(tmp_path):
    """Every line of the README's excerpt but the first (it has the wall time) is in today's output."""
    import re

    from conftest import ROOT

    readme = (ROOT / "README.md").read_text()
    excerpt = re.search(r"On the shipped example \(excerpt\):\n\n```text\n(.*?)```", readme, flags=re.S).group(1)
    proc = run("fit-scurve", EXAMPLE, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = excerpt.strip("\n").splitlines()
    assert lines[0].split(" (")[0] in proc.stdout
    for line in lines[1:]:
        assert line in proc.stdout, line


def test_analytical_model_free_and_fix(tmp_path):
    proc = run("fit-scurve", EXAMPLE, "--model", "analytical", "--free", "astigmatism_mm,gain,offset,dz0_um",
               "--fix", "detector_half_um=45", "--candidates", "2", "--json", "a.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "a.json").read_text())
    assert data["model"] == "analytical"
    assert data["free"] == ["astigmatism_mm", "gain", "offset", "dz0_um"]
    assert data["parameters"]["detector_half_um"] == 45.0


@pytest.mark.parametrize(
    "content, fragments",
    [
        ("dz_um,e_F\n" + "\n".join(f"{i},{(-1) ** i}" for i in range(10)), ["10 distinct Δz points"]),
        ("dz_um,e_F\n1,2\n3,x\n", ["line 3, column 'e_F'", "'x' is not a number"]),
        ("dz_um,e_F\n1,2\n3,nan\n", ["line 3", "nan is not finite"]),
        ("position,e_F\n1,2\n", ["missing Δz column"]),
        ("dz_um,volts\n1,2\n", ["missing signal column"]),
        ("dz_um,e_F\n" + "\n".join(f"{i},0.25" for i in range(30)), ["flat"]),
    ],
)
def test_bad_csv_exits_2(tmp_path, content, fragments):
    (tmp_path / "bad.csv").write_text(content)
    assert_one_line_error(run("fit-scurve", "bad.csv", cwd=tmp_path), 2, "bad.csv", *fragments)


def test_quadrant_file_joint_fit_and_the_structured_residuals_warning(tmp_path):
    """VA..VD: e_F and Σ fitted together, per-quadrant gains reported; --no-sum fits e_F alone; a free list that
    leaves out the imbalance gets the lack-of-fit warning (and still exits 0: the fit itself worked)."""
    params = default_parameters().with_values({"imbalance": 0.05, "gain": 0.9})
    model = SCurveModel("gaussian", params)
    dz = np.linspace(-20, 20, 300)
    unit = SCurveModel("gaussian", params.with_values({"gain": 1.0, "imbalance": 0.0}))
    diff, frac, _ = unit.evaluate_all(dz * 1e-6)
    p_ac, p_bd = (frac + diff) / 4, (frac - diff) / 4
    rng = np.random.default_rng(2)
    g_ac, g_bd = 0.9 * 1.05, 0.9 * 0.95
    quad = np.column_stack([g_ac * p_ac, g_bd * p_bd, g_ac * p_ac, g_bd * p_bd]) + 0.01
    quad += 0.003 * rng.standard_normal(quad.shape)
    assert np.allclose(quad[:, 0] + quad[:, 2] - quad[:, 1] - quad[:, 3], model.evaluate(dz * 1e-6), atol=0.02)
    (tmp_path / "q.csv").write_text("dz_um,VA,VB,VC,VD\n" + "\n".join(
        f"{z:.4f}," + ",".join(f"{v:.6g}" for v in row) for z, row in zip(dz, quad)) + "\n")
    proc = run("fit-scurve", "q.csv", "--json", "q.json", "--plot", "q.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "q.json").read_text())
    assert data["signals"] == ["e_F", "sum"] and data["sum"]["source"] == "quadrants"
    assert "sum_offset" in data["free"] and "imbalance" in data["free"]
    assert set(data["quadrant_gains"]) == {"A", "B", "C", "D"}
    assert data["quadrant_gains"]["A"]["gain"] == pytest.approx(g_ac, rel=0.03)
    assert "fitted together with Σ" in proc.stdout and "quadrant gains" in proc.stdout
    proc = run("fit-scurve", "q.csv", "--no-sum", "--json", "e.json", cwd=tmp_path)
    assert proc.returncode == 0 and json.loads((tmp_path / "e.json").read_text())["signals"] == ["e_F"]
    proc = run("fit-scurve", "q.csv", "--free", "astigmatism_mm,detector_half_um,gain,offset,dz0_um", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "warning: structured residuals: the model misses something" in proc.stderr


def test_bad_options_exit_2(tmp_path):
    assert_one_line_error(run("fit-scurve", EXAMPLE, "--free", "focus", cwd=tmp_path), 2, "unknown parameter 'focus'")
    assert_one_line_error(run("fit-scurve", EXAMPLE, "--free", " , ", cwd=tmp_path), 2, "--free", "'auto'")
    assert_one_line_error(run("fit-scurve", EXAMPLE, "--fix", "gain", cwd=tmp_path), 2, "--fix 'gain'", "name=value")
    assert_one_line_error(run("fit-scurve", EXAMPLE, "--candidates", "9", cwd=tmp_path), 2, "--candidates")
    assert_one_line_error(run("fit-scurve", EXAMPLE, "--model", "ray", cwd=tmp_path), 2, "invalid choice")
    assert_one_line_error(run("fit-scurve", "missing.csv", cwd=tmp_path), 2, "missing.csv", "file not found")


def test_batch_mode_with_a_failing_file(tmp_path):
    folder = tmp_path / "line"
    folder.mkdir()
    write_curve(folder / "unit1.csv", astigmatism_mm=1.0, detector_half_um=50.0)
    write_curve(folder / "unit2.csv", seed=1, astigmatism_mm=1.3, detector_half_um=40.0, gain=0.7)
    (folder / "unit3.csv").write_text("dz_um,e_F\n1,2\n")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    proc = run("fit-scurve", folder, "--jobs", "2", "--out-dir", "out", "--model", "analytical", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr  # one file had bad input; the others were fitted
    assert "2 of 3 files fitted" in proc.stdout
    assert "unit3.csv" in proc.stderr and "Traceback" not in proc.stderr
    rows = list(csv.DictReader((tmp_path / "out" / "summary.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "ok", "input error"]
    assert float(rows[1]["astigmatism_mm"]) == pytest.approx(1.3, rel=0.05)
    for stem in ("unit1", "unit2"):
        assert json.loads((tmp_path / "out" / f"{stem}.json").read_text())["model"] == "analytical"
    assert not (tmp_path / "out" / "unit3.json").exists()
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # inputs untouched


def test_batch_mode_by_glob(tmp_path):
    write_curve(tmp_path / "a.csv")
    write_curve(tmp_path / "b.csv", seed=3)
    proc = run("fit-scurve", "*.csv", "--out-dir", "fits", "--plots", "--model", "analytical", "--candidates", "1",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "fits" / "a.png").exists() and (tmp_path / "fits" / "b.json").exists()
    assert_one_line_error(run("fit-scurve", "*.csv", "--json", "x.json", cwd=tmp_path), 2, "batch mode")


def test_columns_option_reads_an_instruments_header_single_and_batch(tmp_path):
    """A tab-separated export with its own names: --columns fits it to the same parameters as the standard file;
    without it the one-line error names the option; a wrong name is exit 2 naming the column and the header."""
    lines = EXAMPLE.read_text().splitlines()
    rows = [r.replace(",", "\t") for r in lines[1:]]
    (tmp_path / "in").mkdir()
    for name in ("a.csv", "b.csv"):
        (tmp_path / "in" / name).write_text("\n".join(["Defocus [um]\tFE [V]", *rows]) + "\n")
    own = run("fit-scurve", "in/a.csv", "--columns", "dz=Defocus [um]", "e_F=FE", "--json", "own.json", cwd=tmp_path)
    std = run("fit-scurve", EXAMPLE, "--json", "std.json", cwd=tmp_path)
    assert own.returncode == 0 == std.returncode, own.stderr
    a, b = (json.loads((tmp_path / f).read_text())["parameters"] for f in ("own.json", "std.json"))
    for key, value in b.items():
        assert a[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
    assert_one_line_error(run("fit-scurve", "in/a.csv", cwd=tmp_path), 2, "missing Δz column",
                          "(--columns ROLE=NAME)", "'Defocus [um]'")
    assert_one_line_error(run("fit-scurve", "in/a.csv", "--columns", "dz=Defocus", "e_F=Focus", cwd=tmp_path), 2,
                          "the column given for e_F, 'Focus', is not in the header", "'FE [V]'")
    assert_one_line_error(run("fit-scurve", "in/a.csv", "--columns", "z=Defocus", cwd=tmp_path), 2,
                          "--columns: unknown role 'z'")
    batch = run("fit-scurve", "in", "--columns", "dz=Defocus", "e_F=FE", "--out-dir", "out", cwd=tmp_path)
    assert batch.returncode == 0, batch.stderr
    with open(tmp_path / "out" / "summary.csv") as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["ok", "ok"]


def test_jobs_out_of_range_is_refused_for_a_single_file_too(tmp_path):
    """--jobs is checked when parsed: a single-file run does not use it, but 0 or 300 is not silently accepted."""
    for value, fragment in (("0", "0 is not in 1 to 256"), ("300", "300 is not in 1 to 256"),
                            ("two", "'two' is not a whole number")):
        assert_one_line_error(run("fit-scurve", EXAMPLE, "--jobs", value, cwd=tmp_path), 2, "--jobs", fragment)
