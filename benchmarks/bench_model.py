"""Cost of building and evaluating Γ(θ) and Γ'θ for random dense parametrized models with n = 2, 4, 8, 16 states.

The work: a continuous-time model with d0 = n parameters, every entry of F, G, C a nonlinear expression of θ, sampled by
exact ZOH. "build" parses the document and makes the first Γ, Γ'θ call (CasADi graph construction and AD); "Γ" and
"Γ+Γ'θ" are medians of later calls. The baseline, measured in the same run, is what one would write without greybox:
the same matrices evaluated numerically, scipy's cont2discrete + ss2tf for Γ, and central finite differences
(2·d0 more evaluations) for Γ'θ. "ratio" is baseline / ours for Γ+Γ'θ. "growth" is the exponent of the cost between
successive n (cost ∝ n^growth).

Run: python benchmarks/bench_model.py [--repeat N]
"""

from __future__ import annotations

import argparse
import math
import time

import casadi as ca
import numpy as np
import scipy.signal as ss
from _common import median_time

from greybox.modelfile import model_from_dict
from greybox.testing import random_model_document


def baseline(model):
    mats = model.symbolic_matrices()
    f = ca.Function("m", [model.symbols], [mats[k] for k in ("F", "G", "C", "D")])
    shapes = [mats[k].shape for k in ("F", "G", "C", "D")]
    free = model.parameters.free_index

    def gamma(p):
        F, G, C, D = (np.array(v).reshape(s) for v, s in zip(f(p), shapes))
        Ad, Bd, Cd, Dd, _ = ss.cont2discrete((F, G, C, D), model.Ts, method="zoh")
        num, den = ss.ss2tf(Ad, Bd, Cd, Dd)
        return np.concatenate([den[1:], num[0, 1:]])

    def gamma_and_fd(p):
        g = gamma(p)
        cols = []
        for i in free:
            h = 1e-6 * max(1.0, abs(p[i]))
            e = np.zeros_like(p)
            e[i] = h
            cols.append((gamma(p + e) - gamma(p - e)) / (2 * h))
        return g, np.column_stack(cols)

    return gamma_and_fd


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=30)
    args = parser.parse_args()
    print(__doc__.split("\n\n")[0])
    header = f"{'n':>3} {'d0':>3} {'build ms':>9} {'Γ ms':>8} {'Γ+Γ′θ ms':>9} {'baseline ms':>11} {'ratio':>7} {'growth':>7}"
    print(header)
    print("-" * len(header))
    previous = None
    for n in (2, 4, 8, 16):
        doc = random_model_document(n, time="continuous", seed=n)
        t0 = time.perf_counter()
        model = model_from_dict(doc)
        model.gamma_and_jacobian()
        build = time.perf_counter() - t0
        t_gamma, _ = median_time(model.gamma, args.repeat)
        t_both, _ = median_time(model.gamma_and_jacobian, args.repeat)
        ref = baseline(model)
        p = model.full_parameters()
        g_ref, j_ref = ref(p)
        g, j = model.gamma_and_jacobian()
        assert np.linalg.norm(g - g_ref) / np.linalg.norm(g_ref) < 1e-8, "Γ disagrees with the baseline"
        t_base, _ = median_time(lambda: ref(p), max(5, args.repeat // 3))
        growth = "" if previous is None else f"{math.log(t_both / previous) / math.log(2):7.2f}"
        previous = t_both
        print(f"{n:>3} {model.d0:>3} {build * 1e3:9.1f} {t_gamma * 1e3:8.3f} {t_both * 1e3:9.3f} {t_base * 1e3:11.3f} "
              f"{t_base / t_both:7.1f} {growth:>7}")
    print("build includes the one-time construction of the expm switch for each block size (shared across models).")


if __name__ == "__main__":
    main()
