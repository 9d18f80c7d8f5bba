"""S-curve fitting: IPOPT with CasADi AD against scipy.optimize.least_squares with a finite-difference Jacobian.

The work: the shipped 401-point example (data/scurve_example.csv) and a 400-point synthetic Gaussian S-curve, fitted
with the Gaussian model and its default free set (6 parameters). Both solvers get the same model, the same data, the
same scaled variables and the same start (the first automatic start value); the time is the median over repeats to
reach the final cost, which must agree. Ours is one IPOPT solve with the compiled residual and its AD gradient
(Gauss–Newton Hessian). Two baselines: least_squares on the same natively compiled residual ("scipy C"), and on the
residual run by CasADi's virtual machine, as one gets it without code generation ("scipy VM"). "full fit" is the
complete ``fit_scurve`` call with its defaults: ``model="auto"`` (the core fit with the Gaussian and with the pupil model,
4 starts each on a subsample, refinement; the smaller cost goes on) and the automatic free set (the F-test
selection of the optional parameters by nested warm-started fits, standard errors, the lack-of-fit verdict, features
and sensitivities), against the 0.5 s goal (issue 30 allows 1 s); "core" is the same call with the core free set given
(no selection, both models' core fits).

Long curves: ``greybox fit-scurve`` on a seeded 10⁶-row CSV in a fresh process (reading, selection on 4000 points,
the final fit on Hermite knots, covariance, verdict, JSON), against the 10 s goal; and, in process on 2·10⁵ rows, the
fit on knots against the same fit with every point through the compiled model (parameters compared in standard
errors).

Run: python benchmarks/bench_scurve.py [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from _common import median_time
from scipy.optimize import least_squares

from greybox.dvd._scurve_nlp import _Problem
from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.scurve_fit import fit_scurve, start_values, variable_scales
from greybox.dvd.scurve_io import SCurveData, read_scurve_csv

ROOT = Path(__file__).resolve().parents[1]




def synthetic() -> SCurveData:
    truth = {"astigmatism_mm": 1.15, "detector_half_um": 42.0, "gain": 0.8, "offset": 0.03, "dz0_um": 0.7,
             "beam_quality": 1.3}
    model = SCurveModel("gaussian", default_parameters("gaussian").with_values(truth))
    dz = np.linspace(-25e-6, 25e-6, 400)
    e = model.evaluate(dz) + 0.01 * np.random.default_rng(0).standard_normal(dz.size)
    return SCurveData(dz=dz, e=e, sigma=None, unit="um", source="synthetic 400 points")


def compare(data: SCurveData, repeat: int) -> tuple:
    params = default_parameters("gaussian")
    model = SCurveModel("gaussian", params)
    start = start_values(data, "gaussian", params, 1)[0]
    free = params.free_names
    scale = variable_scales(free, start, data)
    x0 = np.array([start[n] for n in free]) / scale
    lb, ub = params.bounds()
    full = params.values()
    problem = _Problem(model, data.dz, data.e, None, (1.0, 1.0), scale, "gauss-newton")
    t_ours, (x_ours, f_ours, outcome) = median_time(lambda: problem.solve(x0, lb / scale, ub / scale, full), repeat)
    weight = 1.0 / (data.dz.size * np.var(data.e))
    free_index = params.free_index
    N = data.dz.size

    def baseline(point_function):
        mapped = point_function.map(N, "serial")

        def residual(x):
            p = full.copy()
            p[free_index] = x * scale
            return np.array(mapped(data.dz[None, :], np.repeat(p[:, None], N, axis=1))[0]).ravel() - data.e

        def run():
            return least_squares(residual, x0, jac="2-point", bounds=(lb / scale, ub / scale), method="trf",
                                 x_scale="jac", ftol=1e-12, xtol=1e-12, gtol=1e-12)

        t, sol = median_time(run, max(3, repeat // 2))
        return t, 0.5 * weight * float(sol.fun @ sol.fun), sol.nfev + sol.njev * len(free)

    t_c, f_c, n_c = baseline(model.fast_function)
    t_vm, f_vm, n_vm = baseline(model.function)
    t_full, fit = median_time(lambda: fit_scurve(data), repeat)
    t_core, _ = median_time(lambda: fit_scurve(data, free=list(free)), repeat)
    return t_ours, f_ours, outcome.iterations, (t_c, f_c, n_c), (t_vm, f_vm, n_vm), (t_full, t_core)


def long_curve(n: int, seed: int = 1):
    truth = {"astigmatism_mm": 1.1, "detector_half_um": 45.0, "beam_quality": 1.4, "dz0_um": 0.35, "gain": 0.85,
             "offset": 0.025, "imbalance": 0.04}
    model = SCurveModel("gaussian", default_parameters("gaussian").with_values(truth))
    rng = np.random.default_rng(seed)
    dz_um = np.sort(rng.uniform(-20.0, 20.0, n))
    return dz_um, model.evaluate(dz_um * 1e-6) + 0.008 * rng.standard_normal(n)


def long_curves(repeat: int) -> list[str]:
    import subprocess
    import tempfile
    import time

    import greybox.dvd.scurve_fit as F

    missed = []
    print("\nLong curves (Gaussian model, automatic free set)")
    dz_um, e = long_curve(200_000)
    data = SCurveData(dz=dz_um * 1e-6, e=e, sigma=None, unit="um", source="2e5 rows")
    t_knots, on_knots = median_time(lambda: fit_scurve(data), max(1, repeat // 3))
    saved = F.KNOTS_ABOVE
    F.KNOTS_ABOVE = 10**12
    try:
        t_points, per_point = median_time(lambda: fit_scurve(data), 1)
    finally:
        F.KNOTS_ABOVE = saved
    worst = max(abs(on_knots.parameters[n].value - per_point.parameters[n].value) / per_point.std_errors[n]
                for n in per_point.free_names)
    print(f"2·10⁵ rows in process: on {on_knots.tabulation['knots']} knots {t_knots:.2f} s, every point "
          f"{t_points:.2f} s, ratio {t_points / t_knots:.1f}; parameters differ by at most {worst:.1e} standard errors")
    if worst > 1e-3:
        missed.append(f"fit on knots differs from the per-point fit by {worst:.1e} standard errors (goal ≤ 1e-3)")
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "scurve_1e6.csv"
        dz_um, e = long_curve(1_000_000)
        np.savetxt(csv, np.column_stack([dz_um, e]), delimiter=",", header="dz_um,e_F", comments="", fmt="%.9f")
        times = []
        for _ in range(max(1, repeat // 3)):
            t0 = time.perf_counter()
            script = Path(sys.executable).parent / "greybox"  # the console script, as a user runs it
            command = [str(script)] if script.exists() else [sys.executable, "-c",
                                                             "import sys; from greybox.cli import main; sys.exit(main())"]
            proc = subprocess.run([*command, "fit-scurve", str(csv), "--json", str(Path(tmp) / "fit.json")],
                                  capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                missed.append(f"fit-scurve on 10⁶ rows failed: {proc.stderr.strip()[-200:]}")
                return missed
        t_cli = float(np.median(times))
        head = proc.stdout.splitlines()[:3]
    print(f"greybox fit-scurve, 10⁶ rows, fresh process: {t_cli:.2f} s (goal ≤ 10 s)")
    for line in head:
        print("   " + line)
    if t_cli > 10:
        missed.append(f"fit-scurve on 10⁶ rows {t_cli:.1f} s (goal ≤ 10 s)")
    return missed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    print(__doc__.split("\n\n")[0])
    header = (f"{'data':<21} {'ours s':>7} {'iter':>4} {'scipy C s':>9} {'evals':>5} {'ratio':>5} {'scipy VM s':>10} "
              f"{'ratio':>5} {'cost ours':>11} {'cost C':>11} {'cost VM':>11} {'full fit s':>10} {'core s':>6}")
    print(header)
    print("-" * len(header))
    missed = []
    for data in (read_scurve_csv(ROOT / "data" / "scurve_example.csv"), synthetic()):
        t_ours, f_ours, iters, (t_c, f_c, n_c), (t_vm, f_vm, _), (t_full, t_core) = compare(data, args.repeat)
        name = Path(data.source).name
        print(f"{name:<21} {t_ours:7.3f} {iters:4d} {t_c:9.3f} {n_c:5d} {t_c / t_ours:5.1f} {t_vm:10.3f} "
              f"{t_vm / t_ours:5.1f} {f_ours:11.6g} {f_c:11.6g} {f_vm:11.6g} {t_full:10.3f} {t_core:6.3f}")
        if t_c / t_ours < 5:
            missed.append(f"{name}: IPOPT fit {t_c / t_ours:.1f} × faster than scipy with compiled residuals (goal ≥ 5)")
        if t_full > 0.5:
            missed.append(f"{name}: full fit with the automatic free set {t_full:.2f} s (goal ≤ 0.5 s)")
    print("ratio = scipy / ours (goal ≥ 5); evals = residual evaluations incl. finite differences; full fit (automatic "
          "free set) goal ≤ 0.5 s.")
    missed += long_curves(args.repeat)
    for line in missed:
        print(f"MISSED: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
