"""`greybox identify --algorithm oe` through the console script: open-loop CSV and DaISy records, validation,
JSON, plot and the error paths."""

import json

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run
from conftest import DATA
from scipy.signal import lfilter

MODEL = """[model]
time = "continuous"
Ts = 0.1
[parameters]
k = { value = 1.0, min = 0.01, max = 100 }
a = { value = 1.0, min = 0.001, max = 100 }
[matrices]
F = [["-a"]]
G = [["k*a"]]
C = [[1]]
"""


@pytest.fixture
def open_loop(tmp_path):
    """y = k a/(s + a) u sampled by ZOH at 0.1 s, k = 2, a = 0.3, noise 0.02."""
    rng = np.random.default_rng(0)
    u = np.repeat(rng.standard_normal(120), 10)
    e = np.exp(-0.3 * 0.1)
    y = lfilter([0, 2 * (1 - e)], [1, -e], u) + 0.02 * rng.standard_normal(u.size)
    (tmp_path / "lag.toml").write_text(MODEL)
    (tmp_path / "ol.csv").write_text("t,u,y\n" + "\n".join(f"{0.1 * k:.1f},{a:.10g},{b:.10g}"
                                                           for k, (a, b) in enumerate(zip(u, y))))
    (tmp_path / "ol.dat").write_text("\n".join(f"  {a:.7e}\t{b:.7e}" for a, b in zip(u, y)))
    return tmp_path


def test_open_loop_fit_with_validation(open_loop):
    proc = run("identify", "lag.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--validate", "0.25",
               "--starts", "2", "--estimate-x0", "--json", "oe.json", "--plot", "oe.png", cwd=open_loop)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((open_loop / "oe.json").read_text())
    assert doc["status"] == "converged" and doc["loop"] == "open loop" and doc["samples"] == 900
    assert doc["theta"]["k"] == pytest.approx(2.0, rel=0.02) and doc["theta"]["a"] == pytest.approx(0.3, rel=0.05)
    assert 0 < doc["theta_std"]["k"] < 0.05 and doc["correlation"]["names"] == ["k", "a"]
    assert doc["validation"]["samples"] == 300 and doc["validation"]["fit_percent"][0] > 95
    assert len(doc["starts"]) == 2 and "y_hat" not in doc["validation"]
    assert (open_loop / "oe.png").read_bytes()[:4] == b"\x89PNG"
    assert "validation fit" in proc.stdout and "±" in proc.stdout


def test_daisy_dat_record_and_validation_file(open_loop):
    proc = run("identify", "lag.toml", "ol.dat", "--controller", "none", "--algorithm", "oe", "--validation",
               "ol.csv", "--estimate-x0", "--json", "d.json", cwd=open_loop)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((open_loop / "d.json").read_text())
    assert doc["validation"]["data"] == "ol.csv" and len(doc["x0"]) == 1


@pytest.mark.parametrize("args, fragments", [
    (["ol.csv", "--controller", "none"], ["--controller none (open loop) is for --algorithm oe"]),
    (["ol.csv", "--controller", "none", "--algorithm", "oe", "--excitation", "reference"],
     ["needs the excitation at the input"]),
    (["ol.csv", "--controller", "none", "--algorithm", "oe", "--validate", "1.5"], ["validate must be"]),
    (["ol.csv", "--controller", "none", "--algorithm", "oe", "--starts", "1000"], ["starts = 1000 exceeds the cap"]),
    (["bad.dat", "--controller", "none", "--algorithm", "oe"], ["bad.dat", "3 columns", "1 inputs then 1 outputs"]),
    (["bad.csv", "--controller", "none", "--algorithm", "oe"], ["bad.csv", "line 3, column 'y'", "not a number"]),
    (["noy.csv", "--controller", "none", "--algorithm", "oe"], ["noy.csv", "expected column y"]),
])
def test_oe_bad_input(open_loop, args, fragments):
    (open_loop / "bad.dat").write_text("1 2 3\n4 5 6\n")
    (open_loop / "bad.csv").write_text("u,y\n1,2\n3,x\n" + "1,2\n" * 20)
    (open_loop / "noy.csv").write_text("u,z\n" + "1,2\n" * 20)
    assert_one_line_error(run("identify", "lag.toml", *args, cwd=open_loop), 2, *fragments)


def test_closed_loop_oe_on_the_shipped_seed_record(tmp_path):
    proc = run("identify", DATA / "seed_plant.toml", DATA / "seed_record.csv", "--controller",
               DATA / "seed_controller.toml", "--algorithm", "oe", "--theta0", "theta1=0.3", "theta2=1.0", "theta3=0",
               "theta4=-0.5", "--json", "s.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "s.json").read_text())
    theta = np.array([doc["theta"][k] for k in ("theta1", "theta2", "theta3", "theta4")])
    std = np.array([doc["theta_std"][k] for k in ("theta1", "theta2", "theta3", "theta4")])
    assert np.all(np.abs(theta - [0.6, 2.1, -0.5, -1.2]) < 4 * std + 1e-3)


def test_an_undetermined_parameter_is_null_and_not_converged(open_loop):
    """k does not enter this model (G = a): JᵀWJ is singular, its standard error is null in the JSON, exit 1."""
    (open_loop / "bad_model.toml").write_text(MODEL.replace('G = [["k*a"]]', 'G = [["a"]]'))
    proc = run("identify", "bad_model.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--json",
               "n.json", cwd=open_loop)
    assert_one_line_error(proc, 1, "not converged", "JᵀWJ is singular")
    doc = json.loads((open_loop / "n.json").read_text())
    assert doc["theta_std"]["k"] is None and doc["status"].startswith("not converged")


CD_ARM = ["identify", str(DATA / "cd_arm.toml"), str(DATA / "cd_arm_daisy.dat"), "--controller", "none", "--algorithm",
          "oe", "--remove-means", "--validate", "548", "--estimate-x0"]


@pytest.mark.slow
def test_ctrl_c_during_the_strategy_reports_and_writes_the_best_so_far(tmp_path):
    """A real SIGINT once the strategy has finished a start: the best so far is printed and written, "interrupted",
    exit 130."""
    import signal
    import subprocess
    import time

    from cli_helpers import greybox_script
    from conftest import as_at_a_terminal

    proc = subprocess.Popen([greybox_script(), *CD_ARM, "--json", "cut.json"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=as_at_a_terminal)  # CI may ignore SIGINT
    seen = ""
    t0 = time.monotonic()
    while "fitting (starts of the strategy)" not in seen and time.monotonic() - t0 < 200:
        seen += proc.stderr.readline()  # the bar's first line comes after the first finished start
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in out and "greybox: interrupted" in err
    doc = json.loads((tmp_path / "cut.json").read_text())
    assert doc["status"].startswith("interrupted") and doc["strategy"]["interrupted"] and doc["starts"]
    assert doc["cost"] == pytest.approx(min(s["cost"] for s in doc["starts"] if s["cost"] is not None))


def test_starts_and_strategy_are_exclusive(open_loop):
    proc = run("identify", "lag.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--starts", "2",
               "--strategy", "auto", cwd=open_loop)
    assert_one_line_error(proc, 2, "--starts N and --strategy auto exclude each other")
    proc = run("identify", "lag.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--strategy", "single",
               "--time-budget", "5", cwd=open_loop)
    assert_one_line_error(proc, 2, "--time-budget is for --strategy auto")


def test_the_default_is_the_strategy_with_its_landscape(open_loop):
    proc = run("identify", "lag.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--validate", "0.25",
               "--json", "a.json", cwd=open_loop)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((open_loop / "a.json").read_text())
    assert doc["strategy"]["name"] == "auto" and doc["strategy"]["ran"] == len(doc["starts"]) == 18
    assert [r["cost"] for r in doc["landscape"]] == sorted(r["cost"] for r in doc["landscape"])
    assert doc["landscape"][0]["cost"] == pytest.approx(min(s["cost"] for s in doc["starts"]))
    assert all(len(r["validation_fit"]) == 1 for r in doc["landscape"])
    assert "starts by training cost" in proc.stdout and "reached the best training cost within 0.1 %" in proc.stdout
