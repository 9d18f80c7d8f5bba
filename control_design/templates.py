"""Templates on sensitivity functions: upper bounds in dB over frequency bands, the modulus-margin bound and the
delay-margin bound |1 − S_yp(e^{jω})| < 1/|1 − e^{−jωτ}| (4.4 and after; |1 − S_yp| = |S_yr|).

A template is evaluated on a grid ω (rad/sample) as a bound vector b(ω) (linear, not dB) over its band; outside the
band it is inactive. :func:`check_templates` reports, per template, whether it holds on a grid and the worst value of
20·log10(|X|/b) (0 dB = on the bound).

Each kind of template ("band", "modulus", "delay") is declared once, as a :class:`TemplateKind` in
:data:`TEMPLATE_KINDS`: its name, where a spec file gives it and the keys it reads there, how those entries become a
:class:`Template`, how it bounds and how it is labelled. The spec parser (:mod:`.spec`) and :class:`Template` both
read the declaration; a new kind is one :func:`register_template_kind` call.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from greybox.errors import InputError
from greybox.validate import check_keys, real

from .sensitivity import FUNCTIONS, Loop

__all__ = ["Template", "TemplateKind", "TEMPLATE_KINDS", "register_template_kind", "modulus_template",
           "delay_template", "check_templates", "TemplateCheck"]

DELAY_CAP_DB = 40.0  # the delay bound tends to ∞ as ω → 0; above this it constrains nothing worth a cone


@dataclass(frozen=True)
class Template:
    """|function(e^{jω})| ≤ bound over [f_min_hz, f_max_hz]; ``kind`` is "band", "modulus" or "delay".

    Attributes
    ----------
    function : str
        Syp, Sup, Syv or Syr.
    upper_db : float
        The bound in dB.
    f_min_hz, f_max_hz : float
        The band (f_max None for Nyquist).
    kind : str
        "band", "modulus" or "delay".
    delay_s : float
        The delay margin of a delay template.
    name : str
        A label for reports.

    Raises
    ------
    InputError
        When the function is unknown, the bound not finite or the band empty.
    """

    function: str
    upper_db: float
    f_min_hz: float = 0.0
    f_max_hz: float | None = None
    kind: str = "band"
    delay_s: float = 0.0
    name: str = ""

    def __post_init__(self):
        if self.kind not in TEMPLATE_KINDS:
            raise InputError(f"template kind must be one of {', '.join(TEMPLATE_KINDS)}, got {self.kind!r}")
        if self.function not in FUNCTIONS[:4]:
            raise InputError(f"template function must be one of Syp, Sup, Syv, Syr, got {self.function!r}")
        if not math.isfinite(self.upper_db):
            raise InputError(f"template upper_db must be finite, got {self.upper_db!r}")
        if self.f_min_hz < 0 or (self.f_max_hz is not None and self.f_max_hz <= self.f_min_hz):
            raise InputError(f"template band [{self.f_min_hz}, {self.f_max_hz}] Hz is empty or negative")

    @property
    def label(self) -> str:
        """The template in words, for reports and the binding-template message.

        """
        return self.name or TEMPLATE_KINDS[self.kind].label(self)

    def band(self, Ts: float) -> tuple[float, float]:
        """The band in Hz, f_max clipped to Nyquist.

        """
        nyquist = 0.5 / Ts
        return self.f_min_hz, min(self.f_max_hz if self.f_max_hz is not None else nyquist, nyquist)

    def bound(self, omega: np.ndarray, Ts: float) -> np.ndarray:
        """Linear bound at ω (rad/sample), NaN outside the band (inactive)."""
        f = omega / (2 * math.pi * Ts)
        lo, hi = self.band(Ts)
        active = (f >= lo - 1e-12) & (f <= hi + 1e-12)
        return np.where(active, TEMPLATE_KINDS[self.kind].bound(self, omega, Ts), np.nan)

    def to_dict(self, Ts: float) -> dict:
        """function, upper_db, band, kind and label, JSON-ready.

        """
        lo, hi = self.band(Ts)
        return {"function": self.function, "upper_db": self.upper_db, "band": [lo, hi], "kind": self.kind,
                "label": self.label, **{key: getattr(self, key) for key in TEMPLATE_KINDS[self.kind].reported}}


@dataclass(frozen=True)
class TemplateKind:
    """One kind of template, declared once: what the spec parser reads and what a :class:`Template` of it does.

    Attributes
    ----------
    name : str
        The kind, :attr:`Template.kind`.
    section : {"margins", "template"}
        Where a spec file gives it: keys of the ``[margins]`` table, or one ``[[template]]`` table per template.
    keys : tuple of str
        The spec keys it reads (the ``[margins]`` keys, or those a ``[[template]]`` table may hold).
    read : callable
        ``read(table, where)``: the checked values of its keys (InputError naming ``where.key``).
    make : callable
        ``make(values, Ts)``: the :class:`Template` (InputError without the file, which the parser prefixes).
    bound : callable
        ``bound(template, omega, Ts)``: the linear bound at ω (rad/sample), before the band is applied.
    label : callable
        ``label(template)``: the template in words.
    reported : tuple of str
        The :class:`Template` fields its ``to_dict`` adds.
    """

    name: str
    section: str
    keys: tuple[str, ...]
    read: Callable[[Mapping, str], dict]
    make: Callable[[dict, float], Template]
    bound: Callable[[Template, np.ndarray, float], np.ndarray]
    label: Callable[[Template], str]
    reported: tuple[str, ...] = ()


#: The template kinds by name, in the order a spec's templates are built (margins first, then the tables).
TEMPLATE_KINDS: dict[str, TemplateKind] = {}


def register_template_kind(kind: TemplateKind) -> TemplateKind:
    """Add a kind to :data:`TEMPLATE_KINDS` (the spec parser and :class:`Template` read it from there).

    Parameters
    ----------
    kind : TemplateKind
        The declaration.

    Returns
    -------
    TemplateKind
        ``kind`` itself.

    Raises
    ------
    InputError
        When the name is taken, or the section is not "margins" or "template".
    """
    if kind.name in TEMPLATE_KINDS:
        raise InputError(f"template kind {kind.name!r} is already registered")
    if kind.section not in ("margins", "template"):
        raise InputError(f"template kind {kind.name!r}: section must be 'margins' or 'template', got {kind.section!r}")
    TEMPLATE_KINDS[kind.name] = kind
    return kind


def _flat(template: Template, omega: np.ndarray, Ts: float) -> np.ndarray:
    return np.full(omega.shape, 10 ** (template.upper_db / 20))


def _delay_bound(template: Template, omega: np.ndarray, Ts: float) -> np.ndarray:
    tau = template.delay_s / Ts
    with np.errstate(divide="ignore"):
        b = 1.0 / np.abs(1 - np.exp(-1j * omega * tau))
    return np.where(20 * np.log10(b) > DELAY_CAP_DB, np.nan, b)


def _band_label(template: Template) -> str:
    top = "Nyquist" if template.f_max_hz is None else f"{template.f_max_hz:g} Hz"
    return f"|{template.function}| ≤ {template.upper_db:g} dB on [{template.f_min_hz:g} Hz, {top}]"


_BAND_KEYS = ("function", "upper_db", "f_min_hz", "f_max_hz", "name")


def _read_band(table: Mapping, where: str) -> dict:
    check_keys(table, _BAND_KEYS, where)
    for key in ("function", "upper_db"):
        if key not in table:
            raise InputError(f"{where}: missing {key}")
    f_max = table.get("f_max_hz")
    return {"function": table["function"], "upper_db": real(table["upper_db"], f"{where}.upper_db"),
            "f_min_hz": real(table.get("f_min_hz", 0.0), f"{where}.f_min_hz", minimum=0),
            "f_max_hz": None if f_max is None else real(f_max, f"{where}.f_max_hz", positive=True),
            "name": str(table.get("name", ""))}


def _make_band(values: dict, Ts: float) -> Template:
    template = Template(values["function"], values["upper_db"], values["f_min_hz"], values["f_max_hz"],
                        name=values["name"])
    f_min, f_max = values["f_min_hz"], values["f_max_hz"]
    if f_min >= 0.5 / Ts:
        raise InputError(f"f_min_hz = {f_min:g} is at or above the Nyquist frequency {0.5 / Ts:g} Hz (the band would "
                         "be empty)")
    if f_max is not None and f_max > 0.5 / Ts * (1 + 1e-12):
        raise InputError(f"f_max_hz = {f_max:g} is above the Nyquist frequency {0.5 / Ts:g} Hz (the discrete loop "
                         "has no frequency there)")
    return template


def _margin_reader(key: str) -> Callable[[Mapping, str], dict]:
    """The reader of one number of the ``[margins]`` table."""
    return lambda table, where: {key: real(table[key], f"{where}.{key}")}


def modulus_template(modulus: float) -> Template:
    """|S_yp| ≤ 1/ΔM everywhere: the modulus-margin template.

    Parameters
    ----------
    modulus : float
        ΔM, in (0, 1.5).

    Returns
    -------
    Template

    Raises
    ------
    InputError
        When ΔM is out of range.
    """
    if not 0 < modulus < 1.5:
        raise InputError(f"[margins] modulus must be in (0, 1.5), got {modulus!r}")
    return Template("Syp", -20 * math.log10(modulus), kind="modulus")


def delay_template(delay_s: float, Ts: float) -> Template:
    """|S_yr| ≤ 1/|1 − e^{−jωτ}|: the delay-margin template.

    Parameters
    ----------
    delay_s : float
        The delay margin τ in seconds.
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    Template

    Raises
    ------
    InputError
        When τ is not positive.
    """
    if not delay_s > 0:
        raise InputError(f"[margins] delay_s must be positive, got {delay_s!r}")
    return Template("Syr", 0.0, kind="delay", delay_s=float(delay_s))


register_template_kind(TemplateKind(
    "modulus", "margins", ("modulus",), _margin_reader("modulus"), lambda v, Ts: modulus_template(v["modulus"]), _flat,
    lambda t: f"modulus margin (|Syp| ≤ {t.upper_db:+.2f} dB)"))
register_template_kind(TemplateKind(
    "delay", "margins", ("delay_s",), _margin_reader("delay_s"), lambda v, Ts: delay_template(v["delay_s"], Ts),
    _delay_bound, lambda t: f"delay margin {t.delay_s:g} s (|Syr| template)", reported=("delay_s",)))
register_template_kind(TemplateKind("band", "template", _BAND_KEYS, _read_band, _make_band, _flat, _band_label))


@dataclass(frozen=True)
class TemplateCheck:
    """One template evaluated on a grid.

    Attributes
    ----------
    template : Template
        The template.
    satisfied : bool
        The worst value is within 1e-6 dB of the bound.
    worst_db : float
        max of 20 log10(|X| / bound) over the band.
    worst_frequency_hz : float
        Where it occurs.
    worst_value_db : float
        |X| there, in dB.
    """
    template: Template
    satisfied: bool
    worst_db: float  # max of 20 log10(|X| / bound) over the band; ≤ 0 when satisfied
    worst_frequency_hz: float
    worst_value_db: float

    def to_dict(self, Ts: float) -> dict:
        """The template and its worst value, JSON-ready.

        """
        return {**self.template.to_dict(Ts), "satisfied": self.satisfied, "worst_db": self.worst_db,
                "worst_frequency_hz": self.worst_frequency_hz, "worst_value_db": self.worst_value_db}


def check_templates(loop: Loop, templates: list, omega: np.ndarray, *, tolerance_db: float = 1e-6) -> list[TemplateCheck]:
    """Evaluate templates on a loop over a grid.

    Parameters
    ----------
    loop : Loop
        The plant and controller.
    templates : list of Template
        The bounds.
    omega : numpy.ndarray
        Frequencies in rad/sample.
    tolerance_db : float
        How far above the bound still counts as met.

    Returns
    -------
    list of TemplateCheck
    """
    out = []
    for t in templates:
        b = t.bound(omega, loop.Ts)
        mask = np.isfinite(b)
        if not mask.any():
            out.append(TemplateCheck(t, True, -math.inf, math.nan, math.nan))
            continue
        mag = np.abs(loop.response(t.function, omega[mask]))
        ratio_db = 20 * np.log10(np.maximum(mag, 1e-300) / b[mask])
        k = int(np.argmax(ratio_db))
        out.append(TemplateCheck(t, bool(ratio_db[k] <= tolerance_db), float(ratio_db[k]),
                                 float(omega[mask][k] / (2 * math.pi * loop.Ts)), float(20 * math.log10(max(mag[k], 1e-300)))))
    return out
