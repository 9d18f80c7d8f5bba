"""The result of :func:`~greybox.dvd.scurve_fit.fit_scurve`: the fitted parameters with their standard errors
(:class:`FittedParameter`, :class:`FittedParameters`) and the fit report :class:`SCurveFit` (text, JSON, figure).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from greybox.parameters import Parameter, ParameterSet
from greybox.results import Estimate, Result, figure_axes

from .optics import SCurveModel
from .scurve_features import SCurveFeatures, refuse_path
from .scurve_io import SCurveData
from .scurve_select import StructureSelection, _jsonable

__all__ = ["FittedParameter", "FittedParameters", "SCurveFit"]


class FittedParameter(Estimate):
    """A fitted parameter: its value as a float that carries its standard error ``.std`` (NaN for a fixed one), and
    the :class:`~greybox.parameters.Parameter`'s name, unit, bounds and fixed flag.

    ``float(p)``, arithmetic and formatting use the value; ``p.value`` is it as a plain float.

    Parameters
    ----------
    parameter : Parameter
        The parameter at its fitted value.
    std : float, optional
        Its standard error.
    """

    parameter: Parameter

    def __new__(cls, parameter: Parameter, std: float = math.nan) -> FittedParameter:
        obj = super().__new__(cls, parameter.value, std)
        obj.parameter = parameter
        return obj

    def __reduce__(self):
        return (FittedParameter, (self.parameter, self.std))

    @property
    def name(self) -> str:
        """The parameter's name.

        Returns
        -------
        str
        """
        return self.parameter.name

    @property
    def unit(self) -> str:
        """The parameter's unit.

        Returns
        -------
        str
        """
        return self.parameter.unit

    @property
    def min(self) -> float:
        """The lower bound.

        Returns
        -------
        float
        """
        return self.parameter.min

    @property
    def max(self) -> float:
        """The upper bound.

        Returns
        -------
        float
        """
        return self.parameter.max

    @property
    def fixed(self) -> bool:
        """Whether the parameter was held fixed.

        Returns
        -------
        bool
        """
        return self.parameter.fixed

    @property
    def description(self) -> str:
        """The parameter's description.

        Returns
        -------
        str
        """
        return self.parameter.description


class FittedParameters(ParameterSet):
    """The fitted parameter set: a :class:`~greybox.parameters.ParameterSet` (values, bounds, free set; usable as the
    model's parameters) whose entries are :class:`FittedParameter` values, floats with ``.std``.

    ``float(fit.parameters["gain"])`` is the fitted gain, ``fit.parameters["gain"].std`` its standard error.

    Parameters
    ----------
    parameters : ParameterSet or iterable of Parameter
        The fitted values.
    std_errors : mapping of str to float, optional
        Standard errors of the free parameters.
    """

    def __init__(self, parameters: ParameterSet | list[Parameter] = (), std_errors: Mapping[str, float] | None = None):
        super().__init__(list(parameters._params if isinstance(parameters, ParameterSet) else parameters))
        self._std = {name: float(v) for name, v in (std_errors or {}).items()}

    def __getitem__(self, name: str) -> FittedParameter:
        parameter = super().__getitem__(name)
        return FittedParameter(parameter, self._std.get(name, math.nan))

    def __iter__(self) -> Iterator[FittedParameter]:
        return (FittedParameter(p, self._std.get(p.name, math.nan)) for p in self._params)

    def estimates(self) -> dict[str, Estimate]:
        """Every parameter as an :class:`~greybox.results.Estimate` by name (std NaN for the fixed ones).

        Returns
        -------
        dict of str to Estimate
        """
        return {p.name: Estimate(p.value, self._std.get(p.name, math.nan)) for p in self._params}


@dataclass(repr=False)
class SCurveFit(Result):
    """Result of :func:`~greybox.dvd.scurve_fit.fit_scurve`; positions in metres internally, :meth:`to_dict`
    converts to the data's unit.

    Attributes
    ----------
    kind : str
        The S-curve model.
    parameters : FittedParameters
        The fitted values (fixed ones unchanged), a ParameterSet whose entries are floats with ``.std``:
        ``float(fit.parameters["gain"])``, ``fit.parameters["gain"].std``.
    std_errors : dict
        σ²(JᵀJ)⁻¹ standard errors of the free parameters.
    correlation : numpy.ndarray
        Their correlation matrix.
    rms_residual, r2 : float
        Residual rms and R².
    status : str
        IPOPT's return status.
    success : bool
        IPOPT converged.
    iterations : int
        IPOPT iterations.
    time_s : float
        Wall time of the fit.
    features : SCurveFeatures
        Of the fitted curve.
    sensitivities, relative_sensitivities : dict
        AD sensitivities of every feature to every parameter.
    data : SCurveData
        The data fitted.
    fitted : numpy.ndarray
        The model at the data's Δz.
    noise_estimate : float
        The noise level of e_F (:func:`~greybox.dvd.scurve_io.noise_level` of the residual).
    hessian : str
        "gauss-newton" or "exact".
    starts : list of dict
        Every multi-start candidate and its outcome.
    warnings : list of str
        Everything worth a look.
    structure : StructureSelection
        With ``free="auto"``: every optional parameter tried, a list of ``{parameter, kept, statistic (F), p_value,
        max_correlation, correlated_with, reason}``.
    fit_quality : dict
        ``verdict`` ("at the noise floor" or "structured residuals: the model misses something"), ``rms_over_noise``
        and ``residual_test`` of e_F, and ``signals`` with the same per fitted signal.
    sum_fitted : numpy.ndarray or None
        The model's Σ at the data's Δz, when Σ was fitted.
    sum_rms_residual : float or None
        Its rms residual.
    weights : (float, float) or None
        1/σ of e_F and Σ in the joint fit.
    quadrant_gains : dict or None
        Per-quadrant gain, offset and relative gain when the data give VA..VD.
    model_choice : dict or None
        With ``model="auto"``: ``{candidates, costs, chosen}``, the weighted cost ‖r‖² of each model's core fit.
    tabulation : dict or None
        For a curve of more than :data:`~greybox.dvd.scurve_fit.KNOTS_ABOVE` rows: ``{knots, max_relative_error}``
        of the Hermite knots the final fit evaluated the model on (the error relative to the peak-to-peak, between
        knots, at the optimum).
    """

    kind: str
    parameters: ParameterSet
    std_errors: dict[str, float]
    correlation: np.ndarray
    rms_residual: float
    r2: float
    status: str
    success: bool
    iterations: int
    time_s: float
    features: SCurveFeatures
    sensitivities: dict
    relative_sensitivities: dict
    data: SCurveData
    fitted: np.ndarray
    noise_estimate: float
    hessian: str = "gauss-newton"
    starts: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    structure: StructureSelection = field(default_factory=StructureSelection)
    fit_quality: dict = field(default_factory=dict)
    sum_fitted: np.ndarray | None = None
    sum_rms_residual: float | None = None
    weights: tuple[float, float] | None = None
    quadrant_gains: dict | None = None
    tabulation: dict | None = None
    model_choice: dict | None = None

    def __post_init__(self):
        if not isinstance(self.parameters, FittedParameters):
            self.parameters = FittedParameters(self.parameters, self.std_errors)
        if not isinstance(self.structure, StructureSelection):
            self.structure = StructureSelection(self.structure)

    @property
    def verdict(self) -> str:
        """"at the noise floor" or "structured residuals: the model misses something"."""
        return self.fit_quality.get("verdict", "")

    @property
    def model(self) -> SCurveModel:
        """The fitted S-curve model (e_F and Σ at any Δz in metres).

        Returns
        -------
        SCurveModel
        """
        return SCurveModel(self.kind, self.parameters)

    def summary(self) -> str:
        """Key numbers: points, rms residual, R², the verdict, gain, astigmatic distance, detector size, zero crossing.

        Returns
        -------
        str
        """
        p = self.parameters
        zero = self.features.zero_crossing
        unit = self.data.unit_label
        where = "n/a" if zero is None else f"{zero / self.data.scale:.4g} {unit}"
        return (f"{self.kind}, {self.data.dz.size} points of {Path(self.data.source).name}, rms {self.rms_residual:.3g} V, "
                f"R² {self.r2:.6f}, {self.verdict or 'no verdict'}; gain {p['gain']!r}, astigmatism_mm "
                f"{p['astigmatism_mm']!r}, detector_half_um {p['detector_half_um']!r}; zero crossing {where}; IPOPT "
                f"{self.status}")

    @property
    def free_names(self) -> tuple[str, ...]:
        """The fitted parameters.

        """
        return self.parameters.free_names

    def to_dict(self) -> dict:
        """The JSON of ``greybox fit-scurve``, positions in the data's unit.

        """
        scale = self.data.scale
        feats = self.features.to_dict(scale)
        lin = feats["linear_range"]
        return {
            "model": self.kind,
            "source": self.data.source,
            "dz_unit": self.data.unit,
            "parameters": self.parameters.as_dict(),
            "free": list(self.free_names),
            "units": {p.name: p.unit for p in self.parameters},
            "std_errors": self.std_errors,
            "correlation": {"names": list(self.free_names), "matrix": np.round(self.correlation, 12).tolist()},
            "rms_residual": self.rms_residual,
            "noise_estimate": self.noise_estimate,
            "r2": self.r2,
            "points": int(self.data.dz.size),
            "signals": ["e_F"] + ([] if self.sum_fitted is None else ["sum"]),
            "sum": None if self.sum_fitted is None else {
                "source": self.data.sum_kind, "rms_residual": self.sum_rms_residual,
                "weights": {"e_F": self.weights[0], "sum": self.weights[1]}},
            "structure": list(self.structure),
            "model_choice": _jsonable(self.model_choice),
            "fit_quality": _jsonable(self.fit_quality),
            "quadrant_gains": self.quadrant_gains,
            "features": {
                **feats,
                "linear_range_width": None if lin is None else lin[1] - lin[0],
                "lock_on_width": feats["lock_on_range"][1] - feats["lock_on_range"][0],
            },
            "sensitivities": {
                "units": "d(feature in SI: m, V, V/m)/d(parameter in its unit)",
                "absolute": self.sensitivities,
                "relative": self.relative_sensitivities,
            },
            "solver": {
                "name": "ipopt",
                "status": self.status,
                "success": self.success,
                "iterations": self.iterations,
                "hessian": self.hessian,
                "time_s": self.time_s,
                "starts": self.starts,
                "tabulation": self.tabulation,
            },
            "warnings": list(self.warnings),
        }

    def text(self) -> str:
        """The report printed by ``greybox fit-scurve``.

        """
        unit = self.data.unit_label
        lines = [f"{self.data.source}: {self.kind} S-curve fit, {self.data.dz.size} points, IPOPT {self.status} "
                 f"({self.iterations} iterations, {self.time_s:.3f} s, {len(self.starts)} starts)"]
        lines.append(f"  rms residual {self.rms_residual:.4g} (noise estimate {self.noise_estimate:.4g}), R² = {self.r2:.6f}")
        if self.tabulation:
            lines.append(f"  model evaluated on {self.tabulation['knots']} Hermite knots (max error "
                         f"{self.tabulation['max_relative_error']:.2g} of the peak-to-peak between knots)")
        if self.sum_fitted is not None:
            lines.append(f"  fitted together with Σ ({'VA + VB + VC + VD' if self.data.sum_kind == 'quadrants' else 'sum column'}"
                         f"): rms residual {self.sum_rms_residual:.4g}, weights 1/σ = {self.weights[0]:.4g}, "
                         f"{self.weights[1]:.4g} per V")
        if self.model_choice:
            costs = ", ".join(f"{k} {v:.6g}" for k, v in self.model_choice["costs"].items())
            lines.append(f"  model chosen from the data (--model auto): {self.kind}, the smaller cost of the core fits "
                         f"({costs})")
        if self.structure:
            lines += ["  " + line for line in self.structure.text().splitlines()]
        q = self.fit_quality
        if q:
            parts = [f"{name} rms/noise {v['rms_over_noise']:.3f} (≤ {v['rms_bound']:.3f}), autocorrelation p = "
                     f"{v['residual_test']['p_value']:.3g}" for name, v in q["signals"].items()]
            lines.append(f"  fit quality: {q['verdict']} ({'; '.join(parts)})")
        lines.append("  parameter                 value         std error   unit")
        for p in self.parameters:
            se = self.std_errors.get(p.name)
            tag = f"{se:12.4g}" if se is not None else "       fixed"
            lines.append(f"  {p.name:<20} {p.value:14.6g} {tag}   {p.unit}")
        lines.append("  features:")
        lines += ["    " + line for line in self.features.text(self.data.scale, unit).splitlines()]
        if self.quadrant_gains:
            lines.append("  quadrant gains (V per unit beam power, relative to their mean): " + ", ".join(
                f"{q} {v['gain']:.4g} ({v['relative']:.4f})" for q, v in self.quadrant_gains.items()))
        lines.append("  relative sensitivities (p/F_ref)·∂F/∂p of the features (positions: F_ref = lock-on width):")
        names = [n for n in self.parameters.names if any((r.get(n) or 0) != 0 for r in self.relative_sensitivities.values())]
        widths = [max(11, len(n)) + 2 for n in names]  # whole names: f_objective_mm, not f_objective_m
        lines.append("    " + " " * 15 + "".join(f"{n:>{w}}" for n, w in zip(names, widths)))
        for feature, row in self.relative_sensitivities.items():
            cells = "".join(f"{'—':>{w}}" if row[n] is None else f"{(row[n] if abs(row[n]) > 1e-9 else 0.0):{w}.4g}"
                            for n, w in zip(names, widths))
            lines.append(f"    {feature:<15}{cells}")
        return "\n".join(lines)

    def plot(self, ax: object = None):
        """Data and fit, the linear-gain line and the lock-on range (top); Σ and its fit when fitted (middle);
        residuals with the ±noise band and the fit-quality verdict (bottom).

        Parameters
        ----------
        ax : matplotlib Axes or sequence of Axes, optional
            None: a new figure with every panel. One Axes: the data and the fit only. A sequence: one Axes per panel
            (2, or 3 with Σ).

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        TypeError
            When ``ax`` is a file name (call ``fit.plot().savefig(name)``).
        ValueError
            When a sequence of Axes has another length than the panels.
        """
        refuse_path(ax, "fit")
        joint = self.sum_fitted is not None
        rows = 3 if joint else 2
        if ax is None:
            fig, axes = figure_axes(None, size=(8, 7.5 if joint else 6), nrows=rows, sharex=True,
                                    gridspec_kw={"height_ratios": [3, 2, 1.4] if joint else [3, 1.2]})
            axes, own = list(axes), True
        else:
            fig, _ = figure_axes(ax)
            axes, own = (list(np.ravel(ax)) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]), False
            if len(axes) not in (1, rows):
                raise ValueError(f"plot(ax): give one Axes (data and fit) or {rows} (every panel), got {len(axes)}")
        unit, scale = self.data.unit_label, self.data.scale
        x = self.data.dz / scale
        dense = np.linspace(self.data.dz[0], self.data.dz[-1], 1500)
        model = SCurveModel(self.kind, self.parameters)
        top, bottom = axes[0], (axes[-1] if len(axes) > 1 else None)
        curve_e, curve_s = model.evaluate_signals(dense)
        top.plot(x, self.data.e, ".", ms=3, color="0.45", label="data")
        top.plot(dense / scale, curve_e, color="C0", lw=1.6, label=f"{self.kind} fit")
        f = self.features
        lo, hi = (v / scale for v in f.lock_on_range)
        top.axvspan(lo, hi, color="C2", alpha=0.10, label="lock-on range")
        if f.zero_crossing is not None:
            z0, slope = f.zero_crossing, f.slope_at_zero
            span = np.array([f.dz_min, f.dz_max])
            top.plot(span / scale, slope * (span - z0), "--", color="C3", lw=1, label="linear gain")
            if f.linear_range is not None:
                for v in f.linear_range:
                    top.axvline(v / scale, color="C3", lw=0.6, ls=":")
        top.plot([f.dz_max / scale, f.dz_min / scale], [f.e_max, f.e_min], "v", color="C1", ms=6, label="peaks")
        top.set_ylabel("e_F (V)")
        kept = [d["parameter"] for d in self.structure if d["kept"]]
        extra = f"; auto free set added {', '.join(kept)}" if kept else ""
        title = f"{self.data.source}: rms residual {self.rms_residual:.3g}, R² {self.r2:.5f}{extra}"
        inches = top.get_position().width * top.figure.get_figwidth()
        width = max(40, int(inches * 12))  # characters per line at this font size: the title is never cut
        top.set_title(textwrap.fill(title, width), fontsize="medium")
        top.legend(fontsize="small", loc="upper left")
        top.grid(alpha=0.3)
        if bottom is None:
            top.set_xlabel(f"Δz ({unit})")
            return fig
        if joint:
            mid = axes[1]
            mid.plot(x, self.data.sigma, ".", ms=3, color="0.45", label="Σ data")
            mid.plot(dense / scale, curve_s, color="C4", lw=1.6, label="Σ fit")
            mid.set_ylabel("Σ (V)")
            mid.legend(fontsize="small", loc="upper left")
            mid.grid(alpha=0.3)
        noise = self.noise_estimate
        bottom.axhspan(-noise, noise, color="C0", alpha=0.12, label="± noise estimate (e_F)")
        bottom.plot(x, self.data.e - self.fitted, ".", ms=3, color="C0", label="e_F")
        if joint:
            bottom.plot(x, self.data.sigma - self.sum_fitted, ".", ms=2, color="C4", alpha=0.7, label="Σ")
        bottom.axhline(0, color="black", lw=0.8)
        bottom.set_xlabel(f"Δz ({unit})")
        bottom.set_ylabel("residual (V)")
        q = self.fit_quality
        if q:  # each signal's numbers: the verdict may come from Σ while e_F passes
            signals = q.get("signals") or {"e_F": q}
            parts = [f"{'Σ' if name == 'sum' else name} rms/noise {s['rms_over_noise']:.3f}, autocorrelation p = "
                     f"{s['residual_test']['p_value']:.2g}" for name, s in signals.items()]
            bottom.set_title(f"{q['verdict'].split(':')[0]}: " + "; ".join(parts), fontsize="small")
        bottom.legend(fontsize="x-small", loc="upper right", ncol=3)
        bottom.grid(alpha=0.3)
        if own:
            fig.tight_layout()
        return fig
