"""Controller design: the Youla program (clarabel vs SCS; cutting planes vs the dense program), the K_RS3 design of
the DVD case study, balanced truncation (ours vs python-control's balred with slycot) and margins on 10⁴ frequencies.

1. The shaping program of data/design_example.toml on 2000 log-spaced frequencies with nQ = 20, solved by clarabel
   and by SCS through cvxpy on the same problem (goal: clarabel ≥ 10× faster and ≤ 0.3 s). Times are wall-clock for
   cvxpy's solve (compilation included) and the solvers' own reported times.
2. The same program by cutting planes, checked on 20 000 log-spaced frequencies, against the dense 2000-point
   program at its fastest: clarabel handed the cones directly (no cvxpy compilation), and through cvxpy. Goal: the
   same t* within 1e-3 relative and ≥ 5× faster than the faster dense run.
3. K_RS3 of data/dvd_pickup.toml (Youla nQ = 60 on 1052 frequencies, margin iterations, reduction, 26 box plants):
   cutting planes (the default) against the dense program (goal ≤ 2 s; the controllers agree).
4. Balanced truncation of the 120-state SLICOT CD player (../shared/data) to 20 states (goal: within 1.5× of balred).
5. Modulus, delay, phase and gain margins of the example loop on 10⁴ frequencies (goal ≤ 5 ms).

Run: python benchmarks/bench_design.py [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from _common import median_time

from greybox.control_design.design import design
from greybox.control_design.poles import desired_polynomial
from greybox.control_design.reduction import balanced_truncation
from greybox.control_design.sensitivity import Loop, margins
from greybox.control_design.spec import load_spec
from greybox.control_design.youla import CentralSolution, youla_shape
from greybox.rs import frequency_grid

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "slicot_cdplayer.mat"




def example_program():
    """The spec of data/design_example.toml and its central solution (the Youla program's data)."""
    spec = load_spec(ROOT / "data" / "design_example.toml")
    p = spec.plant
    P = desired_polynomial(spec.poles, p.Ts, p.A)
    return spec, CentralSolution.solve(p.A, p.B, p.delay, P, HS=spec.HS, HR=spec.HR, Ts=p.Ts)[0]


def bench_youla(repeat):
    spec, central = example_program()
    omega = frequency_grid(2000, lowest=1e-3, spacing="log")
    rows = []
    for solver in ("CLARABEL", "SCS"):
        t, res = median_time(lambda: youla_shape(central, spec.templates, order=20, omega=omega, solver=solver),
                             repeat)
        rows.append((solver, t, res.solve_time_s, res.t, res.status))
    return rows


def bench_cutting(repeat):
    spec, central = example_program()
    coarse = frequency_grid(2000, lowest=1e-3, spacing="log")
    fine = frequency_grid(20000, lowest=1e-3, spacing="log")
    rows = []
    for label, kw in (("dense 2000, clarabel direct", dict(omega=coarse, backend="clarabel")),
                      ("dense 2000, cvxpy + clarabel", dict(omega=coarse, backend="cvxpy")),
                      ("cutting, 20000 checked", dict(omega=fine, method="cutting"))):
        t, res = median_time(lambda kw=kw: youla_shape(central, spec.templates, order=20, **kw), repeat)
        rows.append((label, t, res))
    return rows


def bench_krs3(repeat):
    from greybox.dvd.actuator import uncertainty_set
    from greybox.dvd.case_study import setup
    from greybox.dvd.controllers import designed_controller

    focus = setup(ROOT / "data" / "dvd_pickup.toml", "focus", procedure="startup")  # the loop, without designing
    loop, cfg = focus.loop, focus.config
    A, B, d = loop.design_plant()
    thetas = uncertainty_set(loop.actuator, cfg.uncertainty_box, points=cfg["robustness"]["points"])
    checks = [loop.design_plant(t) for t in thetas[1:]]
    kw = {k: v for k, v in cfg["focus.designed"].items() if k != "youla_method"}
    rows = []
    for method in ("cutting", "dense"):
        t, res = median_time(lambda m=method: designed_controller(A, B, d, loop.Ts, focus.standard.controller,
                                                                  check_plants=checks, youla_method=m, **kw),
                             repeat if method == "cutting" else max(1, repeat // 2))
        rows.append((method, t, res))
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

    print("\n2. Youla by cutting planes (nQ = 20) against the dense program")
    print(f"{'program':<30} {'wall s':>8} {'solver s':>9} {'t*':>10} {'cones':>6} {'rounds':>6}")
    rows = bench_cutting(args.repeat)
    for label, t, res in rows:
        print(f"{label:<30} {t:8.3f} {res.solve_time_s:9.3f} {res.t:10.6f} {res.cones:6d} {res.rounds:6d}")
    dense_best = min(rows[0][1], rows[1][1])
    cut_t, cut = rows[2][1], rows[2][2]
    rel = abs(cut.t - rows[0][2].t) / rows[0][2].t
    print(f"ratio fastest dense / cutting {dense_best / cut_t:.1f} (goal ≥ 5); t* differs by {rel:.1e} relative "
          f"(goal ≤ 1e-3); the cutting answer holds on all {cut.grid_points} frequencies")
    if dense_best / cut_t < 5:
        missed.append(f"Youla cutting planes: {dense_best / cut_t:.1f}× the dense program (goal ≥ 5)")
    if rel > 1e-3:
        missed.append(f"Youla cutting planes: t* {rel:.1e} from the dense program (goal ≤ 1e-3)")

    print("\n3. K_RS3 design of data/dvd_pickup.toml")
    rows = bench_krs3(args.repeat)
    for method, t, res in rows:
        print(f"youla_method = {method:<8} {t:7.2f} s  ({res.iterations} margin iterations, Youla solver "
              f"{res.solve_time_s:.2f} s, modulus margin {res.margins.modulus:.4f})")
    (_, t_cut, d_cut), (_, t_dense, d_dense) = rows
    dR = float(np.max(np.abs(d_cut.controller.R - d_dense.controller.R)) / np.max(np.abs(d_dense.controller.R)))
    print(f"dense / cutting {t_dense / t_cut:.1f}×; the two K_RS3 differ by {dR:.1e} (max |ΔR| / max |R|); "
          f"goal ≤ 2 s")
    if t_cut > 2.0:
        missed.append(f"K_RS3 design: {t_cut:.2f} s (goal ≤ 2 s)")
    if d_cut.iterations != d_dense.iterations or dR > 1e-3:
        missed.append(f"K_RS3 design: cutting planes and the dense program disagree ({dR:.1e})")

    print("\n4. Balanced truncation, SLICOT CD player 120 → 20 states")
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

    print("\n5. Margins on 10⁴ frequencies")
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
