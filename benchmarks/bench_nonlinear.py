"""The nonlinear output-error fit on the EMPS friction axis in closed loop, against the same fit written with scipy.

The work: data/friction_axis.toml (q'' = (35.15 u − Fv q' − Fc tanh(q'/1e-3) − offset)/M, RK4 with 4 steps per
sample) in its loop with data/emps_controller.toml (S u = T r − R y, u saturated at ±10 V, one-sample delay) on the
shipped simulated record data/emps_record.csv (10 000 samples at 1 kHz), θ = (M, Fv, Fc, offset) from 30 % off the
reference values. Ours: greybox.fitting.nonlinear_fit.fit_nonlinear, single shooting (IPOPT, Gauss–Newton, exact
forward sensitivities run natively), median of --repeat runs after one warm-up (which compiles the loop once per
machine; its time is printed too). Baseline, measured in the same run: what a Python user writes —
scipy.optimize.least_squares (trf, x_scale="jac", θ normalised by θ(0)) around the same loop and the same RK4 in a
plain Python scalar loop (math.tanh on floats: faster per sample than numpy on 2-vectors), the Jacobian by its
default 2-point differences; median of --baseline-repeat runs. Both must reach the same θ (1e-3 relative); the goal
is ours ≥ 10× faster. A missed goal exits 1.

Run: python benchmarks/bench_nonlinear.py [--repeat N] [--baseline-repeat N]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from _common import median_time
from scipy.optimize import least_squares

from greybox.fitting.io import read_closed_loop_csv
from greybox.fitting.nonlinear_fit import fit_nonlinear
from greybox.fitting.nonlinear_loop import read_known_controller
from greybox.nonlinear import load_nonlinear

ROOT = Path(__file__).resolve().parents[1]
GOAL = 10.0
OFF = np.array([1.3, 0.7, 1.3, 0.7])


def simulate(theta, qg, R, T, u_max, Ts=1e-3, substeps=4):
    """The closed loop, sample by sample, as the controller file describes it (delay 1, S = 1)."""
    M, Fv, Fc, offset = theta
    h = Ts / substeps
    q = v = 0.0
    u_next, y1, y2 = 0.0, 0.0, 0.0
    r0, r2, t0 = R[0], R[2], T[0]
    out = np.empty(qg.size)
    for k in range(qg.size):
        u = u_next
        out[k] = q
        u_next = min(max(t0 * qg[k] - r0 * q - r2 * y2, -u_max), u_max)
        y2, y1 = y1, q
        for _ in range(substeps):
            a1 = (35.15 * u - Fv * v - Fc * math.tanh(v / 1e-3) - offset) / M
            v2 = v + h / 2 * a1
            a2 = (35.15 * u - Fv * v2 - Fc * math.tanh(v2 / 1e-3) - offset) / M
            v3 = v + h / 2 * a2
            a3 = (35.15 * u - Fv * v3 - Fc * math.tanh(v3 / 1e-3) - offset) / M
            v4 = v + h * a3
            a4 = (35.15 * u - Fv * v4 - Fc * math.tanh(v4 / 1e-3) - offset) / M
            q += h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            v += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--baseline-repeat", type=int, default=1)
    args = parser.parse_args()
    print(__doc__.split("\n\n")[0])
    model = load_nonlinear(ROOT / "data" / "friction_axis.toml")
    controller = read_known_controller(ROOT / "data" / "emps_controller.toml", model)
    data = read_closed_loop_csv(ROOT / "data" / "emps_record.csv", Ts=model.Ts)
    start = model.parameters.values() * OFF

    def ours():
        return fit_nonlinear(model, data.r[None, :], data.y[None, :], controller=controller, theta0=start)

    t0 = time.perf_counter()
    ours()
    cold = time.perf_counter() - t0
    t_ours, result = median_time(ours, args.repeat)
    scale = np.sqrt(1.0 / (np.var(data.y) * data.y.size))  # the same cost: Σ (e²/var y)/N

    def baseline():
        def residual(z):
            return scale * (simulate(z * start, data.r, controller.R, controller.T, float(controller.u_max[0]))
                            - data.y)
        return least_squares(residual, np.ones(4), method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)

    t_base, sol = median_time(baseline, args.baseline_repeat)
    theta_base = sol.x * start
    agree = float(np.max(np.abs(theta_base / result.theta - 1)))
    names = model.parameters.free_names
    print(f"{'':<10}" + "".join(f"{n:>12}" for n in names) + f"{'seconds':>10}")
    print(f"{'greybox':<10}" + "".join(f"{v:12.5f}" for v in result.theta) + f"{t_ours:10.3f}")
    print(f"{'scipy':<10}" + "".join(f"{v:12.5f}" for v in theta_base) + f"{t_base:10.3f}")
    ratio = t_base / t_ours
    print(f"greybox median of {args.repeat} (first run, compiling: {cold:.2f} s), {result.iterations} IPOPT "
          f"iterations; scipy median of {args.baseline_repeat}, {sol.nfev} residual evaluations; θ agree to "
          f"{agree:.1e}; ratio {ratio:.1f}×")
    missed = []
    if agree > 1e-3:
        missed.append(f"the baseline reached another θ (relative difference {agree:.2e})")
    if ratio < GOAL:
        missed.append(f"greybox {ratio:.1f}× faster than scipy (goal ≥ {GOAL:.0f}×)")
    for line in missed:
        print(f"MISSED: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
