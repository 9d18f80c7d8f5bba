"""The DaISy 96-007 CD-player arm: a grey-box model against black-box baselines
=============================================================================

The grey-box model data/cd_arm.toml fitted by output error, against black-box baselines of equal or higher order
(identification issue §4; the table and plot of docs/cd_arm.md).

Data: data/cd_arm_daisy.dat (DaISy 96-007, shipped with its source and terms in data/README.md; 2048 × [u1 u2 y1 y2],
Ts unknown: 1). Training: the first 1500 samples, their means removed from everything; validation: the last 548, by
simulation from the inputs alone with x0 by least squares on the validation data. Fit % = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) per output.

Baselines: N4SID of order 2 and 4 (nfoursid, 10 block rows: its best settings on this record), and MIMO ARX with
na = 2, nb = 3 (lags 0..2, the data have feedthrough) by least squares, each simulated the same way.

Grey boxes: data/cd_arm.toml (24 parameters) and data/cd_arm_compact.toml (22), each fitted from its own file's
values by the output-error fit's default global strategy (``strategy="auto"``: θ(0), an ARX start mapped to the grey
box, a Sobol design in the bounds, the best by training cost polished by IPOPT), what ``greybox identify --algorithm
oe`` does by default; about a minute each. ``--single`` fits from the file's values with one IPOPT start instead (the
former default); ``--staged`` frees data/cd_arm.toml's parameters in five nested stages, each warm-started from the
last (minutes).

Run from the project root: python examples/cd_arm.py [--single | --staged] [--plot docs/cd_arm.png]
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from greybox.fitting.io import read_open_loop_record
from greybox.fitting.oe import compare_figure, fit_output_error, fit_percent, split_record, validate_simulation
from greybox.modelfile import load_model

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "cd_arm_daisy.dat"  # shipped: see data/README.md for its source and terms
STAGES = [["D11", "D12", "D21", "D22"], ["a1", "k11", "k21", "a2", "k12", "k22"], ["w2", "z2", "p21", "p22", "c12"],
          ["w1", "z1", "p11", "p12", "c21"], ["v11", "v21", "v12", "v22"]]


def records():
    data = read_open_loop_record(DATA, 2, 2)
    return split_record(data.u, data.y, fraction=548, remove_means=True)


def simulate_ss(A, B, C, D, u, y):
    """Fit % of a discrete state-space model on (u, y), x0 by least squares (ŷ is affine in x0)."""
    n, N = A.shape[0], u.shape[1]

    def run(x, with_input):
        out = np.zeros((C.shape[0], N))
        for k in range(N):
            out[:, k] = C @ x + (D @ u[:, k] if with_input else 0)
            x = A @ x + (B @ u[:, k] if with_input else 0)
        return out

    base = run(np.zeros(n), True)
    O = np.column_stack([run(e, False).ravel() for e in np.eye(n)])
    x0 = np.linalg.lstsq(O, (y - base).ravel(), rcond=None)[0]
    return fit_percent(y, base + (O @ x0).reshape(y.shape))


def n4sid(ut, yt, uv, yv, order):
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    frame = pd.DataFrame({"u1": ut[0], "u2": ut[1], "y1": yt[0], "y2": yt[1]})
    model = NFourSID(frame, output_columns=["y1", "y2"], input_columns=["u1", "u2"], num_block_rows=10)
    model.subspace_identification()
    ss, _ = model.system_identification(rank=order)
    return simulate_ss(ss.a, ss.b, ss.c, ss.d, uv, yv), order * 4 + 4


def arx(ut, yt, uv, yv, na=2, nb=3):
    """y(k) = −Σ A_i y(k−i) + Σ B_j u(k−j), i = 1..na, j = 0..nb−1, by least squares; simulated on validation as a
    state-space model (x0 by least squares)."""
    N = yt.shape[1]
    k0 = max(na, nb - 1)
    rows = [np.concatenate([-yt[:, k - i] for i in range(1, na + 1)] + [ut[:, k - j] for j in range(nb)])
            for k in range(k0, N)]
    theta = np.linalg.lstsq(np.array(rows), yt[:, k0:].T, rcond=None)[0].T  # 2 × (2na + 2nb)
    A = [theta[:, 2 * i : 2 * i + 2] for i in range(na)]
    B = [theta[:, 2 * na + 2 * j : 2 * na + 2 * j + 2] for j in range(nb)]
    # state x(k) = [y(k−1), y(k−2), u(k−1), u(k−2)] (observer-free realisation of the difference equation)
    p, m = 2, 2
    n = p * na + m * (nb - 1)
    Ass, Bss, Css, Dss = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), B[0]
    for i in range(na):
        Css[:, p * i : p * i + p] = -A[i]
    for j in range(1, nb):
        Css[:, p * na + m * (j - 1) : p * na + m * j] = B[j]
    # y(k) = Css x(k) + B0 u(k); shift registers
    Ass[0:p, :] = Css
    Bss[0:p, :] = Dss
    for i in range(1, na):
        Ass[p * i : p * i + p, p * (i - 1) : p * i] = np.eye(p)
    Bss[p * na : p * na + m, :] = np.eye(m)
    for j in range(2, nb):
        Ass[p * na + m * (j - 1) : p * na + m * j, p * na + m * (j - 2) : p * na + m * (j - 1)] = np.eye(m)
    return simulate_ss(Ass, Bss, Css, Dss, uv, yv), theta.size


def grey_box(ut, yt, path="cd_arm.toml", strategy="auto", staged=False):
    """The grey box of data/PATH fitted from its file's values: (model, result)."""
    model = load_model(ROOT / "data" / path)
    if not staged:
        return model, fit_output_error(model, ut, yt, estimate_x0=True, strategy=strategy)
    values = {**model.parameters.as_dict(), "p11": 0.01, "p12": 0.01, "p21": 0.01, "p22": 0.01}
    free: list[str] = []
    for k, stage in enumerate(STAGES):
        free += stage
        params = model.parameters.with_values(values).with_fixed({n: n not in free for n in model.parameters.names})
        staged_model = model.with_parameters(params)
        result = fit_output_error(staged_model, ut, yt, estimate_x0=True, starts=3, seed=k, max_iter=500)
        values.update(zip(staged_model.parameters.free_names, map(float, result.theta)))
        print(f"  stage {k + 1}: {len(free)} free, training fit {np.round(result.fit_percent, 1)}", file=sys.stderr)
    return staged_model, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--single", action="store_true", help="one IPOPT start from each file's values")
    how.add_argument("--staged", action="store_true", help="data/cd_arm.toml in five nested stages")
    parser.add_argument("--plot")
    parser.add_argument("--json")
    args = parser.parse_args()
    ut, yt, uv, yv = records()
    rows = []
    for order in (2, 4):
        try:
            fits, count = n4sid(ut, yt, uv, yv, order)
            rows.append((f"N4SID n = {order} (nfoursid)", order, count, fits, None))
        except ImportError:
            print("nfoursid is not installed: N4SID rows left out", file=sys.stderr)
            break
    fits, count = arx(ut, yt, uv, yv)
    rows.append(("ARX na = 2, nb = 3 (least squares)", "na 2", count, fits, None))
    how = "staged" if args.staged else ("1 start" if args.single else "strategy auto")
    fitted = []
    for path in ("cd_arm.toml",) if args.staged else ("cd_arm.toml", "cd_arm_compact.toml"):
        model, result = grey_box(ut, yt, path, "single" if args.single else "auto", args.staged)
        check = validate_simulation(model, result.theta, uv, yv, estimate_x0=True, source="last 548 samples")
        rows.append((f"grey box data/{path} (oe, {how})", model.n_states, model.d0, check["fit_percent"],
                     result.seconds))
        fitted.append((path, result, check))
    print("| model | order | parameters | fit y1 % | fit y2 % | fit s |\n|---|---|---|---|---|---|")
    for name, order, count, fits, seconds in rows:
        print(f"| {name} | {order} | {count} | {fits[0]:.1f} | {fits[1]:.1f} | "
              f"{'' if seconds is None else f'{seconds:.0f}'} |")
    for path, result, _ in fitted:
        solver = "" if result.solver_status in result.status else f", IPOPT {result.solver_status}"
        print(f"{path}: {result.status}{solver}, training cost {result.cost:.5f}, "
              f"{result.seconds:.1f} s")
    if args.plot:
        fig = compare_figure(fitted[0][2], f"DaISy CD-player arm, validation: grey box data/{fitted[0][0]} ({how})")
        fig.savefig(args.plot, dpi=110)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": [{"model": r[0], "order": r[1], "parameters": r[2],
                                                          "fit_percent": list(map(float, r[3])), "seconds": r[4]}
                                                         for r in rows]}, indent=1))


if __name__ == "__main__":
    main()
