"""Generate data/emps_record.csv and data/emps_controller.toml, the nonlinear fit's first proving case.

The structure is the EMPS benchmark's (Janot, Gautier and Brunot, 2019 Workshop on Nonlinear System Identification
Benchmarks): a prismatic axis q'' = (g_tau·u − Fv·q' − Fc·tanh(q'/1e-3) − offset)/M, g_tau = 35.15 N/V, at its
published reference values M = 95.11 kg, Fv = 203.5 N s/m, Fc = 20.39 N, offset = −3.165 N, sampled at 1 kHz, in
closed loop with the benchmark's cascade controller u(k+1) = kv·(kp·(q_g(k) − q(k)) − v̂(k)), v̂(k) = (q(k) −
q(k−2))/(2 Ts), kp = 160.18, kv = 243.45, u saturated at ±10 V.

The record is SIMULATED, not the benchmark's measurement: the excitation and the noise are this project's. The
reference q_g is a multi-sine (0.05 m at 0.4 Hz, 0.02 m at 1.1 Hz, 5 mm at 2.9 Hz) under a 0.5 s smooth ramp in and
out, 10 s long (the drive saturates on about 5 % of the samples), and the measured position carries white noise of
0.1 µm standard deviation (seed 0), which the controller sees, as in a real loop. (Noise inside a nonlinear loop
biases an output-error fit, whose simulated loop is noise-free: with 1 µm the offset comes out 8 % low and Fc
0.7 % low; docs/guide/nonlinear.md.) The axis is integrated by classical
RK4 with 20 steps per sample, written here independently of greybox (the fit's model uses 4). Columns k, r (= q_g,
m), y (= measured q, m), u (the applied input, V).

Run from the project root: python data/make_emps_record.py [OUTDIR] (seeded: the same files every time; OUTDIR
defaults to data/).
"""

import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
TS, SAMPLES, NOISE, SUBSTEPS = 1e-3, 10_000, 1e-7, 20
G_TAU, KP, KV, U_MAX = 35.15, 160.18, 243.45, 10.0
M, FV, FC, OFFSET = 95.11, 203.5, 20.39, -3.165


def reference(samples: int = SAMPLES) -> np.ndarray:
    t = np.arange(samples) * TS
    ramp = np.clip(t / 0.5, 0, 1) ** 2 * np.clip((t[-1] - t) / 0.5, 0, 1) ** 2
    return ramp * (0.05 * np.sin(2 * np.pi * 0.4 * t) + 0.02 * np.sin(2 * np.pi * 1.1 * t + 1)
                   + 0.005 * np.sin(2 * np.pi * 2.9 * t + 2))


def simulate(qg: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The loop sample by sample: (measured q, applied u)."""
    def accel(v: float, u: float) -> float:
        return (G_TAU * u - FV * v - FC * math.tanh(v / 1e-3) - OFFSET) / M

    q = v = 0.0
    u_next, past = 0.0, [0.0, 0.0]  # the input computed at k − 1; measured q(k − 1), q(k − 2)
    h = TS / SUBSTEPS
    ys, us = np.empty(qg.size), np.empty(qg.size)
    for k in range(qg.size):
        u = u_next
        y = q + noise[k]
        ys[k], us[k] = y, u
        v_hat = (y - past[1]) / (2 * TS)
        u_next = min(max(KV * (KP * (qg[k] - y) - v_hat), -U_MAX), U_MAX)
        past = [y, past[0]]
        for _ in range(SUBSTEPS):  # q' = v, v' = accel(v, u)
            k1q, k1v = v, accel(v, u)
            k2q, k2v = v + h / 2 * k1v, accel(v + h / 2 * k1v, u)
            k3q, k3v = v + h / 2 * k2v, accel(v + h / 2 * k2v, u)
            k4q, k4v = v + h * k3v, accel(v + h * k3v, u)
            q += h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return ys, us


def controller_toml() -> str:
    R = [KV * KP + KV / (2 * TS), 0.0, -KV / (2 * TS)]
    return ("# The EMPS benchmark's cascade controller (Janot, Gautier and Brunot, 2019): u(k+1) = kv·(kp·(q_g(k) − q(k))"
            " − v̂(k)),\n# v̂(k) = (q(k) − q(k−2))/(2 Ts), kp = 160.18, kv = 243.45, saturated at ±10 V. As an RS "
            "controller S u = T r − R y:\n# S = 1, T = kv·kp, R = kv·kp + kv/(2 Ts)·(1 − q⁻²), computed at k and "
            "applied at k + 1 (delay = 1).\n"
            f"[controller]\nname = \"EMPS cascade\"\nR = [{', '.join(repr(v) for v in R)}]\nS = [1.0]\n"
            f"T = [{KV * KP!r}]\nTs = {TS!r}\nu_max = {U_MAX!r}\ndelay = 1\n")


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE
    qg = reference()
    y, u = simulate(qg, NOISE * np.random.default_rng(0).standard_normal(SAMPLES))
    lines = ["k,r,y,u"] + [f"{k},{a:.10g},{b:.10g},{c:.10g}" for k, (a, b, c) in enumerate(zip(qg, y, u))]
    (out / "emps_record.csv").write_text("\n".join(lines) + "\n")
    (out / "emps_controller.toml").write_text(controller_toml())
    print(f"wrote {out / 'emps_record.csv'} ({SAMPLES} samples, {np.mean(np.abs(u) >= U_MAX):.1%} saturated) and "
          f"{out / 'emps_controller.toml'}")


if __name__ == "__main__":
    main()
