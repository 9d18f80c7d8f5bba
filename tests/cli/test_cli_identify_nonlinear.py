"""`greybox identify NONLINEAR.toml DATA --algorithm oe` through the console script: an open-loop discrete model
against its numpy simulation, the shipped EMPS closed loop by multiple shooting, and the one-line errors."""

import json

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run
from conftest import DATA

MODEL = """[model]
name = "tanh lag"
time = "discrete"
Ts = 0.01
[parameters]
a = { value = 0.6, min = -0.99, max = 0.99 }
b = { value = 1.5, min = 0.0, max = 10.0 }
[inputs]
names = ["u"]
[states]
names = ["x"]
[dynamics]
x_next = ["a*x + b*tanh(u)"]
y = ["x"]
"""


@pytest.fixture
def open_loop(tmp_path):
    """x(k+1) = 0.8 x + 2 tanh(u), y = x + noise 0.01, written by numpy."""
    rng = np.random.default_rng(0)
    u = np.repeat(rng.standard_normal(80), 10)
    x, ys = 0.0, []
    for uk in u:
        ys.append(x)
        x = 0.8 * x + 2.0 * np.tanh(uk)
    y = np.array(ys) + 0.01 * rng.standard_normal(u.size)
    (tmp_path / "tanh.toml").write_text(MODEL)
    (tmp_path / "ol.csv").write_text("u,y\n" + "\n".join(f"{a:.10g},{b:.10g}" for a, b in zip(u, y)))
    (tmp_path / "blows.toml").write_text(MODEL.replace("a*x + b*tanh(u)", "a*x + x**3 + b*tanh(u)"))
    return tmp_path


def test_open_loop_fit_with_validation(open_loop):
    proc = run("identify", "tanh.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--validate", "0.25",
               "--json", "fit.json", "--plot", "fit.png", cwd=open_loop)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((open_loop / "fit.json").read_text())
    assert abs(doc["theta"]["a"] - 0.8) < 0.01 and abs(doc["theta"]["b"] - 2.0) < 0.02, doc["theta"]
    assert doc["validation"]["fit_percent"][0] > 80 and "single shooting" in doc["loop"]  # from x0 = 0: a transient
    assert (open_loop / "fit.png").stat().st_size > 0


def test_the_emps_closed_loop_by_multiple_shooting(tmp_path):
    proc = run("identify", DATA / "friction_axis.toml", DATA / "emps_record.csv", "--controller",
               DATA / "emps_controller.toml", "--algorithm", "oe", "--theta0", "M=123.643", "Fv=142.45", "Fc=26.507",
               "offset=-2.2155", "--shooting", "multiple", "--segments", "10", "--json", "emps.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    theta = json.loads((tmp_path / "emps.json").read_text())["theta"]
    reference = {"M": 95.11, "Fv": 203.5, "Fc": 20.39, "offset": -3.165}  # Janot, Gautier and Brunot (2019)
    assert all(abs(theta[k] / v - 1) < 0.01 for k, v in reference.items()), theta


@pytest.mark.parametrize("args, fragments", [
    (["tanh.toml", "ol.csv", "--controller", "none", "--algorithm", "rls2"], ["recursive laws need Γ'θ"]),
    (["tanh.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--segments", "4"],
     ["--segments is for --shooting multiple"]),
    (["tanh.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--starts", "3"], ["--starts"]),
    (["tanh.toml", "ol.csv", "--controller", "none", "--algorithm", "oe", "--shooting", "multiple", "--segments",
      "900"], ["900 segments"]),
    ([str(DATA / "seed_plant.toml"), str(DATA / "seed_record.csv"), "--controller", str(DATA / "seed_controller.toml"),
      "--algorithm", "oe", "--shooting", "multiple", "--starts", "4"], ["one start"]),
    ([str(DATA / "seed_plant.toml"), str(DATA / "seed_record.csv"), "--controller", str(DATA / "emps_controller.toml")],
     ["[controller] T: only the nonlinear output-error fit"]),
])
def test_bad_input_is_one_line_and_exit_2(open_loop, args, fragments):
    assert_one_line_error(run("identify", *args, cwd=open_loop), 2, *fragments)


def test_the_linear_fit_by_multiple_shooting_is_the_single_shooting_one(tmp_path):
    base = ["identify", DATA / "seed_plant.toml", DATA / "seed_record.csv", "--controller",
            DATA / "seed_controller.toml", "--algorithm", "oe"]
    assert run(*base, "--json", "single.json", cwd=tmp_path).returncode == 0
    proc = run(*base, "--shooting", "multiple", "--segments", "6", "--json", "multiple.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    single, multiple = (json.loads((tmp_path / f).read_text()) for f in ("single.json", "multiple.json"))
    for name, value in single["theta"].items():  # the linear fit's own NLP (fitting.oe) against the generic one
        assert abs(multiple["theta"][name] / value - 1) < 1e-6, (name, value, multiple["theta"][name])
        assert abs(multiple["theta_std"][name] / single["theta_std"][name] - 1) < 1e-4


def test_a_bad_saturation_and_a_blow_up(open_loop):
    (open_loop / "k.toml").write_text("[controller]\nR = [0.5]\nS = [1.0]\nTs = 0.01\nu_max = -1\n")
    (open_loop / "cl.csv").write_text("r,y\n" + "\n".join(f"{np.sin(k / 9):.6f},0" for k in range(100)))
    assert_one_line_error(run("identify", "tanh.toml", "cl.csv", "--controller", "k.toml", "--algorithm", "oe",
                              cwd=open_loop), 2, "k.toml: [controller] u_max must be a positive number")
    assert_one_line_error(run("identify", "blows.toml", "ol.csv", "--controller", "none", "--algorithm", "oe",
                              cwd=open_loop), 1, "the simulated state is not finite from sample", "at θ = [0.6, 1.5]")
