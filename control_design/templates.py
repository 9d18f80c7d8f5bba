"""Templates on sensitivity functions: upper bounds in dB over frequency bands, the modulus-margin bound and the
delay-margin bound |1 − S_yp(e^{jω})| < 1/|1 − e^{−jωτ}| (4.4 and after; |1 − S_yp| = |S_yr|).

A template is evaluated on a grid ω (rad/sample) as a bound vector b(ω) (linear, not dB) over its band; outside the
band it is inactive. :func:`check_templates` reports, per template, whether it holds on a grid and the worst value of
20·log10(|X|/b) (0 dB = on the bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from greybox.errors import InputError

from .sensitivity import FUNCTIONS, Loop

__all__ = ["Template", "modulus_template", "delay_template", "check_templates", "TemplateCheck"]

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
        if self.name:
            return self.name
        if self.kind == "modulus":
            return f"modulus margin (|Syp| ≤ {self.upper_db:+.2f} dB)"
        if self.kind == "delay":
            return f"delay margin {self.delay_s:g} s (|Syr| template)"
        top = "Nyquist" if self.f_max_hz is None else f"{self.f_max_hz:g} Hz"
        return f"|{self.function}| ≤ {self.upper_db:g} dB on [{self.f_min_hz:g} Hz, {top}]"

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
        if self.kind == "delay":
            tau = self.delay_s / Ts
            with np.errstate(divide="ignore"):
                b = 1.0 / np.abs(1 - np.exp(-1j * omega * tau))
            b = np.where(20 * np.log10(b) > DELAY_CAP_DB, np.nan, b)
        else:
            b = np.full(omega.shape, 10 ** (self.upper_db / 20))
        return np.where(active, b, np.nan)

    def to_dict(self, Ts: float) -> dict:
        """function, upper_db, band, kind and label, JSON-ready.

        """
        lo, hi = self.band(Ts)
        return {"function": self.function, "upper_db": self.upper_db, "band": [lo, hi], "kind": self.kind,
                "label": self.label, **({"delay_s": self.delay_s} if self.kind == "delay" else {})}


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
