"""Verification of a controller on one plant: the fine grid, the closed-loop roots, margins and templates.

:func:`check_plant` puts a plant in closed loop with R, S and checks it on the verification grid
(:func:`verification_grid`, 20 000 frequencies): stability by the closed-loop roots, the modulus, delay, phase and
gain margins, and every template's worst value. Every design (pole placement, Youla shaping, reduction, the
fixed-order refinement, the LTI bound's central controllers) is checked the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from greybox.results import Result
from greybox.rs import frequency_grid

from .sensitivity import Loop, Margins, margins
from .spec import PlantSpec
from .templates import TemplateCheck, check_templates

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["PlantCheck", "check_plant", "verification_grid", "exact_delay_note"]


def verification_grid(n: int = 20000) -> np.ndarray:
    """The fine verification grid: n frequencies on [10⁻⁵·π, π] rad/sample, half log-spaced, half linear.

    Parameters
    ----------
    n : int
        Number of points before merging.

    Returns
    -------
    numpy.ndarray
        ω in rad/sample, sorted and unique.
    """
    return frequency_grid(n, lowest=1e-5)



def exact_delay_note(check: object, margins: object) -> str:
    """For a delay template that fails: the |S_yr| template is a sufficient condition for the delay margin, not a
    necessary one, so say what the exact delay margin Δτ (at the gain crossovers) gives; '' otherwise."""
    template = check.template
    if check.satisfied or template.kind != "delay" or not math.isfinite(margins.delay_s):
        return ""
    verdict = "meets" if margins.delay_s >= template.delay_s else "misses"
    return (f"; the template is sufficient, not necessary: the exact delay margin Δτ = {margins.delay_s:.4g} s "
            f"{verdict} {template.delay_s:g} s")

@dataclass(frozen=True, repr=False)
class PlantCheck(Result):
    """One plant in closed loop with the designed controller, verified on the fine grid.

    Attributes
    ----------
    name : str
        The plant's name.
    stable : bool
        Every closed-loop pole inside the unit circle.
    margins : Margins
        Modulus, delay, phase and gain margins.
    templates : list of TemplateCheck
        Every template's worst value.
    loop : Loop
        The loop itself.
    """
    name: str
    stable: bool
    margins: Margins
    templates: list[TemplateCheck]
    loop: Loop

    def summary(self) -> str:
        """Name, stability, modulus and delay margins, templates met.

        Returns
        -------
        str
        """
        met = sum(t.satisfied for t in self.templates)
        return (f"{self.name}: {'stable' if self.stable else 'UNSTABLE'}, ΔM = {self.margins.modulus:.4f}, "
                f"Δτ = {self.margins.delay_s:.4g} s, templates {met}/{len(self.templates)} met")

    def text(self) -> str:
        """The summary and one line per template.

        Returns
        -------
        str
        """
        return "\n".join([self.summary(), *(f"  {'ok  ' if t.satisfied else 'FAIL'} {t.template.label}: worst "
                                            f"{t.worst_db:+.2f} dB at {t.worst_frequency_hz:.4g} Hz"
                                            f"{exact_delay_note(t, self.margins)}" for t in self.templates)])

    def plot(self, ax: object = None, *, kind: str = "bode") -> Figure:
        """This plant's loop: :func:`~.loop_plots.plot_loop` (``"bode"``, ``"nyquist"`` or ``"sensitivities"``).

        Parameters
        ----------
        ax : matplotlib Axes or sequence of Axes, optional
            Where to draw.
        kind : str
            Which plot.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .loop_plots import plot_loop

        return plot_loop(self, kind, ax=ax)

    def to_dict(self) -> dict:
        """name, stable, margins, templates and the plant (A, B, delay), JSON-ready.

        Returns
        -------
        dict
        """
        return {"name": self.name, "stable": self.stable, "margins": self.margins.to_dict(),
                "templates": [t.to_dict(self.loop.Ts) for t in self.templates],
                "plant": {"A": self.loop.A.tolist(), "B": self.loop.B.tolist(), "delay": int(self.loop.d)}}



def check_plant(plant: PlantSpec, R, S, templates, omega) -> PlantCheck:
    """The plant in closed loop with R, S, verified on ``omega``.

    Parameters
    ----------
    plant : PlantSpec
        The plant.
    R, S : array_like
        The controller, q⁰ term first, fixed parts included.
    templates : list of Template
        The templates to check.
    omega : numpy.ndarray
        The grid in rad/sample (:func:`verification_grid`).

    Returns
    -------
    PlantCheck
    """
    loop = Loop(plant.A, plant.B, plant.delay, R, S, plant.Ts, plant.name)
    return PlantCheck(plant.name, loop.is_stable(), margins(loop, omega), check_templates(loop, templates, omega), loop)
