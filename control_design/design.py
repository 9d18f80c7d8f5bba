"""The design chain: spec → fixed parts → P → Bezout → (Youla shaping) → (reduction) → verification.

:func:`design` returns a :class:`DesignResult` with the controller R, S (q⁰ term first, fixed parts included), the
closed-loop polynomial P, margins and template checks on a fine grid for the design plant and every check plant, and
the Youla program's report. The design grid is log-spaced over (10⁻³·π, π] rad/sample plus the template band edges;
verification uses 20 000 frequencies and reports the worst violation between design-grid points.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from greybox.errors import ComputationError, InputError
from greybox.results import Result
from greybox.rs import frequency_grid

from .poles import desired_polynomial
from .sensitivity import Margins
from .spec import DesignSpec, spec_from_dict, spec_from_system
from .verification import PlantCheck, check_plant, exact_delay_note, verification_grid
from .youla import CentralSolution, YoulaResult, youla_shape

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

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


@dataclass(repr=False)
class DesignResult(Result):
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
    fixed_order : dict or None
        The fixed-order refinement's report (:class:`~.order_design.OrderResult`), when ``order`` was given.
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
    fixed_order: dict | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def templates_met(self) -> bool:
        """Every template holds for the design plant on the verification grid.

        Returns
        -------
        bool
        """
        return all(t.satisfied for t in self.nominal.templates)

    @property
    def margins(self) -> Margins:
        """The design plant's stability margins (``nominal.margins``): modulus, delay, phase and gain.

        Returns
        -------
        Margins
        """
        return self.nominal.margins

    @property
    def Ts(self) -> float:
        """The sampling period in seconds.

        Returns
        -------
        float
        """
        return self.spec.plant.Ts

    def controller(self, name: str = "K"):
        """The designed controller as an :class:`~greybox.rs.RSController` (``.to_transfer_function()`` gives the
        python-control one).

        Parameters
        ----------
        name : str
            The controller's name.

        Returns
        -------
        RSController
        """
        from greybox.rs import RSController

        return RSController(name, self.R, self.S, self.Ts, f"designed from {self.spec.source}")

    def summary(self) -> str:
        """Orders, stability, the four margins and whether the templates hold.

        Returns
        -------
        str
        """
        m = self.margins
        met = sum(t.satisfied for t in self.nominal.templates)
        return (f"nR = {self.R.size - 1}, nS = {self.S.size - 1}, {'stable' if self.nominal.stable else 'UNSTABLE'}, "
                f"ΔM = {m.modulus:.4f}, Δτ = {m.delay_s:.4g} s, Δφ = {m.phase_deg:.2f}°, ΔG = {m.gain_db:.2f} dB, "
                f"templates {met}/{len(self.nominal.templates)} met, {len(self.checks)} check plant(s)")

    def to_dict(self) -> dict:
        """The JSON of ``greybox design``.

        Returns
        -------
        dict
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
            "fixed_order": self.fixed_order,
            "warnings": self.warnings,
        }

    def text(self) -> str:
        """The controller, margins, Youla report and template checks, as printed by ``greybox design``.

        Returns
        -------
        str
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
                             f"{abs(t.worst_db):.2f} dB){exact_delay_note(t, c.margins)}")
        if self.robustness:
            rb = self.robustness
            worst = rb["worst_case"]
            theta = ", ".join(f"{k}={v:.4g}" for k, v in worst["theta"].items())
            lines.append(f"  robustness ({rb['method']}, {rb['plants']} plants): {100 * rb['fraction_passed']:.1f}% pass, "
                         f"{100 * rb['fraction_stable']:.1f}% stable; worst modulus margin "
                         f"{rb['worst_modulus'] if rb['worst_modulus'] is not None else float('nan'):.4f} at {theta}")
        if self.fixed_order:
            fo = self.fixed_order
            lines.append(f"  fixed order {fo['order']} (from {fo['start']}): smallest template margin "
                         f"{fo['objective_db']:+.3f} dB over every template and plant, "
                         f"{'everything met' if fo['met'] else 'NOT met'}; binding: {fo['binding']} "
                         f"({fo['time_s']:.2f} s)")
        if self.reduction:
            r = self.reduction
            lines.append(f"  reduced from nS = {r['from_order']} to {r['order']}: error bound {r['error_bound']:.3g}, "
                         f"measured {r['hinf_error']:.3g}")
        return "\n".join(lines)

    def plot(self, ax: object = None, *, kind: str = "sensitivities") -> Figure:
        """The designed loop, design plant and every check plant (:func:`~.loop_plots.plot_loop`):
        ``"sensitivities"`` (|S_yp|, |S_up| and every templated function with its templates), ``"bode"`` or
        ``"nyquist"`` of the open loop with its margins.

        Parameters
        ----------
        ax : matplotlib Axes or sequence of Axes, optional
            Where to draw; a new figure when None.
        kind : {"sensitivities", "bode", "nyquist"}
            Which plot.

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        InputError
            When ``kind`` is unknown.
        """
        from .loop_plots import plot_loop

        return plot_loop(self, kind, ax=ax)


def _trim(p: np.ndarray) -> np.ndarray:
    """Drop trailing coefficients below 1e-12 of the largest (round-off of the Youla and reduction algebra)."""
    p = np.asarray(p, dtype=float)
    keep = np.nonzero(np.abs(p) > 1e-12 * np.abs(p).max())[0]
    return p[: keep[-1] + 1] if keep.size else p[:1]


def design(spec: DesignSpec | Mapping | object, *, Ts: float | None = None, executor: Executor | None = None,
           progress: Callable | None = None, **options) -> DesignResult:
    """The design chain: fixed parts → P → Bezout → Youla shaping → reduction → verification.

    ``spec`` is a parsed spec file, a spec document (the TOML's tables as a dict), or the plant itself as a
    python-control ``TransferFunction`` / ``StateSpace`` (or scipy ``dlti`` / ``lti``) with the spec's other tables
    as keywords, in python-control's manner::

        G = control.tf([1.0], [1.0, 1.0])                       # continuous: sampled at Ts by exact ZOH
        result = design(G, Ts=0.1, integrator=True, poles=[{"z": 0.5, "multiplicity": 2}],
                        margins={"modulus": 0.5})
        result.margins.modulus, result.controller().to_transfer_function()

    Parameters
    ----------
    spec : DesignSpec, Mapping or a SISO system
        From :func:`~.spec.load_spec`; or a document for :func:`~.spec.spec_from_dict`; or the design plant (see
        :func:`~.spec.spec_from_system`).
    Ts : float, optional
        The sampling period for a continuous-time plant (a discrete plant's dt must agree when given).
    executor : concurrent.futures.Executor, optional
        Runs the robustness analysis' plants.
    progress : callable, optional
        ``progress(done, total)`` during the robustness analysis.
    **options
        With a system: the ``[design]`` keys (``poles``, ``HS``, ``HR``, ``integrator``, ``internal_model``,
        ``notches``, ``youla_order``, ``objective``, ``reduce_to``, …), ``margins`` ({modulus, delay_s}),
        ``templates`` (list of [[template]] tables), ``checks`` (further systems or plant tables), ``delay`` (extra
        samples) and ``name``.

    Returns
    -------
    DesignResult

    Raises
    ------
    InputError
        When the poles or fixed parts cannot be placed (a common root, too many poles), a keyword is unknown, or
        the plant is not a valid SISO system (continuous without Ts, MIMO, not causal).
    ComputationError
        When the Youla program is infeasible or fails, or the controller does not stabilise the design plant.
    """
    if isinstance(spec, DesignSpec):
        if options or Ts is not None:
            raise InputError(f"design(): a parsed DesignSpec takes no further options (got "
                             f"{', '.join(sorted([*options, *(['Ts'] if Ts is not None else [])]))})")
    elif isinstance(spec, Mapping):
        if options or Ts is not None:
            raise InputError("design(): a spec document takes no further options; put them in its tables")
        spec = spec_from_dict(spec, source="design()")
    else:
        spec = spec_from_system(spec, Ts=Ts, **options)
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
    fixed_order = None
    if spec.order is not None:
        from .order_design import reduced_starts, refine_order

        starts = reduced_starts(spec, _trim(R), _trim(S), spec.order)
        if youla is not None:  # the pole-placement controller too (reduced when of higher order)
            starts += [(f"pole placement: {name}", r, s)
                       for name, r, s in reduced_starts(spec, _trim(bez.R), _trim(bez.S), spec.order)]
        refined = refine_order(spec, spec.order, starts)
        if not refined.met:
            raise ComputationError(f"{spec.source}: no controller of order {spec.order} found that meets every "
                                   f"template on every plant: smallest margin {refined.objective_db:+.3f} dB, "
                                   f"binding: {refined.binding}")
        fixed_order = refined.to_dict()
        R, S = refined.R, refined.S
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
                        bezout_condition=bez.condition, reduction=reduction, robustness=robustness, fixed_order=fixed_order,
                        warnings=warnings)
