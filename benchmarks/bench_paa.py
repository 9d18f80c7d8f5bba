"""RLS-2 on the seed's §2.5 plant: samples per second of the compiled CasADi recursion against the numpy per-sample
loop, measured in the same run, and memory with and without histories.

The work: Landau's CLID controller around the seed plant, PRBS excitation, output noise; RLS-2 with variable
forgetting from θ̂(0) = 0. Ours: ``ClosedLoopIdentifier.run`` (one CasADi step compiled to native code, run by
fold in chunks of 8192). Baseline: ``fitting.paa.run_numpy`` on the first 20 000 samples (it is linear in N).
Memory: the peak of Python-tracked allocations (tracemalloc) during the run, with and without θ̂/ε° histories.
Goal: ≥ 2 M samples/s and ≥ 20 × the loop.

Run: python benchmarks/bench_paa.py [--repeat N]
"""

from __future__ import annotations

import argparse
import tracemalloc
from pathlib import Path

import numpy as np
from _common import median_time

from fitting.paa import ClosedLoopIdentifier, PAASettings, run_numpy
from greybox.modelfile import load_model
from greybox.simulation import simulate_closed_loop

ROOT = Path(__file__).resolve().parents[1]
R = np.array([0.8659, -1.2763, 0.5204])
S = np.array([1, -0.6283, -0.3717])


def record(N, seed=0):
    model = load_model(ROOT / "data" / "seed_plant.toml")
    rng = np.random.default_rng(seed)
    r = np.repeat(np.sign(rng.standard_normal(N // 2 + 1)), 2)[:N]
    return model, r, simulate_closed_loop(model, R, S, r, p=0.05 * rng.standard_normal(N)).y


def peak_memory(fn):
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(__doc__.split("\n\n")[0])
    model, r, y = record(20_000)
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="rls2"))
    t_loop, _ = median_time(lambda: run_numpy(ident, r, y, theta0=np.zeros(4)), 1)
    loop_rate = r.size / t_loop
    print(f"{'N':>9} {'ours s':>8} {'ours Ms/s':>10} {'loop Ms/s':>10} {'ratio':>7} {'peak MB hist':>13} {'peak MB none':>13}")
    for N in (100_000, 1_000_000):
        model, r, y = record(N)
        ident.run(r[:5000], y[:5000], theta0=np.zeros(4))  # warm: compiled library loaded, chunk runners built
        t_ours, res = median_time(lambda: ident.run(r, y, theta0=np.zeros(4), history=False), args.repeat)
        with_hist = peak_memory(lambda: ident.run(r, y, theta0=np.zeros(4), history=True))
        without = peak_memory(lambda: ident.run(r, y, theta0=np.zeros(4), history=False))
        rate = N / t_ours
        print(f"{N:>9} {t_ours:8.3f} {rate / 1e6:10.2f} {loop_rate / 1e6:10.4f} {rate / loop_rate:7.0f} "
              f"{with_hist / 2**20:13.1f} {without / 2**20:13.1f}")
    print("goal: ≥ 2 M samples/s and ≥ 20 × the numpy loop; Γ(θ̂) at the end:", np.round(res.gamma, 4))


if __name__ == "__main__":
    main()
