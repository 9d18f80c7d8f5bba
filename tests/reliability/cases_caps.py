"""Replay cases of issue #31's "Hangs and memory": unbounded reads (a byte cap per input kind, read in a bounded way
from any kind of file) and caps on the products of sizes that bound a command's work (checked up front, exit 2
naming the factors). Collected by cases.py; the signal, FIFO and timing tests are in test_caps.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from cases import DATA, Case, both, edit, link, model_text, write

ZERO = "/dev/zero"
TOML_CAP = "MAX_TOML_BYTES"
CSV_CAP = "MAX_CSV_BYTES"
BIG_TOML = "# padding\n" * 1_100_000  # 11 MB of comments: valid TOML, above the 10 MB cap


def padded(name: str, source: str) -> callable:
    """``name``: a copy of the standard input ``source`` with 11 MB of TOML comments after it."""
    def setup(folder: Path) -> None:
        (folder / name).write_text((folder / source).read_text() + BIG_TOML)
    return setup


def record(name: str, samples: int) -> callable:
    def setup(folder: Path) -> None:
        r = np.sign(np.sin(0.37 * np.arange(samples)) + 0.1)
        (folder / name).write_text("r,y\n" + "\n".join(f"{a:g},{0.5 * a:g}" for a in r) + "\n")
    return setup


def compressed_npz(name: str, n: int) -> callable:
    def setup(folder: Path) -> None:  # a few kB on disk, n² doubles once decompressed
        np.savez_compressed(folder / name, A=np.zeros((n, n)), B=np.ones((n, 1)), C=np.ones((1, n)), dt=0.1)
    return setup


def compressed_mat(name: str, n: int) -> callable:
    def setup(folder: Path) -> None:
        from scipy.io import savemat

        savemat(folder / name, {"A": np.zeros((n, n)), "B": np.ones((n, 1)), "C": np.ones((1, n)), "dt": 0.1},
                do_compression=True)
    return setup


def states(name: str, n: int) -> callable:
    def setup(folder: Path) -> None:
        np.savez(folder / name, A=np.eye(n) * 0.5, B=np.ones((n, 1)), C=np.ones((1, n)), dt=0.1)
    return setup


def spec_with(design: str) -> callable:
    return edit("spec.toml", "youla_order = 10", design)


def cases() -> list[Case]:
    out: list[Case] = []
    add = out.append
    identify = ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml"]

    # -- fixed-order design: the orders' programs bounded together (MAX_ORDER_WORK) ---------------------------------
    add(Case("caps-design-orders-curve", ["design", "spec.toml", "--orders", "1..40"], 2,
             ("--orders: Σ order³ × plants × templates", "exceeds the cap")))
    add(Case("caps-design-order-above-max", ["design", "spec.toml", "--order", "61"], 2, ("--order", "60")))

    # -- endless devices as inputs: refused at the cap, never read to a MemoryError --------------------------------
    for label, argv, cap in [
        ("model", ["model", ZERO], TOML_CAP),
        ("identify-model", ["identify", ZERO, "rec.csv", "--controller", "ctrl.toml"], TOML_CAP),
        ("identify-record", ["identify", "model.toml", ZERO, "--controller", "ctrl.toml"], CSV_CAP),
        ("identify-controller", ["identify", "model.toml", "rec.csv", "--controller", ZERO], TOML_CAP),
        ("design", ["design", ZERO], TOML_CAP),
        ("simulate", ["simulate", "startup", ZERO], TOML_CAP),
        ("design-dvd", ["design-dvd", ZERO], TOML_CAP),
        ("codegen", ["codegen", ZERO, "--numeric", "float", "--out-dir", "gen"], TOML_CAP),
        ("fit-scurve", ["fit-scurve", ZERO], CSV_CAP),
        ("reduce-json", ["reduce", "z.json", "--order", "1"], TOML_CAP),
        ("reduce-npz", ["reduce", "z.npz", "--order", "1"], "MAX_ARCHIVE_BYTES"),
    ]:
        setup = None
        if label.startswith("reduce"):
            setup = link(argv[1], ZERO)
        add(Case(f"caps-devzero-{label}", argv, 2, (cap, "greybox.limits"), setup=setup, timeout=40))
    add(Case("caps-devzero-actuator", ["simulate", "startup", "cfg.toml"], 2, (ZERO, TOML_CAP),
             setup=edit("cfg.toml", 'actuator = "dvd_focus_actuator.toml"', f'actuator = "{ZERO}"'), timeout=40))
    add(Case("caps-devzero-record-symlink", ["identify", "model.toml", "z.csv", "--controller", "ctrl.toml"], 2,
             ("z.csv", CSV_CAP), setup=link("z.csv", ZERO), timeout=40))
    add(Case("caps-devzero-model-symlink", ["model", "m.toml"], 2, ("m.toml", TOML_CAP), setup=link("m.toml", ZERO)))

    # -- regular files above the document cap: refused by their size, naming it -------------------------------
    for label, argv, name, source in [
        ("model", ["model", "big.toml"], "big.toml", "model.toml"),
        ("spec", ["design", "big.toml"], "big.toml", "spec.toml"),
        ("config", ["simulate", "startup", "big.toml"], "big.toml", "cfg.toml"),
        ("controller", ["identify", "model.toml", "rec.csv", "--controller", "big.toml"], "big.toml", "ctrl.toml"),
        ("actuator", ["simulate", "startup", "cfg.toml"], "dvd_focus_actuator.toml", "dvd_focus_actuator.toml"),
    ]:
        setup = padded(name, source)
        add(Case(f"caps-bigtoml-{label}", argv, 2, (name, "bytes, more than the cap of 10 MB", TOML_CAP),
                 setup=setup))
    add(Case("caps-bigjson-reduce", ["reduce", "big.json", "--order", "1"], 2, ("big.json", TOML_CAP),
             setup=write("big.json", '{"R": [1], "S": [1], "pad": "' + "x" * 10_100_000 + '"}')))

    # -- archives whose arrays are far larger than their files ------------------------------------------------
    add(Case("caps-npz-bomb", ["reduce", "bomb.npz", "--order", "1"], 2, ("bomb.npz", "A is 4000×4000", "MAX_STATE_SPACE"),
             setup=compressed_npz("bomb.npz", 4000)))
    add(Case("caps-mat-bomb", ["reduce", "bomb.mat", "--order", "1"], 2, ("bomb.mat", "A is 4000×4000", "MAX_STATE_SPACE"),
             setup=compressed_mat("bomb.mat", 4000)))
    add(Case("caps-reduce-states", ["reduce", "s.npz", "--order", "2"], 2, ("states", "1001", "1 000"),
             setup=states("s.npz", 1001)))

    # -- products of sizes: each within its own cap, their product is not ----------------------------------------
    for label, design, fragment in [
        ("design-at-both-caps", "youla_order = 500\ngrid_points = 20000", "500 × 20000"),
        ("design-just-over", "youla_order = 200\ngrid_points = 10001", "200 × 10001"),
        ("design-wide-q", "youla_order = 400\ngrid_points = 6000", "400 × 6000"),
    ]:
        add(Case(f"caps-{label}", ["design", "spec.toml"], 2, ("youla_order × grid_points", fragment, "2 000 000"),
                 setup=spec_with(design)))
    add(Case("caps-identify-delay-samples", ["identify", "m.toml", "long.csv", "--controller", "ctrl.toml"], 2,
             ("delay × samples × --passes", "1000 × 300001 × 1 = 300 001 000", "300 000 000"),
             setup=both(write("m.toml", model_text(delay="1000")), record("long.csv", 300_001)), timeout=60))
    add(Case("caps-identify-delay-passes", identify[:2] + ["long.csv"] + identify[3:] + ["--passes", "4"], 2,
             ("delay × samples × --passes", "400 × 200000 × 4 = 320 000 000"),
             setup=both(edit("model.toml", "delay = 0", "delay = 400"), record("long.csv", 200_000)), timeout=60))
    add(Case("caps-psd-frequencies-duration", ["simulate", "psd", "cfg.toml"], 2,
             ("[psd]", "f_rot_hz entries × duration_s × fs_hz", "40 000 000"),
             setup=_psd(f_rot="[15.0, 20.0, 33.0]", duration="200.0")))
    add(Case("caps-psd-many-frequencies", ["simulate", "psd", "cfg.toml"], 2,
             ("f_rot_hz entries × duration_s × fs_hz",),
             setup=_psd(f_rot="[" + ", ".join(f"{10 + k * 0.5:g}" for k in range(60)) + "]", duration="10.0")))
    # -- products of a model's sizes: Γ'θ, a recursive identification's step and run, an output-error fit --------
    add(Case("caps-model-gamma-jacobian", ["model", "big.toml"], 2,
             ("big.toml", "Γ(θ) coefficients (states + outputs × inputs × states)", "8224 × 256", "2 000 000",
              "32 states, 16 outputs × 16 inputs"),
             setup=write("big.toml", dense_model(32, 256, 16, 16))))
    add(Case("caps-identify-step-work", ["identify", "m.toml", "long.csv", "--controller", "ctrl.toml"], 2,
             ("step work", "states = 16", "free parameters = 16", "1 114 368", "200 000"),
             setup=both(write("m.toml", dense_model(16, 16)), record("long.csv", 3000))))
    add(Case("caps-identify-step-runs", ["identify", "m8.toml"] + identify[2:] + ["--passes", "2000"], 2,
             ("step work × samples × --passes", "148480 × 400 × 2000", "100 000 000 000", "states 8"),
             setup=write("m8.toml", dense_model(8, 32))))
    oe = ["identify", "model.toml", "long.csv", "--controller", "ctrl.toml", "--algorithm", "oe"]
    add(Case("caps-oe-work", oe + ["--starts", "100", "--max-iter", "10000"], 2,
             ("samples × outputs × parameters × --starts × --max-iter", "3000 × 1 × 4 × 100 × 10000", "400 000 000"),
             setup=record("long.csv", 3000)))
    add(Case("caps-oe-default-at-the-sample-cap", oe + ["--starts", "1", "--max-iter", "200"], 2,
             ("samples × outputs × parameters × --starts × --max-iter", "1000000 × 1 × 4 × 1 × 200"),
             setup=record("long.csv", 1_000_000), timeout=90))
    add(Case("caps-oe-starts", oe + ["--starts", "100", "--max-iter", "10"], 2,
             ("samples × outputs × --starts", "30000 × 1 × 100", "1 000 000"), setup=record("long.csv", 30_000)))
    add(Case("caps-scurve-exact", ["fit-scurve", "big.csv", "--hessian", "exact", "--candidates", "7", "--free",
                                   "gain,offset,dz0_um"], 2,
             ("big.csv: --hessian = exact", "points (rows, × 2 with the sum) × --candidates on all the points", "30000 × 7",
              "200 000"), setup=scurve("big.csv", 30_000)))
    robust = (DATA / "robust_example.toml").read_text()
    add(Case("caps-robustness-plants-order", ["design", "rob.toml"], 2,
             ("[robustness] plants × closed-loop order³", "20000 × ", "80 000 000 000"),
             setup=both(write("servo_plant.toml", (DATA / "servo_plant.toml").read_text()),
                        write("rob.toml", robust.replace('method = "grid"\npoints = 3', 'method = "monte_carlo"\n'
                                                         'samples = 20000').replace("youla_order = 6",
                                                                                    "youla_order = 200")))))
    add(Case("caps-robust-iterations", ["design", "spec.toml"], 2,
             ("(robust_iterations + 1) × (1 + [[plant.check]] plants) × templates × youla_order × grid_points",
              "101 × 2 × 4 × 100 × 2000", "30 000 000"),
             setup=edit("spec.toml", "youla_order = 10\nrobust = false",
                        "youla_order = 100\nrobust = true\nrobust_iterations = 100\ngrid_points = 2000")))
    add(Case("caps-robust-program", ["design", "spec.toml"], 2,
             ("(1 + [[plant.check]] plants) × templates × youla_order × grid_points", "2 × 4 × 200 × 10000",
              "8 000 000"),
             setup=edit("spec.toml", "youla_order = 10\nrobust = false",
                        "youla_order = 200\nrobust = true\nrobust_iterations = 1\ngrid_points = 10000")))
    return out


def dense_model(states: int, parameters: int, inputs: int = 1, outputs: int = 1) -> str:
    """A discrete model whose A, B and C are dense in its parameters (the worst case of Γ'θ's symbolic work)."""
    names = [f"p{k}" for k in range(parameters)]

    def matrix(rows, cols, first, diagonal=False):
        cells = [[f"0.5 + {names[(i * cols + j + first) % parameters]}" if diagonal and i == j else
                  f"0.01 * {names[(i * cols + j + first) % parameters]}" for j in range(cols)] for i in range(rows)]
        return "[" + ", ".join("[" + ", ".join(f'"{c}"' for c in row) + "]" for row in cells) + "]"

    return ("[model]\ntime = \"discrete\"\n[parameters]\n" + "".join(f"{n} = 0.01\n" for n in names)
            + f"[matrices]\nA = {matrix(states, states, 0, True)}\nB = {matrix(states, inputs, 1)}\n"
            + f"C = {matrix(outputs, states, 2)}\n")


def scurve(name: str, points: int) -> callable:
    def setup(folder: Path) -> None:
        d = np.loadtxt(folder / "scurve_example.csv", delimiter=",", skiprows=1)
        z = np.linspace(d[0, 0], d[-1, 0], points)
        e = np.interp(z, d[:, 0], d[:, 1])
        (folder / name).write_text("dz_um,e_F\n" + "\n".join(f"{a:.6f},{b:.6g}" for a, b in zip(z, e)) + "\n")
    return setup


def _psd(f_rot: str, duration: str) -> callable:
    def setup(folder: Path) -> None:
        text = (folder / "cfg.toml").read_text()
        head, _, tail = text.partition("\n[psd]\n")  # the table's header line, not a comment naming it
        head += "\n"
        lines = ("\n" + tail).split("\n")
        for k, line in enumerate(lines):
            if line.startswith("f_rot_hz"):
                lines[k] = f"f_rot_hz = {f_rot}"
            elif line.startswith("duration_s"):
                lines[k] = f"duration_s = {duration}"
            elif line.startswith("["):
                break
        (folder / "cfg.toml").write_text(head + "[psd]" + "\n".join(lines))
    return setup
