"""The replay table: bad (and a few good) command lines for every subcommand, by class of failure.

Each case runs in a folder holding the standard inputs of :func:`standard_inputs` plus whatever its ``setup`` writes.
``expect`` is the exit code; ``fragments`` must appear in the one stderr line; ``absent`` are files that must not exist
afterwards (no partial output), ``present`` files that must.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data"
R = [0.8659, -1.2763, 0.5204]
S = [1, -0.6283, -0.3717]


@dataclass
class Case:
    id: str
    argv: list[str]
    expect: int
    fragments: tuple[str, ...] = ()
    setup: Callable[[Path], None] | None = None
    absent: tuple[str, ...] = ()
    present: tuple[str, ...] = ()
    timeout: int = 60
    changes_inputs: bool = False  # the case is about a file it rewrites on purpose (none so far)
    extra: dict = field(default_factory=dict)


def standard_inputs(folder: Path, design_json: dict) -> None:
    """model.toml, ctrl.toml, ctrl.json, rec.csv, s.csv, spec.toml, cfg.toml (+ actuator and S-curve), x.npz, c.json."""
    shutil.copy(DATA / "seed_plant.toml", folder / "model.toml")
    (folder / "ctrl.toml").write_text(f"[controller]\nR = {R}\nS = {S}\n")
    (folder / "ctrl.json").write_text(json.dumps({"R": R, "S": S, "Ts": 1.0}))
    rng = np.random.default_rng(1)
    r = np.repeat(np.sign(rng.standard_normal(200)), 2)
    y = np.convolve(r, [0, 0.5, 0.3, 0.1])[: r.size] + 0.01 * rng.standard_normal(r.size)
    (folder / "rec.csv").write_text("r,y\n" + "\n".join(f"{a:g},{b:.6g}" for a, b in zip(r, y)) + "\n")
    shutil.copy(DATA / "scurve_example.csv", folder / "s.csv")
    shutil.copy(DATA / "design_example.toml", folder / "spec.toml")
    for name in ("dvd_pickup.toml", "dvd_focus_actuator.toml", "dvd_radial_actuator.toml", "scurve_example.csv"):
        shutil.copy(DATA / name, folder / name)
    os.rename(folder / "dvd_pickup.toml", folder / "cfg.toml")
    A = np.diag([0.9, 0.8, -0.5, 0.3, 0.6, 0.2])
    A[0, 1] = 0.1
    np.savez(folder / "x.npz", A=A, B=np.ones((6, 1)), C=np.arange(1.0, 7.0)[None, :], D=np.zeros((1, 1)), dt=0.1)
    (folder / "c.json").write_text(json.dumps(design_json))


def write(name: str, text: str | bytes) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return setup


def edit(name: str, old: str, new: str) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        text = (folder / name).read_text()
        assert old in text, (name, old)
        (folder / name).write_text(text.replace(old, new, 1))
    return setup


def both(*steps) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        for step in steps:
            step(folder)
    return setup


def npz(name: str, **arrays) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        np.savez(folder / name, **arrays)
    return setup


def link(name: str, target: str) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        os.symlink(target, folder / name)
    return setup


MODEL = """[model]
time = "discrete"
delay = {delay}
[parameters]
a = {value}
[matrices]
A = [["a"]]
B = [[1]]
C = [[1]]
"""


def model_text(delay="0", value="0.5") -> str:
    return MODEL.format(delay=delay, value=value)


def spec_text(design: str = "", plant: str = 'Ts = 0.05\ndelay = 2\nA = [1, -1.5, 0.7]\nB = [1.0, 0.5]', extra: str = ""
              ) -> str:
    return f"[plant]\n{plant}\n\n[design]\npoles = [{{ z = 0.5, multiplicity = 3 }}]\n{design}\n{extra}"


DEEP_TOML = "a = " + "[" * 5000 + "]" * 5000 + "\n"
DEEP_JSON = "[" * 100000 + "]" * 100000
BIG_INT = "1" + "0" * 400
BOM = "\ufeff"


def config(**sections) -> Callable[[Path], None]:
    """A pick-up configuration c2.toml: the shipped actuator and S-curve, plus ``sections`` (section → {key: value},
    a subsection by its dotted name, "focus.startup")."""
    from greybox.modelfile import model_to_toml

    doc = {"focus": {"actuator": "dvd_focus_actuator.toml", "scurve": {"csv": "scurve_example.csv"}}}
    for name, keys in sections.items():
        table = doc
        for part in name.split("."):
            table = table.setdefault(part, {})
        table.update(keys)
    return write("c2.toml", model_to_toml(doc))


def cases() -> list[Case]:
    out: list[Case] = []
    add = out.append

    # -- data loss: an output that is an input, a special target -------------------------------------------------
    add(Case("loss-model-json-is-input", ["model", "model.toml", "--json", "model.toml"], 2, ("is the input",)))
    add(Case("loss-model-json-symlink", ["model", "model.toml", "--json", "l.toml"], 2, ("is the input",),
             setup=link("l.toml", "model.toml")))
    add(Case("loss-model-json-dotdot", ["model", "model.toml", "--json", "sub/../model.toml"], 2, ("is the input",),
             setup=write("sub/keep", "x")))
    add(Case("loss-model-json-plot-same", ["model", "model.toml", "--json", "o.png", "--plot", "o.png"], 2,
             ("same file",), absent=("o.png",)))
    add(Case("loss-fit-json-is-input", ["fit-scurve", "s.csv", "--json", "s.csv"], 2, ("is the input",)))
    add(Case("loss-fit-plot-is-input", ["fit-scurve", "s.csv", "--sensitivity-plot", "s.csv"], 2, ("format",)))
    add(Case("loss-identify-json-record", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml",
                                           "--json", "rec.csv"], 2, ("is the input",)))
    add(Case("loss-identify-json-controller", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml",
                                               "--json", "ctrl.toml"], 2, ("is the input",)))
    add(Case("loss-identify-json-model", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml",
                                          "--json", "./model.toml"], 2, ("is the input",)))
    add(Case("loss-reduce-output-is-input", ["reduce", "x.npz", "--order", "3", "--npz", "x.npz"], 2,
             ("is the input",)))
    add(Case("loss-reduce-json-is-input", ["reduce", "c.json", "--order", "3", "--json", "c.json"], 2,
             ("is the input",)))
    add(Case("loss-design-json-spec", ["design", "spec.toml", "--json", "spec.toml"], 2, ("is the input",)))
    add(Case("loss-design-json-plant-model", ["design", "m.toml", "--json", "model.toml"], 2, ("is the input",),
             setup=write("m.toml", spec_text(plant='model = "model.toml"'))))
    add(Case("loss-simulate-json-actuator", ["simulate", "startup", "cfg.toml", "--json", "dvd_focus_actuator.toml"],
             2, ("is the input",)))
    add(Case("loss-simulate-json-radial-actuator", ["simulate", "track-capture", "cfg.toml", "--json",
                                                    "dvd_radial_actuator.toml"], 2, ("is the input",)))
    add(Case("loss-design-dvd-json-radial-actuator", ["design-dvd", "cfg.toml", "--loop", "radial", "--json",
                                                      "dvd_radial_actuator.toml"], 2, ("is the input",)))
    add(Case("loss-simulate-json-scurve", ["simulate", "psd", "cfg.toml", "--json", "scurve_example.csv"], 2,
             ("is the input",)))
    add(Case("loss-simulate-plot-controller", ["simulate", "startup", "cfg.toml", "--controller", "ctrl.json",
                                               "--plot", "ctrl.json"], 2, ("format",)))
    add(Case("loss-case-study-report-config", ["case-study", "dvd", "cfg.toml", "--report", "cfg.toml"], 2,
             ("is the input",)))
    add(Case("loss-case-study-out-dir-overlaps-input", ["case-study", "dvd", "cfg.toml", "--out-dir", ".",
                                                        "--controller", "case_study.json"], 2, ("is the input",),
             setup=write("case_study.json", json.dumps({"R": [1.0], "S": [1.0], "Ts": 1 / 88200}))))
    add(Case("loss-batch-summary-is-input", ["fit-scurve", "d", "--out-dir", "d"], 2, ("is the input",),
             setup=both(write("d/summary.csv", "dz_um,e_F\n"), lambda f: shutil.copy(f / "s.csv", f / "d" / "a.csv"))))
    add(Case("loss-batch-json-is-input", ["fit-scurve", "d/a.csv", "d/b.json", "--out-dir", "d"], 2,
             ("is the input",), setup=both(lambda f: (f / "d").mkdir(), lambda f: shutil.copy(f / "s.csv", f / "d/a.csv"),
                                           lambda f: shutil.copy(f / "s.csv", f / "d/b.json"))))
    add(Case("loss-model-json-dev-full", ["model", "model.toml", "--json", "/dev/full"], 1, ("disk is full",)))
    add(Case("ok-model-json-dev-null", ["model", "model.toml", "--json", "/dev/null"], 0))
    add(Case("ok-model-json-stdout", ["model", "model.toml", "--json", "-"], 0, extra={"stdout": '"gamma"'}))
    add(Case("ok-model-json-through-symlink", ["model", "model.toml", "--json", "l.json"], 0, present=("out.json",),
             setup=both(write("out.json", "old"), link("l.json", "out.json")), extra={"symlink": "l.json"}))
    add(Case("loss-output-folder-missing", ["model", "model.toml", "--json", "nowhere/o.json"], 2, ("does not exist",)))
    add(Case("loss-output-is-directory", ["model", "model.toml", "--json", "sub"], 2, ("directory",),
             setup=write("sub/keep", "x")))
    add(Case("loss-out-dir-is-file", ["fit-scurve", "s.csv", "scurve_example.csv", "--out-dir", "model.toml"], 2,
             ("not a folder",)))

    # -- sizes: every cap before any allocation ------------------------------------------------------------------
    add(Case("cap-identify-delay-longer-than-record", ["identify", "m.toml", "rec.csv", "--controller", "ctrl.toml"], 2,
             ("memory",), setup=write("m.toml", model_text("900")), timeout=20))
    add(Case("cap-design-delay-sylvester", ["design", "d.toml"], 2, ("Sylvester",),
             setup=write("d.toml", spec_text(plant="Ts = 0.05\ndelay = 999\nA = [1, -0.5]\nB = [1.0]"))))
    for delay in ("100000", "1000000000", BIG_INT):
        add(Case(f"cap-model-delay-{len(delay)}", ["model", "m.toml"], 2, ("delay",), setup=write("m.toml",
                                                                                              model_text(delay))))
        add(Case(f"cap-identify-delay-{len(delay)}", ["identify", "m.toml", "rec.csv", "--controller", "ctrl.toml"],
                 2, ("delay",), setup=write("m.toml", model_text(delay))))
    big = "[" + ", ".join(["[" + ", ".join(["0"] * 100) + "]"] * 100) + "]"
    add(Case("cap-model-states", ["model", "m.toml"], 2, ("cap",),
             setup=write("m.toml", f'[model]\ntime = "discrete"\n[matrices]\nA = {big}\nB = {big}\nC = {big}\n')))
    params = "\n".join(f"p{i} = 1.0" for i in range(300))
    add(Case("cap-model-parameters", ["model", "m.toml"], 2, ("cap",),
             setup=write("m.toml", f'[model]\ntime = "discrete"\n[parameters]\n{params}\n[matrices]\nA = [[0.5]]\n'
                                   'B = [[1]]\nC = [[1]]\n')))
    add(Case("cap-identify-controller-coefficients", ["identify", "model.toml", "rec.csv", "--controller", "k.toml"],
             2, ("cap",), setup=write("k.toml", "[controller]\nR = [" + ", ".join(["0.1"] * 200000) + "]\nS = [1]\n")))
    add(Case("cap-identify-passes", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml", "--passes",
                                     "1000000000"], 2, ("cap",)))
    for key, value in [("youla_order", "1000000"), ("grid_points", "1000000000"), ("reduce_to", "100000"),
                       ("robust_iterations", "100000")]:
        add(Case(f"cap-design-{key}", ["design", "d.toml"], 2, (key,), setup=write("d.toml", spec_text(f"{key} = {value}"))))
    add(Case("cap-design-delay", ["design", "d.toml"], 2, ("delay",),
             setup=write("d.toml", spec_text(plant="Ts = 0.05\ndelay = 100000\nA = [1, -0.5]\nB = [1.0]"))))
    add(Case("cap-design-A-coefficients", ["design", "d.toml"], 2, ("cap",),
             setup=write("d.toml", spec_text(plant="Ts = 0.05\nA = [1" + ", 0" * 5000 + "]\nB = [1.0]"))))
    add(Case("cap-design-multiplicity", ["design", "d.toml"], 2, ("multiplicity",),
             setup=write("d.toml", spec_text().replace("multiplicity = 3", "multiplicity = 1000000"))))
    add(Case("cap-design-internal-model-harmonics", ["design", "d.toml"], 2, ("harmonics",),
             setup=write("d.toml", spec_text("internal_model = [{ frequency_hz = 0.1, harmonics = 100000 }]"))))
    add(Case("cap-design-robustness-samples", ["design", "d.toml"], 2, ("samples",), setup=write("d.toml", spec_text(
        plant='model = "model.toml"', extra='[robustness]\nmethod = "monte_carlo"\nsamples = 100000000\n'
        '[robustness.parameters]\ntheta1 = {min=0, max=1}'))))
    for section, key, value in [("psd", "duration_s", 1e6), ("focus.startup", "duration_s", 1e5),
                                ("focus.jump", "duration_s", 1e5), ("sampling", "computation_delay", 10**9),
                                ("robustness", "points", 200), ("focus.designed", "youla_order", 10**6),
                                ("psd", "segment_samples", 10**9)]:
        add(Case(f"cap-simulate-{section}-{key}", ["simulate", "psd", "c2.toml"], 2, (key,),
                 setup=config(**{section: {key: value}})))
    radial = {"actuator": "dvd_radial_actuator.toml"}
    for procedure, section, key, value in [("track-jump", "radial.jump", "tracks", 10**6),
                                           ("track-jump", "radial.jump", "duration_s", 1e5),
                                           ("track-capture", "radial.capture", "duration_s", 1e5),
                                           ("radial-psd", "radial.designed", "youla_order", 10**6)]:
        add(Case(f"cap-simulate-{section}-{key}", ["simulate", procedure, "c2.toml"], 2, (key,),
                 setup=config(radial=radial, **{section: {key: value}})))
    add(Case("message-radial-without-actuator", ["simulate", "track-capture", "c2.toml"], 2, ("[radial] actuator",),
             setup=config()))
    add(Case("message-radial-jump-too-fast-to-count", ["simulate", "track-jump", "c2.toml"], 2, ("too fast to count",),
             setup=config(radial=radial, **{"radial.jump": {"max_jump_speed_um_per_s": 50000.0}})))
    add(Case("cap-csv-cell", ["fit-scurve", "c.csv"], 2, ("line 2",), setup=write("c.csv", "dz_um,e_F\n" + "1" * 200000
                                                                                  + ",0.1\n")))
    add(Case("cap-csv-cell-long-number", ["identify", "model.toml", "c.csv", "--controller", "ctrl.toml"], 2,
             ("characters",), setup=write("c.csv", "r,y\n" + "1" * 1000 + ",0\n")))
    add(Case("cap-reduce-order-above", ["reduce", "x.npz", "--order", "100"], 2, ("order",)))
    add(Case("cap-jobs", ["fit-scurve", "s.csv", "scurve_example.csv", "--jobs", "0"], 2, ("--jobs",)))

    # -- silently accepted before: now input errors --------------------------------------------------------------
    add(Case("accept-pole-above-nyquist", ["design", "d.toml"], 2, ("Nyquist",), setup=write("d.toml", spec_text().replace(
        "poles = [{ z = 0.5, multiplicity = 3 }]", "poles = [{ frequency_hz = 30.0, damping = 0.7 }, { z = 0.5 }]"))))
    add(Case("accept-template-above-nyquist", ["design", "d.toml"], 2, ("Nyquist",), setup=write("d.toml", spec_text(
        "youla_order = 4", extra="[[template]]\nfunction = \"Syp\"\nupper_db = 6.0\nf_min_hz = 50.0\n"))))
    add(Case("accept-identify-zero-record", ["identify", "model.toml", "z.csv", "--controller", "ctrl.toml"], 2,
             ("no excitation",), setup=write("z.csv", "r,y\n" + "0,0\n" * 400)))
    add(Case("accept-identify-constant-record", ["identify", "model.toml", "z.csv", "--controller", "ctrl.toml"], 2,
             ("no excitation",), setup=write("z.csv", "r,y\n" + "1,0.5\n" * 400)))
    add(Case("accept-identify-controller-Ts", ["identify", "model.toml", "rec.csv", "--controller", "k.json"], 2,
             ("Ts",), setup=write("k.json", json.dumps({"R": R, "S": S, "Ts": 0.01}))))
    add(Case("accept-controller-Ts-string", ["identify", "model.toml", "rec.csv", "--controller", "k.json"], 2,
             ("Ts",), setup=write("k.json", json.dumps({"R": R, "S": S, "Ts": "fast"}))))
    add(Case("accept-npz-complex", ["reduce", "y.npz", "--order", "1"], 2, ("complex",),
             setup=npz("y.npz", A=np.eye(2) * (0.5 + 0.1j), B=np.ones((2, 1)), C=np.ones((1, 2)))))
    for dt in (-1.0, float("nan")):
        add(Case(f"accept-npz-dt-{dt}", ["reduce", "y.npz", "--order", "1"], 2, ("dt",),
                 setup=npz("y.npz", A=np.eye(2) * 0.5, B=np.ones((2, 1)), C=np.ones((1, 2)), dt=dt)))
    add(Case("accept-npz-dt-empty", ["reduce", "y.npz", "--order", "1"], 2, ("dt",),
             setup=npz("y.npz", A=np.eye(2) * 0.5, B=np.ones((2, 1)), C=np.ones((1, 2)), dt=np.array([]))))
    add(Case("accept-csv-underscore", ["identify", "model.toml", "u.csv", "--controller", "ctrl.toml"], 2,
             ("1_0", "not a number"), setup=write("u.csv", "r,y\n1_0,1\n")))
    add(Case("accept-csv-infinity", ["fit-scurve", "u.csv"], 2, ("not finite",),
             setup=write("u.csv", "dz_um,e_F\n1,infinity\n")))
    add(Case("accept-literal-bracket-name", ["fit-scurve", "data[1].csv", "--json", "o.json"], 0, present=("o.json",),
             setup=lambda f: shutil.copy(f / "s.csv", f / "data[1].csv"), timeout=120))

    # -- internal errors where the input is at fault -------------------------------------------------------------
    add(Case("internal-model-big-int", ["model", "m.toml"], 2, ("a",), setup=write("m.toml", model_text(value=BIG_INT))))
    add(Case("internal-spec-big-int-Ts", ["design", "d.toml"], 2, ("Ts",),
             setup=write("d.toml", spec_text(plant=f"Ts = {BIG_INT}\nA = [1, -0.5]\nB = [1.0]"))))
    add(Case("internal-config-big-int", ["simulate", "psd", "c2.toml"], 2, ("fs_hz",),
             setup=both(config(), lambda f: (f / "c2.toml").write_text(f"[sampling]\nfs_hz = {BIG_INT}\n"
                                                                       + (f / "c2.toml").read_text()))))
    for command in (["model", "deep.toml"], ["design", "deep.toml"], ["simulate", "psd", "deep.toml"]):
        add(Case(f"internal-deep-toml-{command[0]}", command, 2, ("nested too deeply",), setup=write("deep.toml",
                                                                                                    DEEP_TOML)))
    add(Case("internal-deep-json-controller", ["identify", "model.toml", "rec.csv", "--controller", "deep.json"], 2,
             ("invalid JSON",), setup=write("deep.json", DEEP_JSON)))
    add(Case("internal-deep-json-reduce", ["reduce", "deep.json", "--order", "1"], 2, ("invalid JSON",),
             setup=write("deep.json", DEEP_JSON)))
    for name, doc in [("list", "[1, 2]"), ("scalar", "3"), ("null", "null"), ("string", '"R"')]:
        add(Case(f"internal-controller-json-{name}", ["identify", "model.toml", "rec.csv", "--controller", "k.json"], 2,
                 ("k.json",), setup=write("k.json", doc)))
        add(Case(f"internal-reduce-json-{name}", ["reduce", "k.json", "--order", "1"], 2, ("k.json",),
                 setup=write("k.json", doc)))
    add(Case("internal-mimo-controller-shapes", ["identify", "two.toml", "rec2.csv", "--controller", "K.toml",
                                                 "--algorithm", "mimo"], 2, ("[controller]",), setup=both(
        write("two.toml", '[model]\ntime = "discrete"\n[parameters]\na = 0.5\n[matrices]\nA = [["a", 0], [0, 0.3]]\n'
                          'B = [[1, 0], [0, 1]]\nC = [[1, 0], [0, 1]]\n'),
        write("rec2.csv", "r1,r2,y1,y2\n" + "".join(f"{(-1) ** (k // 3)},{(-1) ** (k // 5)},0.1,0.2\n"
                                                     for k in range(200))),
        write("K.toml", "[controller]\nA = [[0.5]]\nB = [[1, 2, 3]]\nC = [[1], [1]]\nD = [[0.1, 0], [0, 0.1]]\n"))))
    for label, change in [("Ts-string", ('"Ts": 0.05', '"Ts": "fast"')), ("Ts-zero", ('"Ts": 0.05', '"Ts": 0')),
                          ("Ts-negative", ('"Ts": 0.05', '"Ts": -0.05')), ("HS-string", ('"HS": [', '"HS": "x", "y": ['))]:
        add(Case(f"internal-reduce-{label}", ["reduce", "k.json", "--order", "3"], 2, ("k.json",),
                 setup=lambda f, change=change: (f / "k.json").write_text(
                     (f / "c.json").read_text().replace(*change, 1))))
    add(Case("internal-unsupported-plot-extension", ["model", "model.toml", "--plot", "bode.xyz"], 2,
             ("unsupported figure format",), absent=("bode.xyz",)))
    add(Case("internal-extreme-csv-values", ["fit-scurve", "e.csv"], 2, (),
             setup=write("e.csv", "dz_um,e_F\n" + "".join(f"{k},{1e308 if k % 2 else -1e308}\n" for k in range(40)))))
    add(Case("internal-model-bool-Ts", ["model", "m.toml"], 2, ("Ts",), setup=write(
        "m.toml", '[model]\ntime = "continuous"\nTs = true\n[matrices]\nF = [[-1]]\nG = [[1]]\nC = [[1]]\n')))

    # -- messages --------------------------------------------------------------------------------------------------
    add(Case("message-long-coefficient-list", ["design", "d.toml"], 2, ("[plant].B",), setup=write("d.toml", spec_text(
        plant="Ts = 0.05\nA = [1, -0.5]\nB = [" + ", ".join(["1.0"] * 900 + ['"x"']) + "]")), extra={"max_len": 450}))
    add(Case("message-long-expression", ["model", "m.toml"], 2, ("…",), setup=write("m.toml", model_text().replace(
        'A = [["a"]]', 'A = [["' + "a + " * 500 + 'a)"]]')), extra={"max_len": 450}))
    add(Case("message-prefix-once", ["design", "d.toml"], 2, ("[[template]] 0.upper_db",), setup=write(
        "d.toml", spec_text(extra='[[template]]\nfunction = "Syp"\nupper_db = "high"\n')), extra={"once": "d.toml"}))
    add(Case("message-text-as-npz", ["reduce", "t.npz", "--order", "1"], 2, ("not a numpy .npz archive",),
             setup=write("t.npz", "hello\n")))
    add(Case("ok-bom-toml", ["model", "b.toml"], 0, setup=lambda f: (f / "b.toml").write_text(
        BOM + (f / "model.toml").read_text(), encoding="utf-8")))
    add(Case("ok-bom-csv", ["identify", "model.toml", "b.csv", "--controller", "ctrl.toml"], 0,
             setup=lambda f: (f / "b.csv").write_text(BOM + (f / "rec.csv").read_text(), encoding="utf-8")))
    add(Case("message-unstable-controller-startup", ["simulate", "startup", "cfg.toml", "--controller", "k.toml"], 2,
             ("does not stabilise",), setup=write("k.toml", "[controller]\nR = [-5.0]\nS = [1.0]\nTs = "
                                                  f"{1 / 88200!r}\n")))

    # -- malformed inputs, every reader ------------------------------------------------------------------------------
    garbage = {"missing": None, "empty": "", "binary": b"\x00\xff\xfe\x89PNG\r\n", "not-utf8": b"a = \xff\xfe\n",
               "invalid": "[[[ nope", "directory": "DIR"}

    def broken(name: str, kind: str):
        content = garbage[kind]
        if content is None:
            return None
        if content == "DIR":
            return lambda f: (f / name).mkdir()
        return write(name, content)

    commands = {
        "model": (["model", "bad.toml"], "bad.toml"),
        "design": (["design", "bad.toml"], "bad.toml"),
        "simulate": (["simulate", "startup", "bad.toml"], "bad.toml"),
        "case-study": (["case-study", "dvd", "bad.toml", "--out-dir", "o"], "bad.toml"),
        "fit-scurve": (["fit-scurve", "bad.csv"], "bad.csv"),
        "identify-model": (["identify", "bad.toml", "rec.csv", "--controller", "ctrl.toml"], "bad.toml"),
        "identify-data": (["identify", "model.toml", "bad.csv", "--controller", "ctrl.toml"], "bad.csv"),
        "identify-controller": (["identify", "model.toml", "rec.csv", "--controller", "bad.toml"], "bad.toml"),
        "reduce-json": (["reduce", "bad.json", "--order", "1"], "bad.json"),
        "reduce-npz": (["reduce", "bad.npz", "--order", "1"], "bad.npz"),
        "simulate-controller": (["simulate", "startup", "cfg.toml", "--controller", "bad.json"], "bad.json"),
    }
    for label, (argv, name) in commands.items():
        for kind in garbage:
            if kind == "empty" and label in ("model", "design", "simulate", "identify-model"):
                fragments = (name,)  # an empty TOML document is valid TOML: the missing section is named
            else:
                fragments = (name,)
            add(Case(f"malformed-{label}-{kind}", argv, 2, fragments, setup=broken(name, kind)))

    # wrong types and unknown keys, each file format
    for label, text, fragment in [
        ("model-unknown-section", model_text() + "[extra]\nx = 1\n", "unknown key 'extra'"),
        ("model-matrix-shape", model_text().replace("B = [[1]]", "B = [[1, 2], [3, 4]]"), "expected"),
        ("model-eval-attempt", model_text().replace('A = [["a"]]', 'A = [["__import__(\'os\').system(\'x\')"]]'),
         "not allowed"),
        ("model-lambda", model_text().replace('A = [["a"]]', 'A = [["(lambda: 1)()"]]'), "not allowed"),
        ("model-attribute", model_text().replace('A = [["a"]]', 'A = [["a.real"]]'), "not allowed"),
        ("model-string-delay", model_text(delay='"1"'), "delay"),
        ("model-negative-delay", model_text(delay="-1"), "delay"),
        ("model-float-delay", model_text(delay="1.5"), "delay"),
        ("model-nan-value", model_text(value="nan"), "finite"),
        ("model-bool-value", model_text(value="true"), "number"),
    ]:
        add(Case(f"types-{label}", ["model", "m.toml"], 2, (fragment,), setup=write("m.toml", text)))
    for label, design, fragment in [
        ("youla-string", 'youla_order = "ten"', "youla_order"), ("youla-negative", "youla_order = -1", "youla_order"),
        ("robust-number", "robust = 1", "robust"), ("objective-unknown", 'objective = "best"', "objective"),
        ("unknown-key", "speed = 3", "unknown key 'speed'"), ("HS-not-monic", "HS = [2, -1]", "HS"),
        ("HS-empty", "HS = []", "HS"), ("poles-not-list", 'poles = "fast"', "poles"),
        ("grid-small", "grid_points = 3", "grid_points"), ("band-one", "objective_band_hz = [1.0]", "objective_band_hz"),
    ]:
        add(Case(f"types-design-{label}", ["design", "d.toml"], 2, (fragment,),
                 setup=write("d.toml", spec_text(design).replace("poles = [{ z = 0.5, multiplicity = 3 }]\n", "")
                             if label == "poles-not-list" else spec_text(design))))
    for label, section, keys, fragment in [
        ("fs-negative", "sampling", {"fs_hz": -1.0}, "fs_hz"),
        ("delay-float", "sampling", {"computation_delay": 1.5}, "computation_delay"),
        ("unknown-key", "psd", {"f_rot": [15.0]}, "unknown key 'f_rot'"),
        ("ramp-order", "focus.startup", {"ramp_V": [1.0, 0.0]}, "ramp_V"),
        ("controller-choice", "focus.startup", {"controller": "best"}, "controller"),
        ("band-above-nyquist", "focus.designed", {"band_hz": [12.0, 1e9]}, "band_hz"),
        ("harmonics-string", "disc", {"harmonics": "many"}, "harmonics"),
        ("settle-longer", "psd", {"settle_s": 5.0}, "settle_s"),
        ("unknown-section", "extra", {"x": 1}, "unknown section"),
        ("scurve-both", "focus.scurve", {"parameters": {"gain": 1.0}}, "exactly one"),
        ("actuator-missing", "focus", {"actuator": "nowhere.toml"}, "nowhere.toml"),
        ("scurve-csv-missing", "focus.scurve", {"csv": "nowhere.csv"}, "nowhere.csv"),
    ]:
        add(Case(f"types-config-{label}", ["simulate", "psd", "c2.toml"], 2, (fragment,),
                 setup=config(**{section: keys})))
    for label, text, fragment in [
        ("no-dz-column", "x,e_F\n1,2\n", "Δz"), ("no-signal", "dz_um,v\n1,2\n", "signal"),
        ("ragged", "dz_um,e_F\n1,2,3\n", "fields"), ("few-points", "dz_um,e_F\n" + "".join(f"{k},{(-1) ** k}\n"
                                                                                          for k in range(10)), "points"),
        ("flat", "dz_um,e_F\n" + "".join(f"{k},1\n" for k in range(40)), "flat"),
        ("one-lobe", "dz_um,e_F\n" + "".join(f"{k},{max(0, 10 - abs(k - 20))}\n" for k in range(40)), "lobe"),
        ("header-numbers", "1,2\n3,4\n", "header"), ("duplicate-column", "dz_um,e_F,e_F\n1,2,3\n", "twice"),
        ("dz-no-unit", "dz,e_F\n1,2\n", "unit"), ("two-dz", "dz_um,dz_nm,e_F\n1,2,3\n", "Δz columns"),
        ("nan-cell", "dz_um,e_F\n1,nan\n", "not finite"), ("text-cell", "dz_um,e_F\n1,abc\n", "not a number"),
    ]:
        add(Case(f"csv-scurve-{label}", ["fit-scurve", "b.csv"], 2, (fragment,), setup=write("b.csv", text)))
    for label, text, fragment in [
        ("no-y", "r,u\n1,2\n", "missing column 'y'"), ("gap-numbers", "r1,r3,y1,y2\n1,2,3,4\n", "numbered"),
        ("ragged", "r,y\n1,2,3\n", "fields"), ("short", "r,y\n1,2\n-1,0\n", "samples"),
        ("text", "r,y\n1,x\n", "not a number"), ("unequal-dims", "r,y\n" + "1,0\n-1,1\n" * 20 + "1\n", "fields"),
    ]:
        add(Case(f"csv-record-{label}", ["identify", "model.toml", "b.csv", "--controller", "ctrl.toml"], 2, (fragment,),
                 setup=write("b.csv", text)))
    for label, text, fragment in [
        ("no-table", "R = [1]\nS = [1]\n", "[controller]"), ("no-S", "[controller]\nR = [1]\n", "missing S"),
        ("s0-zero", "[controller]\nR = [1]\nS = [0, 1]\n", "s0"), ("strings", '[controller]\nR = ["a"]\nS = [1]\n', "R"),
        ("bools", "[controller]\nR = [true]\nS = [1]\n", "R"), ("empty", "[controller]\nR = []\nS = [1]\n", "R"),
        ("nested", "[controller]\nR = [[1]]\nS = [1]\n", "R"), ("table-scalar", "controller = 5\n", "[controller]"),
    ]:
        add(Case(f"controller-{label}", ["identify", "model.toml", "rec.csv", "--controller", "k.toml"], 2, (fragment,),
                 setup=write("k.toml", text)))
    for label, arrays, fragment in [
        ("missing-C", dict(A=np.eye(2) * 0.5, B=np.ones((2, 1))), "missing matrix C"),
        ("strings", dict(A=np.array([["a"]]), B=np.ones((1, 1)), C=np.ones((1, 1))), "not numeric"),
        ("shapes", dict(A=np.eye(2) * 0.5, B=np.ones((3, 1)), C=np.ones((1, 2))), "shapes"),
        ("nan", dict(A=np.eye(2) * np.nan, B=np.ones((2, 1)), C=np.ones((1, 2))), "non-finite"),
        ("3d", dict(A=np.ones((2, 2, 2)), B=np.ones((2, 1)), C=np.ones((1, 2))), "dimensions"),
    ]:
        add(Case(f"npz-{label}", ["reduce", "y.npz", "--order", "1"], 2, (fragment,), setup=npz("y.npz", **arrays)))

    # -- options -------------------------------------------------------------------------------------------------
    for label, argv, fragment in [
        ("theta-not-number", ["model", "model.toml", "--theta", "theta1=abc"], "not a number"),
        ("theta-unknown", ["model", "model.toml", "--theta", "zz=1"], "no parameter"),
        ("theta-no-equals", ["model", "model.toml", "--theta", "theta1"], "name=value"),
        ("theta-inf", ["model", "model.toml", "--theta", "theta1=inf"], "finite"),
        ("fit-starts", ["fit-scurve", "s.csv", "--candidates", "0"], "--candidates"),
        ("fit-free-unknown", ["fit-scurve", "s.csv", "--free", "zz"], "unknown parameter"),
        ("fit-fix-unknown", ["fit-scurve", "s.csv", "--fix", "zz=1"], "unknown parameter"),
        ("fit-dz-unit-contradicts", ["fit-scurve", "s.csv", "--dz-unit", "nm"], "--dz-unit"),
        ("identify-lambda1", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml", "--lambda1", "1.5"],
         "--lambda1"),
        ("identify-f0", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml", "--f0", "-1"], "--f0"),
        ("identify-alpha", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml", "--algorithm", "igm1",
                            "--alpha", "-1"], "--alpha"),
        ("identify-passes-zero", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml", "--passes", "0"],
         "--passes"),
        ("identify-theta0-unknown", ["identify", "model.toml", "rec.csv", "--controller", "ctrl.toml", "--theta0",
                                     "zz=1"], "no parameter"),
        ("reduce-order-negative", ["reduce", "x.npz", "--order", "-1"], "order"),
        ("reduce-unknown-suffix", ["reduce", "model.toml", "--order", "1"], "expected a controller .json"),
        ("reduce-output-for-controller", ["reduce", "c.json", "--order", "3", "--npz", "o.npz"], "--npz"),
        ("batch-json", ["fit-scurve", "s.csv", "scurve_example.csv", "--json", "o.json"], "batch mode"),
        ("single-out-dir", ["fit-scurve", "s.csv", "--out-dir", "o"], "batch mode"),
        ("unknown-subcommand", ["fly"], "invalid choice"),
        ("missing-required", ["reduce", "x.npz"], "--order"),
    ]:
        add(Case(f"option-{label}", argv, 2, (fragment,)))
    # -- more classes, one module each (tests/reliability/cases_*.py, each with a cases() of its own) -------------
    import importlib

    for path in sorted(Path(__file__).parent.glob("cases_*.py")):
        out.extend(importlib.import_module(path.stem).cases())
    return out
