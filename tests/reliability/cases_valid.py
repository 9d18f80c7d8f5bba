"""Replay cases of issue #31's "Tracebacks, wrong exits, silent acceptance" and "Unclear": bad values that ended in an
internal error, a wrong exit or a silent pass, and two messages that named the wrong thing. Each bad input now exits 2
with one line naming the flag, key, column or value (or, for a controller that does not match the record, exit 1 with
the verdict saying so)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from cases import DATA, Case, both, config, edit, spec_text, write

WRONG = "[controller]\nR = [40, -30]\nS = [1, -1]\nTs = 1.0\n"  # the wrong controller
RIGHT_R, RIGHT_S = [0.8659, -1.2763, 0.5204], [1, -0.6283, -0.3717]  # the record's (data/seed_controller.toml)


def seed_rows(samples: int = 3000) -> list[tuple[int, float, float, float]]:
    """(k, r, y, u) of the seed loop (data/seed_plant.toml with data/seed_controller.toml), made as
    data/make_seed_record.py makes the shipped record, with the plant input u kept."""
    from greybox.modelfile import load_model
    from greybox.simulation import prbs, simulate_closed_loop

    model = load_model(DATA / "seed_plant.toml")
    r = prbs(samples, cells=7, divider=2)
    run = simulate_closed_loop(model, RIGHT_R, RIGHT_S, r, p=0.05 * np.random.default_rng(0).standard_normal(samples))
    return [(k, float(a), float(b), float(c)) for k, (a, b, c) in enumerate(zip(r, run.y, run.u))]


def record(name: str, header: str, row) -> callable:
    """A CSV ``name`` with ``header`` and one line ``row(k, r, y, u)`` per sample of the seed loop."""
    def setup(folder: Path) -> None:
        (folder / name).write_text(header + "\n" + "".join(row(*s) + "\n" for s in seed_rows()))
    return setup


RESONANCE = """[model]
time = "continuous"
Ts = {Ts}
[parameters]
w = 31415.9
[matrices]
F = [[0, 1], ["-w*w", "-0.02*w"]]
G = [[0], [1]]
C = [["w*w", 0]]
"""  # a 5 kHz resonance (w = 2π·5000 rad/s, ζ = 0.01)


def scurve(dz) -> callable:
    """An S-curve CSV b.csv: Δz from ``dz(k)``, e_F a sine with two lobes."""
    return write("b.csv", "dz_um,e_F\n" + "".join(f"{dz(k)!r},{math.sin(k / 5):.6g}\n" for k in range(60)))


def cases() -> list[Case]:
    out: list[Case] = []
    add = out.append
    identify = ["identify", "model.toml"]

    # -- internal errors on bad input ---------------------------------------------------------------------------
    add(Case("valid-mimo-one-output-report", identify + ["u.csv", "--controller", "ctrl.toml", "--algorithm", "mimo"],
             0, setup=record("u.csv", "k,r,y", lambda k, r, y, u: f"{k},{r:g},{y:.10g}"), timeout=120))
    add(Case("valid-reduce-order-zero", ["reduce", "x.npz", "--order", "0"], 2, ("--order", "at least 1")))
    add(Case("valid-reduce-order-zero-controller", ["reduce", "c.json", "--order", "0"], 2, ("--order",)))
    for label, pair in (("huge", "1e300,1e-300"), ("tiny", "1e-300,1e300"), ("ratio", "1e7,1e-7")):
        add(Case(f"valid-codegen-full-scale-{label}", ["codegen", "c.json", "--numeric", "q15", f"--full-scale={pair}",
                                                       "--out-dir", "gen"], 2, ("--full-scale", "E_FS/U_FS"),
                 absent=("gen",)))
    add(Case("valid-codegen-full-scale-double", ["codegen", "c.json", "--numeric", "double",
                                                 "--full-scale=1e300,1e-300", "--out-dir", "gen"], 2,
             ("--full-scale",), absent=("gen",)))
    add(Case("valid-scurve-dz-huge", ["fit-scurve", "b.csv"], 2, ("Δz spans",), setup=scurve(lambda k: k * 1e300)))
    add(Case("valid-scurve-dz-overflowing-span", ["fit-scurve", "b.csv"], 2, ("Δz spans",),
             setup=scurve(lambda k: (k - 30) / 30 * 1e308)))
    add(Case("valid-simulate-deviation-huge", ["simulate", "psd", "c2.toml"], 2, ("[disc] deviation_um", "[0, 5000]"),
             setup=config(disc={"deviation_um": 1e300})))

    # -- a wrong controller must not "converge" -----------------------------------------------------------------
    with_u = record("u.csv", "k,r,y,u", lambda k, r, y, u: f"{k},{r:g},{y:.10g},{u:.10g}")
    add(Case("valid-identify-wrong-controller-u", identify + ["u.csv", "--controller", "w.toml"], 1,
             ("not converged", "does not match the record's u"), setup=both(with_u, write("w.toml", WRONG)),
             timeout=120))
    add(Case("valid-identify-right-controller-u", identify + ["u.csv", "--controller", "ctrl.toml", "--json", "o.json"],
             0, setup=with_u, present=("o.json",), timeout=120))
    add(Case("valid-identify-scaled-controller-u", identify + ["u.csv", "--controller", "w.toml"], 1,
             ("does not match the record's u",), setup=both(with_u, write(
                 "w.toml", f"[controller]\nR = {[1.5 * v for v in RIGHT_R]}\nS = {RIGHT_S}\n")), timeout=120))

    # -- records ------------------------------------------------------------------------------------------------
    for label, header, row, fragment in [
        ("duplicate-y", "r,y,y", lambda k, r, y, u: f"{r:g},{y:.10g},{y:.10g}", "column 'y' appears twice"),
        ("duplicate-case", "r,y,Y", lambda k, r, y, u: f"{r:g},{y:.10g},{y:.10g}", "appears twice"),
        ("duplicate-u", "r,y,u,u", lambda k, r, y, u: f"{r:g},{y:.10g},{u:.10g},{u:.10g}", "column 'u' appears twice"),
        ("k-shuffled", "k,r,y", lambda k, r, y, u: f"{(7 * k) % 3000},{r:g},{y:.10g}", "column k"),
        ("k-repeated", "k,r,y", lambda k, r, y, u: f"{k - (k == 5)},{r:g},{y:.10g}", "column k"),
        ("k-gap", "k,r,y", lambda k, r, y, u: f"{k + (k > 100)},{r:g},{y:.10g}", "column k"),
        ("t-jitter", "t,r,y", lambda k, r, y, u: f"{k + 0.3 * (k == 50)},{r:g},{y:.10g}", "not uniformly spaced"),
        ("t-decreasing", "t,r,y", lambda k, r, y, u: f"{-k},{r:g},{y:.10g}", "must increase"),
        ("t-other-Ts", "t,r,y", lambda k, r, y, u: f"{0.5 * k},{r:g},{y:.10g}", "the model samples at Ts = 1"),
    ]:
        add(Case(f"valid-record-{label}", identify + ["b.csv", "--controller", "ctrl.toml"], 2, (fragment,),
                 setup=record("b.csv", header, row), timeout=120))
    add(Case("valid-record-t-matching-Ts", identify + ["b.csv", "--controller", "ctrl.toml"], 0,
             setup=record("b.csv", "t,r,y", lambda k, r, y, u: f"{float(k)},{r:g},{y:.10g}"), timeout=120))
    add(Case("valid-record-oe-duplicate", identify + ["b.csv", "--controller", "none", "--algorithm", "oe",
                                                      "--excitation", "input"], 2, ("appears twice",),
             setup=record("b.csv", "u,y,y", lambda k, r, y, u: f"{u:.10g},{y:.10g},{y:.10g}")))

    # -- controller files ---------------------------------------------------------------------------------------
    for label, text, fragment in [
        ("unknown-key", f"[controller]\nR = {RIGHT_R}\nS = {RIGHT_S}\nTS = 0.1\n", "unknown key 'TS'"),
        ("misspelt-S", f"[controller]\nR = {RIGHT_R}\nS = {RIGHT_S}\nSS = [1]\n", "unknown key 'SS'"),
        ("state-space-no-D", "[controller]\nA = [[0.5]]\nB = [[1]]\nC = [[1]]\n", "unknown key 'A'"),
    ]:
        add(Case(f"valid-controller-{label}", identify + ["rec.csv", "--controller", "k.toml"], 2, (fragment,),
                 setup=write("k.toml", text)))
    add(Case("valid-codegen-controller-unknown-key", ["codegen", "k.toml", "--numeric", "double", "--out-dir", "g"], 2,
             ("unknown key 'gain'",), setup=write("k.toml", f"[controller]\nR = {RIGHT_R}\nS = {RIGHT_S}\ngain = 2\n"),
             absent=("g",)))

    # -- design specs -------------------------------------------------------------------------------------------
    for label, design, extra, fragment in [
        ("band-reversed", 'objective = "min_sup"\nyoula_order = 4\nobjective_band_hz = [5, 1]', "",
         "[design].objective_band_hz"),
        ("band-above-nyquist", 'objective = "min_sup"\nyoula_order = 4\nobjective_band_hz = [1, 100]', "",
         "Nyquist"),
        ("band-negative", 'objective = "min_sup"\nyoula_order = 4\nobjective_band_hz = [-1, 2]', "",
         "[design].objective_band_hz"),
        ("band-missing", 'objective = "min_sup"\nyoula_order = 4', "", "d.toml: [design] objective = 'min_sup' needs"),
        ("integrator-string", 'integrator = "yes"', "", "[design].integrator"),
        ("integrator-number", "integrator = 1", "", "[design].integrator"),
        ("nyquist-opening-string", 'nyquist_opening = "true"', "", "[design].nyquist_opening"),
        ("template-f-max-above-nyquist", "youla_order = 4",
         '[[template]]\nfunction = "Sup"\nupper_db = 10.0\nf_max_hz = 50.0\n', "f_max_hz"),
        ("template-f-max-below-f-min", "youla_order = 4",
         '[[template]]\nfunction = "Sup"\nupper_db = 10.0\nf_min_hz = 3.0\nf_max_hz = 1.0\n', "template band"),
    ]:
        add(Case(f"valid-design-{label}", ["design", "d.toml"], 2, (fragment,),
                 setup=write("d.toml", spec_text(design, extra=extra))))
    add(Case("valid-design-poles-empty", ["design", "d.toml"], 2, ("[design].poles = []",),
             setup=write("d.toml", spec_text().replace("poles = [{ z = 0.5, multiplicity = 3 }]", "poles = []"))))
    add(Case("valid-design-plant-model-and-Ts", ["design", "d.toml"], 2, ("[plant]", "Ts"),
             setup=write("d.toml", spec_text(plant='model = "model.toml"\nTs = 0.5'))))
    add(Case("valid-design-infeasible-template-named", ["design", "spec.toml"], 1,
             ("binding template is |Syp| ≤ -200 dB",), setup=edit("spec.toml", "upper_db = 0.0", "upper_db = -200.0"),
             timeout=180))

    # -- flags --------------------------------------------------------------------------------------------------
    for jobs in ("0", "-1", "100000"):
        add(Case(f"valid-design-jobs-{jobs}", ["design", "robust.toml", "--jobs", jobs], 2, ("--jobs",),
                 setup=both(write("robust.toml", (DATA / "robust_example.toml").read_text()),
                            write("servo_plant.toml", (DATA / "servo_plant.toml").read_text()))))
    add(Case("valid-codegen-name-empty", ["codegen", "c.json", "--numeric", "double", "--name", "", "--out-dir", "g"],
             2, ("--name",), absent=("g",)))
    add(Case("valid-codegen-paa-other-Ts", ["codegen", "ctrl.json", "--numeric", "double", "--paa", "m.toml",
                                            "--out-dir", "g"], 2, ("Ts",), absent=("g",),
             setup=write("m.toml", (DATA / "seed_plant.toml").read_text().replace("Ts = 1.0", "Ts = 0.5"))))
    add(Case("valid-fit-fix-and-free", ["fit-scurve", "s.csv", "--fix", "gain=1", "--free", "gain"], 2,
             ("--fix gain", "--free gain")))

    # -- DVD configuration values far outside any drive ----------------------------------------------------------
    for label, sections, fragment in [
        ("focus-offset-huge", {"focus.startup": {"focus_offset_um": 1e300}}, "[focus.startup] focus_offset_um"),
        ("startup-f-rot-huge", {"focus.startup": {"f_rot_hz": 1e9}}, "[focus.startup] f_rot_hz"),
        ("jump-f-rot-huge", {"focus.jump": {"f_rot_hz": 1e9}}, "[focus.jump] f_rot_hz"),
        ("psd-f-rot-huge", {"psd": {"f_rot_hz": [15.0, 1e9]}}, "[psd] f_rot_hz"),
        ("startup-deviation-huge", {"focus.startup": {"deviation_um": 1e300}}, "[focus.startup] deviation_um"),
        ("jump-deviation-huge", {"focus.jump": {"deviation_um": 1e300}}, "[focus.jump] deviation_um"),
        ("eccentricity-huge", {"disc": {"eccentricity_um": 1e300}}, "[disc] eccentricity_um"),
        ("layer-spacing-huge", {"disc": {"layer_spacing_um": 1e9}}, "[disc] layer_spacing_um"),
        ("track-pitch-huge", {"radial": {"track_pitch_um": 1e6}}, "[radial] track_pitch_um"),
        ("fs-huge", {"sampling": {"fs_hz": 1e12}}, "[sampling] fs_hz"),
        ("jump-fade-longer", {"focus.jump": {"fade_s": 1.0}}, "[focus.jump] fade_s"),
        ("psd-fade-longer", {"psd": {"fade_s": 5.0}}, "[psd] fade_s"),
        ("track-jump-fade-longer", {"radial.jump": {"fade_s": 1.0}}, "[radial.jump] fade_s"),
        ("fs-too-slow-for-seek", {"sampling": {"fs_hz": 44100.0}}, "[sampling] fs_hz = 44100"),
    ]:
        add(Case(f"valid-config-{label}", ["simulate", "psd", "c2.toml"], 2, (fragment,), setup=config(**sections)))
    add(Case("valid-config-range-named", ["simulate", "startup", "c2.toml"], 2, ("accepted range [-5000, 5000]",),
             setup=config(**{"focus.startup": {"focus_offset_um": -1e4}})))

    # -- a continuous mode above Nyquist ------------------------------------------------------------------------
    add(Case("valid-model-resonance-above-nyquist", ["model", "m.toml"], 2, ("4999", "Nyquist frequency 500 Hz"),
             setup=write("m.toml", RESONANCE.format(Ts="0.001"))))
    add(Case("valid-model-resonance-sampled-fast", ["model", "m.toml"], 0,
             setup=write("m.toml", RESONANCE.format(Ts="5e-05"))))
    add(Case("valid-identify-model-resonance-above-nyquist", ["identify", "m.toml", "rec.csv", "--controller",
                                                              "ctrl.toml"], 2, ("Nyquist",),
             setup=write("m.toml", RESONANCE.format(Ts="0.001"))))
    return out
