"""Issue #31's data-loss cases that the replay table cannot express: a disk that fills up at the second output
(RLIMIT_FSIZE), Ctrl-C as the first output appears, closed stdout/stderr pipes, SIGINT during start-up, and the
commit mechanism itself (greybox.outputs.commit_together)."""

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import DATA, as_at_a_terminal

from greybox.errors import ComputationError, InputError
from greybox.outputs import commit_together, make_folder, write_json, write_text

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="rlimits, signals and pipes as on Linux")

OLD = "old output\n"


def greybox() -> str:
    return str(Path(sys.executable).parent / "greybox")


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*.tmp"))


@pytest.fixture
def inputs(tmp_path):
    for name in ("design_example.toml", "dvd_pickup.toml", "dvd_focus_actuator.toml", "dvd_radial_actuator.toml",
                 "scurve_example.csv", "seed_plant.toml"):
        shutil.copy(DATA / name, tmp_path / name)
    return tmp_path


def run(argv, cwd, **kwargs):
    return subprocess.run([greybox(), *map(str, argv)], cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"}, **kwargs)


# -- the commit mechanism ----------------------------------------------------------------------------------------

def test_nothing_is_visible_before_the_commit_and_everything_after(tmp_path):
    with commit_together():
        write_json(tmp_path / "a.json", {"a": 1})
        write_text(tmp_path / "b.txt", "b")
        assert not (tmp_path / "a.json").exists() and not (tmp_path / "b.txt").exists()
        assert len(leftovers(tmp_path)) == 2  # staged beside their targets
    assert json.loads((tmp_path / "a.json").read_text()) == {"a": 1} and (tmp_path / "b.txt").read_text() == "b"
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("failure", [ComputationError("late"), KeyboardInterrupt()])
def test_a_failure_leaves_the_previous_state(tmp_path, failure):
    (tmp_path / "a.json").write_text(OLD)
    with pytest.raises(type(failure)), commit_together():
        make_folder(tmp_path / "new" / "deeper")
        write_json(tmp_path / "a.json", {"a": 1})
        write_text(tmp_path / "new" / "deeper" / "b.txt", "b")
        raise failure
    assert (tmp_path / "a.json").read_text() == OLD
    assert not (tmp_path / "new").exists() and leftovers(tmp_path) == []


def test_a_device_that_fails_at_the_commit_undoes_the_files(tmp_path):
    (tmp_path / "a.json").write_text(OLD)
    with pytest.raises(ComputationError, match="disk is full"), commit_together():
        write_json(tmp_path / "a.json", {"a": 1})
        write_text(tmp_path / "b.txt", "b")
        write_text("/dev/full", "c")
    assert (tmp_path / "a.json").read_text() == OLD and not (tmp_path / "b.txt").exists()
    assert leftovers(tmp_path) == []


def test_nested_contexts_commit_once_and_a_rewrite_replaces(tmp_path):
    with commit_together():
        with commit_together():
            write_text(tmp_path / "a.txt", "first")
        assert not (tmp_path / "a.txt").exists()  # the inner context joined the outer one
        write_text(tmp_path / "a.txt", "second")
    assert (tmp_path / "a.txt").read_text() == "second" and leftovers(tmp_path) == []


def test_a_folder_that_existed_is_kept_on_a_failure(tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep").write_text(OLD)
    with pytest.raises(InputError), commit_together():
        make_folder(tmp_path / "o")
        write_text(tmp_path / "o" / "x", "x")
        raise InputError("late")
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["keep"]


def test_a_failing_rename_removes_the_rest(tmp_path, monkeypatch):
    """The documented window: renames done before a failing one stay; the others are removed, not half-done."""
    real = os.replace
    calls = []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(ComputationError, match="disk is full"), commit_together():
        for name in "abc":
            write_text(tmp_path / name, name)
    assert (tmp_path / "a").read_text() == "a" and not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
    assert leftovers(tmp_path) == []


# -- the reproductions through the console script --------------------------------------------------------

def test_disk_full_at_the_png_leaves_no_json(inputs):
    """`greybox design design_example.toml --json d.json --plot d.png` with the disk full at the PNG: exit 1, no d.json
    (the JSON is about 6 kB, the PNG about 140 kB; RLIMIT_FSIZE 50 kB lets the first through only)."""
    limit = 50_000

    def small_disk():  # pragma: no cover - runs in the child
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = run(["design", "design_example.toml", "--json", "d.json", "--plot", "d.png"], inputs,
               preexec_fn=small_disk)
    assert proc.returncode == 1 and "disk is full" in proc.stderr and "d.png" in proc.stderr, proc.stderr
    assert not (inputs / "d.json").exists() and not (inputs / "d.png").exists() and leftovers(inputs) == []
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_design_dvd_json_to_dev_full_leaves_no_controllers(inputs):
    (inputs / "old").mkdir()
    (inputs / "old" / "K_RS3.toml").write_text(OLD)
    for folder in ("o", "old"):
        proc = run(["design-dvd", "dvd_pickup.toml", "--out-dir", folder, "--json", "/dev/full"], inputs)
        assert proc.returncode == 1 and "disk is full" in proc.stderr.splitlines()[-1], proc.stderr
    assert not (inputs / "o").exists()
    assert sorted(p.name for p in (inputs / "old").iterdir()) == ["K_RS3.toml"]
    assert (inputs / "old" / "K_RS3.toml").read_text() == OLD


@pytest.mark.slow
def test_simulate_plot_to_dev_full_leaves_no_json(inputs):
    proc = run(["simulate", "startup", "dvd_pickup.toml", "--json", "s.json", "--plot", "/dev/full"], inputs)
    assert proc.returncode == 1 and "disk is full" in proc.stderr, proc.stderr
    assert not (inputs / "s.json").exists() and leftovers(inputs) == []


@pytest.mark.parametrize("argv, outputs", [
    (["model", "seed_plant.toml", "--json", "m.json", "--plot", "m.png"], ("m.json", "m.png")),
    (["design", "design_example.toml", "--json", "d.json", "--plot", "d.png"], ("d.json", "d.png")),
    (["fit-scurve", "scurve_example.csv", "--json", "f.json", "--plot", "f.png"], ("f.json", "f.png")),
], ids=["model", "design", "fit-scurve"])
def test_ctrl_c_as_the_first_output_appears_leaves_none_or_all(inputs, argv, outputs):
    proc = subprocess.Popen([greybox(), *argv], cwd=inputs, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, preexec_fn=as_at_a_terminal, env={**os.environ, "MPLBACKEND": "Agg"})
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline:
        if any((inputs / name).exists() for name in outputs):
            proc.send_signal(signal.SIGINT)
            break
        time.sleep(0.0005)
    _, err = proc.communicate(timeout=60)
    present = {name for name in outputs if (inputs / name).exists()}
    assert present in (set(), set(outputs)), (present, err)
    assert proc.returncode in (0, 130) and "Traceback" not in err, err
    assert leftovers(inputs) == []


def closed_pipe() -> int:
    """The write end of a pipe whose reader has already gone: every write to it is EPIPE."""
    read, write = os.pipe()
    os.close(read)
    return write


def run_into_closed_pipe(argv, cwd, *, stderr_too: bool = True):
    fd = closed_pipe()
    try:
        proc = subprocess.run([greybox(), *map(str, argv)], cwd=cwd, stdout=fd,
                              stderr=fd if stderr_too else subprocess.PIPE, timeout=300,
                              env={**os.environ, "MPLBACKEND": "Agg"})
    finally:
        os.close(fd)
    return proc


def test_a_closed_pipe_keeps_a_batch_and_its_summary(inputs):
    """fit-scurve's batch progress goes to stderr: into a closed pipe the batch still writes every file, exit 0."""
    shutil.copy(inputs / "scurve_example.csv", inputs / "second.csv")
    proc = run_into_closed_pipe(["fit-scurve", "scurve_example.csv", "second.csv", "--out-dir", "o"], inputs)
    assert proc.returncode == 0
    assert sorted(p.name for p in (inputs / "o").iterdir()) == ["scurve_example.json", "second.json", "summary.csv"]


def test_a_closed_pipe_keeps_the_outputs(inputs):
    proc = run_into_closed_pipe(["design", "design_example.toml", "--json", "d.json", "--plot", "d.png"], inputs)
    assert proc.returncode == 0
    assert json.loads((inputs / "d.json").read_text())["R"] and (inputs / "d.png").stat().st_size > 1000


def test_a_closed_stderr_keeps_the_exit_code_truthful(inputs):
    """The one error line cannot be printed: the exit code still says bad input (not 0)."""
    proc = run_into_closed_pipe(["model", "missing.toml", "--json", "m.json"], inputs)
    assert proc.returncode == 2 and not (inputs / "m.json").exists()


def test_help_into_a_closed_pipe(inputs):
    proc = run_into_closed_pipe(["design", "--help"], inputs, stderr_too=False)
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr


def test_help_into_head():
    proc = subprocess.run(f"'{greybox()}' --help | head -n 1", shell=True, capture_output=True, text=True, timeout=60)
    assert proc.stdout.startswith("usage: greybox") and proc.stderr == "", proc.stderr


@pytest.mark.slow
def test_design_dvd_into_head_keeps_the_controllers(inputs):
    """The issue's reproduction: `design-dvd dvd_pickup.toml --out-dir o --json d.json 2>&1 | head -c 1`."""
    script = f"'{greybox()}' design-dvd dvd_pickup.toml --out-dir o --json d.json 2>&1 | head -c 1; exit ${{PIPESTATUS[0]}}"
    proc = subprocess.run(["bash", "-c", script], cwd=inputs, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout
    assert sorted(p.name for p in (inputs / "o").iterdir()) == ["K_RS3.toml", "K_act.toml", "K_capture.toml"]
    assert json.loads((inputs / "d.json").read_text())["controllers"]["K_RS3"]


# -- Ctrl-C anywhere in main -------------------------------------------------------------------------------------

def test_keyboard_interrupt_before_run_handles_it_is_exit_130(monkeypatch, capsys):
    """A KeyboardInterrupt in main outside the command (here in the numpy set-up of run()) is one line and 130."""
    import numpy as np

    from greybox.cli import main

    def interrupted(**kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "seterr", interrupted)
    try:
        code = main(["model", str(DATA / "seed_plant.toml")])
    except KeyboardInterrupt:  # escaped main: a traceback and exit -2 from the console script
        pytest.fail("KeyboardInterrupt escaped greybox.cli.main")
    assert code == 130
    assert capsys.readouterr().err == "greybox: interrupted\n"


def test_main_restores_the_streams(capsys):
    from greybox.cli import main

    saved = sys.stdout, sys.stderr
    assert main(["model", str(DATA / "seed_plant.toml")]) == 0
    assert (sys.stdout, sys.stderr) == saved and "Γ" in capsys.readouterr().out


def test_sigint_during_start_up_is_exit_130(tmp_path):
    """SIGINT at 20 ms steps through start-up (imports included): 'greybox: interrupted' and 130, or a finished run.
    The sweep starts once a bare interpreter would have started (Python's own site import is no code of ours)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare = 1.5 * (time.perf_counter() - t0)
    outcomes = []
    for k in range(25):
        proc = subprocess.Popen([greybox(), "model", str(DATA / "seed_plant.toml"), "--json", "m.json"], cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                preexec_fn=as_at_a_terminal)
        time.sleep(bare + 0.02 * k)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        outcomes.append((proc.returncode, err))
        (tmp_path / "m.json").unlink(missing_ok=True)
    for code, err in outcomes:
        assert "Traceback" not in err and (code == 0 or (code == 130 and err == "greybox: interrupted\n")), (code, err)
