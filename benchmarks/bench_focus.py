"""DVD focus loop: samples per second of the compiled loop step (mapaccum over chunks, native code) against the same
step called once per sample from Python and against CasADi's virtual machine, measured in the same run.

The work: one second of the locked focus loop at fs = 88.2 kHz (88 200 samples) with K_act, the worst-case disc at
33 Hz, FE noise and the Gaussian S-curve evaluated every sample (the PSD run of the case study): from its cubic Hermite
table (the default), and with the exact model (60-node quadrature).
Ours: ``FocusLoop.simulate`` (chunks of 4096 samples, compiled). Baselines: ``run_python_loop`` (the step called per
sample; on the first 10 000 samples, it is linear in N) and the uncompiled mapaccum in CasADi's VM.
Also: the radial loop (push-pull TE, its sequencer, the eccentric disc at 33 Hz, K_act) on the same work against its
step per sample from Python (goal ≥ 20× real time, like focus), and the wall time of a full
``greybox case-study dvd`` (goal: under 2 minutes).

Run: python benchmarks/bench_focus.py [--repeat N]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import median_time

from greybox.dvd import focus_loop as fl
from greybox.dvd import loop_engine
from greybox.dvd.actuator import load_actuator
from greybox.dvd.controllers import standard_controller
from greybox.dvd.disc import Disc
from greybox.dvd.optics import SCurveModel
from greybox.dvd.radial_loop import RadialLoop

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--no-case-study", action="store_true")
    args = parser.parse_args()
    print(__doc__.split("\n\n")[0])
    loop = fl.FocusLoop(load_actuator(ROOT / "data" / "dvd_focus_actuator.toml"), SCurveModel("gaussian"))
    A, B, d = loop.design_plant()
    kact = standard_controller(A, B, d, loop.Ts).controller
    disc = Disc(f_rot_hz=33.0)
    n = 88200
    t = np.arange(n) * loop.Ts
    zd = disc.vertical_deviation(t) * loop_engine.smooth_start(t, 0.05)
    noise = disc.noise(n)
    loop.simulate(zd[:100], main=kact, disc=disc)  # compile (or load from the cache) outside the timing
    ours, run = median_time(lambda: loop.simulate(zd, main=kact, disc=disc, noise=noise), args.repeat)

    m = 10000
    py, ref = median_time(lambda: loop.simulate(zd[:m], main=kact, disc=disc, noise=noise[:m], python_loop=True), 1)
    assert np.allclose(ref.e, run.e[:m], rtol=1e-10, atol=1e-12)
    py_full = py * n / m

    exact_loop = loop.exact()
    exact_loop.simulate(zd[:100], main=kact, disc=disc)
    exact_time, exact_run = median_time(lambda: exact_loop.simulate(zd, main=kact, disc=disc, noise=noise), args.repeat)
    ptp = float(np.ptp(loop.scurve.evaluate(np.linspace(-20e-6, 20e-6, 2001))))
    table_error = float(np.max(np.abs(exact_run.e - run.e)) / ptp)

    key = (loop.step_kind, loop.matrices()[0].shape[0], loop.delay, max(kact.R.size, kact.S.size, 2), 1)
    compiled_runner = fl._chunk_runner(key[0], *key[1:])
    vm = loop_engine.chunk_function(fl._step(*key), "focus_vm")
    fl._chunk_runner.cache_clear()
    original = fl._chunk_runner
    fl._chunk_runner = lambda *a: vm  # noqa: E731
    try:
        vm_time, vm_run = median_time(lambda: loop.simulate(zd, main=kact, disc=disc, noise=noise), 1)
    finally:
        fl._chunk_runner = original
    assert np.allclose(vm_run.e, run.e, rtol=1e-10, atol=1e-12)
    del compiled_runner

    print(f"\n{'work':<44}{'median s':>10}{'Msamples/s':>12}{'ratio':>8}")
    print(f"{'compiled mapaccum, 88 200 samples (ours)':<44}{ours:>10.3f}{n / ours / 1e6:>12.3f}{1.0:>8.1f}")
    print(f"{'  the same with the exact S-curve model':<44}{exact_time:>10.3f}{n / exact_time / 1e6:>12.3f}"
          f"{exact_time / ours:>8.1f}")
    print(f"{'same step per sample from Python (scaled)':<44}{py_full:>10.3f}{n / py_full / 1e6:>12.3f}"
          f"{py_full / ours:>8.1f}")
    print(f"{'uncompiled mapaccum (CasADi VM)':<44}{vm_time:>10.3f}{n / vm_time / 1e6:>12.3f}{vm_time / ours:>8.1f}")
    print(f"real time: one second of loop in {ours:.3f} s with the Hermite table ({1 / ours:.1f}× faster than real time; "
          f"goal ≥ 20×, issue 15), {exact_time:.3f} s with the exact model ({1 / exact_time:.1f}×); the table's e_F "
          f"differs from the exact run's by {table_error:.2g} of the curve's peak-to-peak")
    missed = [] if 1 / ours >= 20 else [f"focus loop {1 / ours:.1f}× real time (goal ≥ 20×)"]

    radial = RadialLoop(load_actuator(ROOT / "data" / "dvd_radial_actuator.toml"))
    Ar, Br, dr = radial.design_plant()
    kact_r = standard_controller(Ar, Br, dr, radial.Ts).controller
    xt = disc.radial_deviation(t) * loop_engine.smooth_start(t, 0.05)
    te_noise = radial.detector.noise(n)
    radial.simulate(xt[:100], main=kact_r)  # compile (or load) outside the timing
    r_ours, r_run = median_time(lambda: radial.simulate(xt, main=kact_r, noise=te_noise), args.repeat)
    r_py, r_ref = median_time(lambda: radial.simulate(xt[:m], main=kact_r, noise=te_noise[:m], python_loop=True), 1)
    assert np.allclose(r_ref.e, r_run.e[:m], rtol=1e-10, atol=1e-12)
    print(f"radial loop: one second in {r_ours:.3f} s ({1 / r_ours:.1f}× real time; goal ≥ 20×), the step per "
          f"sample from Python {r_py * n / m:.2f} s ({r_py * n / m / r_ours:.0f}× slower)")
    if 1 / r_ours < 20:
        missed.append(f"radial loop {1 / r_ours:.1f}× real time (goal ≥ 20×)")

    if not args.no_case_study:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            script = Path(sys.executable).parent / "greybox"
            subprocess.run([str(script), "case-study", "dvd", str(ROOT / "data" / "dvd_pickup.toml"), "--out-dir", tmp],
                           check=True, capture_output=True)
            elapsed = time.perf_counter() - t0
            print(f"full case study (greybox case-study dvd): {elapsed:.1f} s (goal < 120 s)")
            if elapsed >= 120:
                missed.append(f"case study {elapsed:.0f} s (goal < 120 s)")
    for line in missed:
        print(f"MISSED: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
