"""`greybox scurve-reference`: a wave-optics curve written as a CSV that fit-scurve reads, and bad configurations."""

import json

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run

from greybox.dvd.scurve_io import read_scurve_csv
from greybox.dvd.wave import WaveOptics, wave_scurve

CONFIG = """[optics]
fill = 0.8
zernike = { spherical = 0.03 }
gap_um = 2.0

[scan]
dz_min_um = -12.0
dz_max_um = 12.0
points = 25
"""


def test_the_curve_is_the_library_s_and_fit_scurve_reads_it(tmp_path):
    (tmp_path / "ref.toml").write_text(CONFIG)
    proc = run("scurve-reference", "ref.toml", "--out", "curve.csv", "--json", "curve.json", "--plot", "curve.png",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "ref.toml: 25 points on [-12, 12] µm" in proc.stdout
    data = read_scurve_csv(tmp_path / "curve.csv")
    expected = wave_scurve(np.linspace(-12, 12, 25), WaveOptics(fill=0.8, zernike={"spherical": 0.03}, gap_um=2.0))
    assert np.allclose(data.dz * 1e6, expected.dz_um) and np.allclose(data.e, expected.focus_error, atol=1e-8)
    assert np.allclose(data.sigma, expected.sum, atol=1e-8) and data.sum_kind == "column"
    saved = json.loads((tmp_path / "curve.json").read_text())
    assert saved["optics"]["fill"] == 0.8 and len(saved["quadrants"]) == 25
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
    fit = run("fit-scurve", "curve.csv", "--json", "fit.json", cwd=tmp_path)
    assert fit.returncode == 0, fit.stderr


@pytest.mark.parametrize("text, fragment", [
    ("[optics]\nzernike = { trefoil = 0.1 }\n", "ref.toml: [optics]: unknown Zernike term 'trefoil'"),
    ("[optics]\ncolour = 2\n", "ref.toml: [optics]: unknown key 'colour'"),
    ("[scan]\npoints = 1000000\n", "ref.toml: [scan] points"),
    ("[scan]\ndz_min_um = 5\ndz_max_um = -5\n", "must be below dz_max_um"),
    ("[scan]\nnoise_mv = -1\n", "noise_mv"),
    ("[lens]\nNA = 0.5\n", "unknown table [lens]"),
    ("[optics\n", "ref.toml"),
    ('[optics]\ntruncate = "no"\n', "ref.toml: [optics]: truncate must be true or false"),
    ("[optics]\nspot_offset_um = 1.0\n", "ref.toml: [optics]: spot_offset_um must be two numbers"),
    ('[optics]\nspot_offset_um = ["a", "b"]\n', "spot_offset_um must be two numbers"),
    ("[optics]\nfil = 1\n", "unknown key 'fil' (known: wavelength_nm"),
])
def test_bad_configurations_are_one_line_errors(tmp_path, text, fragment):
    (tmp_path / "ref.toml").write_text(text)
    proc = run("scurve-reference", "ref.toml", "--out", "curve.csv", cwd=tmp_path)
    assert_one_line_error(proc, 2, fragment)
    assert not (tmp_path / "curve.csv").exists()


def test_the_output_may_not_be_the_input(tmp_path):
    (tmp_path / "ref.toml").write_text(CONFIG)
    proc = run("scurve-reference", "ref.toml", "--out", "ref.toml", cwd=tmp_path)
    assert_one_line_error(proc, 2, "ref.toml")
    assert (tmp_path / "ref.toml").read_text() == CONFIG


def test_the_curve_alone_on_stdout(tmp_path):
    (tmp_path / "ref.toml").write_text(CONFIG)
    proc = run("scurve-reference", "ref.toml", "--out", "-", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "dz_um,e_F,sum" and len(lines) == 26  # the header and 25 points, nothing else
    assert "ref.toml: 25 points" in proc.stderr
