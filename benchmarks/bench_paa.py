"""RLS-2 on the seed's §2.5 plant: samples per second of the compiled CasADi recursion against a hand-written C loop
of the same law (benchmarks/limits/rls2_seed.c, cc -O2) and the numpy per-sample loop, measured in the same run, and
memory with and without histories.

The work: Landau's CLID controller around the seed plant, PRBS excitation, output noise; RLS-2 with variable
forgetting from θ̂(0) = 0. Ours: ``ClosedLoopIdentifier.run`` (one CasADi step compiled to native code, run by
fold in chunks of 8192). Baseline: ``greybox.fitting.paa.run_numpy`` on the first 20 000 samples (it is linear in N).
The hand-written limit: the same record, law and predictor written plainly in C (Γ = Mθ, J⁺ = M⁻¹), compiled by the
benchmark itself with the system cc -O2, timed inside the program around the loop alone (reading the record excluded);
its θ̂ is checked against ours (to 1e-8).
Memory: the peak of Python-tracked allocations (tracemalloc) during the run, with and without θ̂/ε° histories.
Nonlinear Γ(θ) (reported, no goal): a continuous-time actuator sampled exactly (ZOH: Γ through a Padé-13 matrix
exponential; θ = ω0², 2ζω0, gain) in closed loop, RLS-2 from 50 % off, against benchmarks/limits/rls2_gamma.c: the
same law written plainly in C around CasADi's generated C of Γ(θ) and Γ'θ (cc -O2), θ̂ compared.
Goals: ≥ 50 % of the hand-written C loop's rate at 10⁶ samples (issue 15), ≥ 2 M samples/s and ≥ 20 × the numpy
loop. A missed goal prints a MISSED line and exits 1.

Run: python benchmarks/bench_paa.py [--repeat N]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np
from _common import median_time

from greybox.fitting.paa import ClosedLoopIdentifier, PAASettings, run_numpy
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


def c_limit(r, y, tmp: Path):
    """θ̂ and the loop's seconds of benchmarks/limits/rls2_seed.c on (r, y), or None without a C compiler."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    exe = tmp / "rls2_seed"
    subprocess.run([cc, "-O2", "-o", str(exe), str(ROOT / "benchmarks" / "limits" / "rls2_seed.c")], check=True)
    record_file = tmp / "record.bin"
    np.concatenate([r, y]).astype(np.float64).tofile(record_file)
    s = PAASettings()
    out = subprocess.run([str(exe), str(record_file), str(r.size), str(s.f0), str(s.lambda1), str(s.lambda0),
                          str(s.lambda2), str(s.guard), "0", "0", "0", "0"], capture_output=True, text=True, check=True)
    values = out.stdout.split()
    return np.array(values[:4], dtype=float), float(values[4])


def nonlinear_gamma(tmp: Path, repeat: int, N: int = 50_000):
    """Ours and the C loop around generated Γ/Γ'θ on a continuous-time actuator sampled exactly (the model of
    tests/fitting/test_paa.py: θ = (ω0², 2ζω0, gain), Γ nonlinear, d0 = 3 < 2n = 4), in closed loop with a pole-placement
    controller, PRBS at the reference, from 50 % off: (ours s, C s or None, θ̂ ours, θ̂ C, truth)."""
    import casadi as ca

    from greybox import Parameter, ParameterSet, ParametricStateSpace
    from greybox.control_design.bezout import solve_bezout
    from greybox.control_design.poles import desired_polynomial
    from greybox.simulation import prbs

    def actuator(values):
        w2, c, k = (ca.SX.sym(n) for n in ("w2", "c", "k"))
        return ParametricStateSpace(
            parameters=ParameterSet([Parameter(n, v) for n, v in zip(("w2", "c", "k"), values)]),
            symbols=ca.vertcat(w2, c, k), matrices={"F": ca.vertcat(ca.horzcat(0, 1), ca.horzcat(-w2, -c)),
                                                    "G": ca.vertcat(0, k), "C": ca.horzcat(1, 0)},
            time="continuous", Ts=0.01, discretization="zoh", name="actuator")

    truth = np.array([(2 * np.pi * 2.0) ** 2, 2 * 0.3 * 2 * np.pi * 2.0, (2 * np.pi * 2.0) ** 2])
    plant = actuator(truth)
    A, B = plant.siso_polynomials()
    K = solve_bezout(A, B, 0, desired_polynomial([{"frequency_hz": 3.0, "damping": 0.8}], 0.01), HS=[1, -1])
    r = prbs(N, divider=4)
    y = simulate_closed_loop(plant, K.R, K.S, r, p=0.005 * np.random.default_rng(3).standard_normal(N)).y
    theta0 = truth * np.array([1.5, 0.5, 1.5])
    model = actuator(theta0)
    ident = ClosedLoopIdentifier(model, K.R, K.S, settings=PAASettings(algorithm="rls2"))
    # the step is MX (the exponential is not expanded): compiled for long runs (MX_COMPILE_SAMPLES) or when its loop
    # library is cached; here both ways are timed, the compile (10–30 s, once per machine) done before
    from greybox.compiled import ChunkRunners

    vm = ChunkRunners(ident.step, None, 8192)
    vm._runners[8192] = ident.step.fold(8192)
    ident._runners[8192] = vm
    t_vm, res_vm = median_time(lambda: ident.run(r, y, theta0=theta0, history=False), 1)
    ident._runners.clear()
    ident._chunk_runners(8192, samples=10**9)(8192)  # built (or loaded from the cache)
    ident.run(r[:9000], y[:9000], theta0=theta0)  # warm
    t_ours, res = median_time(lambda: ident.run(r, y, theta0=theta0, history=False), max(1, repeat))
    assert np.allclose(res.theta, res_vm.theta, rtol=1e-9)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return t_ours, t_vm, None, res.theta, None, truth
    th = ca.MX.sym("theta", model.parameters.d0)
    gj = model.gamma_function(jacobian=True)(th)
    gen = ca.CodeGenerator("gamma.c", {"with_header": False})
    gen.add(ca.Function("gamma_jac", [th], [gj[0], ca.densify(gj[1])]))
    gen.add(ca.Function("gamma_val", [th], [model.gamma_function()(th)]))
    gen.generate(str(tmp) + "/")
    exe = tmp / "rls2_gamma"
    subprocess.run([cc, "-O2", "-o", str(exe), str(ROOT / "benchmarks" / "limits" / "rls2_gamma.c"),
                    str(tmp / "gamma.c"), "-lm"], check=True)
    s = ident.law
    lower, upper = model.parameters.bounds()
    head = np.array([N, ident.n, ident.d, ident.d0, ident.R.size, ident.S.size, ident.T.size, ident.ny, ident.nu,
                     ident.nr], dtype=np.int64)
    body = np.concatenate([[s.f0, s.lambda1, s.lambda0, s.lambda2, s.guard, s.rcond], theta0, lower, upper, ident.R,
                           ident.S, ident.T, r, y]).astype(np.float64)
    config = tmp / "config.bin"
    config.write_bytes(head.tobytes() + body.tobytes())
    out = subprocess.run([str(exe), str(config)], capture_output=True, text=True, check=True).stdout.split()
    return t_ours, t_vm, float(out[-1]), res.theta, np.array(out[:-1], dtype=float), truth


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(__doc__.split("\n\n")[0])
    model, r, y = record(20_000)
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="rls2"))
    t_loop, _ = median_time(lambda: run_numpy(ident, r, y, theta0=np.zeros(4)), 1)
    loop_rate = r.size / t_loop
    print(f"{'N':>9} {'ours s':>8} {'ours Ms/s':>10} {'C Ms/s':>8} {'of C':>6} {'loop Ms/s':>10} {'ratio':>7} "
          f"{'peak MB hist':>13} {'peak MB none':>13}")
    missed = []
    with tempfile.TemporaryDirectory() as tmp:
        for N in (100_000, 1_000_000):
            model, r, y = record(N)
            ident.run(r[:5000], y[:5000], theta0=np.zeros(4))  # warm: compiled library loaded, chunk runners built
            t_ours, res = median_time(lambda: ident.run(r, y, theta0=np.zeros(4), history=False), args.repeat)
            with_hist = peak_memory(lambda: ident.run(r, y, theta0=np.zeros(4), history=True))
            without = peak_memory(lambda: ident.run(r, y, theta0=np.zeros(4), history=False))
            limit = c_limit(r, y, Path(tmp))
            rate = N / t_ours
            c_rate = N / limit[1] if limit else float("nan")
            if limit is not None and not np.allclose(limit[0], res.theta, rtol=1e-8, atol=1e-10):
                print(f"the C loop's θ̂ {limit[0]} differs from ours {res.theta}")
                return 1
            print(f"{N:>9} {t_ours:8.3f} {rate / 1e6:10.2f} {c_rate / 1e6:8.2f} {rate / c_rate:6.1%} "
                  f"{loop_rate / 1e6:10.4f} {rate / loop_rate:7.0f} {with_hist / 2**20:13.1f} {without / 2**20:13.1f}")
    print("goals at 10⁶ samples: ≥ 50 % of the hand-written C loop, ≥ 2 M samples/s, ≥ 20 × the numpy loop; "
          "Γ(θ̂) at the end:", np.round(res.gamma, 4))
    with tempfile.TemporaryDirectory() as tmp:
        t_nl, t_vm, t_nl_c, th_ours, th_c, truth = nonlinear_gamma(Path(tmp), args.repeat)
    N_nl = 50_000
    print(f"nonlinear Γ (continuous-time actuator, exact ZOH), {N_nl} samples: ours compiled {N_nl / t_nl / 1e3:.1f} k "
          f"samples/s (virtual machine {N_nl / t_vm / 1e3:.1f} k)"
          + ("" if t_nl_c is None else f", C around generated Γ/Γ'θ {N_nl / t_nl_c / 1e3:.1f} k samples/s, "
             f"ours at {t_nl_c / t_nl:.1%} (VM {t_nl_c / t_vm:.1%}); θ̂/θ ours {np.round(th_ours / truth, 5)}, C "
             f"{np.round(th_c / truth, 5)}"))
    if th_c is not None and not np.allclose(th_c, th_ours, rtol=1e-6, atol=1e-9):
        missed.append(f"nonlinear Γ: the C loop's θ̂ {th_c} differs from ours {th_ours}")
    if limit is not None and rate < 0.5 * c_rate:
        missed.append(f"RLS-2 runs at {rate / c_rate:.1%} of the hand-written C loop ({rate / 1e6:.2f} against "
                      f"{c_rate / 1e6:.2f} M samples/s; goal ≥ 50 %)")
    if rate < 2e6:
        missed.append(f"RLS-2 runs at {rate / 1e6:.2f} M samples/s (goal ≥ 2)")
    if rate < 20 * loop_rate:
        missed.append(f"RLS-2 is {rate / loop_rate:.0f} × the numpy loop (goal ≥ 20)")
    for line in missed:
        print(f"MISSED: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
