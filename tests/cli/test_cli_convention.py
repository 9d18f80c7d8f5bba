"""One CLI convention for every subcommand (docs/cli.md): every default in --help, renamed options refused with the
new name, every output path checked before any work, and a batch interrupted by Ctrl-C leaving complete files and a
summary that says so."""

import argparse
import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_one_line_error, greybox_script, run
from conftest import DATA, as_at_a_terminal

from greybox.cli import build_parser
from greybox.cli.common import DefaultsFormatter


def subparsers():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


def test_every_subcommand_is_walked():
    assert set(subparsers()) == {"model", "fit-scurve", "scurve-reference", "identify", "design", "reduce", "codegen",
                                 "simulate", "design-dvd", "case-study"}


@pytest.mark.parametrize("name", sorted(subparsers()))
def test_every_subcommand_has_debug(name):
    assert "--debug" in subparsers()[name].format_help()


@pytest.mark.parametrize("name", sorted(subparsers()))
def test_help_shows_every_default(name):
    """An option with a default (not a flag, not 'not given') says it in --help, with its value."""
    parser = subparsers()[name]
    formatter = DefaultsFormatter(parser.prog)
    missing = []
    for action in parser._actions:
        if not action.option_strings or action.help == argparse.SUPPRESS or action.nargs == 0:
            continue
        if action.default in (None, argparse.SUPPRESS):
            continue
        text = " ".join(formatter._expand_help(action).split())
        shown = {str(action.default)}
        if isinstance(action.default, float):
            shown |= {f"{action.default:g}", f"{action.default:g}".replace("e-0", "e-")}
        if "default" not in text or not any(v in text for v in shown):
            missing.append(f"{action.option_strings[0]} (default {action.default!r}): {text!r}")
    assert not missing, missing


def test_help_of_the_issue_options_show_their_defaults():
    text = " ".join(subparsers()["identify"].format_help().split())
    for option, value in (("--lambda1", "0.95"), ("--lambda0", "0.99"), ("--f0", "1000.0"), ("--passes", "1")):
        segment = text[text.index(f" {option} ", text.index("options:")):][:200]  # its line in the options list
        assert f"(default {value})" in segment, segment


@pytest.mark.parametrize("argv, old, new", [
    (["codegen", "k.toml", "--numeric", "q15", "--output", "gen"], "--output", "--out-dir"),
    (["codegen", "k.toml", "--numeric", "q15", "--out-dir", "gen", "--report", "q.json"], "--report", "--json"),
    (["reduce", "x.npz", "--order", "3", "--output", "r.npz"], "--output", "--npz"),
    (["design-dvd", "cfg.toml", "--save-controllers", "K"], "--save-controllers", "--out-dir"),
    (["fit-scurve", "s.csv", "--starts", "2"], "--starts", "--candidates"),
])
def test_renamed_option_is_refused_naming_the_new_one(argv, old, new, tmp_path):
    proc = run(*argv, cwd=tmp_path)
    assert_one_line_error(proc, 2, f"{old} was renamed {new}")
    assert old not in subparsers()[argv[0]].format_help()  # hidden from --help


def _state_space(path):
    rng = np.random.default_rng(0)
    np.savez(path, A=np.diag(rng.uniform(-0.9, 0.9, 6)), B=rng.standard_normal((6, 1)),
             C=rng.standard_normal((1, 6)), D=np.zeros((1, 1)), dt=1.0)
    return path


CONTROLLER = DATA / "seed_controller.toml"
IDENTIFY = ["identify", DATA / "seed_plant.toml", DATA / "seed_record.csv", "--controller", CONTROLLER]
MISSING = [  # (argv, the option, the path): an output in a folder that does not exist
    (["model", DATA / "seed_plant.toml", "--json", "nosuch/m.json"], "--json", "nosuch/m.json"),
    (["model", DATA / "seed_plant.toml", "--plot", "nosuch/m.png"], "--plot", "nosuch/m.png"),
    (["fit-scurve", DATA / "scurve_example.csv", "--json", "nosuch/f.json"], "--json", "nosuch/f.json"),
    (["fit-scurve", DATA / "scurve_example.csv", "--sensitivity-plot", "nosuch/s.png"], "--sensitivity-plot",
     "nosuch/s.png"),
    (["scurve-reference", DATA / "wave_reference.toml", "--out", "nosuch/c.csv"], "--out", "nosuch/c.csv"),
    (["scurve-reference", DATA / "wave_reference.toml", "--out", "c.csv", "--json", "nosuch/c.json"], "--json",
     "nosuch/c.json"),
    ([*IDENTIFY, "--json", "nosuch/i.json"], "--json", "nosuch/i.json"),
    ([*IDENTIFY, "--algorithm", "oe", "--plot", "nosuch/i.png"], "--plot", "nosuch/i.png"),
    (["design", DATA / "design_example.toml", "--plot", "nosuch/d.png"], "--plot", "nosuch/d.png"),
    (["reduce", "sys.npz", "--order", "3", "--npz", "nosuch/r.npz"], "--npz", "nosuch/r.npz"),
    (["codegen", CONTROLLER, "--numeric", "q15", "--out-dir", "gen", "--json", "nosuch/q.json"], "--json",
     "nosuch/q.json"),
    (["simulate", "psd", DATA / "dvd_pickup.toml", "--json", "nosuch/p.json"], "--json", "nosuch/p.json"),
    (["simulate", "track-jump", DATA / "dvd_pickup.toml", "--plot", "nosuch/j.png"], "--plot", "nosuch/j.png"),
    (["design-dvd", DATA / "dvd_pickup.toml", "--json", "nosuch/d.json"], "--json", "nosuch/d.json"),
    (["case-study", "dvd", DATA / "dvd_pickup.toml", "--report", "nosuch/r.md"], "--report", "nosuch/r.md"),
    (["case-study", "dvd", DATA / "dvd_pickup.toml", "--json", "nosuch/c.json"], "--json", "nosuch/c.json"),
]


@pytest.mark.parametrize("argv, option, path", MISSING, ids=[" ".join(map(str, c[0][:2])) + " " + c[1]
                                                             for c in MISSING])
def test_output_in_a_missing_folder_is_refused_before_any_work(argv, option, path, tmp_path):
    """Each of these runs for seconds to minutes; refused at once (the bound is generous: it includes the import)."""
    _state_space(tmp_path / "sys.npz")
    t0 = time.perf_counter()
    proc = run(*argv, cwd=tmp_path)
    elapsed = time.perf_counter() - t0
    assert_one_line_error(proc, 2, f"{option} {path}", "does not exist")
    assert elapsed < 5.0, elapsed
    assert proc.stdout == ""  # nothing was computed, nothing printed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sys.npz"]  # and no folder created (gen/ of codegen)


@pytest.mark.parametrize("argv", [
    ["fit-scurve", "a.csv", "b.csv", "--out-dir", "file.txt/fits"],
    ["fit-scurve", "a.csv", "b.csv", "--out-dir", "file.txt"],
    [*IDENTIFY[:2], "a.csv", "b.csv", "--controller", CONTROLLER, "--out-dir", "file.txt"],
    ["codegen", CONTROLLER, "--numeric", "q15", "--out-dir", "file.txt"],
    ["design-dvd", DATA / "dvd_pickup.toml", "--out-dir", "file.txt/K"],
    ["case-study", "dvd", DATA / "dvd_pickup.toml", "--out-dir", "file.txt"],
])
def test_an_out_dir_that_cannot_be_created_is_refused_before_any_work(argv, tmp_path):
    (tmp_path / "file.txt").write_text("not a folder\n")
    for name in ("a.csv", "b.csv"):
        shutil.copy(DATA / "scurve_example.csv", tmp_path / name)
    t0 = time.perf_counter()
    proc = run(*argv, cwd=tmp_path)
    assert_one_line_error(proc, 2, "--out-dir file.txt", "not a folder")
    assert time.perf_counter() - t0 < 5.0
    assert (tmp_path / "file.txt").read_text() == "not a folder\n"


def test_out_dir_is_created_with_its_parents_and_a_file_through_a_symlink_is_checked_at_its_target(tmp_path):
    (tmp_path / "link.json").symlink_to(tmp_path / "gone" / "x.json")
    proc = run("model", DATA / "seed_plant.toml", "--json", "link.json", cwd=tmp_path)
    assert_one_line_error(proc, 2, "--json link.json", f"folder {tmp_path / 'gone'} does not exist")
    proc = run("codegen", CONTROLLER, "--numeric", "double", "--out-dir", "a/b/c", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a" / "b" / "c" / "rs_controller.c").is_file()


@pytest.mark.skipif(sys.platform != "linux", reason="signals as on Linux")
@pytest.mark.parametrize("kind", ["fit-scurve", "identify"])
def test_ctrl_c_in_a_batch_leaves_complete_files_and_an_interrupted_summary(kind, tmp_path):
    """A real SIGINT once the first per-file JSON exists: exit 130, every JSON there parses, summary.csv lists every
    input, the ones without a JSON as "interrupted", and stdout says how many ran."""
    n = 40
    source = DATA / ("scurve_example.csv" if kind == "fit-scurve" else "seed_record.csv")
    for i in range(n):
        shutil.copy(source, tmp_path / f"r{i:02d}.csv")
    argv = (["fit-scurve", "r*.csv"] if kind == "fit-scurve" else
            ["identify", DATA / "seed_plant.toml", "r*.csv", "--controller", CONTROLLER, "--passes", "30"])
    proc = subprocess.Popen([greybox_script(), *map(str, argv), "--out-dir", "out"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=as_at_a_terminal)
    deadline = time.monotonic() + 120
    while not (tmp_path / "out").is_dir() or not list((tmp_path / "out").glob("r*.json")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no file written in 120 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (out, err)
    assert err.strip().splitlines()[-1] == "greybox: interrupted", err
    with open(tmp_path / "out" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    key = "file" if kind == "fit-scurve" else "data"
    assert sorted(Path(r[key]).name for r in rows) == [f"r{i:02d}.csv" for i in range(n)]
    ran = [r for r in rows if r["status"] != "interrupted"]
    written = sorted(p.name for p in (tmp_path / "out").iterdir() if p.name != "summary.csv")
    assert written == sorted(Path(r[key]).stem + ".json" for r in ran)  # no partial, no temporary file
    assert 1 <= len(ran) < n
    for name in written:
        json.loads((tmp_path / "out" / name).read_text())
    assert f"interrupted: {len(ran)} of {n}" in out, out


def test_a_name_value_list_ends_where_the_values_do():
    """`--fix gap_mm=20 DATA.csv` leaves DATA.csv to the positional argument (was 'the following arguments are
    required: DATA.csv'); values stay negative-safe and a bare --fix is still refused."""
    from greybox.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["fit-scurve", "--fix", "gap_mm=20", "beam_quality=1.2", "s.csv", "t.csv"])
    assert args.fix == ["gap_mm=20", "beam_quality=1.2"] and args.inputs == ["s.csv", "t.csv"]
    args = parser.parse_args(["identify", "m.toml", "--theta0", "theta1=0.3", "theta4=-0.5", "r.csv",
                              "--controller", "k.toml"])
    assert args.theta0 == ["theta1=0.3", "theta4=-0.5"] and args.data == ["r.csv"]
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["fit-scurve", "s.csv", "--fix"])
    assert exc.value.code == 2


@pytest.mark.parametrize("argv", [
    ["model", DATA / "seed_plant.toml"],
    ["design", DATA / "design_example.toml"],
    ["fit-scurve", DATA / "scurve_example.csv"],
    ["identify", DATA / "seed_plant.toml", DATA / "seed_record.csv", "--controller", DATA / "seed_controller.toml"],
], ids=lambda a: a[0])
def test_json_to_stdout_is_the_json_alone(argv, tmp_path):
    """--json -: stdout is the JSON document only (for | jq), the text report goes to stderr."""
    proc = run(*argv, "--json", "-", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert isinstance(json.loads(proc.stdout), dict)
    assert proc.stderr.strip(), "the text report moved to stderr"


def test_two_outputs_to_stdout_are_refused(tmp_path):
    assert_one_line_error(run("design", DATA / "design_example.toml", "--json", "-", "--plot", "-", cwd=tmp_path), 2,
                          "--json and --plot are both '-'")


def test_an_unknown_option_is_reported_by_its_subcommand_with_the_closest_one(tmp_path):
    proc = run("design", DATA / "design_example.toml", "--jsn", "d.json", cwd=tmp_path)
    assert_one_line_error(proc, 2, "greybox design: error: unrecognized arguments: --jsn d.json",
                          "did you mean --json?", "greybox design --help")
    assert_one_line_error(run("design", DATA / "design_example.toml", "extra", cwd=tmp_path), 2,
                          "unrecognized arguments: extra (see 'greybox design --help')")
