"""The real console script `greybox`, run in a temporary folder: exit codes, messages and output files."""

import json
import subprocess

import numpy as np
import pytest
import scipy.signal as ss
from cli_helpers import assert_one_line_error, greybox_script, run
from conftest import DATA

SEED = DATA / "seed_plant.toml"


def test_model_summary_json_and_plot(tmp_path):
    proc = run("model", SEED, "--json", "out.json", "--plot", "bode.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Γ(θ)" in proc.stdout and "poles" in proc.stdout and "DC gain" in proc.stdout
    data = json.loads((tmp_path / "out.json").read_text())
    for key in ("parameters", "theta", "A", "B", "C", "D", "gamma", "jacobian", "poles", "Ts", "delay"):
        assert key in data
    assert data["parameters"] == ["theta1", "theta2", "theta3", "theta4"]
    np.testing.assert_allclose(data["gamma"]["a"], [-1.5, 0.7], atol=1e-15)
    np.testing.assert_allclose(data["gamma"]["b"], [1.0, 0.5], atol=1e-15)
    np.testing.assert_array_equal(data["jacobian"], [[1, -1, 0, 0], [0, 0, 1, -1], [1, 1, 1, 1], [0, 0, -1, 0]])
    # poles of z² − 1.5z + 0.7
    poles = np.sort_complex([complex(*p) for p in data["poles"]])
    np.testing.assert_allclose(poles, np.sort_complex(np.roots([1, -1.5, 0.7])), atol=1e-12)
    assert (tmp_path / "bode.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind


def test_theta_override(tmp_path):
    proc = run("model", SEED, "--theta", "theta1=1.0", "theta3=0.2", "--json", "o.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    gamma = json.loads((tmp_path / "o.json").read_text())["gamma"]
    t1, t2, t3, t4 = 1.0, 2.1, 0.2, -1.2
    np.testing.assert_allclose(gamma["a"] + gamma["b"], [t1 - t2, t3 - t4, t1 + t2 + t3 + t4, -t3], atol=1e-14)


def test_unseen_style_continuous_model(tmp_path):
    """A continuous grey-box model with exact sampling: Γ to 1e-8 of scipy, Γ'θ columns to 1e-4 of finite differences."""
    text = """
[model]
name = "dc-motor"
time = "continuous"
Ts = 0.002
discretization = "zoh"
delay = 1
[parameters]
J = { value = 0.01, min = 1e-4, max = 1 }
b = 0.1
Kt = 0.05
L = 0.5
Rw = 1.0
[matrices]
F = [["-b/J", "Kt/J"], ["-Kt/L", "-Rw/L"]]
G = [[0], ["1/L"]]
C = [[1, 0]]
"""
    (tmp_path / "motor.toml").write_text(text)
    proc = run("model", "motor.toml", "--json", "o.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "o.json").read_text())

    def reference(J, b, Kt, L, Rw):
        F = np.array([[-b / J, Kt / J], [-Kt / L, -Rw / L]])
        G = np.array([[0.0], [1 / L]])
        Ad, Bd, Cd, Dd, _ = ss.cont2discrete((F, G, np.array([[1.0, 0]]), np.zeros((1, 1))), 0.002, method="zoh")
        num, den = ss.ss2tf(Ad, Bd, Cd, Dd)
        return np.concatenate([den[1:], num[0, 1:]])

    p0 = np.array([0.01, 0.1, 0.05, 0.5, 1.0])
    ours = np.array(data["gamma"]["a"] + data["gamma"]["b"])
    ref = reference(*p0)
    assert np.linalg.norm(ours - ref) / np.linalg.norm(ref) <= 1e-8
    jac = np.array(data["jacobian"])
    for i in range(5):
        h = 1e-6 * p0[i]
        e = np.zeros(5)
        e[i] = h
        fd = (reference(*(p0 + e)) - reference(*(p0 - e))) / (2 * h)
        assert np.linalg.norm(jac[:, i] - fd) / np.linalg.norm(fd) <= 1e-4, data["parameters"][i]
    assert data["delay"] == 1 and data["Ts"] == 0.002


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["model", "missing.toml"], ["missing.toml", "file not found"]),
        (["model", SEED, "--theta", "theta9=1"], ["--theta theta9", "no parameter 'theta9'"]),
        (["model", SEED, "--theta", "theta1=abc"], ["--theta 'theta1=abc'", "not a number"]),
        (["model", SEED, "--theta", "theta1"], ["expected name=value"]),
        (["model", SEED, "--theta", "theta1=nan"], ["must be finite"]),
        (["model", SEED, "--theta", "theta2=9"], ["theta2", "outside [min, max]"]),
        (["model", SEED, "--json", "no/such/folder/out.json"], ["no/such/folder/out.json", "does not exist"]),
        (["model"], ["the following arguments are required"]),
        (["model", SEED, "--colour"], ["unrecognized arguments: --colour"]),
        (["frobnicate"], ["invalid choice"]),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, fragments):
    assert_one_line_error(run(*args, cwd=tmp_path), 2, *fragments)


def test_malformed_and_malicious_files_exit_2(tmp_path):
    (tmp_path / "bad.toml").write_text("[model\nname = 1")
    assert_one_line_error(run("model", "bad.toml", cwd=tmp_path), 2, "bad.toml", "invalid TOML")
    evil = SEED.read_text().replace('"-theta3"', "\"__import__('os').system('touch PWNED')\"")
    (tmp_path / "evil.toml").write_text(evil)
    assert_one_line_error(run("model", "evil.toml", cwd=tmp_path), 2, "evil.toml", "[matrices] C[0][1]", "__import__")
    assert not (tmp_path / "PWNED").exists()


def test_computation_failure_exits_1_and_leaves_outputs_alone(tmp_path):
    (tmp_path / "blowup.toml").write_text(
        '[model]\ntime = "continuous"\nTs = 1.0\n[parameters]\nk = 900.0\n[matrices]\nF = [["k"]]\nG = [[1]]\nC = [[1]]\n'
    )
    (tmp_path / "out.json").write_text("previous")
    proc = run("model", "blowup.toml", "--json", "out.json", cwd=tmp_path)
    assert_one_line_error(proc, 1, "blowup.toml", "A0 is not finite", "k=900")
    assert (tmp_path / "out.json").read_text() == "previous"


def test_theta_outside_the_model_domain_exits_2(tmp_path):
    (tmp_path / "root.toml").write_text(
        '[model]\ntime = "continuous"\nTs = 0.1\n[parameters]\nk = 4.0\n[matrices]\nF = [["-sqrt(k)"]]\nG = [[1]]\nC = [[1]]\n'
    )
    assert run("model", "root.toml", cwd=tmp_path).returncode == 0
    proc = run("model", "root.toml", "--theta", "k=-1", cwd=tmp_path)
    assert_one_line_error(proc, 2, "root.toml", "[matrices] F[0][0] is not finite", "k=-1")


def test_debug_shows_traceback(tmp_path):
    proc = run("model", "missing.toml", "--debug", cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" in proc.stderr and "file not found" in proc.stderr


def test_input_file_is_never_modified(tmp_path):
    copy = tmp_path / "seed.toml"
    copy.write_bytes(SEED.read_bytes())
    assert run("model", copy, "--theta", "theta1=0.1", "--json", "o.json", cwd=tmp_path).returncode == 0
    assert copy.read_bytes() == SEED.read_bytes()


def test_version_and_help(tmp_path):
    proc = run("--version", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.startswith("greybox ")
    proc = run("model", "--help", cwd=tmp_path)
    assert proc.returncode == 0 and "--theta" in proc.stdout


def test_output_into_a_closed_pipe_still_writes_files(tmp_path):
    """`greybox model ... | head -0`: the reader is gone before the first line (so the first print hits a broken
    pipe, whatever the pipe buffer size); the JSON is still written and the exit code is 0."""
    proc = subprocess.Popen([greybox_script(), "model", str(SEED), "--json", "o.json"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert b"Traceback" not in err and b"internal error" not in err
    assert json.loads((tmp_path / "o.json").read_text())["gamma"]["a"] == pytest.approx([-1.5, 0.7])


def test_a_nonlinear_model_is_linearised_and_its_linear_file_reads_back(tmp_path):
    import tomllib

    proc = run("model", DATA / "friction_axis.toml", "--at", "v=0.05", "u=0.3", "--linear-out", "lin.toml",
               "--json", "m.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "nonlinear model 'friction axis': 2 states (q, v)" in proc.stdout
    assert "not an equilibrium" in proc.stdout and "poles (z):" in proc.stdout
    lin = tomllib.loads((tmp_path / "lin.toml").read_text())
    # ∂v'/∂v = −(Fv + Fc/ε·(1 − tanh²(v/ε)))/M at v = 0.05, ε = 1e-3; ∂v'/∂u = 35.15/M
    M, Fv, Fc, eps = 95.11, 203.5, 20.39, 1e-3
    assert abs(lin["matrices"]["F"][1][1] + (Fv + Fc / eps * (1 - np.tanh(0.05 / eps) ** 2)) / M) < 1e-12
    assert abs(lin["matrices"]["G"][1][0] - 35.15 / M) < 1e-12
    again = run("model", "lin.toml", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    bad = run("model", DATA / "friction_axis.toml", "--at", "w=1", cwd=tmp_path)
    assert_one_line_error(bad, 2, "--at w", "states: q, v; inputs: u")
    linear = run("model", DATA / "seed_plant.toml", "--at", "x=1", cwd=tmp_path)
    assert_one_line_error(linear, 2, "--at and --linear-out are for nonlinear model files")
