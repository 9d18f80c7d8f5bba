"""The design chain: spec → fixed parts → P → Bezout → (Youla shaping) → (reduction) → verification.

:func:`design` returns a :class:`DesignResult` with the controller R, S (q⁰ term first, fixed parts included), the
closed-loop polynomial P, margins and template checks on a fine grid for the design plant and every check plant, and
the Youla program's report. The design grid is log-spaced over (10⁻³·π, π] rad/sample plus the template band edges;
verification uses 20 000 frequencies and reports the worst violation between design-grid points.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from greybox.errors import ComputationError
from greybox.rs import frequency_grid

from .poles import desired_polynomial
from .sensitivity import Loop, Margins, margins
from .spec import DesignSpec, PlantSpec
from .templates import TemplateCheck, check_templates
from .youla import CentralSolution, YoulaResult, youla_shape

__all__ = ["DesignResult", "PlantCheck", "design", "design_grid", "verification_grid"]


def design_grid(spec: DesignSpec) -> np.ndarray:
    """The design grid of a spec: ``grid_points`` log-spaced frequencies on [10⁻³·π, π] rad/sample plus every
    template's band edges.

    Parameters
    ----------
    spec : DesignSpec
        The design spec.

    Returns
    -------
    numpy.ndarray
        ω in rad/sample, sorted and unique.
    """
    Ts = spec.plant.Ts
    edges = [2 * math.pi * f * Ts for t in spec.templates for f in t.band(Ts)]
    return frequency_grid(spec.grid_points, lowest=1e-3, spacing="log", extra=edges)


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


@dataclass(frozen=True)
class PlantCheck:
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

    def to_dict(self) -> dict:
        """name, stable, margins, templates and the plant (A, B, delay), JSON-ready.

        """
        return {"name": self.name, "stable": self.stable, "margins": self.margins.to_dict(),
                "templates": [t.to_dict(self.loop.Ts) for t in self.templates],
                "plant": {"A": self.loop.A.tolist(), "B": self.loop.B.tolist(), "delay": int(self.loop.d)}}


@dataclass
class DesignResult:
    """The designed controller and its verification.

    Attributes
    ----------
    spec : DesignSpec
        The spec it was designed from.
    R, S : numpy.ndarray
        The controller, q⁰ term first, fixed parts included.
    P : numpy.ndarray
        The closed-loop polynomial of the design plant.
    nominal : PlantCheck
        The design plant's verification.
    checks : list of PlantCheck
        The check plants' verification.
    youla : YoulaResult or None
        The Youla program's report (None for pole placement alone).
    bezout_condition : float
        The Sylvester matrix's condition number.
    reduction : dict or None
        The reduction's report, when ``reduce_to`` was given.
    robustness : dict or None
        The robustness report, when ``[robustness]`` was given.
    warnings : list of str
        Everything worth a look.
    """
    spec: DesignSpec
    R: np.ndarray
    S: np.ndarray
    P: np.ndarray
    nominal: PlantCheck
    checks: list[PlantCheck]
    youla: YoulaResult | None
    bezout_condition: float
    reduction: dict | None = None
    robustness: dict | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def templates_met(self) -> bool:
        """Every template holds for the design plant on the verification grid.

        """
        return all(t.satisfied for t in self.nominal.templates)

    def to_dict(self) -> dict:
        """The JSON of ``greybox design``.

        """
        m = self.nominal.margins
        return {
            "source": self.spec.source,
            "Ts": self.spec.plant.Ts,
            "R": self.R.tolist(),
            "S": self.S.tolist(),
            "nR": int(self.R.size - 1),
            "nS": int(self.S.size - 1),
            "P": self.P.tolist(),
            "HS": self.spec.HS.tolist(),
            "HR": self.spec.HR.tolist(),
            "plant": {"A": self.spec.plant.A.tolist(), "B": self.spec.plant.B.tolist(), "delay": self.spec.plant.delay},
            "stable": self.nominal.stable,
            "margins": m.to_dict(),
            "templates": [t.to_dict(self.spec.plant.Ts) for t in self.nominal.templates],
            "checks": [c.to_dict() for c in self.checks],
            "youla": self.youla.to_dict() if self.youla is not None else {"order": 0, "Q": [], "objective": None,
                                                                          "t": None, "status": "not used",
                                                                          "solve_time_s": 0.0},
            "bezout_condition": self.bezout_condition,
            "reduction": self.reduction,
            "robustness": self.robustness,
            "warnings": self.warnings,
        }

    def text(self) -> str:
        """The controller, margins, Youla report and template checks, as printed by ``greybox design``.

        """
        m = self.nominal.margins
        fmt = lambda p: "[" + ", ".join(f"{v:.8g}" for v in p) + "]"  # noqa: E731
        lines = [f"{self.spec.source}: RS controller, nR = {self.R.size - 1}, nS = {self.S.size - 1}, "
                 f"closed loop {'stable' if self.nominal.stable else 'UNSTABLE'}"]
        lines.append(f"  R = {fmt(self.R)}")
        lines.append(f"  S = {fmt(self.S)}")
        lines.append(f"  P = {fmt(self.P)}")
        lines.append(f"  margins: modulus {m.modulus:.4f}, delay {m.delay_s:.4g} s, phase {m.phase_deg:.2f}°, "
                     f"gain {m.gain_db:.2f} dB")
        if self.youla is not None:
            y = self.youla
            t = "" if y.t is None else f", t = {y.t:.4f}"
            how = (f"cutting planes: {y.cones} cones of {y.grid_points} frequencies, {y.rounds} programs"
                   if y.method == "cutting" else f"{y.cones} cones")
            how = f" ({how})" if y.cones else ""
            lines.append(f"  Youla: order {y.Q.size - 1}, objective {y.objective}{t}, {y.status} in {y.solve_time_s:.3f} s"
                         f"{how}; binding: {y.binding}")
        for c in [self.nominal, *self.checks]:
            lines.append(f"  {c.name}: {'stable' if c.stable else 'UNSTABLE'}, modulus {c.margins.modulus:.4f}, "
                         f"delay {c.margins.delay_s:.4g} s")
            for t in c.templates:
                if not math.isfinite(t.worst_db):  # the template's band holds no grid frequency
                    lines.append(f"    ok   {t.template.label}: no frequency of the grid in its band")
                    continue
                bound = t.worst_value_db - t.worst_db  # the bound where the template comes closest
                lines.append(f"    {'ok  ' if t.satisfied else 'FAIL'} {t.template.label}: |{t.template.function}| "
                             f"{t.worst_value_db:+.2f} dB at {t.worst_frequency_hz:.4g} Hz against the bound "
                             f"{bound:+.2f} dB there ({'margin' if t.worst_db <= 0 else 'over by'} "
                             f"{abs(t.worst_db):.2f} dB)")
        if self.robustness:
            rb = self.robustness
            worst = rb["worst_case"]
            theta = ", ".join(f"{k}={v:.4g}" for k, v in worst["theta"].items())
            lines.append(f"  robustness ({rb['method']}, {rb['plants']} plants): {100 * rb['fraction_passed']:.1f}% pass, "
                         f"{100 * rb['fraction_stable']:.1f}% stable; worst modulus margin "
                         f"{rb['worst_modulus'] if rb['worst_modulus'] is not None else float('nan'):.4f} at {theta}")
        if self.reduction:
            r = self.reduction
            lines.append(f"  reduced from nS = {r['from_order']} to {r['order']}: error bound {r['error_bound']:.3g}, "
                         f"measured {r['hinf_error']:.3g}")
        return "\n".join(lines)

    def plot(self, axes=None):
        """|S_yp| and |S_up| (dB) with their templates, for the design plant and each check plant, and a panel for
        every other sensitivity function that has a template (the delay-margin template is on |S_yr|). Each template
        has its own line style; the legends sit beside the axes, off the curves."""
        import matplotlib

        functions = ["Syp", "Sup"] + [f for f in dict.fromkeys(t.function for t in self.spec.templates)
                                      if f not in ("Syp", "Sup")]
        if axes is None:
            matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt

            fig, axes = plt.subplots(len(functions), 1, sharex=True, figsize=(10, 3.4 * len(functions)))
        else:
            fig = axes[0].figure
        Ts = self.spec.plant.Ts
        w = verification_grid(4000)
        f = w / (2 * math.pi * Ts)
        styles = [(":", "black"), ("-.", "dimgray"), ((0, (5, 1, 1, 1, 1, 1)), "black"), ("--", "gray"),
                  ((0, (1, 3)), "black")]
        for ax, function in zip(axes, functions):
            for k, c in enumerate([self.nominal, *self.checks]):
                ax.semilogx(f, 20 * np.log10(np.abs(c.loop.response(function, w))), lw=1.6 if k == 0 else 1.0,
                            ls="-" if k == 0 else "--", label=c.name)
            for j, t in enumerate(x for x in self.spec.templates if x.function == function):
                ls, colour = styles[j % len(styles)]
                with np.errstate(divide="ignore"):
                    ax.semilogx(f, 20 * np.log10(t.bound(w, Ts)), color=colour, lw=1.3, ls=ls, label=t.label)
            low = min(line.get_ydata()[np.isfinite(line.get_ydata())].max() for line in ax.get_lines()) - 60
            ax.set_ylim(bottom=max(ax.get_ylim()[0], low))  # notches and zeros at Nyquist would squash the plot
            ax.set_ylabel(f"|{function}| (dB)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        axes[-1].set_xlabel("frequency (Hz)")
        axes[0].set_title(f"{self.spec.source}: nR = {self.R.size - 1}, nS = {self.S.size - 1}")
        fig.tight_layout()
        return fig


def _trim(p: np.ndarray) -> np.ndarray:
    """Drop trailing coefficients below 1e-12 of the largest (round-off of the Youla and reduction algebra)."""
    p = np.asarray(p, dtype=float)
    keep = np.nonzero(np.abs(p) > 1e-12 * np.abs(p).max())[0]
    return p[: keep[-1] + 1] if keep.size else p[:1]


def check_plant(plant: PlantSpec, R, S, templates, omega) -> PlantCheck:
    loop = Loop(plant.A, plant.B, plant.delay, R, S, plant.Ts, plant.name)
    return PlantCheck(plant.name, loop.is_stable(), margins(loop, omega), check_templates(loop, templates, omega), loop)


def design(spec: DesignSpec, *, executor: Executor | None = None, progress: Callable | None = None) -> DesignResult:
    """The design chain: fixed parts → P → Bezout → Youla shaping → reduction → verification.

    Parameters
    ----------
    spec : DesignSpec
        From :func:`~control_design.spec.load_spec`.
    executor : concurrent.futures.Executor, optional
        Runs the robustness analysis' plants.
    progress : callable, optional
        ``progress(done, total)`` during the robustness analysis.

    Returns
    -------
    DesignResult

    Raises
    ------
    InputError
        When the poles or fixed parts cannot be placed (a common root, too many poles).
    ComputationError
        When the Youla program is infeasible or fails, or the controller does not stabilise the design plant.
    """
    plant = spec.plant
    P = desired_polynomial(spec.poles, plant.Ts, plant.A, where=f"{spec.source}: [design].poles")
    central, bez = CentralSolution.solve(plant.A, plant.B, plant.delay, P, HS=spec.HS, HR=spec.HR, Ts=plant.Ts)
    warnings = list(spec.warnings) + bez.warnings
    R, S = bez.R, bez.S
    youla = None
    grid = design_grid(spec)
    if spec.youla_order > 0:
        if spec.robust and spec.checks:
            from .robust_design import robust_youla

            youla, notes = robust_youla(central, spec.templates, [plant, *spec.checks], order=spec.youla_order,
                                        omega=grid, iterations=spec.robust_iterations)
            warnings += notes
        else:
            if spec.youla_method == "cutting":  # the bounds hold on the verification grid itself
                grid = np.union1d(verification_grid(), grid)
            youla = youla_shape(central, spec.templates, order=spec.youla_order, objective=spec.objective,
                                band_hz=spec.objective_band_hz, omega=grid, method=spec.youla_method)
        R, S = youla.R, youla.S
        if youla.t is not None and youla.t > 1 + 1e-6:
            warnings.append(f"the templates cannot all be met with youla_order = {spec.youla_order}: slack "
                            f"t = {youla.t:.4g} > 1; binding: {youla.binding}")
    reduction = None
    if spec.reduce_to is not None:
        from .reduction import reduce_controller

        red = reduce_controller(R, S, plant.Ts, spec.reduce_to, HS=spec.HS, HR=spec.HR,
                                plant=(plant.A, plant.B, plant.delay))
        reduction = red.to_dict()
        R, S = red.R, red.S
        warnings += red.warnings
    fine = verification_grid()
    nominal = check_plant(plant, R, S, spec.templates, fine)
    if not nominal.stable:
        raise ComputationError(f"{spec.source}: the designed controller does not stabilise the design plant "
                               f"(max |pole| = {np.max(np.abs(nominal.loop.closed_loop_poles())):.4f})")
    checks = [check_plant(p, R, S, spec.templates, fine) for p in spec.checks]
    for t in nominal.templates:
        if not t.satisfied and (youla is None or youla.t is None or youla.t <= 1 + 1e-6):
            warnings.append(f"{t.template.label} is violated by {t.worst_db:.3f} dB at {t.worst_frequency_hz:.4g} Hz "
                            "on the fine verification grid (between design-grid points)")
    robustness = None
    if spec.robustness is not None:
        from .robustness import analyse

        robustness = analyse(spec, R, S, executor=executor, progress=progress).to_dict()
    return DesignResult(spec=spec, R=_trim(R), S=_trim(S), P=_trim(nominal.loop.P), nominal=nominal, checks=checks, youla=youla,
                        bezout_condition=bez.condition, reduction=reduction, robustness=robustness, warnings=warnings)
