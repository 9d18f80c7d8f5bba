"""Ctrl-C and special output targets through the real console script."""

import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, as_at_a_terminal

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="signals and FIFOs as on Linux")


def greybox() -> str:
    return str(Path(sys.executable).parent / "greybox")


@pytest.fixture(scope="module")
def slow_scurve(tmp_path_factory):
    """An S-curve of 200 000 points: with the exact Hessian (the per-point evaluation; Gauss–Newton on Hermite knots
    fits it in about a second) IPOPT takes well over ten seconds."""
    from greybox.dvd.optics import SCurveModel

    folder = tmp_path_factory.mktemp("slow")
    dz = np.linspace(-30e-6, 30e-6, 200_000)
    e = SCurveModel("gaussian").evaluate(dz) + 0.01 * np.random.default_rng(0).standard_normal(dz.size)
    path = folder / "big.csv"
    path.write_text("dz_um,e_F\n" + "\n".join(f"{a * 1e6:.6f},{b:.6f}" for a, b in zip(dz, e)))
    return path


def interrupt_after(argv, cwd, delay_s: float):
    proc = subprocess.Popen([greybox(), *map(str, argv)], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=as_at_a_terminal)
    time.sleep(delay_s)
    assert proc.poll() is None, "finished before the interrupt: make the case slower"
    proc.send_signal(signal.SIGINT)
    t0 = time.perf_counter()
    out, err = proc.communicate(timeout=30)
    return proc.returncode, err, time.perf_counter() - t0


@pytest.mark.slow
def test_ctrl_c_stops_an_ipopt_fit(slow_scurve, tmp_path):
    code, err, waited = interrupt_after(["fit-scurve", slow_scurve, "--candidates", "7", "--hessian", "exact", "--json",
                                         "o.json"], tmp_path, 4.0)
    assert code == 130 and err.strip().splitlines()[-1] == "greybox: interrupted", err
    assert waited < 5.0  # one IPOPT iteration (of the free-set selection on 4000 points) at most
    assert not (tmp_path / "o.json").exists()


@pytest.mark.slow
def test_ctrl_c_stops_a_simulation(tmp_path):
    code, err, waited = interrupt_after(["simulate", "psd", DATA / "dvd_pickup.toml", "--json", "o.json"], tmp_path, 3.0)
    assert code == 130 and "interrupted" in err, err
    assert waited < 3.0  # between Youla solves, or between simulation chunks
    assert not (tmp_path / "o.json").exists()


def test_fifo_target_is_written_not_replaced(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    received = {}

    def read():
        with open(fifo) as fh:
            received["text"] = fh.read()

    reader = threading.Thread(target=read)
    reader.start()
    proc = subprocess.run([greybox(), "model", DATA / "seed_plant.toml", "--json", fifo], capture_output=True,
                          text=True, timeout=60)
    reader.join(timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert json.loads(received["text"])["gamma"]


def test_device_targets_stay_devices(tmp_path):
    proc = subprocess.run([greybox(), "model", DATA / "seed_plant.toml", "--json", "/dev/null", "--plot", "/dev/null"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and stat.S_ISCHR(os.stat("/dev/null").st_mode), proc.stderr
    proc = subprocess.run([greybox(), "model", DATA / "seed_plant.toml", "--plot", "/dev/full"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1 and "disk is full" in proc.stderr and stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_write_errors_are_classified(tmp_path):
    """A full disk is a computation failure (exit 1); a permission problem is the user's (exit 2)."""
    import errno

    from greybox.errors import ComputationError, InputError
    from greybox.outputs import _os_error

    assert isinstance(_os_error("x", OSError(errno.ENOSPC, "No space left")), ComputationError)
    assert isinstance(_os_error("x", OSError(errno.EACCES, "Permission denied")), InputError)
    assert isinstance(_os_error("x", OSError(errno.EROFS, "Read-only file system")), InputError)


@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_a_compile_dies_with_greybox(tmp_path, how):
    """Kill greybox (SIGKILL, or Ctrl-C) while the C compiler runs: no compiler process survives it."""
    script = (
        "import tomllib\n"
        "from pathlib import Path\n"
        "from greybox.modelfile import model_from_dict\n"
        "from greybox.fitting.paa import ClosedLoopIdentifier\n"
        f"doc = tomllib.loads(Path({str(DATA / 'seed_plant.toml')!r}).read_text())\n"
        "doc['model']['delay'] = 900\n"
        "ClosedLoopIdentifier(model_from_dict(doc), [0.8659, -1.2763, 0.5204], [1, -0.6283, -0.3717])\n"
    )
    cache = tmp_path / "cache"
    proc = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "GREYBOX_CACHE_DIR": str(cache)})

    def compilers() -> list[str]:
        out = subprocess.run(["ps", "-ww", "-eo", "pid,args"], capture_output=True, text=True).stdout
        return [line for line in out.splitlines() if str(cache) in line and "python" not in line]

    for _ in range(1200):  # wait for the compile to start (building the graph comes first)
        if compilers():
            break
        time.sleep(0.05)
    assert compilers(), "the compile did not start"
    proc.send_signal(how)
    proc.wait(timeout=30)
    deadline = time.time() + 10
    while compilers() and time.time() < deadline:
        time.sleep(0.1)
    assert not compilers(), compilers()


def test_an_ignored_sigint_stays_ignored():
    """A process started with SIGINT ignored (a shell's background job, nohup) stays immune, as Python leaves it: the
    interrupt contexts install no handler of their own; with SIGINT at its default they do."""
    from greybox.cli.common import batch_interrupt
    from greybox.interrupt import catches_sigint, deferred_interrupt

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert not catches_sigint()
        for context in (deferred_interrupt(), batch_interrupt()):
            with context:
                assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        signal.signal(signal.SIGINT, signal.default_int_handler)
        assert catches_sigint()
        for context in (deferred_interrupt(), batch_interrupt()):
            with context:
                assert signal.getsignal(signal.SIGINT) not in (signal.SIG_IGN, signal.default_int_handler)
            assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_an_error_a_library_raised_for_a_ctrl_c_is_reported_as_the_interruption():
    """CasADi's argument conversion turns a KeyboardInterrupt into 'Wrong number or type of arguments' (seen once in
    CI at a Ctrl-C during `simulate psd`); a SIGINT seen through the wake-up pipe makes that error exit 130."""
    import subprocess
    import sys

    code = (
        "import os, signal, time\n"
        "from greybox.cli.common import run\n"
        "from greybox.cli.wakeup import watch_sigint\n"
        "watch_sigint()\n"
        "def command():\n"
        "    try:\n"
        "        os.kill(os.getpid(), signal.SIGINT); time.sleep(0.2)\n"
        "    except KeyboardInterrupt:\n"
        "        pass\n"
        "    raise TypeError('Wrong number or type of arguments')\n"
        "def plain():\n"
        "    raise TypeError('a bug')\n"
        "print(run(plain, False), flush=True)\n"
        "print(run(command, False))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          preexec_fn=as_at_a_terminal)
    assert proc.stdout.split() == ["1", "130"], (proc.stdout, proc.stderr)
    assert proc.stderr.splitlines() == ["greybox: error: internal error: a bug", "greybox: interrupted"], proc.stderr


def test_command_interrupt_is_deferred_out_of_the_import_machinery():
    """The console script's Ctrl-C handler raises KeyboardInterrupt as Python's does, except inside importlib's frames
    (an import lock's weakref callback only prints a KeyboardInterrupt as 'Exception ignored' and the command ran
    on): there it re-arms a 5 ms SIGALRM and raises once the interrupted frame is outside the import."""
    import sys

    from greybox import _startup

    namespace = {"sys": sys}
    exec(compile("def frame():\n    return sys._getframe()\n", "<frozen importlib._bootstrap>", "exec"), namespace)
    inside, outside = namespace["frame"](), sys._getframe()
    previous = signal.getsignal(signal.SIGALRM)
    try:
        assert _startup.command_interrupt(signal.SIGINT, inside) is None  # deferred, not raised
        assert _startup._pending[0] and signal.getitimer(signal.ITIMER_REAL)[0] > 0
        signal.setitimer(signal.ITIMER_REAL, 0)
        assert _startup._retry(signal.SIGALRM, inside) is None and _startup._pending[0]  # still inside: again
        signal.setitimer(signal.ITIMER_REAL, 0)
        with pytest.raises(KeyboardInterrupt):
            _startup._retry(signal.SIGALRM, outside)
        assert not _startup._pending[0]
        with pytest.raises(KeyboardInterrupt):
            _startup.command_interrupt(signal.SIGINT, outside)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        _startup._pending[0] = False
