"""`greybox identify` through the real console script."""

import json

import numpy as np
import pytest

from conftest import DATA
from greybox.modelfile import load_model
from greybox.simulation import simulate_closed_loop
from test_cli import assert_one_line_error, run

R = [0.8659, -1.2763, 0.5204]
S = [1, -0.6283, -0.3717]


@pytest.fixture
def record(tmp_path):
    model = load_model(DATA / "seed_plant.toml")
    rng = np.random.default_rng(1)
    N = 3000
    r = np.repeat(np.sign(rng.standard_normal(N // 2)), 2)
    sim = simulate_closed_loop(model, R, S, r, p=0.05 * rng.standard_normal(N))
    (tmp_path / "clid.csv").write_text("t,r,y\n" + "\n".join(f"{k},{a},{b:.10g}" for k, (a, b) in enumerate(zip(r, sim.y))))
    (tmp_path / "ctrl.toml").write_text(f"[controller]\nR = {R}\nS = {S}\n")
    (tmp_path / "ctrl.json").write_text(json.dumps({"R": R, "S": S, "Ts": 1.0}))
    return tmp_path


@pytest.mark.parametrize("controller, algorithm", [("ctrl.toml", "rls2"), ("ctrl.json", "igm2"), ("ctrl.toml", "gm2")])
def test_identify_recovers_the_seed_plant(record, controller, algorithm):
    proc = run("identify", DATA / "seed_plant.toml", "clid.csv", "--controller", controller, "--algorithm", algorithm,
               "--theta0", "theta1=0.3", "theta2=1.0", "theta3=0", "theta4=-0.5", "--passes", "2", "--json", "id.json",
               "--plot", "id.png", cwd=record)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((record / "id.json").read_text())
    for key in ("theta", "gamma", "algorithm", "samples", "final_eps_rms", "validation", "status"):
        assert key in data
    gamma = np.array(data["gamma"]["a"] + data["gamma"]["b"])
    tol = 0.03 if algorithm == "rls2" else 0.1
    np.testing.assert_allclose(gamma, [-1.5, 0.7, 1.0, 0.5], atol=tol)
    assert data["samples"] == 3000 and data["status"] == "converged"
    unc = data["validation"]["uncorrelation"]
    assert len(unc["rn"]) == 2 and unc["threshold"] == pytest.approx(2.17 / np.sqrt(3000))
    if algorithm == "rls2":  # the gradient methods get close but not to validation accuracy in 2 passes
        assert unc["passed"]
    assert (record / "id.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "setup, args, fragments",
    [
        (lambda p: (p / "bad.csv").write_text("r,y\n1,2\n1,x\n"), ["bad.csv", "--controller", "ctrl.toml"],
         ["bad.csv", "line 3, column 'y'", "'x' is not a number"]),
        (lambda p: (p / "bad.csv").write_text("r,z\n1,2\n"), ["bad.csv", "--controller", "ctrl.toml"],
         ["missing column 'y'"]),
        (lambda p: (p / "bad.csv").write_text("r,y\n" + "1,2\n" * 12), ["bad.csv", "--controller", "ctrl.toml"],
         ["12 samples", "10·d0"]),
        (lambda p: (p / "c.toml").write_text("[controller]\nR = [1]\n"), ["clid.csv", "--controller", "c.toml"],
         ["c.toml", "missing S"]),
        (lambda p: None, ["clid.csv", "--controller", "ctrl.toml", "--theta0", "theta9=1"], ["no parameter 'theta9'"]),
        (lambda p: None, ["clid.csv", "--controller", "ctrl.toml", "--lambda1", "1.5"], ["--lambda1"]),
    ],
)
def test_identify_bad_input(record, setup, args, fragments):
    setup(record)
    assert_one_line_error(run("identify", DATA / "seed_plant.toml", *args, cwd=record), 2, *fragments)


def test_identify_divergence_exits_1(record):
    proc = run("identify", DATA / "seed_plant.toml", "clid.csv", "--controller", "ctrl.toml", "--algorithm", "igm1",
               "--alpha", "50", cwd=record)
    assert_one_line_error(proc, 1, "diverged at sample", "smaller gain")
