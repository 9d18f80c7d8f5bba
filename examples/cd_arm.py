"""The DaISy 96-007 CD-player arm: a grey-box model against black-box baselines
=============================================================================

The grey-box model data/cd_arm.toml fitted by output error, against black-box baselines of equal or higher order
(identification issue §4; the table and plot of docs/cd_arm.md).

Data: data/cd_arm_daisy.dat (DaISy 96-007, shipped with its source and terms in data/README.md; 2048 × [u1 u2 y1 y2],
Ts unknown: 1). Training: the first 1500 samples, their means removed from everything; validation: the last 548, by
simulation from the inputs alone with x0 by least squares on the validation data. Fit % = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) per output.

Baselines: N4SID of order 2 and 4 (nfoursid, 10 block rows: its best settings on this record), and MIMO ARX with
na = 2, nb = 3 (lags 0..2, the data have feedthrough) by least squares, each simulated the same way.

Grey box: by default refitted from docs/cd_arm_estimate.json (one IPOPT start, a few seconds); ``--staged`` fits it
from the model file's physical start instead, freeing the parameters in five nested stages (static compliance,
actuator lags, the high mode, the low mode, the velocity shapes), each warm-started from the last (minutes).

Run from the project root: python examples/cd_arm.py [--staged] [--plot docs/cd_arm.png]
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


def grey_box(ut, yt, staged: bool):
    model = load_model(ROOT / "data" / "cd_arm.toml")
    if not staged:
        estimate = json.loads((ROOT / "docs" / "cd_arm_estimate.json").read_text())
        model = model.with_parameters(model.parameters.with_values(estimate))
        return model, fit_output_error(model, ut, yt, estimate_x0=True, max_iter=500)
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
    parser.add_argument("--staged", action="store_true")
    parser.add_argument("--plot")
    parser.add_argument("--json")
    args = parser.parse_args()
    ut, yt, uv, yv = records()
    rows = []
    for order in (2, 4):
        try:
            fits, count = n4sid(ut, yt, uv, yv, order)
            rows.append((f"N4SID n = {order} (nfoursid)", order, count, fits))
        except ImportError:
            print("nfoursid is not installed: N4SID rows left out", file=sys.stderr)
            break
    fits, count = arx(ut, yt, uv, yv)
    rows.append(("ARX na = 2, nb = 3 (least squares)", "na 2", count, fits))
    model, result = grey_box(ut, yt, args.staged)
    check = validate_simulation(model, result.theta, uv, yv, estimate_x0=True, source="last 548 samples")
    rows.append(("grey box data/cd_arm.toml (output error, IPOPT)", model.n_states, model.d0, check["fit_percent"]))
    print("| model | order | parameters | fit y1 % | fit y2 % |\n|---|---|---|---|---|")
    for name, order, count, fits in rows:
        print(f"| {name} | {order} | {count} | {fits[0]:.1f} | {fits[1]:.1f} |")
    print(f"grey box: {result.status}, IPOPT {result.solver_status}, {result.seconds:.1f} s")
    if args.plot:
        fig = compare_figure(check, "DaISy CD-player arm, validation: grey-box output-error model")
        fig.savefig(args.plot, dpi=110)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": [{"model": r[0], "order": r[1], "parameters": r[2],
                                                          "fit_percent": list(map(float, r[3]))} for r in rows]},
                                              indent=1))


if __name__ == "__main__":
    main()
