"""`greybox design` and `greybox reduce` through the real console script."""

import json

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run
from conftest import DATA


def test_design_json_and_plot(tmp_path):
    proc = run("design", DATA / "design_example.toml", "--json", "d.json", "--plot", "d.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "d.json").read_text())
    for key in ("R", "S", "nR", "nS", "P", "margins", "templates", "checks", "youla"):
        assert key in data
    for key in ("modulus", "delay_s", "phase_deg", "gain_db"):
        assert isinstance(data["margins"][key], float)
    for t in data["templates"]:
        assert {"function", "upper_db", "band", "satisfied", "worst_db"} <= set(t) and t["satisfied"]
    assert data["checks"][0]["name"] == "heavy load" and data["checks"][0]["stable"]
    for key in ("order", "Q", "objective", "t", "status", "solve_time_s"):
        assert key in data["youla"]
    # an own evaluator: A S + q⁻ᵈ B R = P, and P stable
    A, B, d = np.array([1, -1.5, 0.7]), np.array([0, 1.0, 0.5]), 2
    R, S = np.array(data["R"]), np.array(data["S"])
    lhs = np.polyadd(np.convolve(A, S)[::-1], np.convolve(np.concatenate([np.zeros(d), B]), R)[::-1])[::-1]
    P = np.array(data["P"])
    np.testing.assert_allclose(lhs[: P.size], P, atol=1e-9)
    assert np.max(np.abs(np.roots(P))) < 1
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"


def test_reduce_controller_json(tmp_path):
    assert run("design", DATA / "design_example.toml", "--json", "d.json", cwd=tmp_path).returncode == 0
    proc = run("reduce", "d.json", "--order", "3", "--json", "r.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "small-gain" in proc.stdout
    # the weighted reduction's 2Σ is not called a bound (issue #25: it printed "2Σ bound 0.0989, measured H∞ 0.241")
    assert "a weighted reduction: no bound on the H∞ error" in proc.stdout and "2Σ bound" not in proc.stdout
    data = json.loads((tmp_path / "r.json").read_text())
    for key in ("hsv", "order", "error_bound", "hinf_error"):
        assert key in data
    assert data["order"] == 3 and len(data["S"]) == 4
    assert data["weighted"] and data["stability_measure"] < 1  # the design JSON carries the plant
    assert abs(sum(data["S"])) < 1e-9  # H_S = 1 − q⁻¹ kept
    # own evaluator: the reduced controller still stabilises the plant
    A, B = np.array([1, -1.5, 0.7]), np.array([0, 0, 0, 1.0, 0.5])  # q⁻² B
    P = np.polyadd(np.convolve(A, data["S"])[::-1], np.convolve(B, data["R"])[::-1])[::-1]
    assert np.max(np.abs(np.roots(P))) < 1


def test_reduce_state_space_npz_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    A = rng.standard_normal((8, 8))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    np.savez(tmp_path / "sys.npz", A=A, B=rng.standard_normal((8, 1)), C=rng.standard_normal((1, 8)), dt=0.01)
    proc = run("reduce", "sys.npz", "--order", "3", "--npz", "red.npz", "--json", "r.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    red = np.load(tmp_path / "red.npz")
    assert red["A"].shape == (3, 3) and float(red["dt"]) == 0.01
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["hinf_error"] <= data["error_bound"]


def test_reduce_cdplayer_mat(tmp_path, shared_data):
    proc = run("reduce", shared_data / "slicot_cdplayer.mat", "--order", "12", "--json", "cd.json", "--npz",
               "cd.npz", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "cd.json").read_text())
    assert data["hsv"][0] == pytest.approx(1.1715e6, rel=1e-4)
    assert data["hinf_error"] <= data["error_bound"]
    assert "dt" not in np.load(tmp_path / "cd.npz")


@pytest.mark.parametrize(
    "files, args, code, fragments",
    [
        ({"s.toml": "[plant]\nTs = 0.1\nA = [1, -0.5]\nB = [1.0]\n[design]\ncolour = 2\n"}, ["design", "s.toml"], 2,
         ["s.toml", "[design] has unknown key 'colour'"]),
        ({"s.toml": "[plant\n"}, ["design", "s.toml"], 2, ["s.toml", "invalid TOML"]),
        ({"s.toml": "[plant]\nTs = 0.1\nA = [1, -0.5]\nB = [1.0]\n[design]\npoles = [{z = 0.2}]\n"
                    "youla_order = 2\nobjective = 'min_q'\n[[template]]\nfunction = 'Syp'\nupper_db = -60\n"},
         ["design", "s.toml"], 1, ["Youla program is infeasible", "binding template"]),
        ({"c.json": '{"R": [1, 0.5]}'}, ["reduce", "c.json", "--order", "1"], 2, ["c.json", "missing key 'S'"]),
        ({"c.json": "{nope"}, ["reduce", "c.json", "--order", "1"], 2, ["c.json", "invalid JSON"]),
        ({"x.txt": "1"}, ["reduce", "x.txt", "--order", "1"], 2, ["expected a controller .json"]),
        ({}, ["reduce", "none.npz", "--order", "1"], 2, ["none.npz", "file not found"]),
    ],
)
def test_bad_input_and_failures(tmp_path, files, args, code, fragments):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    assert_one_line_error(run(*args, cwd=tmp_path), code, *fragments)


def _closed_loop_stable(plant, R, S):
    """numpy.roots of A S + q⁻ᵈ B R (B with its q⁰ zero), all inside the unit circle."""
    A = np.array(plant["A"])
    qB = np.concatenate([np.zeros(plant["delay"]), plant["B"]])
    AS, BR = np.convolve(A, S), np.convolve(qB, R)
    P = np.zeros(max(AS.size, BR.size))
    P[: AS.size] += AS
    P[: BR.size] += BR
    return bool(np.all(np.abs(np.roots(np.trim_zeros(P, "b"))) < 1))


@pytest.mark.slow
def test_design_order_8_meets_every_load_of_the_flexible_transmission(tmp_path):
    proc = run("design", DATA / "flexible_transmission.toml", "--order", "8", "--json", "d.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "fixed order 8" in proc.stdout and "everything met" in proc.stdout
    data = json.loads((tmp_path / "d.json").read_text())
    assert data["nS"] == 8 and data["fixed_order"]["order"] == 8 and data["fixed_order"]["met"]
    assert data["fixed_order"]["objective_db"] > 0
    R, S = np.array(data["R"]), np.array(data["S"])
    for c in [{"plant": data["plant"], "margins": data["margins"], "templates": data["templates"]}, *data["checks"]]:
        assert _closed_loop_stable(c["plant"], R, S)
        assert c["margins"]["modulus"] >= 0.5 and c["margins"]["delay_s"] >= 0.04
        assert all(t["satisfied"] for t in c["templates"])


@pytest.mark.slow
def test_design_orders_prints_the_curve_and_writes_json_and_plot(tmp_path):
    proc = run("design", DATA / "design_example.toml", "--orders", "3..4", "--json", "c.json", "--plot", "c.png",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "order-versus-performance curve" in proc.stdout and "lowest order meeting everything" in proc.stdout
    data = json.loads((tmp_path / "c.json").read_text())
    assert [r["order"] for r in data["rows"]] == [3, 4]
    assert data["rows"][1]["objective_db"] >= data["rows"][0]["objective_db"] - 1e-9
    assert data["lowest_met"] == next(r["order"] for r in data["rows"] if r["met"])
    for r in data["rows"]:
        assert len(r["S"]) == r["order"] + 1 and set(r["plants"]) == {"design plant", "heavy load"}
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    # the LTI bound next to the curve: the ceiling above what the plants reach alone, above every order's objective
    bound = data["lti_bound"]
    assert bound["order"] == 64 and [p["name"] for p in bound["plants"]] == ["design plant", "heavy load"]
    assert bound["ceiling_db"] >= bound["margin_db"] >= max(r["objective_db"] for r in data["rows"]) - 1e-6
    assert "LTI bound: no controller of any order exceeds" in proc.stdout and "reaches alone" in proc.stdout


@pytest.mark.parametrize("args, fragment", [(["--orders", "3..4", "--bound-order", "7"], "even"),
                                            (["--orders", "3..4", "--bound-order", "258"], "--bound-order"),
                                            (["--order", "3", "--bound-order", "16"], "goes with --orders")])
def test_design_bound_order_is_checked(tmp_path, args, fragment):
    proc = run("design", DATA / "design_example.toml", *args, cwd=tmp_path)
    assert_one_line_error(proc, 2, fragment)


def _impossible_spec(tmp_path):
    text = (DATA / "design_example.toml").read_text()
    text += '\n[[template]]\nname = "impossible rejection"\nfunction = "Syp"\nupper_db = -40.0\nf_min_hz = 0.5\n' \
            'f_max_hz = 1.0\n'
    (tmp_path / "s.toml").write_text(text)
    return "s.toml"


def test_design_order_infeasible_names_the_binding_template(tmp_path):
    proc = run("design", _impossible_spec(tmp_path), "--order", "3", cwd=tmp_path)
    assert_one_line_error(proc, 1, "order 3", "binding: impossible rejection on design plant")


def test_design_orders_infeasible_prints_the_curve_then_fails(tmp_path):
    proc = run("design", _impossible_spec(tmp_path), "--orders", "3..4", "--json", "c.json", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert "no order in the range meets everything" in proc.stdout
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("greybox: error: ") and "no order in 3..4" in last and "impossible rejection" in last
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["lowest_met"] is None and all(not r["met"] for r in data["rows"])


@pytest.mark.parametrize("value", ["5..3", "4", "a..b", "0..2"])
def test_design_orders_must_be_a_range(tmp_path, value):
    proc = run("design", DATA / "design_example.toml", "--orders", value, cwd=tmp_path)
    assert_one_line_error(proc, 2, "--orders")
