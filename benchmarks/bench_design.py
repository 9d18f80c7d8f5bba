"""Controller design: the Youla program (clarabel vs SCS), balanced truncation (ours vs python-control's balred with
slycot) and margins on 10⁴ frequencies.

1. The shaping program of data/design_example.toml on 2000 log-spaced frequencies with nQ = 20, solved by clarabel
   and by SCS through cvxpy on the same problem (goal: clarabel ≥ 10× faster and ≤ 0.3 s). Times are wall-clock for
   cvxpy's solve (compilation included) and the solvers' own reported times.
2. Balanced truncation of the 120-state SLICOT CD player (../shared/data) to 20 states (goal: within 1.5× of balred).
3. Modulus, delay, phase and gain margins of the example loop on 10⁴ frequencies (goal ≤ 5 ms).

Run: python benchmarks/bench_design.py [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from _common import median_time

from control_design.design import design
from control_design.poles import desired_polynomial
from control_design.reduction import balanced_truncation
from control_design.sensitivity import Loop, margins
from control_design.spec import load_spec
from control_design.youla import CentralSolution, youla_shape
from greybox.rs import frequency_grid

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "slicot_cdplayer.mat"




def bench_youla(repeat):
    spec = load_spec(ROOT / "data" / "design_example.toml")
    p = spec.plant
    P = desired_polynomial(spec.poles, p.Ts, p.A)
    central, _ = CentralSolution.solve(p.A, p.B, p.delay, P, HS=spec.HS, HR=spec.HR, Ts=p.Ts)
    omega = frequency_grid(2000, lowest=1e-3, spacing="log")
    rows = []
    for solver in ("CLARABEL", "SCS"):
        t, res = median_time(lambda: youla_shape(central, spec.templates, order=20, omega=omega, solver=solver),
                             repeat)
        rows.append((solver, t, res.solve_time_s, res.t, res.status))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    print(__doc__.split("\n\n")[0])

    print("\n1. Youla program, 2000 frequencies, nQ = 20")
    print(f"{'solver':<10} {'wall s':>8} {'solver s':>9} {'t*':>10} {'status':>10}")
    rows = bench_youla(args.repeat)
    for solver, t, st, tstar, status in rows:
        print(f"{solver:<10} {t:8.3f} {st:9.3f} {tstar:10.6f} {status:>10}")
    print(f"ratio SCS / clarabel: wall {rows[1][1] / rows[0][1]:.1f}, solver {rows[1][2] / rows[0][2]:.1f} "
          f"(goal ≥ 10, clarabel ≤ 0.3 s)")
    missed = []
    if rows[1][1] / rows[0][1] < 10:
        missed.append(f"Youla program: SCS / clarabel {rows[1][1] / rows[0][1]:.1f} (goal ≥ 10)")
    if rows[0][1] > 0.3:
        missed.append(f"Youla program: clarabel {rows[0][1]:.3f} s (goal ≤ 0.3 s)")

    print("\n2. Balanced truncation, SLICOT CD player 120 → 20 states")
    if SHARED.exists():
        from scipy.io import loadmat

        mat = loadmat(SHARED)
        A, B, C = mat["A"].toarray(), np.asarray(mat["B"], float), np.asarray(mat["C"], float)
        t_ours, red = median_time(lambda: balanced_truncation(A, B, C, None, 20), args.repeat)
        try:
            import control
            import slycot  # noqa: F401

            system = control.ss(A, B, C, np.zeros((2, 2)))
            t_ref, _ = median_time(lambda: control.balred(system, 20), args.repeat)
            print(f"ours {t_ours * 1e3:.1f} ms, balred (slycot) {t_ref * 1e3:.1f} ms, ratio ours/balred "
                  f"{t_ours / t_ref:.2f} (goal ≤ 1.5); error bound {red.error_bound:.4g}")
            if t_ours / t_ref > 1.5:
                missed.append(f"balanced truncation: {t_ours / t_ref:.2f} × balred (goal ≤ 1.5)")
        except ImportError as exc:
            print(f"ours {t_ours * 1e3:.1f} ms; balred baseline unavailable ({exc})")
    else:
        print("../shared/data is absent: skipped")

    print("\n3. Margins on 10⁴ frequencies")
    result = design(load_spec(ROOT / "data" / "design_example.toml"))
    loop = result.nominal.loop
    w = frequency_grid(10_000)
    t_m, m = median_time(lambda: margins(loop, w), max(20, args.repeat))
    print(f"margins {t_m * 1e3:.2f} ms (goal ≤ 5 ms): modulus {m.modulus:.4f}, delay {m.delay_s:.4g} s, "
          f"phase {m.phase_deg:.2f}°, gain {m.gain_db:.2f} dB")
    loop2 = Loop(loop.A, loop.B, loop.d, loop.R, loop.S, loop.Ts)
    assert abs(margins(loop2, w).modulus - m.modulus) < 1e-12
    if t_m > 5e-3:
        missed.append(f"margins on 10⁴ frequencies: {t_m * 1e3:.2f} ms (goal ≤ 5 ms)")
    for line in missed:
        print(f"MISSED: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
