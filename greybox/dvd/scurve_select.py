"""Statistics of a fitted free set and the choice of the free set (``free="auto"`` of
:func:`~greybox.dvd.scurve_fit.fit_scurve`).

The covariance σ²(JᵀJ)⁻¹ of the free parameters (σ² = ‖r‖²/(N − d0)) and their correlation; the forward selection of
the optional parameters :data:`OPTIONAL` as nested models by F-tests at :data:`SELECTION_ALPHA`, a kept parameter's
largest correlation with the others below :data:`CORRELATION_BOUND`; and its table, :class:`StructureSelection`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.special import fdtrc

from greybox.errors import ComputationError
from greybox.parameters import ParameterSet
from greybox.results import Result, figure_axes

from ._scurve_nlp import _Solution
from ._scurve_residuals import _Residuals
from .optics import SCurveModel
from .scurve_features import refuse_path
from .scurve_start import variable_scales

__all__ = ["StructureSelection", "OPTIONAL", "SELECTION_ALPHA", "CORRELATION_BOUND"]

# the optional parameters of free="auto", tried as nested models in this order (ties: the smallest p-value wins)
# (gap_mm sets the slope asymmetry of the two focal lines' spot widths, g(1 − L/f) in greybox.dvd.optics)
OPTIONAL = ("beam_quality", "imbalance", "gap_mm", "detector_shift_um")
SELECTION_ALPHA = 0.01  # F-test level: an absent parameter is kept in about 1 % of noise draws
CORRELATION_BOUND = 0.995  # a kept parameter's largest |ρ| with the other free parameters stays below this
NESTED_MAX_ITER = 30  # a nested fit stopped early only understates its cost reduction (a conservative F)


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


def _jsonable(value):
    """numpy scalars and arrays to plain JSON types, recursively."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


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


def _select(core: _Solution, candidates, model, data, s, weights, full_size,
            refit: Callable[[ParameterSet], _Solution]):
    """Forward selection of the optional parameters as nested models (F-test at :data:`SELECTION_ALPHA`).

    Every round linearises at the current optimum: each remaining candidate, freed at its current value (which is the
    current model exactly), gets its largest correlation with the other free parameters from JᵀJ and the Gauss–Newton
    prediction of the cost reduction ‖J δ‖² (δ the least-squares step; a score test). A candidate already collinear
    (|ρ| ≥ :data:`CORRELATION_BOUND`) is not fitted. The others are fitted, warm-started, in the order of their
    predicted reduction, and the first one with p < α whose correlation at its optimum stays below the bound is kept;
    F = (SSR₀ − SSR₁)/(SSR₁/(N − d₁)) with 1 and N − d₁ degrees of freedom (N residuals, d₁ free parameters of the
    larger model). The selection stops in the first round that keeps nothing, so every candidate left out is
    reported with its F-test against the final model. ``refit(params)`` fits a nested free set warm-started from
    ``params``' values (at most :data:`NESTED_MAX_ITER` iterations).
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
                trial = refit(params)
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
