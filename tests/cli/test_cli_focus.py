"""`greybox simulate` and `greybox case-study dvd` through the real console script."""

import json
import tomllib

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run
from conftest import DATA

from greybox.testing import to_toml

CONFIG = DATA / "dvd_pickup.toml"


def config(tmp_path, name="c.toml", **sections):
    """The shipped configuration with absolute file paths and some keys overridden: section={key: value}, a
    subsection by its dotted name (``**{"focus.startup": {...}}``)."""
    doc = tomllib.loads(CONFIG.read_text())
    doc["focus"]["actuator"] = str(DATA / "dvd_focus_actuator.toml")
    doc["focus"]["scurve"]["csv"] = str(DATA / "scurve_example.csv")
    doc["radial"]["actuator"] = str(DATA / "dvd_radial_actuator.toml")
    for section, values in sections.items():
        table = doc
        for part in section.split("."):
            table = table.setdefault(part, {})
        table.update(values)
    path = tmp_path / name
    path.write_text(to_toml(doc))
    return path


def test_simulate_startup_json_and_plot(tmp_path):
    proc = run("simulate", "startup", CONFIG, "--json", "s.json", "--plot", "s.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["locked"] is True and data["controller"] == "K_RS3"
    for key in ("lock_time_s", "residual_rms_um", "max_abs_error_um"):
        assert isinstance(data[key], float)
    assert data["max_abs_error_um"] < 0.2 and 0.02 < data["lock_time_s"] < 0.06
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    assert "LOCKED" in proc.stdout


def test_simulate_startup_without_disc_reports_no_lock(tmp_path):
    cfg = config(tmp_path, **{"focus.startup": {"disc_present": False, "controller": "standard"}})
    proc = run("simulate", "startup", cfg, "--json", "s.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["locked"] is False and data["lock_time_s"] is None and "no S-curve" in data["failure"]


def test_simulate_jump_with_the_standard_controller(tmp_path):
    cfg = config(tmp_path, **{"focus.jump": {"controller": "standard"}})
    proc = run("simulate", "jump", cfg, "--json", "j.json", "--plot", "j.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "j.json").read_text())
    assert data["relocked"] is True and 0 < data["jump_time_s"] < 0.01 and data["controller"] == "K_act"
    assert (tmp_path / "j.png").exists()


def test_simulate_psd_json_keys_and_a_controller_file(tmp_path):
    cfg = config(tmp_path, psd={"duration_s": 0.4, "segment_samples": 16384})
    proc = run("simulate", "psd", cfg, "--json", "p.json", "--plot", "p.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "p.json").read_text())
    names = [c["name"] for c in data["controllers"]]
    assert names == ["K_act", "K_RS3"]
    for c in data["controllers"]:
        assert {"name", "order", "margins", "rms_error_um", "harmonics"} <= set(c) and c["order"] == 3
        assert [h["f_hz"] for h in c["harmonics"]] == [15, 30, 45, 60, 33, 66, 99, 132]
        assert all(isinstance(h["psd_db"], float) for h in c["harmonics"])
    act, rs3 = data["controllers"]
    assert all(b["psd_db"] < a["psd_db"] for a, b in zip(act["harmonics"], rs3["harmonics"]))
    assert rs3["margins"]["modulus"] >= 0.5
    assert all(r["all_stable"] for r in data["robustness"]["controllers"])
    # the designed controller, saved and given back with --controller, reproduces its own numbers
    (tmp_path / "mine.json").write_text(json.dumps({"R": rs3["R"], "S": rs3["S"]}))
    proc = run("simulate", "psd", cfg, "--controller", "mine.json", "--json", "q.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    again = json.loads((tmp_path / "q.json").read_text())["controllers"][1]
    assert again["name"] == "mine"
    np.testing.assert_allclose([h["psd_db"] for h in again["harmonics"]], [h["psd_db"] for h in rs3["harmonics"]],
                               atol=1e-9)


@pytest.mark.parametrize("section, values, fragment", [
    ("focus.startup", {"ramp_rate_V_per_s": -1.0}, "[focus.startup] ramp_rate_V_per_s"),
    ("psd", {"f_rot": [15.0]}, "unknown key 'f_rot'"),
    ("focus.designed", {"band_hz": [200.0, 100.0]}, "[focus.designed] band_hz"),
    ("focus", {"actuator": "missing.toml"}, "missing.toml: file not found"),
    ("focus.scurve", {"parameters": {"gain": 1.0}}, "exactly one of csv"),
    ("sampling", {"fs_hz": -1.0}, "[sampling] fs_hz"),
    ("psd", {"duration_s": 0.2}, "fewer than one Welch segment"),
])
def test_bad_configuration_is_one_line_exit_2(tmp_path, section, values, fragment):
    cfg = config(tmp_path, **{section: values})
    proc = run("simulate", "startup", cfg, cwd=tmp_path)
    assert_one_line_error(proc, 2, fragment)


def test_the_old_focus_named_layout_is_refused_naming_the_new_sections(tmp_path):
    # the layout of the old data/dvd_focus.toml: unprefixed focus sections, [radial_*] and [track_*]
    old = tmp_path / "dvd_focus.toml"
    old.write_text('[loop]\nactuator = "a.toml"\nfs_hz = 88200.0\n[scurve]\ncsv = "s.csv"\n[startup]\n'
                   'duration_s = 0.08\n[radial_designed]\norder = 3\n[track_jump]\ntracks = 10\n')
    proc = run("simulate", "startup", old, cwd=tmp_path)
    assert_one_line_error(proc, 2, "dvd_focus.toml", "old dvd_focus.toml layout", "[loop] → [sampling] and [focus]",
                          "[scurve] → [focus.scurve]", "[startup] → [focus.startup]",
                          "[radial_designed] → [radial.designed]", "[track_jump] → [radial.jump]")


def test_bad_inputs_name_the_file(tmp_path):
    (tmp_path / "bad.toml").write_text("[loop\nactuator = 1")
    assert_one_line_error(run("simulate", "psd", "bad.toml", cwd=tmp_path), 2, "bad.toml", "invalid TOML")
    (tmp_path / "bad.csv").write_text("dz_um,e_F\n0,abc\n")
    cfg = config(tmp_path, **{"focus.scurve": {"csv": str(tmp_path / "bad.csv")}})
    assert_one_line_error(run("simulate", "startup", cfg, cwd=tmp_path), 2, "bad.csv")
    (tmp_path / "c.json").write_text(json.dumps({"R": [1.0], "S": [0.0, 1.0]}))
    assert_one_line_error(run("simulate", "startup", CONFIG, "--controller", "c.json", cwd=tmp_path), 2, "c.json", "s0")
    assert_one_line_error(run("simulate", "walk", CONFIG, cwd=tmp_path), 2, "invalid choice")


@pytest.mark.slow
def test_case_study_writes_figures_json_and_report(tmp_path):
    (tmp_path / "docs").mkdir()  # the folder of a --report file must exist (only --out-dir is created)
    proc = run("case-study", "dvd", CONFIG, "--out-dir", "out", "--report", "docs/report.md", cwd=tmp_path,
               timeout=900)  # about 70 s alone on 2 cores; CI shares the machine
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    for name in ("fig_3_4_startup.png", "fig_4_2_syp.png", "fig_sup.png", "fig_4_3_psd_15hz.png",
                 "fig_4_4_psd_33hz.png", "fig_jump.png", "case_study.json", "fig_radial_capture.png",
                 "fig_radial_jump.png", "fig_radial_psd.png"):
        assert (out / name).exists(), name
    data = json.loads((out / "case_study.json").read_text())  # its time (goal < 120 s) is benchmarks/bench_focus.py's
    assert data["elapsed_s"] > 0
    assert data["startup"]["locked"] and not data["startup_no_disc"]["locked"]
    assert not data["startup_fast_ramp"]["locked"] and data["startup_fast_ramp_linear_scurve"]["locked"]
    assert data["jump"]["relocked"]
    radial = data["radial"]
    assert radial["capture"]["locked"] and radial["jump"]["relocked"] and radial["jump"]["landed"] == 10
    for ff in (data["fair_fight"], radial["fair_fight"]):  # the matched refinement meets K_act_best's margins
        by = {c["name"]: c for c in ff["controllers"]}
        best, matched = by["K_act_best"], by["K_RS3_refined_matched"]
        assert ff["matched_to"]["feasible"]
        for scope in ("nominal", "worst"):
            for key in ("modulus", "gain_db", "phase_deg", "delay_s"):
                assert matched[scope][key] >= best[scope][key] * (1 - 1e-6), (scope, key)
        assert matched["worst_db"] <= best["worst_db"] + 1e-9  # K_act_best is in the class: never worse
        assert ff["grid_search"]["feasible"] > 0 and ff["grid_search"]["best_tau_db"] >= best["worst_db"] - 1e-9
        curve = ff["order_curve"]  # from the matched refinement at order 3, never worse, every row feasible
        assert curve[0]["order"] == 3 and curve[0]["tau_db"] == pytest.approx(matched["worst_db"], abs=1e-9)
        assert all(r["feasible"] for r in curve)
        assert all(b["tau_db"] <= a["tau_db"] + 1e-6 for a, b in zip(curve, curve[1:]))
    report = (tmp_path / "docs" / "report.md").read_text()
    # every target of the checklist met, except the run time's, which depends on the machine's load (its goal is
    # benchmarks/bench_focus.py's); it is there, ticked or not
    unticked = [line for line in report.splitlines() if line.startswith("- [ ]")]
    assert all("runs in under 2 minutes" in line for line in unticked), unticked
    assert report.count("- [x]") + len(unticked) == 12 and "runs in under 2 minutes" in report
    assert report.count("**Goal (≥ 1 dB below K_act_best") == 2
    assert "](../out/fig_4_2_syp.png)" in report


def test_a_controller_file_at_another_sampling_rate_is_refused(tmp_path):
    (tmp_path / "c.json").write_text(json.dumps({"R": [1.0, -0.5], "S": [1.0, -1.0], "Ts": 1e-3}))
    assert_one_line_error(run("simulate", "startup", CONFIG, "--controller", "c.json", cwd=tmp_path), 2, "c.json",
                          "Ts = 0.001")


def test_design_dvd_saves_controllers_that_simulate_reuses(tmp_path):
    proc = run("design-dvd", CONFIG, "--out-dir", "K", "--json", "d.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "K_RS3: nR = 3, nS = 3, modulus margin" in proc.stdout and "margin iteration" in proc.stdout
    data = json.loads((tmp_path / "d.json").read_text())
    assert set(data["controllers"]) == {"K_act", "K_capture", "K_RS3"}
    assert data["designed"]["margins"]["modulus"] >= 0.5
    for name, c in data["controllers"].items():
        saved = tomllib.loads((tmp_path / "K" / f"{name}.toml").read_text())["controller"]
        assert saved["R"] == c["R"] and saved["S"] == c["S"] and saved["Ts"] == c["Ts"]  # exact round trip
    # a startup with the saved K_RS3 is the startup with the designed one, sample for sample
    designed = run("simulate", "startup", CONFIG, "--json", "a.json", cwd=tmp_path)
    reused = run("simulate", "startup", CONFIG, "--controller", "K/K_RS3.toml", "--json", "b.json", cwd=tmp_path)
    assert designed.returncode == 0 and reused.returncode == 0, reused.stderr
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert b["controller"] == "K_RS3" and a["lock_time_s"] == b["lock_time_s"]
    assert a["residual_rms_um"] == b["residual_rms_um"] and a["max_abs_error_um"] == b["max_abs_error_um"]


def test_a_results_file_given_as_controller_says_so(tmp_path):
    (tmp_path / "psd.json").write_text(json.dumps({"procedure": "psd", "controllers": []}))
    proc = run("simulate", "psd", CONFIG, "--controller", "psd.json", cwd=tmp_path)
    assert_one_line_error(proc, 2, "psd.json: missing R: this is a results file, not a controller file")
    assert "design-dvd" in proc.stderr


def test_radial_track_capture_and_jump_json_and_plots(tmp_path):
    proc = run("simulate", "track-capture", CONFIG, "--json", "c.json", "--plot", "c.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["procedure"] == "track-capture" and data["controller"] == "K_RS3"
    assert data["locked"] is True and data["slipped_tracks"] == 0
    assert data["crossing_speed_um_per_s"] <= data["settings"]["max_crossing_speed_um_per_s"]
    assert data["max_abs_error_um"] < 0.022
    assert "push-pull TE" in proc.stdout and "locked at" in proc.stdout
    proc = run("simulate", "track-jump", config(tmp_path, **{"radial.jump": {"tracks": -25, "controller": "standard"}}),
               "--json", "j.json", "--plot", "j.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "j.json").read_text())
    assert data["relocked"] is True and data["landed"] == -25 and data["controller"] == "K_act"
    assert data["coast_samples"] > 0 and data["kick_V"] < 0
    for name in ("c.png", "j.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


def test_radial_psd_json_compares_k_act_and_k_rs3(tmp_path):
    proc = run("simulate", "radial-psd", config(tmp_path, psd={"duration_s": 0.6}), "--json", "p.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "p.json").read_text())
    names = [c["name"] for c in data["controllers"]]
    assert names == ["K_act", "K_RS3"] and data["tracking_tolerance_um"] == 0.022
    k_act, k_rs3 = data["controllers"]
    for c in (k_act, k_rs3):
        assert c["within_tracking_tolerance"] is True and len(c["harmonics"]) == 8
        for h in c["harmonics"]:  # the nonlinear TE PSD at each harmonic is the linear prediction (within 1 dB)
            if h["harmonic"] == 1:
                assert abs(h["psd_db"] - h["linear_prediction_db"]) < 1.0
    # K_RS3 rejects the eccentricity better at every fundamental, and is stable on every plant of the box
    for a, b in zip(k_act["harmonics"], k_rs3["harmonics"]):
        if a["harmonic"] == 1:
            assert b["psd_db"] < a["psd_db"] - 3.0
    assert all(r["all_stable"] for r in data["robustness"]["controllers"])
    assert "tracking error rms" in proc.stdout


def test_design_dvd_radial_saves_controllers_the_radial_procedures_reuse(tmp_path):
    proc = run("design-dvd", CONFIG, "--loop", "radial", "--out-dir", "R", "--json", "d.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "d.json").read_text())
    assert data["loop"] == "radial" and data["designed"]["margins"]["modulus"] >= 0.5
    designed = run("simulate", "track-jump", CONFIG, "--json", "a.json", cwd=tmp_path)
    reused = run("simulate", "track-jump", CONFIG, "--controller", "R/K_RS3.toml", "--json", "b.json", cwd=tmp_path)
    assert designed.returncode == 0 and reused.returncode == 0, reused.stderr
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["landed"] == b["landed"] == 10 and a["jump_time_s"] == b["jump_time_s"]
    assert a["residual_rms_um"] == b["residual_rms_um"]


@pytest.mark.parametrize("section, values, fragment", [
    ("radial.jump", {"tracks": 0}, "[radial.jump] tracks"),
    ("radial.jump", {"tracks": 2.5}, "[radial.jump] tracks"),
    ("radial.jump", {"tracks": 501}, "[radial.jump] tracks"),
    ("radial", {"on_track_modulation": 1.5}, "[radial] on_track_modulation"),
    ("radial", {"bogus": 1}, "bogus"),
    ("radial.capture", {"controller": "best"}, "[radial.capture] controller"),
])
def test_bad_radial_configuration_is_one_line_exit_2(tmp_path, section, values, fragment):
    proc = run("simulate", "track-jump", config(tmp_path, **{section: values}), cwd=tmp_path)
    assert_one_line_error(proc, 2, fragment)
