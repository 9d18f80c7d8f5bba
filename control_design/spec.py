"""Controller-design spec files (TOML) → typed objects. Every problem is an InputError naming the file and key.

::

    [plant]
    Ts = 0.05
    delay = 2
    A = [1, -1.5, 0.7]             # A(q^-1), a0 = 1
    B = [1.0, 0.5]                 # b1, b2, ... of B(q^-1) = b1 q^-1 + ...
    # or: model = "plant.toml", with optional theta = { name = value }
    # or: continuous = { num = [4.0], den = [1, 0.4, 4.0] }   # G(s), descending powers of s, sampled at Ts by
    #     exact zero-order hold (in Python also system = <control.TransferFunction / StateSpace, continuous or discrete>)

    [[plant.check]]                # further plants: checked, and designed for when robust = true
    name = "heavy load"
    delay = 2
    A = [1, -1.6, 0.8]
    B = [0.8, 0.4]

    [design]
    HS = [1, -1]                   # fixed part of S (full polynomial); also integrator = true,
    HR = [1, 1]                    #   internal_model = [{frequency_hz, harmonics, damping}], nyquist_opening = true,
                                   #   notches = [{frequency_hz, damping}]
    poles = [ { frequency_hz = 1.9, damping = 0.8 }, { z = 0.2, multiplicity = 2 } ]
    youla_order = 10               # 0 gives pole placement alone
    robust = false
    objective = "slack"            # slack, min_sup, min_syp (with objective_band_hz = [f1, f2]) or min_q
    reduce_to = 3                  # optional
    order = 8                      # optional, instead of reduce_to: the best controller of nS = 8 for every template
                                   #   on every plant (control_design.order_design), started from the reduced one
    grid_points = 400              # optional: design grid size (dense program)
    youla_method = "dense"         # optional: "cutting" holds the templates on the 20 000-point verification grid
                                   #   by cutting planes instead (not with robust = true)

    [margins]
    modulus = 0.5
    delay_s = 0.04

    [[template]]
    function = "Syp"               # Syp, Sup, Syv or Syr
    upper_db = 0.0
    f_min_hz = 0.0                 # optional, default 0
    f_max_hz = 0.2                 # optional, default Nyquist

    [robustness]                   # optional, needs a model-file plant
    method = "grid"                # or "monte_carlo"
    points = 3                     # grid points per parameter
    samples = 100                  # Monte Carlo draws
    seed = 0
    [robustness.parameters]
    w0 = { min = 250.0, max = 350.0 }                            # a range (uniform for Monte Carlo)
    zeta = { distribution = "normal", mean = 0.1, std = 0.02 }   # or a distribution (Monte Carlo only)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from greybox.errors import InputError
from greybox.inputs import read_toml
from greybox.limits import (
    MAX_COEFFICIENTS,
    MAX_DELAY,
    MAX_GRID_POINTS,
    MAX_ITERATIONS,
    MAX_MULTIPLICITY,
    MAX_ORDER,
    MAX_PLANTS,
    MAX_YOULA_ORDER,
    check_cap,
    check_design_work,
    check_order_work,
    check_robust_work,
)
from greybox.polynomials import poly_mul
from greybox.validate import check_keys, flag, polynomial, real, shorten, whole

from .templates import TEMPLATE_KINDS, Template

__all__ = ["PlantSpec", "DesignSpec", "RobustnessSpec", "load_spec", "spec_from_dict", "spec_from_system"]

_TOP = {"plant", "design", "margins", "template", "robustness"}
_PLANT = {"Ts", "delay", "A", "B", "model", "theta", "name", "check", "continuous", "system"}
_CHECK = {"delay", "A", "B", "model", "theta", "name", "continuous", "system"}
_DESIGN = {"HS", "HR", "integrator", "internal_model", "nyquist_opening", "notches", "poles", "youla_order", "robust",
           "objective", "objective_band_hz", "reduce_to", "grid_points", "robust_iterations",
           "youla_method", "order"}
_ROBUST = {"method", "points", "samples", "seed", "parameters"}


@dataclass(frozen=True)
class PlantSpec:
    """q⁻ᵈB/A with A = [1, a1, ...] and B = [b0, b1, ...] (q⁰ term first), sampled at Ts.

    Attributes
    ----------
    name : str
        The plant's name.
    A, B : numpy.ndarray
        q⁻ᵈ B/A, q⁰ term first.
    delay : int
        d in samples.
    Ts : float
        Sampling period in seconds.
    model : ParametricStateSpace or None
        The model, when the plant came from a model file.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    delay: int
    Ts: float
    model: object = None  # the ParametricStateSpace when the plant came from a model file


@dataclass(frozen=True)
class RobustnessSpec:
    """The ``[robustness]`` section.

    Attributes
    ----------
    method : str
        "grid" or "monte_carlo".
    points : int
        Grid points per parameter.
    samples : int
        Monte Carlo draws.
    seed : int
        The draws' seed.
    parameters : dict
        Name → ("uniform", min, max) or ("normal", mean, std).
    """
    method: str
    points: int
    samples: int
    seed: int
    parameters: dict


@dataclass(frozen=True)
class DesignSpec:
    """A parsed design spec (see the module docstring for the file format).

    Attributes
    ----------
    source : str
        The file.
    plant : PlantSpec
        The design plant.
    checks : list of PlantSpec
        Further plants.
    HS, HR : numpy.ndarray
        Fixed parts.
    poles : list
        Pole specifications.
    youla_order : int
        Order of Q (0: pole placement alone).
    robust : bool
        Enforce the templates for the check plants too.
    objective : str
        The Youla objective.
    objective_band_hz : (float, float) or None
        The band of ``min_sup`` / ``min_syp``.
    reduce_to : int or None
        nS after reduction.
    grid_points : int
        Design grid size.
    youla_method : str
        ``dense`` (one cone per design-grid point) or ``cutting`` (cutting planes on the verification grid).
    templates : list of Template
        Margins and band templates.
    robustness : RobustnessSpec or None
        The robustness analysis.
    robust_iterations : int
        Iterations of the robust design.
    order : int or None
        nS of a fixed-order refinement (:mod:`~.order_design`), None for none.
    warnings : list of str
        Notes from parsing.
    """
    source: str
    plant: PlantSpec
    checks: list[PlantSpec]
    HS: np.ndarray
    HR: np.ndarray
    poles: list
    youla_order: int
    robust: bool
    objective: str
    objective_band_hz: tuple[float, float] | None
    reduce_to: int | None
    grid_points: int
    templates: list[Template]
    robustness: RobustnessSpec | None = None
    robust_iterations: int = 8
    youla_method: str = "dense"
    order: int | None = None
    warnings: list[str] = field(default_factory=list)


def load_spec(path: str | Path) -> DesignSpec:
    """Read and validate a TOML design spec.

    Parameters
    ----------
    path : str or Path
        The spec file; a plant ``model`` path is relative to it.

    Returns
    -------
    DesignSpec

    Raises
    ------
    InputError
        Naming the file, section and key that is wrong.
    """
    path = Path(path)
    doc = read_toml(path, what="TOML design spec")
    return spec_from_dict(doc, source=str(path), base=path.parent)


def _plant(table, where, source, base, Ts=None) -> PlantSpec:
    name = table.get("name", "check plant" if "check" in where else "design plant")
    if "model" in table:
        if "A" in table or "B" in table:
            raise InputError(f"{source}: {where}: give either model or A and B, not both")
        from greybox.modelfile import load_model

        if "Ts" in table:  # it would be ignored: the model file carries the sampling period
            raise InputError(f"{source}: {where}: give Ts in the model file {shorten(table['model'])} only, not "
                             "with model (the file's Ts is used)")
        if not isinstance(table["model"], str) or not table["model"]:
            raise InputError(f"{source}: {where}.model must be a file name, got {shorten(table['model'])}")
        model_path = Path(table["model"])
        if not model_path.is_absolute():
            model_path = base / model_path
        model = load_model(model_path)
        theta = table.get("theta", {})
        if not isinstance(theta, Mapping):
            raise InputError(f"{source}: {where}.theta must be a table of name = value")
        for key in theta:
            if key not in model.parameters:
                raise InputError(f"{source}: {where}.theta: {model_path} has no parameter {key!r}")
        model = model.with_parameters(
            model.parameters.with_values({k: real(v, f"{source}: {where}.theta.{k}") for k, v in theta.items()}))
        if not model.is_siso:
            raise InputError(f"{source}: {where}: {model_path} is not SISO")
        A, B = model.siso_polynomials()
        delay = whole(table.get("delay", model.delay), f"{source}: {where}.delay", minimum=0, maximum=MAX_DELAY)
        if Ts is not None and abs(model.Ts - Ts) > 1e-12 * Ts:
            raise InputError(f"{source}: {where}: {model_path} has Ts = {model.Ts:g}, the design plant {Ts:g}")
        return PlantSpec(str(name), A, B, delay, model.Ts, model)
    given = [k for k in ("A", "model", "continuous", "system") if k in table]
    if len(given) > 1:
        raise InputError(f"{source}: {where}: give one of A and B, model, continuous or system, not {' and '.join(given)}")
    if "continuous" in table or "system" in table:
        table = _sampled(table, where, source, Ts)
    for key in ("A", "B"):
        if key not in table:
            raise InputError(f"{source}: {where}: missing {key} (or give model = \"file.toml\", continuous = "
                             "{num, den} or system)")
    A = polynomial(table["A"], f"{source}: {where}.A", monic=True, max_length=MAX_COEFFICIENTS)
    b = polynomial(table["B"], f"{source}: {where}.B", max_length=MAX_COEFFICIENTS)
    if not np.any(b):
        raise InputError(f"{source}: {where}.B is all zeros")
    delay = whole(table.get("delay", 0), f"{source}: {where}.delay", minimum=0, maximum=MAX_DELAY)
    if Ts is None:
        if "Ts" not in table:
            raise InputError(f"{source}: {where}: missing Ts (seconds)")
        Ts = real(table["Ts"], f"{source}: {where}.Ts", positive=True)
    return PlantSpec(str(name), A, np.concatenate([[0.0], b]), delay, float(Ts))


def _sampled(table: Mapping, where: str, source: str, Ts: float | None) -> dict:
    """A plant table with ``continuous = {num, den}`` or ``system`` as the same table with A, B and Ts (the system
    sampled by exact ZOH when continuous, :func:`greybox.interop.plant_table`); the table's delay adds to the
    system's own."""
    from greybox.interop import plant_table

    if Ts is None and "Ts" in table:
        Ts = real(table["Ts"], f"{source}: {where}.Ts", positive=True)
    if "continuous" in table:
        from scipy import signal

        cont = table["continuous"]
        if not isinstance(cont, Mapping):
            raise InputError(f"{source}: {where}.continuous must be a table {{num = [...], den = [...]}} (powers of s, "
                             "highest first)")
        check_keys(cont, {"num", "den"}, f"{source}: {where}.continuous")
        coefficients = []
        for key in ("num", "den"):
            if key not in cont:
                raise InputError(f"{source}: {where}.continuous: missing {key}")
            coefficients.append(polynomial(cont[key], f"{source}: {where}.continuous.{key}", max_length=MAX_COEFFICIENTS))
        num, den = coefficients
        if not np.any(den) or not np.any(num):
            raise InputError(f"{source}: {where}.continuous: num and den must not be all zeros")
        system = signal.lti(num, den)
        label = f"{where}.continuous"
    else:
        system, label = table["system"], f"{where}.system"
    if Ts is None:
        from greybox.interop import is_continuous

        if is_continuous(system):
            raise InputError(f"{source}: {label}: a continuous-time plant needs Ts (seconds) to be sampled (exact ZOH)")
    try:
        sampled = plant_table(system, Ts=Ts)
    except InputError as exc:
        raise InputError(f"{source}: {label}: {exc}") from None
    out = {k: v for k, v in table.items() if k not in ("continuous", "system")}
    extra = whole(table.get("delay", 0), f"{source}: {where}.delay", minimum=0, maximum=MAX_DELAY)
    out.update(A=sampled["A"], B=sampled["B"], delay=sampled["delay"] + extra, Ts=sampled["Ts"])
    return out


def _resonant_pair(frequency_hz: float, damping: float, Ts: float) -> np.ndarray:
    w = 2 * math.pi * frequency_hz * Ts
    if not 0 < w < math.pi:
        raise InputError(f"frequency {frequency_hz:g} Hz must lie between 0 and the Nyquist frequency {0.5 / Ts:g} Hz")
    rho = math.exp(-damping * 2 * math.pi * frequency_hz * Ts)
    return np.array([1.0, -2 * rho * math.cos(w), rho * rho])


def _templates(doc: Mapping, source: str, Ts: float) -> list[Template]:
    """The templates of a spec: the ``[margins]`` kinds, then one per ``[[template]]`` table, each read and built by
    its declaration in :data:`.templates.TEMPLATE_KINDS`."""
    margin_kinds = [k for k in TEMPLATE_KINDS.values() if k.section == "margins"]
    table_kind = next(k for k in TEMPLATE_KINDS.values() if k.section == "template")
    margins = doc.get("margins", {})
    check_keys(margins, {key for k in margin_kinds for key in k.keys}, f"{source}: [margins]")
    given = [(k, k.read(margins, f"{source}: [margins]")) for k in margin_kinds if any(key in margins for key in k.keys)]
    templates = []
    try:
        templates += [k.make(values, Ts) for k, values in given]
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    raw_templates = doc.get("template", [])
    if not isinstance(raw_templates, list):
        raise InputError(f"{source}: [[template]] must be an array of tables")
    for i, t in enumerate(raw_templates):
        where = f"{source}: [[template]] {i}"
        values = table_kind.read(t, where)
        try:
            templates.append(table_kind.make(values, Ts))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    return templates


def spec_from_dict(doc: Mapping, *, source: str = "<spec>", base: Path = Path(".")) -> DesignSpec:
    """A design spec from its parsed TOML document.

    Parameters
    ----------
    doc : Mapping
        The parsed TOML.
    source : str
        The file name, the start of error messages.
    base : Path
        The folder that model paths are relative to.

    Returns
    -------
    DesignSpec

    Raises
    ------
    InputError
        Naming the section and key that is wrong: unknown keys, missing sections, values of the wrong type or range.
    """
    check_keys(doc, _TOP, f"{source}: top level")
    for section in ("plant", "design"):
        if section not in doc:
            raise InputError(f"{source}: missing [{section}] section")
    check_keys(doc["plant"], _PLANT, f"{source}: [plant]")
    plant = _plant(doc["plant"], "[plant]", source, base)
    checks = []
    raw_checks = doc["plant"].get("check", [])
    if not isinstance(raw_checks, list):
        raise InputError(f"{source}: [[plant.check]] must be an array of tables")
    check_cap(len(raw_checks), MAX_PLANTS, f"{source}: [[plant.check]] count")
    for i, table in enumerate(raw_checks):
        check_keys(table, _CHECK, f"{source}: [[plant.check]] {i}")
        checks.append(_plant(table, f"[[plant.check]] {i}", source, base, Ts=plant.Ts))
    design = doc["design"]
    check_keys(design, _DESIGN, f"{source}: [design]")
    Ts = plant.Ts
    HS = polynomial(design.get("HS", [1.0]), f"{source}: [design].HS", monic=True, max_length=MAX_COEFFICIENTS)
    HR = polynomial(design.get("HR", [1.0]), f"{source}: [design].HR", monic=True, max_length=MAX_COEFFICIENTS)
    if flag(design.get("integrator", False), f"{source}: [design].integrator"):
        HS = poly_mul(HS, [1.0, -1.0])
    check_cap(len(design.get("internal_model", [])), MAX_MULTIPLICITY, f"{source}: [design].internal_model entries")
    check_cap(len(design.get("notches", [])), MAX_MULTIPLICITY, f"{source}: [design].notches entries")
    for i, im in enumerate(design.get("internal_model", [])):
        where = f"{source}: [design].internal_model[{i}]"
        check_keys(im, {"frequency_hz", "harmonics", "damping"}, where)
        f0 = real(im.get("frequency_hz"), f"{where}.frequency_hz", positive=True)
        harmonics = whole(im.get("harmonics", 1), f"{where}.harmonics", minimum=1, maximum=MAX_MULTIPLICITY)
        damping = real(im.get("damping", 0.0), f"{where}.damping", minimum=0)
        for k in range(1, harmonics + 1):
            try:
                HS = poly_mul(HS, _resonant_pair(k * f0, damping, Ts))
            except InputError as exc:
                raise InputError(f"{where}: harmonic {k}: {exc}") from None
    if flag(design.get("nyquist_opening", False), f"{source}: [design].nyquist_opening"):
        HR = poly_mul(HR, [1.0, 1.0])
    for i, notch in enumerate(design.get("notches", [])):
        where = f"{source}: [design].notches[{i}]"
        check_keys(notch, {"frequency_hz", "damping"}, where)
        frequency = real(notch.get("frequency_hz"), f"{where}.frequency_hz", positive=True)
        damping = real(notch.get("damping", 0.0), f"{where}.damping", minimum=0)
        try:
            HR = poly_mul(HR, _resonant_pair(frequency, damping, Ts))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    for name, fixed in (("H_S", HS), ("H_R", HR)):
        check_cap(fixed.size, MAX_COEFFICIENTS, f"{source}: [design] coefficients of {name}")
    for p in [plant, *checks]:
        size = p.delay + p.A.size + p.B.size + HS.size + HR.size
        check_cap(size, MAX_COEFFICIENTS, f"{source}: {p.name}: delay + degrees of A·H_S and B·H_R",
                  cost=f"a Sylvester matrix of {size}² entries")
    poles = design.get("poles", [])
    if not isinstance(poles, list):
        raise InputError(f"{source}: [design].poles must be a list of tables")
    if "poles" in design and not poles:
        raise InputError(f"{source}: [design].poles = [] places no pole (every closed-loop pole at z = 0, deadbeat); "
                         "give at least one pole, e.g. [{ frequency_hz = 1.0, damping = 0.8 }]")
    youla_order = whole(design.get("youla_order", 0), f"{source}: [design].youla_order", minimum=0,
                        maximum=MAX_YOULA_ORDER)
    robust = flag(design.get("robust", False), f"{source}: [design].robust")
    objective = design.get("objective", "slack")
    from .youla import OBJECTIVES

    if objective not in OBJECTIVES:
        raise InputError(f"{source}: [design].objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    band = design.get("objective_band_hz")
    if band is not None:
        if not isinstance(band, list) or len(band) != 2:
            raise InputError(f"{source}: [design].objective_band_hz must be [f_min, f_max]")
        band = tuple(real(v, f"{source}: [design].objective_band_hz") for v in band)
        if not 0 <= band[0] < band[1] <= 0.5 / Ts:
            raise InputError(f"{source}: [design].objective_band_hz = [{band[0]:g}, {band[1]:g}] must be [f_min, f_max] "
                             f"with 0 ≤ f_min < f_max ≤ the Nyquist frequency {0.5 / Ts:g} Hz")
    elif objective in ("min_sup", "min_syp"):
        raise InputError(f"{source}: [design] objective = {objective!r} needs objective_band_hz = [f_min, f_max]")
    reduce_to = design.get("reduce_to")
    if reduce_to is not None:
        reduce_to = whole(reduce_to, f"{source}: [design].reduce_to", minimum=1, maximum=MAX_COEFFICIENTS)
    order = design.get("order")
    if order is not None:
        order = whole(order, f"{source}: [design].order", minimum=max(1, HS.size - 1), maximum=MAX_ORDER)
        if reduce_to is not None:
            raise InputError(f"{source}: [design]: give reduce_to or order, not both (order starts from the "
                             "reduced controller itself)")
    grid_points = whole(design.get("grid_points", 400), f"{source}: [design].grid_points", minimum=20,
                        maximum=MAX_GRID_POINTS)
    check_design_work(f"{source}: [design]", youla_order, grid_points)
    robust_iterations = whole(design.get("robust_iterations", 8), f"{source}: [design].robust_iterations",
                              minimum=1, maximum=MAX_ITERATIONS)
    from .youla import METHODS

    youla_method = design.get("youla_method", "dense")
    if youla_method not in METHODS:
        raise InputError(f"{source}: [design].youla_method must be one of {', '.join(METHODS)}, got {youla_method!r}")
    if youla_method == "cutting" and robust:
        raise InputError(f"{source}: [design].youla_method = \"cutting\" is not available with robust = true (the "
                         "multi-model iteration holds the dense design grid)")

    templates = _templates(doc, source, Ts)
    robustness = None
    if "robustness" in doc:
        robustness = _robustness(doc["robustness"], source, plant)
    loop_order = max(p.delay + p.A.size + p.B.size + HS.size + HR.size for p in [plant, *checks]) + youla_order
    plants = None
    if robustness is not None:
        plants = robustness.samples if robustness.method == "monte_carlo" else \
            robustness.points ** len(robustness.parameters)
    check_robust_work(f"{source}: [design]", checks=len(checks) if robust and checks and youla_order > 0 else None,
                      templates=len(templates), youla_order=youla_order, grid_points=grid_points,
                      iterations=robust_iterations, plants=plants, order=loop_order)
    if order is not None:
        check_order_work(f"{source}: [design].order", [order], 1 + len(checks), len(templates))
    return DesignSpec(source=source, plant=plant, checks=checks, HS=HS, HR=HR, poles=poles, youla_order=youla_order,
                      robust=robust, objective=objective, objective_band_hz=band, reduce_to=reduce_to,
                      grid_points=grid_points, templates=templates, robustness=robustness,
                      robust_iterations=robust_iterations, youla_method=youla_method, order=order)


def spec_from_system(system: object, *, Ts: float | None = None, name: str = "design plant", delay: int = 0,
                     checks: list | tuple = (), margins: Mapping | None = None, templates: list | tuple = (),
                     source: str = "design()", **design: object) -> DesignSpec:
    """A design spec whose plant is a python-control or scipy system, the other tables given as keywords.

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace, scipy.signal.dlti or scipy.signal.lti
        The SISO design plant: discrete (its dt is Ts), or continuous-time, sampled at ``Ts`` by exact zero-order
        hold (as ``control.sample_system(system, Ts, "zoh")``).
    Ts : float, optional
        The sampling period; required for a continuous-time plant.
    name : str
        The plant's name.
    delay : int
        Samples of input delay added to the system's own.
    checks : sequence
        Further plants (systems, sampled at the same Ts, or ``[[plant.check]]`` tables).
    margins : Mapping, optional
        The ``[margins]`` table: ``modulus``, ``delay_s``.
    templates : sequence of Mapping
        The ``[[template]]`` tables.
    source : str
        The start of error messages.
    **design : object
        The ``[design]`` keys (``poles``, ``HS``, ``HR``, ``integrator``, ``youla_order``, …).

    Returns
    -------
    DesignSpec

    Raises
    ------
    InputError
        As :func:`spec_from_dict`, naming the keyword; when the system is not a valid SISO plant.
    """
    plant = {"system": system, "name": name, "delay": delay}
    if Ts is not None:
        plant["Ts"] = Ts
    plant["check"] = [dict(c) if isinstance(c, Mapping) else {"system": c, "name": f"check plant {i}"}
                      for i, c in enumerate(checks)]
    doc = {"plant": plant, "design": dict(design)}
    if margins is not None:
        doc["margins"] = dict(margins)
    if templates:
        doc["template"] = [dict(t) for t in templates]
    return spec_from_dict(doc, source=source)


def _robustness(table, source, plant) -> RobustnessSpec:
    where = f"{source}: [robustness]"
    check_keys(table, _ROBUST, where)
    if plant.model is None:
        raise InputError(f"{where} needs the design plant as a model file ([plant] model = \"file.toml\")")
    method = table.get("method", "grid")
    if method not in ("grid", "monte_carlo"):
        raise InputError(f"{where}.method must be \"grid\" or \"monte_carlo\", got {method!r}")
    points = whole(table.get("points", 3), f"{where}.points", minimum=2)
    samples = whole(table.get("samples", 100), f"{where}.samples", minimum=1, maximum=MAX_PLANTS)
    seed = whole(table.get("seed", 0), f"{where}.seed", minimum=0)
    params = table.get("parameters", {})
    if not isinstance(params, Mapping) or not params:
        raise InputError(f"{where}.parameters must name at least one model parameter")
    out = {}
    for name, spec in params.items():
        at = f"{where}.parameters.{name}"
        if name not in plant.model.parameters:
            raise InputError(f"{at}: the plant model has no parameter {name!r}")
        if not isinstance(spec, Mapping):
            raise InputError(f"{at} must be {{min, max}} or {{distribution, ...}}")
        if "distribution" in spec:
            check_keys(spec, {"distribution", "mean", "std", "min", "max"}, at)
            if spec["distribution"] == "normal":
                out[name] = ("normal", real(spec.get("mean"), f"{at}.mean"), real(spec.get("std"), f"{at}.std",
                                                                                    positive=True))
            elif spec["distribution"] == "uniform":
                lo, hi = real(spec.get("min"), f"{at}.min"), real(spec.get("max"), f"{at}.max")
                if not lo < hi:
                    raise InputError(f"{at}: min must be below max")
                out[name] = ("uniform", lo, hi)
            else:
                raise InputError(f"{at}.distribution must be \"normal\" or \"uniform\", got {spec['distribution']!r}")
            if method == "grid" and out[name][0] == "normal":
                raise InputError(f"{at}: a normal distribution needs method = \"monte_carlo\"")
        else:
            check_keys(spec, {"min", "max"}, at)
            lo, hi = real(spec.get("min"), f"{at}.min"), real(spec.get("max"), f"{at}.max")
            if not lo < hi:
                raise InputError(f"{at}: min must be below max")
            out[name] = ("uniform", lo, hi)
    return RobustnessSpec(method, points, samples, seed, out)
