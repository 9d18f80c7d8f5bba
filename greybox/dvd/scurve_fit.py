"""Fitting S-curves to measured data: CasADi nlpsol with IPOPT, exact derivatives, bounds, scaled parameters.

Problem: minimise ½ Σ_i (e_F(Δz_i; θ) − e_i)² over the free pick-up parameters θ within their bounds. The optimiser
works on x = θ / scale, each scale taken from the start value or from the data (the offset from the signal's span, Δz0
from the peak spacing), so every variable is O(1). The residual and its gradient are natively compiled and mapped over
the data (:mod:`greybox.compiled`). IPOPT gets the gradient Jᵀr from CasADi AD and, by default, the Gauss–Newton
Hessian JᵀJ with a light Marquardt damping; when that stalls it finishes with the exact Hessian of the Lagrangian
(``hessian="exact"`` uses it throughout).

Start values are found from the data: the peaks and the baseline of the tails fix gain, offset and Δz0 (the midpoint
of the peaks); the peak spacing fixes the astigmatic distance through the nominal model's own peak spacing; a multi-start over
the detector size (and beam quality) covers the shape of the lobes. The starts run on a subsample of at most 120
points and the best one is refined on all the data.

Report: parameters with standard errors from σ²(JᵀJ)⁻¹ at the optimum (σ² = SSR/(N − d0)), their correlation matrix,
rms residual, R², IPOPT's status and iteration count, the features of the fitted curve and their sensitivities.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike
from scipy.special import fdtrc

from greybox.compiled import bind
from greybox.errors import ComputationError, InputError
from greybox.fitting.analysis import EXACT_FIT, positive_correlation_test
from greybox.ipopt import IpoptOutcome, IpoptSolver
from greybox.limits import MAX_SCURVE_EXACT, check_product
from greybox.parameters import Parameter, ParameterSet
from greybox.results import Estimate, Result, figure_axes

from .optics import SCurveModel, default_parameters
from .scurve_features import (
    SCurveFeatures,
    feature_sensitivities,
    refuse_path,
    relative_sensitivities,
    scurve_features,
)
from .scurve_io import SCurveData, dz_unit, noise_level

__all__ = ["SCurveFit", "fit_scurve", "FittedParameter", "FittedParameters", "StructureSelection", "start_values",
           "variable_scales", "OPTIONAL", "SELECTION_ALPHA", "CORRELATION_BOUND"]

HESSIANS = ("exact", "gauss-newton")
SUBSAMPLE = 120
COARSE_MAX_ITER = 60
MARQUARDT = 1e-4
# the optional parameters of free="auto", tried as nested models in this order (ties: the smallest p-value wins)
# (gap_mm sets the slope asymmetry of the two focal lines' spot widths, g(1 − L/f) in greybox.dvd.optics)
OPTIONAL = ("beam_quality", "imbalance", "gap_mm", "detector_shift_um")
SELECTION_ALPHA = 0.01  # F-test level: an absent parameter is kept in about 1 % of noise draws
CORRELATION_BOUND = 0.995  # a kept parameter's largest |ρ| with the other free parameters stays below this
SELECTION_POINTS = 4000  # larger curves choose their free set on this many evenly spaced points
KNOTS_ABOVE = 20_000  # Gauss–Newton fits on more rows evaluate the model on Hermite knots (_KnotResiduals)
FIT_KNOTS = 2048  # the first knot count; refined (×4) until the interpolants are within KNOT_TOLERANCE
MAX_FIT_KNOTS = 131_072
KNOT_TOLERANCE = 1e-7  # of each signal's peak-to-peak, measured between the knots
NESTED_MAX_ITER = 30  # a nested fit stopped early only understates its cost reduction (a conservative F)
# variable scales of parameters whose nominal value is 0 (the optimiser works on x = θ / scale)
# or that may end near 0 (the gap, on its bound 0 for equal spot-width slopes)
TYPICAL_SCALE = {"detector_shift_um": 25.0, "imbalance": 0.05, "gap_mm": 20.0}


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


class StructureSelection(Result, list):
    """With ``free="auto"``: the optional parameters tried as nested models, one dict per candidate, ``{parameter,
    kept, statistic (F), p_value, max_correlation, correlated_with, reason}`` (a list of them, as in the JSON).

    Parameters
    ----------
    decisions : list of dict
        One per candidate tried.
    alpha : float
        The F-test level.
    correlation_bound : float
        The largest |ρ| a kept parameter may have with the others.
    """

    def __init__(self, decisions: list[dict] = (), alpha: float = SELECTION_ALPHA,
                 correlation_bound: float = CORRELATION_BOUND):
        super().__init__(decisions)
        self.alpha, self.correlation_bound = float(alpha), float(correlation_bound)

    @property
    def kept(self) -> list[str]:
        """The parameters added to the free set.

        Returns
        -------
        list of str
        """
        return [d["parameter"] for d in self if d["kept"]]

    def summary(self) -> str:
        """Kept and not kept, with p-values.

        Returns
        -------
        str
        """
        if not self:
            return "no optional parameter tried"
        parts = [f"{d['parameter']} {'kept' if d['kept'] else 'not kept'}"
                 + ("" if d.get("p_value") is None else f" (p = {d['p_value']:.2g})") for d in self]
        return f"F-test at α = {self.alpha}: " + ", ".join(parts)

    def text(self) -> str:
        """The selection table of the fit report.

        Returns
        -------
        str
        """
        lines = [f"free set chosen from the data (F-test, α = {self.alpha}, |ρ| < {self.correlation_bound}):"]
        for d in self:
            stat = "" if d["statistic"] is None else f"F = {d['statistic']:.4g}, p = {d['p_value']:.3g}; "
            lines.append(f"  {d['parameter']:<18} {'kept' if d['kept'] else 'not kept':<9} {stat}{d['reason']}")
        return "\n".join(lines) if self else "no optional parameter tried"

    def to_dict(self) -> dict:
        """``{alpha, correlation_bound, kept, decisions}`` (the fit's JSON holds the decisions alone).

        Returns
        -------
        dict
        """
        return {"alpha": self.alpha, "correlation_bound": self.correlation_bound, "kept": self.kept,
                "decisions": _jsonable(list(self))}

    def plot(self, ax: object = None):
        """The evidence −log₁₀ p of each candidate's F-test against the level −log₁₀ α (kept candidates in green;
        a candidate not fitted, collinear already, has no bar).

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        refuse_path(ax, "selection")
        fig, ax = figure_axes(ax, size=(7, 3.5))
        names = [d["parameter"] for d in self]
        evidence = [0.0 if d.get("p_value") is None else -math.log10(max(d["p_value"], 1e-300)) for d in self]
        ax.bar(names, evidence, color=["C2" if d["kept"] else "0.6" for d in self])
        for k, d in enumerate(self):
            if d.get("p_value") is None:
                ax.annotate("not fitted", (k, 0), ha="center", va="bottom", fontsize="small")
        ax.axhline(-math.log10(self.alpha), color="C3", lw=1, ls="--", label=f"α = {self.alpha}")
        ax.set_ylabel("−log₁₀ p (F-test)")
        ax.set_title("optional parameters: kept (green) when p < α and |ρ| < "
                     f"{self.correlation_bound}", fontsize="medium")
        ax.legend(fontsize="small")
        return fig


@dataclass(repr=False)
class SCurveFit(Result):
    """Result of :func:`fit_scurve`; positions in metres internally, :meth:`to_dict` converts to the data's unit.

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
    tabulation : dict or None
        For a curve of more than :data:`KNOTS_ABOVE` rows: ``{knots, max_relative_error}`` of the Hermite knots the
        final fit evaluated the model on (the error relative to the peak-to-peak, between knots, at the optimum).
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
        top.set_title(f"{self.data.source}: rms residual {self.rms_residual:.3g}, R² {self.r2:.5f}{extra}",
                      fontsize="medium")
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
        if q:
            bottom.set_title(f"{q['verdict']}: rms/noise {q['rms_over_noise']:.3f}, residual autocorrelation p = "
                             f"{q['residual_test']['p_value']:.2g}", fontsize="small")
        bottom.legend(fontsize="x-small", loc="upper right", ncol=3)
        bottom.grid(alpha=0.3)
        if own:
            fig.tight_layout()
        return fig


def _jsonable(value):
    """numpy scalars and arrays to plain JSON types, recursively."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@lru_cache(maxsize=64)
def _nominal_peaks(kind: str, values: tuple[tuple[str, float], ...]) -> tuple[float, float, float, float]:
    """(dz_max, e_max, dz_min, e_min) of the model with gain 1, offset 0, Δz0 0: a grid with parabolic refinement."""
    params = default_parameters(kind).with_values(dict(values) | {"gain": 1.0, "offset": 0.0, "dz0_um": 0.0})
    grid = np.linspace(-80e-6, 80e-6, 1601) * params["astigmatism_mm"].value
    e = SCurveModel(kind, params).evaluate(grid)
    out = []
    for k in (int(np.argmax(e)), int(np.argmin(e))):
        k = min(max(k, 1), grid.size - 2)
        y0, y1, y2 = e[k - 1], e[k], e[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
        out += [grid[k] + shift * (grid[1] - grid[0]), y1 - 0.25 * (y0 - y2) * shift]
    return tuple(out)


def _moving_average(e: np.ndarray, k: int) -> np.ndarray:
    """np.convolve(e, ones(2k + 1)/(2k + 1), "same") by a cumulative sum: linear in the number of rows."""
    c = np.concatenate([[0.0], np.cumsum(e)])
    i = np.arange(e.size)
    return (c[np.minimum(i + k + 1, e.size)] - c[np.maximum(i - k, 0)]) / (2 * k + 1)


def start_values(data: SCurveData, kind: str, parameters: ParameterSet, count: int = 7) -> list[dict[str, float]]:
    """Start values from the curve's features, one dict per multi-start candidate (best guess first)."""
    e, dz = data.e, data.dz
    k = max(1, dz.size // 100)
    smooth = _moving_average(e, k) if dz.size > 10 * k else e
    inner = slice(k, dz.size - k) if dz.size > 4 * k else slice(None)
    i_max = np.argmax(smooth[inner]) + (inner.start or 0)
    i_min = np.argmin(smooth[inner]) + (inner.start or 0)
    tail = max(2, dz.size // 10)
    baseline = float(np.median(np.concatenate([e[:tail], e[-tail:]])))
    spacing = abs(dz[i_max] - dz[i_min])
    height = float(smooth[i_max] - smooth[i_min])
    centre = 0.5 * (dz[i_max] + dz[i_min])
    sign = 1.0 if dz[i_max] > dz[i_min] else -1.0
    current = parameters.as_dict()
    h_values = [current["detector_half_um"] * f for f in (1.0, 0.6, 1.7, 0.35, 2.8, 0.8, 1.3)]
    m2_values = [current["beam_quality"] * f for f in (1.0, 1.6, 1.0, 2.2, 1.0, 1.3, 0.8)]
    starts = []
    for h, m2 in list(zip(h_values, m2_values))[:count]:
        h = float(np.clip(h, parameters["detector_half_um"].min, parameters["detector_half_um"].max))
        m2 = float(np.clip(m2, parameters["beam_quality"].min, parameters["beam_quality"].max))
        optics = {n: v for n, v in current.items() if n not in ("gain", "offset", "dz0_um")}
        optics.update(detector_half_um=h, beam_quality=m2)
        dz_max, e_max, dz_min, e_min = _nominal_peaks(kind, tuple(sorted(optics.items())))
        nominal_spacing = abs(dz_max - dz_min)
        nominal_height = e_max - e_min
        start = dict(current)
        start["detector_half_um"] = h
        start["beam_quality"] = m2
        start["astigmatism_mm"] = current["astigmatism_mm"] * spacing / nominal_spacing
        start["gain"] = sign * height / nominal_height
        start["offset"] = baseline
        start["dz0_um"] = (centre - 0.5 * (dz_max + dz_min) * spacing / nominal_spacing) / 1e-6
        if data.sigma is not None and not (parameters["sum_offset"].fixed and parameters["sum_gain"].fixed):
            _sum_start(start, data, kind, parameters)
        starts.append(start)
    return starts


def _sum_start(start: dict, data: SCurveData, kind: str, parameters: ParameterSet) -> None:
    """sum_offset (and a free sum_gain) by linear least squares of Σ on the start's beam fraction on the detector."""
    sub = np.unique(np.linspace(0, data.dz.size - 1, min(SUBSAMPLE, data.dz.size)).round().astype(int))
    fraction = SCurveModel(kind, parameters.with_values({**start, "imbalance": 0.0})).evaluate_all(data.dz[sub])[1]
    basis = abs(start["gain"]) * fraction
    y = data.sigma[sub]
    if not parameters["sum_gain"].fixed:
        coef, *_ = np.linalg.lstsq(np.column_stack([basis, np.ones_like(basis)]), y, rcond=None)
        lo, hi = parameters["sum_gain"].min, parameters["sum_gain"].max
        start["sum_gain"] = float(np.clip(coef[0], lo, hi))
    start["sum_offset"] = float(np.mean(y - start["sum_gain"] * basis))


def variable_scales(free_names, start: dict, data: SCurveData) -> np.ndarray:
    """Scales that make every optimisation variable O(1): |start value|, except the offsets (the signal's span), Δz0
    (the data's peak spacing, in µm), and the detector shift and imbalance (typical values), which may start at 0."""
    out = []
    for name in free_names:
        if name == "offset":
            out.append(max(float(np.ptp(data.e)), 1e-12))
        elif name == "sum_offset":
            out.append(max(float(np.ptp(data.sigma)) if data.sigma is not None else 1.0, 1e-12))
        elif name == "dz0_um":
            out.append(max(abs(data.dz[np.argmax(data.e)] - data.dz[np.argmin(data.e)]) / 1e-6, 1e-3))
        else:
            out.append(max(abs(start[name]), TYPICAL_SCALE.get(name, 1e-12)))
    return np.array(out)


class _Residuals:
    """The stacked weighted residual r = [w_e(e_F(Δz; θ(x)) − e); w_Σ(Σ(Δz; θ(x)) − Σ)] and J = ∂r/∂x at the last x
    asked for, shared by the gradient and the Hessian callbacks (IPOPT asks for both at the same point, and J is the
    expensive part). Without a Σ signal only the e_F block is present."""

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, s: np.ndarray | None, weights, scale):
        self.free = [int(i) for i in model.parameters.free_index]
        self.scale, self.N = scale, dz.size
        self.w_e, self.w_s = float(weights[0]), float(weights[1])
        self.target = np.concatenate([self.w_e * e] + ([] if s is None else [self.w_s * s]))
        self.joint = s is not None
        self.weight = 1.0 / max(_spread(self.w_e * e) + (0.0 if s is None else _spread(self.w_s * s)), 1e-300)
        self._gradient = (model.fast_gradients if self.joint else model.fast_gradient).map(dz.size, "serial")
        self._dz = np.ascontiguousarray(dz, dtype=float)
        self._key: bytes | None = None
        self._value: tuple[np.ndarray, np.ndarray] | None = None
        # numpy memory bound to the mapped function (CasADi's buffer interface): no DM conversion per evaluation.
        # Row-major N × n arrays are CasADi's column-major n × N matrices.
        n_all, N = len(model.parameters), dz.size
        self._P = np.empty((N, n_all))
        self._out = [np.empty(N), np.empty(N), np.empty((N, n_all)), np.empty((N, n_all))] if self.joint else [
            np.empty(N), np.empty((N, n_all))]
        self._bound = bind(self._gradient, [self._dz, self._P], self._out)
        # the values alone, for IPOPT's line-search trial points
        self.e, self.s = np.asarray(e, float), None if s is None else np.asarray(s, float)
        self._values = model.fast_signals.map(N, "serial")
        self._values_out = [np.empty(N), np.empty(N)]
        self._values_bound = bind(self._values, [self._dz, self._P], self._values_out)

    def full(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The full parameter vector: p with the free entries x · scale."""
        full = np.array(p, dtype=float).ravel().copy()
        full[self.free] = np.asarray(x, dtype=float).ravel() * self.scale
        return full

    def cost(self, x: np.ndarray, p: np.ndarray) -> float:
        """½w‖r‖², from the values alone."""
        full = self.full(x, p)
        if self._values_bound is not None:
            self._P[:] = full[None, :]
            self._values_bound()
            values, sums = self._values_out
        else:
            out = self._values(self._dz[None, :], np.repeat(full[:, None], self.N, axis=1))
            values, sums = np.array(out[0]).ravel(), np.array(out[1]).ravel()
        r = self.w_e * (values - self.e)
        total = float(r @ r)
        if self.s is not None:
            q = self.w_s * (sums - self.s)
            total += float(q @ q)
        return 0.5 * self.weight * total

    def value_gradient(self, x: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """½w‖r‖² and its gradient w Jᵀr in x."""
        r, J = self.at(x, p)
        return 0.5 * self.weight * float(r @ r), self.weight * (J.T @ r)

    def gauss_newton(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """w JᵀJ in x."""
        _, J = self.at(x, p)
        return self.weight * (J.T @ J)

    def _evaluate_all(self, full: np.ndarray) -> list[np.ndarray]:
        if self._bound is not None:
            self._P[:] = full[None, :]
            self._bound()
            return self._out
        out = self._gradient(self._dz[None, :], np.repeat(full[:, None], self.N, axis=1))
        return [np.array(v).ravel() if v.shape[0] == 1 else np.array(v).T for v in out]

    def at(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes() + p.tobytes()
        if key != self._key:
            full = p.copy()
            full[self.free] = x * self.scale
            out = self._evaluate_all(full)
            e, e_p = (out[0], out[2]) if self.joint else out
            blocks = [self.w_e * e]
            jac = [self.w_e * e_p[:, self.free]]
            if self.joint:
                blocks.append(self.w_s * out[1])
                jac.append(self.w_s * out[3][:, self.free])
            r = np.concatenate(blocks) - self.target
            J = np.vstack(jac) * self.scale[None, :]
            self._key, self._value = key, (r, J)
        return self._value


class _KnotResiduals:
    """The same residual, its gradient and Gauss–Newton matrix for long curves, in time nearly independent of the rows.

    e_F(Δz; θ) and Σ(Δz; θ) depend on Δz alone, so on K knots Δz_k spread evenly over the data's range the model's
    values and Δz-slopes v = (e_k, e'_k, Σ_k, Σ'_k) and their Jacobian ∂v/∂p (AD, natively compiled) define cubic
    Hermite interpolants; at the data points the prediction is W v with a fixed sparse N × 2K matrix W (four
    entries per row: the Hermite basis at the point). Then

        r = w (W v − y),   Jᵀr = w (∂v/∂x)ᵀ (Wᵀ r),   JᵀJ = w² (∂v/∂x)ᵀ (WᵀW) (∂v/∂x),

    with WᵀW (banded) formed once: a model evaluation costs K points instead of N and each iteration O(N) sparse
    work. :meth:`table_error` measures the interpolants against the exact model on a grid eight times finer than the
    knots; the fit refines the knots until it is below :data:`KNOT_TOLERANCE` of each signal's peak-to-peak.
    """

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, s: np.ndarray | None, weights, scale,
                 knots: int):
        self.model = model
        self.free = [int(i) for i in model.parameters.free_index]
        self.scale, self.N, self.K = scale, dz.size, int(knots)
        self.w_e, self.w_s = float(weights[0]), float(weights[1])
        self.e, self.s = np.asarray(e, float), None if s is None else np.asarray(s, float)
        self.joint = s is not None
        self.target = np.concatenate([self.w_e * self.e] + ([] if s is None else [self.w_s * self.s]))
        self.weight = 1.0 / max(_spread(self.w_e * e) + (0.0 if s is None else _spread(self.w_s * s)), 1e-300)
        self.nodes = np.linspace(float(np.min(dz)), float(np.max(dz)), self.K)
        self.W = self._hermite_map(dz)
        self.WT = self.W.T.tocsr()
        self.G = (self.WT @ self.W).tocsr()  # banded: seven diagonals
        n_all = len(model.parameters)
        self._nodes_in = np.ascontiguousarray(self.nodes)
        self._P = np.empty((self.K, n_all))
        self._v = np.empty((self.K, 4))
        self._v_p = np.empty((self.K, n_all, 4))
        self._map = model.fast_knots.map(self.K, "serial")
        self._bound = bind(self._map, [self._nodes_in, self._P], [self._v, self._v_p])
        self._values_map = model.fast_knot_values.map(self.K, "serial")
        self._values_bound = bind(self._values_map, [self._nodes_in, self._P], [self._v])
        self._key: bytes | None = None
        self._state = None

    full = _Residuals.full

    def _hermite_map(self, points: np.ndarray):
        """The sparse len(points) × 2K matrix that maps an interleaved knot vector (v_0, v'_0, v_1, v'_1, …) to the
        cubic Hermite interpolant at ``points``."""
        from scipy import sparse

        from .scurve_table import hermite_basis

        h = self.nodes[1] - self.nodes[0]
        u = (np.asarray(points, float) - self.nodes[0]) / h
        i = np.clip(np.floor(u).astype(np.int64), 0, self.K - 2)
        h00, h10, h01, h11 = hermite_basis(u - i)
        basis = np.column_stack([h00, h10 * h, h01, h11 * h])
        cols = (2 * i)[:, None] + np.arange(4)[None, :]  # [v_i, v'_i, v_{i+1}, v'_{i+1}] in the interleaved vector
        return sparse.csr_matrix((basis.ravel(), cols.ravel(), np.arange(0, 4 * i.size + 1, 4)),
                                 shape=(i.size, 2 * self.K))

    def _knots(self, full: np.ndarray, with_jacobian: bool):
        self._P[:] = full[None, :]
        if with_jacobian:
            if self._bound is not None:
                self._bound()
            else:
                out = self._map(self._nodes_in[None, :], self._P.T)
                self._v[:] = np.array(out[0]).T
                self._v_p[:] = np.array(out[1]).T.reshape(self.K, -1, 4)
        elif self._values_bound is not None:
            self._values_bound()
        else:
            self._v[:] = np.array(self._values_map(self._nodes_in[None, :], self._P.T)).T
        return self._v

    def _residual(self, v: np.ndarray) -> np.ndarray:
        blocks = [self.w_e * (self.W @ v[:, :2].ravel())]
        if self.joint:
            blocks.append(self.w_s * (self.W @ v[:, 2:].ravel()))
        return np.concatenate(blocks) - self.target

    def _jacobians(self) -> list[np.ndarray]:
        """∂v/∂x of the e_F (and Σ) knot vectors, 2K × n_free each, weighted."""
        vp = self._v_p[:, self.free, :] * self.scale[None, :, None]  # K × n_free × 4
        out = [self.w_e * vp[:, :, :2].transpose(0, 2, 1).reshape(2 * self.K, -1)]
        if self.joint:
            out.append(self.w_s * vp[:, :, 2:].transpose(0, 2, 1).reshape(2 * self.K, -1))
        return out

    def _at_point(self, x, p):
        key = np.asarray(x, float).tobytes() + np.asarray(p, float).tobytes()
        if key != self._key:
            v = self._knots(self.full(x, p), True)
            self._key, self._state = key, (self._residual(v), self._jacobians())
        return self._state

    def cost(self, x: np.ndarray, p: np.ndarray) -> float:
        r = self._residual(self._knots(self.full(x, p), False))  # the cached state holds copies, not _v
        return 0.5 * self.weight * float(r @ r)

    def value_gradient(self, x: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        r, jac = self._at_point(x, p)
        g = jac[0].T @ (self.WT @ r[: self.N])
        if self.joint:
            g = g + jac[1].T @ (self.WT @ r[self.N:])
        return 0.5 * self.weight * float(r @ r), self.weight * g

    def gauss_newton(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        _, jac = self._at_point(x, p)
        return self.weight * sum(D.T @ (self.G @ D) for D in jac)

    def at(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r and J = ∂r/∂x at all N points (J formed as W ∂v/∂x: for the covariance and the report)."""
        r, jac = self._at_point(x, p)
        return r, np.vstack([self.W @ D for D in jac])

    def table_error(self, full: np.ndarray) -> float:
        """max |interpolant − exact| over a grid eight times finer than the knots, relative to each signal's
        peak-to-peak (the larger of e_F and Σ)."""
        fine = np.linspace(self.nodes[0], self.nodes[-1], 8 * (self.K - 1) + 1)[1::2]  # between the knots
        v = self._knots(full, False)
        between = self._hermite_map(fine)
        worst = 0.0
        for col, exact in zip((0, 2), self.model.evaluate_signals(fine, full)):
            approx = between @ v[:, col : col + 2].ravel()
            worst = max(worst, float(np.max(np.abs(approx - exact)) / max(float(np.ptp(exact)), 1e-300)))
        return worst


def _spread(y: np.ndarray) -> float:
    """N·var(y): the objective's normalisation, so that ½w‖r‖² is O(1) whatever the signal's units."""
    return y.size * float(np.var(y))


class _ObjF(ca.Callback):
    """½w‖r‖² alone (IPOPT's line search asks for it at trial points): the residual object's ``cost``, from the
    values only (no Jacobian)."""

    def __init__(self, residuals, n_free: int, n_all: int):
        ca.Callback.__init__(self)
        self.n_free, self.n_all = n_free, n_all
        self.residuals = residuals
        self.construct("nlp_f", {"enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, args):
        return [self.residuals.cost(np.array(args[0]).ravel(), np.array(args[1]).ravel())]

    # nlpsol builds the objective's gradient graph at construction (for the multipliers of p, which are off:
    # calc_lam_p = False); the gradient in x is the shared w Jᵀr, the one in p is NaN so that nothing can use it
    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = _ObjJac(name, self.residuals, self.n_free, self.n_all, opts)
        return self._jacobian


class _ObjJac(ca.Callback):
    def __init__(self, name, residuals: _Residuals, n_free: int, n_all: int, opts):
        ca.Callback.__init__(self)
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 3

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all, 1)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, (self.n_free, self.n_all)[i])

    def eval(self, args):
        _, g = self.residuals.value_gradient(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        return [g[None, :], np.full((1, self.n_all), np.nan)]


class _GradF(ca.Callback):
    def __init__(self, residuals: _Residuals, n_free: int, n_all: int):
        ca.Callback.__init__(self)
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        self.construct("nlp_grad_f", {"enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 2

    def get_name_in(self, i):
        return ("x", "p")[i]

    def get_name_out(self, i):
        return ("f", "grad")[i]

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(self.n_free, 1)

    def eval(self, args):
        f, g = self.residuals.value_gradient(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        return [f, g]


class _HessGN(ca.Callback):
    """Gauss–Newton Hessian of the Lagrangian, lam_f · w (JᵀJ + μ diag(JᵀJ)), upper triangle."""

    def __init__(self, residuals: _Residuals, n_free: int, n_all: int):
        ca.Callback.__init__(self)
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        self.construct("nlp_hess_l", {"enable_fd": False})

    def get_n_in(self):
        return 4

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ("x", "p", "lam_f", "lam_g")[i]

    def get_name_out(self, i):
        return "triu_hess_gamma_x_x"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all, 1, 0)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.upper(self.n_free)

    def eval(self, args):
        H = self.residuals.gauss_newton(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        H = (H + MARQUARDT * np.diag(np.diag(H))) * float(args[2])
        return [ca.triu(ca.DM(H))]


class _Problem:
    """The NLP for one data set and free set, built once and solved from several starts.

    e_F, Σ and their gradients ∂/∂p at one point are natively compiled (:mod:`greybox.compiled`, with the VM as the
    fallback) and mapped over the data. IPOPT gets the objective ½w‖r‖² of the stacked weighted residual, its gradient
    w Jᵀr and the Hessian of the Lagrangian directly — Gauss–Newton w JᵀJ (with Marquardt's diagonal damping; J is
    computed once per iterate and shared), or the exact w (JᵀJ + Σ r_i ∇²r_i) — so no AD runs through the map at
    solve time. With ``knots`` (Gauss–Newton only) the model is evaluated on that many Hermite knots instead of at
    every point (:class:`_KnotResiduals`).
    """

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, s: np.ndarray | None, weights,
                 scale: np.ndarray, hessian: str, max_iter: int = 100, knots: int | None = None):
        if knots is not None and hessian != "gauss-newton":
            raise ValueError("Hermite knots serve the Gauss–Newton Hessian only")
        params = model.parameters
        free = [int(i) for i in params.free_index]
        n_free, n_all, N = len(free), len(params), dz.size
        self.hessian = hessian
        X, P = ca.MX.sym("x", n_free), ca.MX.sym("p", n_all)
        entries = [P[i] for i in range(n_all)]
        for k, i in enumerate(free):
            entries[i] = X[k] * float(scale[k])
        DZ = ca.DM(dz).T
        self.knots = knots
        self.residuals = (_Residuals(model, dz, e, s, weights, scale) if knots is None else
                          _KnotResiduals(model, dz, e, s, weights, scale, knots))
        weight, (w_e, w_s) = self.residuals.weight, (float(weights[0]), float(weights[1]))
        self._objective = _ObjF(self.residuals, n_free, n_all)
        f = self._objective(X, P)
        self._callbacks = [_GradF(self.residuals, n_free, n_all)]
        if hessian == "gauss-newton":
            self._callbacks.append(_HessGN(self.residuals, n_free, n_all))
        else:
            full = ca.repmat(ca.vertcat(*entries), 1, N)
            gradients = model.fast_gradients.map(N, "serial")(DZ, full)
            J = ca.mtimes(w_e * gradients[2][free, :].T, ca.diag(ca.DM(scale)))
            if s is not None:
                J = ca.vertcat(J, ca.mtimes(w_s * gradients[3][free, :].T, ca.diag(ca.DM(scale))))
            xs, ps, d, y = ca.SX.sym("x", n_free), ca.SX.sym("p", n_all), ca.SX.sym("dz"), ca.SX.sym("y", 2)
            sx_entries = [ps[i] for i in range(n_all)]
            for k, i in enumerate(free):
                sx_entries[i] = xs[k] * float(scale[k])
            e_sx, s_sx = model.signals(d, ca.vertcat(*sx_entries))
            r_e = w_e * (e_sx - y[0])
            point = r_e * ca.hessian(r_e, xs)[0]
            if s is not None:
                r_s = w_s * (s_sx - y[1])
                point += r_s * ca.hessian(r_s, xs)[0]
            point_h = ca.Function("h", [xs, ps, d, y], [point]).map(N, "serial")
            Y = ca.DM(np.vstack([e, e if s is None else s]))
            lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
            H = ca.mtimes(J.T, J) + _sum_blocks(point_h(ca.repmat(X, 1, N), ca.repmat(P, 1, N), DZ, Y), n_free, N)
            self._callbacks.append(ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.triu(lam_f * weight * H)],
                                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]))
        opts = {
            "calc_lam_p": False,  # not needed; saves the parameter-gradient evaluations
            # the bounds are physical and far from the optimum: start the barrier small and close to x0
            "ipopt.tol": 1e-8,
            # stop at an acceptable point when the cost has stopped moving: along a nearly flat valley of
            # collinear parameters (beam quality against detector size) the iterates otherwise wander for long
            "ipopt.acceptable_tol": 1e-5,
            "ipopt.acceptable_iter": 5,
            "ipopt.acceptable_obj_change_tol": 1e-9,
            "ipopt.mu_init": 1e-5,
            "ipopt.bound_push": 1e-8,
            "ipopt.bound_frac": 1e-8,
            "ipopt.max_iter": max_iter,
            "grad_f": self._callbacks[0],
            "hess_lag": self._callbacks[1],
        }
        self.solver = IpoptSolver("scurve_fit", {"x": X, "p": P, "f": f}, opts)

    def residual(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r (N, or 2N with Σ) and J = ∂r/∂x (× d0) at x."""
        r, J = self.residuals.at(np.asarray(x, dtype=float).ravel(), np.asarray(p, dtype=float).ravel())
        return r.copy(), J.copy()

    def solve(self, x0, lbx, ubx, full) -> tuple[np.ndarray, float, IpoptOutcome]:
        """x, the cost and IPOPT's outcome from x0 (Ctrl-C stops IPOPT and raises KeyboardInterrupt here)."""
        sol, run = self.solver.solve(x0=x0, lbx=lbx, ubx=ubx, p=full)
        return np.array(sol["x"]).ravel(), float(sol["f"]), run


def _sum_blocks(blocks: ca.MX, n: int, N: int) -> ca.MX:
    """Σ_i of N horizontally stacked n×n blocks."""
    return ca.mtimes(blocks, ca.repmat(ca.DM.eye(n), N, 1))


def _sum_channel(data: SCurveData, use_sum: bool) -> tuple[np.ndarray | None, tuple[str, ...]]:
    """The Σ signal to fit with e_F and its nuisance parameters (sum_offset, and sum_gain for a separate sum column)."""
    if not use_sum or data.sigma is None:
        return None, ()
    return data.sigma, ("sum_offset", "sum_gain") if data.sum_kind == "column" else ("sum_offset",)


def _weights(data: SCurveData, s: np.ndarray | None) -> tuple[float, float]:
    """1/σ per signal from :func:`noise_level` (1 for e_F alone, which leaves the cost in V²)."""
    if s is None:
        return 1.0, 1.0

    def noise(y):
        return max(noise_level(y, data.dz), 1e-9 * max(float(np.ptp(y)), 1e-300))

    return 1.0 / noise(data.e), 1.0 / noise(s)


@dataclass
class _Solution:
    params: ParameterSet  # the fitted values, the free set of this fit
    x: np.ndarray  # scaled free variables
    scale: np.ndarray
    run: IpoptOutcome  # of the last solve
    iterations: int  # over every solve of the fit
    problem: _Problem
    hessian: str
    ssr: float = 0.0  # ‖r‖² of the stacked weighted residual
    records: list = field(default_factory=list)
    tabulation: dict | None = None  # {knots, max_relative_error} of a fit on Hermite knots

    @property
    def converged(self) -> bool:
        return self.run.success


def _finish(sol: _Solution, full: np.ndarray) -> _Solution:
    r, _ = sol.problem.residual(sol.x, full)
    sol.ssr = float(r @ r)
    lb, ub = sol.params.bounds()
    sol.params = sol.params.with_theta(np.clip(sol.x * sol.scale, lb, ub))
    return sol


def _fit_free_set(params, model, data, s, weights, hessian, starts, candidates=None, warm=None,
                  max_iter: int = 100) -> _Solution:
    """Fit one free set: from the multi-start ``candidates`` (coarse subsample, then all the data), or from ``warm``
    (a dict of values: a nested fit from the previous optimum, all the data, at most ``max_iter`` iterations)."""
    free_names = params.free_names
    start = candidates[0] if warm is None else warm
    scale = variable_scales(free_names, start, data)
    lb, ub = params.bounds()
    lbx, ubx = lb / scale, ub / scale
    base_model = SCurveModel(model, params)
    full = params.values()
    knots = FIT_KNOTS if hessian == "gauss-newton" and data.dz.size > KNOTS_ABOVE else None
    fine = _Problem(base_model, data.dz, data.e, s, weights, scale, hessian, max_iter=max_iter, knots=knots)
    if warm is not None:
        x0 = np.clip(np.array([warm[n] for n in free_names]) / scale, lbx, ubx)
        x, _, run = fine.solve(x0, lbx, ubx, full)
        if not np.all(np.isfinite(x)):
            raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({run.status})")
        sol = _Solution(params, x, scale, run, run.iterations, fine, hessian)
        return _finish(_refine_knots(sol, base_model, data, s, weights, max_iter), full)
    sub = np.unique(np.linspace(0, data.dz.size - 1, min(SUBSAMPLE, data.dz.size)).round().astype(int))
    coarse = (_Problem(base_model, data.dz[sub], data.e[sub], None if s is None else s[sub], weights, scale, hessian,
                       max_iter=COARSE_MAX_ITER) if sub.size < data.dz.size else None)
    records = []
    best = None
    for cand in candidates[:starts]:
        x0 = np.clip(np.array([cand[n] for n in free_names]) / scale, lbx, ubx)
        x, cost, run = (coarse or fine).solve(x0, lbx, ubx, full)
        records.append({"start": {n: float(cand[n]) for n in free_names}, "cost": cost,
                        "status": run.status, "iterations": run.iterations})
        if np.isfinite(cost) and np.all(np.isfinite(x)) and (best is None or cost < best[1]):
            best = (x, cost, run)
    if best is None:
        raise ComputationError(f"{data.source}: IPOPT failed from every start ({records[-1]['status']})")
    x, cost, run = fine.solve(best[0], lbx, ubx, full) if coarse is not None else best
    if not np.all(np.isfinite(x)):
        raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({run.status})")
    sol = _Solution(params, x, scale, run, run.iterations, fine, hessian, records=records)
    return _finish(_refine_knots(sol, base_model, data, s, weights, max_iter), full)


def _refine_knots(sol: _Solution, model: SCurveModel, data, s, weights, max_iter: int) -> _Solution:
    """A fit on Hermite knots is kept when the interpolants at its optimum are within :data:`KNOT_TOLERANCE` of the
    exact model; otherwise the knots are multiplied by 4 and the fit resumes from the optimum, up to
    :data:`MAX_FIT_KNOTS`, after which the exact per-point evaluation finishes the fit."""
    full = sol.params.values()
    lb, ub = sol.params.bounds()
    while sol.problem.knots is not None:
        residuals = sol.problem.residuals
        error = residuals.table_error(residuals.full(sol.x, full))
        sol.tabulation = {"knots": sol.problem.knots, "max_relative_error": error}
        if error <= KNOT_TOLERANCE:
            return sol
        knots = sol.problem.knots * 4 if sol.problem.knots * 4 <= min(MAX_FIT_KNOTS, data.dz.size) else None
        problem = _Problem(model, data.dz, data.e, s, weights, sol.scale, sol.hessian, max_iter=max_iter, knots=knots)
        x, _, run = problem.solve(sol.x, lb / sol.scale, ub / sol.scale, full)
        if not np.all(np.isfinite(x)):
            raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({run.status})")
        sol = _Solution(sol.params, x, sol.scale, run, sol.iterations + run.iterations, problem,
                        sol.hessian, records=sol.records)
    return sol


def _exact_finish(sol: _Solution, model: str, data, s, weights) -> _Solution:
    """Gauss–Newton converges slowly along a valley of nearly collinear parameters: finish with the exact Hessian
    (not after a fit on Hermite knots: the exact Hessian needs the per-point graph that the knots avoid)."""
    if sol.converged or sol.hessian != "gauss-newton" or sol.problem.knots is not None:
        return sol
    full = sol.params.values()
    lb, ub = sol.params.bounds()
    problem = _Problem(SCurveModel(model, sol.params), data.dz, data.e, s, weights, sol.scale, "exact")
    x2, _, run2 = problem.solve(sol.x, lb / sol.scale, ub / sol.scale, full)
    if not np.all(np.isfinite(x2)):
        return sol
    r2, _ = problem.residual(x2, full)
    if float(r2 @ r2) > sol.ssr:
        return sol
    out = _Solution(sol.params, x2, sol.scale, run2, sol.iterations + run2.iterations, problem,
                    "gauss-newton, then exact", records=sol.records)
    return _finish(out, full)


def _covariance(sol: _Solution) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Residual r, σ²(JᵀJ)⁻¹ in parameter units (σ² = ‖r‖²/(N − d0)) and whether JᵀJ was singular."""
    full = sol.params.values()
    r, jac_x = sol.problem.residual(sol.x, full)
    J = jac_x / sol.scale[None, :]
    sigma2 = float(r @ r) / max(r.size - sol.params.d0, 1)
    JTJ = J.T @ J
    singular = False
    try:
        cov = sigma2 * np.linalg.inv(JTJ)
        if not np.all(np.isfinite(cov)) or np.linalg.cond(JTJ) > 1e14:
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        cov, singular = sigma2 * np.linalg.pinv(JTJ), True
    return r, cov, J, singular


def _correlation(cov: np.ndarray) -> np.ndarray:
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    return np.where(np.isfinite(corr), corr, 0.0)


def _select(core: _Solution, candidates, model, data, s, weights, hessian, full_size):
    """Forward selection of the optional parameters as nested models (F-test at :data:`SELECTION_ALPHA`).

    Every round linearises at the current optimum: each remaining candidate, freed at its current value (which is the
    current model exactly), gets its largest correlation with the other free parameters from JᵀJ and the Gauss–Newton
    prediction of the cost reduction ‖J δ‖² (δ the least-squares step; a score test). A candidate already collinear
    (|ρ| ≥ :data:`CORRELATION_BOUND`) is not fitted. The others are fitted, warm-started, in the order of their
    predicted reduction, and the first one with p < α whose correlation at its optimum stays below the bound is kept;
    F = (SSR₀ − SSR₁)/(SSR₁/(N − d₁)) with 1 and N − d₁ degrees of freedom (N residuals, d₁ free parameters of the
    larger model). The selection stops in the first round that keeps nothing, so every candidate left out is
    reported with its F-test against the final model.
    """
    current = core
    remaining = list(candidates)
    decisions: dict[str, dict] = {}
    while remaining:
        ranked = []
        for name in remaining:
            params = current.params.with_fixed({name: False})
            rho, partner, predicted = _linearised(params, name, model, data, s, weights)
            if rho >= CORRELATION_BOUND:  # collinear already at the current optimum: not worth a fit
                decisions[name] = {"parameter": name, "kept": False, "statistic": None, "p_value": None,
                                   "max_correlation": rho, "correlated_with": partner,
                                   "reason": f"collinear with {partner} (|ρ| = {rho:.4f} ≥ {CORRELATION_BOUND} at the "
                                             "current optimum); not fitted"}
                continue
            ranked.append((predicted, name, params))
        kept = None
        for predicted, name, params in sorted(ranked, key=lambda t: -t[0]):
            try:
                trial = _fit_free_set(params, model, data, s, weights, hessian, 1, warm=params.as_dict(),
                                      max_iter=NESTED_MAX_ITER)
            except ComputationError as exc:
                decisions[name] = {"parameter": name, "kept": False, "statistic": None, "p_value": None,
                                   "reason": str(exc)}
                continue
            dof = max(full_size - trial.params.d0, 1)
            F = max(current.ssr - trial.ssr, 0.0) / max(trial.ssr / dof, 1e-300)
            p_value = float(fdtrc(1, dof, F))
            corr = _correlation(_covariance(trial)[1])
            k = trial.params.free_names.index(name)
            others = [j for j in range(trial.params.d0) if j != k]
            j_max = max(others, key=lambda j: abs(corr[k, j])) if others else None
            rho = float(abs(corr[k, j_max])) if j_max is not None else 0.0
            decision = {"parameter": name, "kept": False, "statistic": float(F), "p_value": p_value,
                        "predicted_reduction": float(predicted), "reduction": float(current.ssr - trial.ssr),
                        "max_correlation": rho,
                        "correlated_with": trial.params.free_names[j_max] if j_max is not None else None,
                        "value": float(trial.params[name].value), "iterations": trial.iterations,
                        "status": trial.run.status}
            if p_value >= SELECTION_ALPHA:
                decision["reason"] = f"not significant (p = {p_value:.3g} ≥ {SELECTION_ALPHA})"
            elif rho >= CORRELATION_BOUND:
                decision["reason"] = (f"significant but correlated {rho:.4f} ≥ {CORRELATION_BOUND} with "
                                      f"{decision['correlated_with']}")
            else:
                decision["reason"] = f"significant (p = {p_value:.3g} < {SELECTION_ALPHA})"
                decision["kept"] = True
            decisions[name] = decision
            if decision["kept"]:
                kept = (name, trial)
                break
        if kept is None:
            break
        current = kept[1]
        remaining.remove(kept[0])
    return current, [decisions[c] for c in candidates if c in decisions]


def _linearised(params: ParameterSet, name: str, model: str, data, s, weights) -> tuple[float, str | None, float]:
    """At the current values, with ``name`` freed: its largest |ρ| with the other free parameters (from JᵀJ), that
    parameter, and the Gauss–Newton predicted cost reduction ‖J δ‖², δ = argmin ‖r + J δ‖."""
    free_names = params.free_names
    scale = variable_scales(free_names, params.as_dict(), data)
    residuals = _Residuals(SCurveModel(model, params), data.dz, data.e, s, weights, scale)
    r, J = residuals.at(params.theta() / scale, params.values())
    corr = _correlation(np.linalg.pinv(J.T @ J))
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    predicted = float(np.sum((J @ step) ** 2))
    k = free_names.index(name)
    others = [j for j in range(len(free_names)) if j != k]
    if not others:
        return 0.0, None, predicted
    j = max(others, key=lambda i: abs(corr[k, i]))
    return float(abs(corr[k, j])), free_names[j], predicted


def _quality(residual: np.ndarray, dz: np.ndarray, d_share: float, signal: np.ndarray) -> dict:
    """The lack-of-fit check of one signal: the rms residual (N − d0 degrees of freedom) over :func:`noise_level` of
    the residual (what a cubic cannot follow over 9 points: the noise, not a smooth misfit), which must stay below
    1 + max(0.1, 2.25/√N) (three spreads of the ratio for white noise, at least the 10 % of the goal), and the
    one-sided autocorrelation test of the residuals in Δz order (:func:`greybox.fitting.analysis.positive_correlation_test`,
    α = 0.01: a missing smooth term correlates neighbouring residuals positively). A residual below
    :data:`~fitting.analysis.EXACT_FIT` of the signal's rms is an exact fit and passes."""
    N = residual.size
    noise = noise_level(residual, dz)
    rms = float(np.sqrt(residual @ residual / max(N - d_share, 1)))
    exact = rms <= EXACT_FIT * float(np.sqrt(np.mean(signal**2)))
    ratio = 1.0 if exact else (rms / noise if noise > 0 else float("inf"))
    test = positive_correlation_test(residual)
    if exact:
        test["passed"] = True
    bound = 1.0 + max(0.1, 2.25 / np.sqrt(N))
    ok = bool(test["passed"] and ratio <= bound)
    return {"rms_dof": rms, "noise_estimate": noise, "rms_over_noise": float(ratio), "rms_bound": float(bound),
            "residual_test": test, "at_noise_floor": ok}


def _quadrant_gains(data: SCurveData, model: str, params: ParameterSet) -> dict | None:
    """Per-quadrant gain and offset, V_q ≈ g_q P_q + o_q by linear least squares against the fitted model's quadrant
    powers (P_A = P_C = P_AC/2, P_B = P_D = P_BD/2; the pairs swap when the fitted gain is negative)."""
    if data.quadrants is None:
        return None
    unit = params.with_values({"gain": 1.0, "offset": 0.0, "imbalance": 0.0})
    diff, frac, _ = SCurveModel(model, unit).evaluate_all(data.dz)
    p_ac, p_bd = (frac + diff) / 4, (frac - diff) / 4
    if params["gain"].value < 0:
        p_ac, p_bd = p_bd, p_ac
    out = {}
    for q, column, power in zip("ABCD", data.quadrants.T, (p_ac, p_bd, p_ac, p_bd)):
        X = np.column_stack([power, np.ones_like(power)])
        coef, *_ = np.linalg.lstsq(X, column, rcond=None)
        r = column - X @ coef
        cov = float(r @ r) / max(column.size - 2, 1) * np.linalg.inv(X.T @ X)
        out[q] = {"gain": float(coef[0]), "gain_std_error": float(np.sqrt(cov[0, 0])), "offset": float(coef[1]),
                  "rms_residual": float(np.sqrt(np.mean(r**2)))}
    mean = np.mean([v["gain"] for v in out.values()])
    for v in out.values():
        v["relative"] = float(v["gain"] / mean) if mean else float("nan")
    return out


def _as_data(dz, e, unit: str, sum) -> SCurveData:
    """fit_scurve's data: an SCurveData as given, or one from arrays in ``unit``."""
    if isinstance(dz, SCurveData):
        if e is not None or sum is not None:
            raise InputError("fit_scurve: give an SCurveData alone, or the arrays dz and e (and sum), not both")
        if dz_unit(unit) not in ("um", dz.unit):
            raise InputError(f"fit_scurve: unit={unit!r}, but the SCurveData's Δz is reported in {dz.unit} (its dz is "
                             "in metres); leave unit out")
        return dz
    if e is None:
        raise InputError("fit_scurve(dz, e): e_F is missing (give dz and e as arrays, or an SCurveData)")
    return SCurveData.from_arrays(dz, e, unit=unit, sum=sum, source="<arrays>")


def fit_scurve(
    dz: ArrayLike | SCurveData,
    e: ArrayLike | None = None,
    *,
    unit: str = "um",
    sum: ArrayLike | None = None,
    model: str = "gaussian",
    free: list[str] | str | None = "auto",
    fix: dict[str, float] | None = None,
    starts: int = 4,
    hessian: str = "gauss-newton",
    parameters: ParameterSet | None = None,
    use_sum: bool = True,
) -> SCurveFit:
    """Fit the pick-up model to a measured S-curve (e_F, and Σ when the data have it).

    ``fit_scurve(dz, e, unit="um")`` fits arrays; ``fit_scurve(data)`` an :class:`~greybox.dvd.scurve_io.SCurveData`
    (from :func:`~greybox.dvd.scurve_io.read_scurve_csv` or :meth:`SCurveData.from_arrays`). Data that are not a focus
    sweep are refused before any fit, the message naming the unit: a Δz span outside 0.1 µm … 10 mm, e_F without a
    positive and a negative peak about its baseline, NaN or inf, arrays of different lengths, fewer than 20 points.

    Parameters
    ----------
    dz : array_like or SCurveData
        Δz in ``unit`` (1-D; sorted here, repeated Δz averaged), or an SCurveData (then ``e`` and ``sum`` are not
        given).
    e : array_like, optional
        e_F in volts, the same length as ``dz``.
    unit : {"um", "nm", "mm", "m"}
        The unit of ``dz`` given as an array (µm by default; "µm" is accepted). An SCurveData carries its own.
    sum : array_like, optional
        A separately amplified sum signal Σ in volts, fitted with e_F (with its own ``sum_gain`` and ``sum_offset``).
    model : {"gaussian", "analytical"}
    free : "auto", list of str or None
        "auto" (or None): the identifiable core set (the model's default free set), then each optional parameter of
        :data:`OPTIONAL` kept only when an F-test of the nested models says so (:func:`_select`; on more than
        :data:`SELECTION_POINTS` points the core fit and the selection run on that many evenly spaced points and the
        chosen set is then fitted to all of them). A list: exactly
        those parameters, no selection. With a Σ signal, ``sum_offset`` (and ``sum_gain`` for a separate sum column)
        are freed too unless fixed.
    fix : dict, optional
        Parameters to fix, with their values (applied after ``free``; never candidates).
    starts : int
        Number of multi-start candidates (1–7) of the core fit.
    hessian : {"exact", "gauss-newton"}
    parameters : ParameterSet, optional
        Nominal values, bounds and free set; :func:`greybox.dvd.optics.default_parameters` when None.
    use_sum : bool
        Fit Σ together with e_F when the data have it (weights 1/σ from each signal's noise estimate).

    Returns
    -------
    SCurveFit

    Raises
    ------
    InputError
        When the data are not a focus sweep (above), when ``e`` or ``sum`` accompany an SCurveData or ``e`` is
        missing, when the Hessian or starts option, a free or fixed name is not valid, or every parameter is fixed.
    ComputationError
        When IPOPT fails from every start or returns non-finite parameters.
    """
    data = _as_data(dz, e, unit, sum)
    if hessian not in HESSIANS:
        raise InputError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    if not isinstance(starts, int) or isinstance(starts, bool) or not 1 <= starts <= 7:
        raise InputError(f"starts must be a whole number from 1 to 7, got {starts!r}")
    auto = free is None or (isinstance(free, str) and free == "auto")
    if isinstance(free, str) and not auto:
        raise InputError(f"free must be 'auto' or a list of parameter names, got {free!r}")
    params = default_parameters(model) if parameters is None else parameters
    s, nuisance = _sum_channel(data, use_sum)
    fix = dict(fix or {})
    for name in fix:
        params[name]  # raises InputError naming an unknown parameter
    chosen = list(params.free_names) if auto else list(free)
    for name in chosen:
        params[name]
    chosen += [n for n in nuisance if n not in chosen]
    params = params.with_fixed({n: n not in chosen for n in params.names})
    if fix:
        params = params.with_values(fix).with_fixed({n: True for n in fix})
    if params.d0 == 0:
        raise InputError("no free parameters to fit: every parameter is fixed")
    d0 = params.d0
    if data.dz.size <= d0:
        raise InputError(f"{data.source}: {data.dz.size} points for {d0} free parameters")
    warnings = list(data.warnings)
    t_start = time.perf_counter()
    weights = _weights(data, s)
    full_size = data.dz.size * (1 if s is None else 2)

    optional = [n for n in OPTIONAL if n not in params.free_names and n not in fix] if auto else []
    big = bool(optional) and data.dz.size > SELECTION_POINTS
    if hessian == "exact":  # the fits on all the points: one (warm) after a selection on a subset, else every start
        check_product({"points (rows, × 2 with the sum)": full_size, "starts on all the points": 1 if big else starts},
                      MAX_SCURVE_EXACT, f"{data.source}: hessian = exact",
                      cost="up to about 1.7 ms per point and start; the Gauss–Newton Hessian takes a 17th of that")
    candidates = start_values(data, model, params, starts)
    fit_data, s_fit, size = data, s, full_size
    if big:  # the core fit and the selection on evenly spaced points, then the chosen set on all the data
        keep = np.unique(np.linspace(0, data.dz.size - 1, SELECTION_POINTS).round().astype(int))
        s_fit = None if s is None else s[keep]
        fit_data = SCurveData(dz=data.dz[keep], e=data.e[keep], sigma=s_fit, unit=data.unit, source=data.source,
                              sum_kind=data.sum_kind if s is not None else None)
        size = keep.size * (1 if s is None else 2)
    sol = _fit_free_set(params, model, fit_data, s_fit, weights, hessian, starts, candidates=candidates)
    records = sol.records
    structure: list[dict] = []
    if optional and size > d0 + 1:
        sol, structure = _select(sol, optional, model, fit_data, s_fit, weights, hessian, size)
    if big:
        sol = _fit_free_set(sol.params, model, data, s, weights, hessian, 1, warm=sol.params.as_dict())
    sol.records = records
    sol = _exact_finish(sol, model, data, s, weights)
    status, success = sol.run.status, sol.converged
    if not success:
        warnings.append(f"IPOPT did not converge: {status}")

    fitted_params = sol.params
    free_names = fitted_params.free_names
    d0 = fitted_params.d0
    r, cov, _, singular = _covariance(sol)
    if singular:
        warnings.append("JᵀJ is singular at the optimum: the free parameters are not all identifiable from this curve "
                        "(standard errors use the pseudo-inverse)")
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    corr = _correlation(cov)
    lb, ub = fitted_params.bounds()
    for name, value, lo, hi in zip(free_names, fitted_params.theta(), lb, ub):
        if min(value - lo, hi - value) <= 1e-6 * max(hi - lo, 1.0):
            warnings.append(f"{name} ends on its bound [{lo:g}, {hi:g}] at {value:.6g}: its standard error is not "
                            "meaningful there")
    for i in range(d0):
        for j in range(i + 1, d0):
            if abs(corr[i, j]) > CORRELATION_BOUND:
                warnings.append(f"{free_names[i]} and {free_names[j]} are nearly collinear on this curve "
                                f"(correlation {corr[i, j]:+.4f}); consider fixing one of them")
    N = data.dz.size
    w_e, w_s = weights
    residual = r[:N] / w_e  # prediction − data, in volts
    fitted = data.e + residual
    share = d0 if s is None else d0 / 2
    quality = {"e_F": _quality(residual, data.dz, share, data.e)}
    sum_fitted = sum_residual = None
    if s is not None:
        sum_residual = r[N:] / w_s
        sum_fitted = s + sum_residual
        quality["sum"] = _quality(sum_residual, data.dz, share, s)
    floor = all(q["at_noise_floor"] for q in quality.values())
    fit_quality = {
        "verdict": "at the noise floor" if floor else "structured residuals: the model misses something",
        "rms_over_noise": quality["e_F"]["rms_over_noise"],
        "residual_test": quality["e_F"]["residual_test"],
        "signals": quality,
    }
    if not floor:
        bad = [f"{name} rms/noise {q['rms_over_noise']:.3g} (bound {q['rms_bound']:.3g}), "
               f"autocorrelation p = {q['residual_test']['p_value']:.2g}"
               for name, q in quality.items() if not q["at_noise_floor"]]
        warnings.append("structured residuals: the model misses something (" + "; ".join(bad) + ")")
    ssr_e = float(residual @ residual)
    sst = float(np.sum((data.e - data.e.mean()) ** 2))
    fit_model = SCurveModel(model, fitted_params)
    features = scurve_features(fit_model, None, (data.dz[0], data.dz[-1]))
    if features.zero_crossing is None:
        warnings.append("the fitted e_F does not cross zero between its peaks (offset larger than a peak)")
    sens = feature_sensitivities(fit_model, features)
    rel = relative_sensitivities(sens, features, fitted_params.as_dict())
    std_errors = {n: float(v) for n, v in zip(free_names, std)}
    return SCurveFit(
        kind=model,
        parameters=FittedParameters(fitted_params, std_errors),
        std_errors=std_errors,
        correlation=corr,
        rms_residual=float(np.sqrt(ssr_e / N)),
        r2=1.0 - ssr_e / sst if sst > 0 else float("nan"),
        status=status,
        success=success,
        iterations=sol.iterations,
        hessian=sol.hessian,
        time_s=time.perf_counter() - t_start,
        features=features,
        sensitivities=sens,
        relative_sensitivities=rel,
        data=data,
        fitted=fitted,
        noise_estimate=quality["e_F"]["noise_estimate"],
        starts=records,
        warnings=warnings,
        structure=StructureSelection(structure),
        fit_quality=fit_quality,
        sum_fitted=sum_fitted,
        sum_rms_residual=None if sum_residual is None else float(np.sqrt(np.mean(sum_residual**2))),
        weights=(w_e, w_s) if s is not None else None,
        quadrant_gains=_quadrant_gains(data, model, fitted_params),
        tabulation=sol.tabulation,
    )
