"""`greybox identify` through the real console script."""

import json

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run
from conftest import DATA

from greybox.modelfile import load_model
from greybox.simulation import simulate_closed_loop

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
    data = json.loads((record / "id.json").read_text())  # written whatever the verdict
    for key in ("theta", "gamma", "algorithm", "samples", "final_eps_rms", "validation", "checks", "status"):
        assert key in data
    gamma = np.array(data["gamma"]["a"] + data["gamma"]["b"])
    tol = 0.03 if algorithm == "rls2" else 0.1
    np.testing.assert_allclose(gamma, [-1.5, 0.7, 1.0, 0.5], atol=tol)
    unc = data["validation"]["uncorrelation"]
    assert len(unc["rn"]) == 2 and unc["threshold"] == pytest.approx(2.17 / np.sqrt(3000))
    assert data["samples"] == 3000 and (record / "id.png").read_bytes()[:4] == b"\x89PNG"
    checks = data["checks"]
    passed = checks["in_Ds"] and checks["uncorrelation"]["passed"] and checks["settled"]["passed"]
    assert checks["converged"] == passed and (data["status"] == "converged") == passed
    assert proc.returncode == (0 if passed else 1), proc.stderr
    if algorithm == "rls2":
        assert passed and data["status"] == "converged"
    else:  # the constant-gain laws get close, but not to the validation's accuracy on this record: said, exit 1
        assert not unc["passed"]
        assert_one_line_error(proc, 1, "not converged: uncorrelation test failed, max |RN|")


def test_identify_stalled_gm2n_is_not_converged(record):
    """The old default (GM-2 normalised, α = 0.5) stalls on this project's §2.5 record from [0.3, 1, 0, −0.5] at an
    estimated pole near |z| = 1: in D_s and settled, but the uncorrelation test fails by 16×, so exit 1."""
    from greybox.simulation import simulate_closed_loop

    model = load_model(DATA / "seed_plant.toml")
    rng = np.random.default_rng(0)
    import importlib.util

    spec = importlib.util.spec_from_file_location("seed_2_5", DATA.parent / "examples" / "seed_2_5.py")
    seed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(seed)
    r = seed.prbs(3000)
    y = simulate_closed_loop(model, R, S, r, p=0.05 * rng.standard_normal(r.size)).y
    (record / "seed.csv").write_text("r,y\n" + "\n".join(f"{a},{b:.12g}" for a, b in zip(r, y)))
    proc = run("identify", DATA / "seed_plant.toml", "seed.csv", "--controller", "ctrl.toml", "--algorithm", "gm2n",
               "--alpha1", "0.5", "--theta0", "theta1=0.3", "theta2=1.0", "theta3=0", "theta4=-0.5", "--json", "s.json",
               cwd=record)
    assert_one_line_error(proc, 1, "seed.csv", "not converged: uncorrelation test failed, max |RN| 0.65")
    data = json.loads((record / "s.json").read_text())
    assert data["status"].startswith("not converged") and data["checks"]["in_Ds"]
    # GM-2 as (2.26) writes it (not normalised) at our default α = 0.01 converges there in the parametric sense
    proc = run("identify", DATA / "seed_plant.toml", "seed.csv", "--controller", "ctrl.toml", "--algorithm", "gm2",
               "--theta0", "theta1=0.3", "theta2=1.0", "theta3=0", "theta4=-0.5", "--json", "g.json", cwd=record)
    theta = np.array(list(json.loads((record / "g.json").read_text())["theta"].values()))
    assert np.linalg.norm(theta - [0.6, 2.1, -0.5, -1.2]) < 0.02


def test_divergence_above_the_gain_bound_says_so(record):
    proc = run("identify", DATA / "seed_plant.toml", "clid.csv", "--controller", "ctrl.toml", "--algorithm", "gm2",
               "--alpha", "0.5", cwd=record)
    assert_one_line_error(proc, 1, "gm2: θ̂ diverged at sample", "alpha = 0.5 exceeds the stable-gain estimate")


def test_final_eps_rms_does_not_depend_on_the_plot(record):
    args = ("identify", DATA / "seed_plant.toml", "clid.csv", "--controller", "ctrl.toml")
    run(*args, "--json", "a.json", cwd=record)
    run(*args, "--json", "b.json", "--plot", "b.png", cwd=record)
    a, b = (json.loads((record / f).read_text()) for f in ("a.json", "b.json"))
    assert a["final_eps_rms"] == pytest.approx(b["final_eps_rms"], rel=1e-12)
    assert a["status"] == b["status"] == "converged"


@pytest.mark.parametrize("column, fragments", [
    (lambda k: 0.0 * k, ["column r is constant"]),
    (lambda k: np.sin(0.3 * k), ["column r is persistently exciting of order 2 only", "needs order 4"]),
])
def test_identify_without_excitation_is_an_input_error(record, column, fragments):
    k = np.arange(2000)
    r = column(k)
    y = simulate_closed_loop(load_model(DATA / "seed_plant.toml"), R, S, r,
                             p=0.05 * np.random.default_rng(3).standard_normal(k.size)).y
    (record / "flat.csv").write_text("r,y\n" + "\n".join(f"{a:.12g},{b:.12g}" for a, b in zip(r, y)))
    proc = run("identify", DATA / "seed_plant.toml", "flat.csv", "--controller", "ctrl.toml", cwd=record)
    assert_one_line_error(proc, 2, *fragments)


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
        (lambda p: None, ["clid.csv", "--controller", "ctrl.toml", "--lambda2", "2"], ["--lambda2 must be in [0, 2)"]),
        (lambda p: None, ["clid.csv", "--controller", "ctrl.toml", "--alpha", "0.1"],
         ["--alpha does not apply to rls2"]),
        (lambda p: None, ["clid.csv", "--controller", "ctrl.toml", "--algorithm", "igm2", "--alpha2", "1"],
         ["--alpha2 does not apply to igm2", "--alpha1"]),
    ],
)
def test_identify_bad_input(record, setup, args, fragments):
    setup(record)
    assert_one_line_error(run("identify", DATA / "seed_plant.toml", *args, cwd=record), 2, *fragments)


def test_identify_divergence_exits_1(record):
    proc = run("identify", DATA / "seed_plant.toml", "clid.csv", "--controller", "ctrl.toml", "--algorithm", "igm1",
               "--alpha1", "500", "--alpha2", "0", cwd=record)
    assert_one_line_error(proc, 1, "diverged at sample", "smaller gain")


def test_identify_mimo_from_csv(tmp_path):
    import sys

    sys.path.insert(0, str(DATA.parent / "tests" / "fitting"))
    from test_mimo import two_output_model

    truth = np.array([1.2, 0.5, 1.0, 0.6])
    m = two_output_model(truth).discrete_matrices()
    K = np.array([[0.3, 0.2]])
    rng = np.random.default_rng(2)
    N = 4000
    r1 = np.repeat(np.sign(rng.standard_normal(N // 4)), 4)
    x, u_prev, rows = np.zeros(2), 0.0, []
    for k in range(N):
        yk = m.C @ x + 0.01 * rng.standard_normal(2)
        rows.append(f"{r1[k]},0,{yk[0]:.10g},{yk[1]:.10g}")
        u = float((K @ (np.array([r1[k], 0.0]) - yk))[0])
        x = m.A @ x + m.B.ravel() * u_prev
        u_prev = u
    (tmp_path / "mimo.csv").write_text("r1,r2,y1,y2\n" + "\n".join(rows))
    (tmp_path / "K.toml").write_text("[controller]\nD = [[0.3, 0.2]]\n")
    doc = ("[model]\ntime = \"discrete\"\ndelay = 1\n[parameters]\na = 0.84\nc = 0.7\ng1 = 0.6\ng2 = 0.9\n"
           "[matrices]\nA = [[\"a\", 1], [\"-c\", 0]]\nB = [[1], [0]]\nC = [[\"g1\", 0], [0, \"g2\"]]\n")
    (tmp_path / "two.toml").write_text(doc)
    proc = run("identify", "two.toml", "mimo.csv", "--controller", "K.toml", "--algorithm", "mimo", "--f0", "10",
               "--schedule", "decreasing", "--passes", "2", "--json", "m.json", "--plot", "m.png", "--validation", "mimo.csv",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "m.png").read_bytes()[:4] == b"\x89PNG"  # the MIMO plot is drawn, not skipped
    data = json.loads((tmp_path / "m.json").read_text())
    got = np.array([data["theta"][k] for k in ("a", "c", "g1", "g2")])
    assert np.all(np.abs(got - truth) <= 0.05 * truth), got
    assert data["validation"]["in_Ds"] and data["status"] == "converged"
    assert np.array(data["gamma"]["b"]).shape == (2, 1, 2)
    assert len(data["validation"]["uncorrelation"]["rn"]) == 2  # per output
    assert min(data["simulation_validation"]["fit_percent"]) > 90 and data["simulation_validation"]["samples"] == 4000
    (tmp_path / "bad.toml").write_text("[controller]\nD = [[0.3]]\n")
    assert_one_line_error(run("identify", "two.toml", "mimo.csv", "--controller", "bad.toml", "--algorithm", "mimo",
                              cwd=tmp_path), 2, "bad.toml", "D is 1×1, expected 1×2")


@pytest.mark.parametrize("algorithm, code, fragment", [
    ("rls2", 0, "status converged"),
    ("igm1", 0, "status converged"),
    ("igm2", 1, "not converged: uncorrelation test failed, max |RN| 0.0459 > 0.0396"),
    ("gm2", 1, "not converged: uncorrelation test failed, max |RN| 0.0506 > 0.0396"),
    ("gm2n", 0, "status converged"),
])
def test_the_documented_command_on_the_shipped_record(tmp_path, algorithm, code, fragment):
    """docs/identification.md's table, first column: `greybox identify data/seed_plant.toml data/seed_record.csv
    --controller data/seed_controller.toml --algorithm X` (θ̂(0) = the model file's values), its status and exit code."""
    proc = run("identify", DATA / "seed_plant.toml", DATA / "seed_record.csv", "--controller",
               DATA / "seed_controller.toml", "--algorithm", algorithm, cwd=tmp_path)
    assert proc.returncode == code, proc.stderr
    assert fragment in proc.stdout.splitlines()[0]


def test_columns_read_a_loggers_header_single_batch_and_oe(record):
    """The same record with a logger's names: --columns gives the estimate of the standard file, in single and batch
    mode and for --algorithm oe; without it the one-line error names the option; a bad role is exit 2."""
    lines = (record / "clid.csv").read_text().splitlines()
    (record / "logs").mkdir()
    for name in ("a.csv", "b.csv"):
        (record / "logs" / name).write_text("\n".join(["time [s],setpoint,position [um]", *lines[1:]]) + "\n")
    roles = ["--columns", "t=time", "r=setpoint", "y=position"]
    for algorithm in ("rls2", "oe"):
        std = run("identify", DATA / "seed_plant.toml", "clid.csv", "--controller", "ctrl.toml", "--algorithm", algorithm,
                  "--json", f"std_{algorithm}.json", cwd=record)
        own = run("identify", DATA / "seed_plant.toml", "logs/a.csv", "--controller", "ctrl.toml", "--algorithm",
                  algorithm, *roles, "--json", f"own_{algorithm}.json", cwd=record)
        assert std.returncode == own.returncode == 0, own.stderr
        a, b = (json.loads((record / f"{k}_{algorithm}.json").read_text())["theta"] for k in ("own", "std"))
        assert a == pytest.approx(b, rel=1e-12)
    batch = run("identify", DATA / "seed_plant.toml", "logs", "--controller", "ctrl.toml", *roles, "--out-dir", "out",
                cwd=record)
    assert batch.returncode == 0, batch.stderr
    theta = json.loads((record / "out" / "a.json").read_text())["theta"]
    assert theta == pytest.approx(json.loads((record / "std_rls2.json").read_text())["theta"], rel=1e-12)
    assert_one_line_error(run("identify", DATA / "seed_plant.toml", "logs/a.csv", "--controller", "ctrl.toml",
                              cwd=record), 2, "missing column 'r'", "(--columns ROLE=NAME)", "'setpoint'")
    assert_one_line_error(run("identify", DATA / "seed_plant.toml", "logs/a.csv", "--controller", "ctrl.toml",
                              "--columns", "x=setpoint", cwd=record), 2, "--columns: unknown role 'x'")
