"""The report of one recursive identification run: :class:`IdentificationReport` (θ̂, the validation, the verdict, the
identifiability), returned by :func:`greybox.fitting.identify.identify`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from greybox.results import Estimate, Result, figure_axes

from .monitor import PAAResult

__all__ = ["IdentificationReport"]


@dataclass(repr=False)
class IdentificationReport(Result):
    """The estimate, its validation and the verdict of one identification run.

    ``repr`` is one line (algorithm, samples, θ̂, status), ``str`` the text report; ``theta`` gives each θ̂ as an
    :class:`greybox.results.Estimate` (a float with ``.std``), ``to_dict()`` the JSON of ``greybox identify``,
    ``plot()`` θ̂(k) and ε°(k).

    Attributes
    ----------
    model, data : str
        Where the model and the record came from.
    result : PAAResult
        θ̂, Γ(θ̂), ε° and the histories.
    law : dict
        The adaptation law's name and gains.
    parameter_names : tuple of str
        The free parameters, in the order of θ̂.
    gamma : dict
        ``{"a": [...], "b": [...]}``.
    validation : dict
        Uncorrelation test, closed-loop poles, D_s, closeness, SPR and convexity (SISO); uncorrelation per output,
        D_s and SPR (MIMO).
    status : str
        "converged" or "not converged: …" naming each failed check (:func:`verdict`).
    checks : dict
        The checks behind the status.
    outputs : int
        Number of model outputs.
    warnings : list of str
        Notes of the run (a gain above its stable estimate, bounds that held θ̂).
    gain_bound : dict or None
        The stable-gain estimate of a law that is not normalised (:func:`greybox.fitting.identifier.gain_bound`).
    covariance : numpy.ndarray or None
        The output-error covariance of θ̂, σ̂²(JᵀJ)⁻¹ (:func:`greybox.fitting.responses.output_error_covariance`; SISO).
    theta_true : numpy.ndarray or None
        The true θ when known (drawn dashed by :meth:`plot`).
    identifiability : Identifiability or None
        What the record determines, from the output-error information at θ̂ (the verdict's).
    gain_identifiability : Identifiability or None
        The same from RLS-2's adaptation gain, Γ'θᵀ F(N)⁻¹ Γ'θ / σ̂² (RLS-2 only).
    """

    model: str
    data: str
    result: PAAResult
    law: dict
    parameter_names: tuple[str, ...]
    gamma: dict
    validation: dict
    status: str
    checks: dict = field(default_factory=dict)
    outputs: int = 1
    warnings: list[str] = field(default_factory=list)
    gain_bound: dict | None = None
    covariance: np.ndarray | None = None
    theta_true: np.ndarray | None = None
    identifiability: object = None
    gain_identifiability: object = None

    @property
    def converged(self) -> bool:
        """Every check behind "converged" passed."""
        return self.status == "converged"

    @property
    def theta_std(self) -> np.ndarray:
        """The standard errors of θ̂ (NaN where no covariance is known)."""
        if self.covariance is None:
            return np.full(len(self.parameter_names), math.nan)
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def theta(self) -> dict[str, Estimate]:
        """θ̂ by parameter name, each an :class:`~greybox.results.Estimate` (``.std`` from the covariance)."""
        return {name: Estimate(float(v), float(s)) for name, v, s in
                zip(self.parameter_names, self.result.theta, self.theta_std)}

    def to_dict(self) -> dict:
        """The JSON of ``greybox identify``: model, data, algorithm, schedule, samples, passes, theta, theta_std,
        covariance, gamma, final_eps_rms, validation and status.

        Returns
        -------
        dict
        """
        r = self.result
        finite = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731 - unknown: null in the JSON
        return {"model": self.model, "data": self.data, "algorithm": r.algorithm, "law": self.law,
                "schedule": self.law.get("schedule"), "samples": r.samples, "passes": r.passes,
                "theta": {k: float(v) for k, v in self.theta.items()},
                "theta_std": {k: finite(v.std) for k, v in self.theta.items()},
                "covariance": None if self.covariance is None else np.asarray(self.covariance).tolist(),
                "gamma": self.gamma, "final_eps_rms": r.final_eps_rms,
                "final_eps_post_rms": r.final_eps_post_rms, "drift": r.drift, "bound_hits": r.bound_hits,
                "gain_bound": self.gain_bound, "validation": self.validation, "checks": self.checks,
                "status": self.status, "warnings": self.warnings,
                "identifiability": None if self.identifiability is None else self.identifiability.to_dict(),
                "identifiability_gain": None if self.gain_identifiability is None else
                self.gain_identifiability.to_dict()}

    def summary(self) -> str:
        """Algorithm, samples, θ̂ and the status on one line.

        Returns
        -------
        str
        """
        r = self.result
        theta = ", ".join(f"{k}={float(v):.4g}" for k, v in list(self.theta.items())[:6])
        more = ", …" if len(self.parameter_names) > 6 else ""
        status = self.status if len(self.status) < 60 else self.status[:57] + "…"
        return f"{r.algorithm}, {r.samples} samples × {r.passes}, θ̂ = [{theta}{more}], {status}"

    def text(self) -> str:
        """The report: θ̂ ± σ, Γ(θ̂), the checks behind the verdict.

        Returns
        -------
        str
        """
        r = self.result
        outputs = f", {self.outputs} outputs" if self.outputs > 1 else ""
        lines = [f"{self.data}: {r.algorithm} on {r.samples} samples × {r.passes} pass(es){outputs}; final ε° rms "
                 f"{r.final_eps_rms:.4g}; status {self.status}"]
        for name, value in self.theta.items():
            std = f" ± {value.std:.3g}" if math.isfinite(value.std) else ""
            lines.append(f"  {name:<16} = {float(value): .8g}{std}")
        if self.outputs == 1:
            fmt = lambda v: ", ".join(f"{x:.6g}" for x in np.ravel(v))  # noqa: E731 (one-output MIMO nests b)
            lines.append(f"  Γ(θ̂): a = [{fmt(self.gamma['a'])}], b = [{fmt(self.gamma['b'])}]")
        c = self.checks
        if c:
            unc, settled = c["uncorrelation"], c["settled"]
            lines.append(f"  checks: in D_s {'yes' if c['in_Ds'] else 'NO'}; uncorrelation max |RN(i)| = "
                         f"{unc['max_rn']:.4f} (threshold {unc['threshold']:.4f}: "
                         f"{'passed' if unc['passed'] else 'FAILED'}); drift {100 * settled['drift']:.3g} % "
                         f"(tolerance {100 * settled['tolerance']:.3g} %: {'settled' if settled['passed'] else 'MOVING'})")
            if "controller" in c:
                k = c["controller"]
                lines.append(f"  controller vs the record's u: normalised rms equation error {k['mismatch']:.3g} "
                             f"(tolerance {k['tolerance']:.3g}: {'matches' if k['passed'] else 'MISMATCH'})")
        for report in (self.identifiability, self.gain_identifiability):
            if report is not None:
                lines.append(report.text())
        return "\n".join(lines)

    def plot(self, ax: object = None, *, theta_true: ArrayLike | None = None) -> object:
        """θ̂(k) and ε°(k) over all passes against a logarithmic sample axis (the transient stays visible), the legend
        beside the data, the true θ dashed when known. Parameters whose magnitudes differ by more than 100× are drawn
        relative to |θ̂(N)| (or |θ| when the truth is given).

        Parameters
        ----------
        ax : pair of matplotlib Axes, optional
            (top, bottom) to draw into; a new figure when None.
        theta_true : array_like, optional
            The true θ (overrides the report's ``theta_true``).

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        InputError
            When the run kept no histories (``history=False``) or ``theta_true`` has the wrong size.
        """
        from greybox.errors import InputError

        hist = self.result.theta_history
        if hist is None or self.result.eps_prior is None:
            raise InputError("the report has no θ̂(k) history: identify with history=True to plot it")
        truth = self.theta_true if theta_true is None else np.asarray(theta_true, dtype=float).ravel()
        if truth is not None and truth.size != len(self.parameter_names):
            raise InputError(f"theta_true has {truth.size} values, the model {len(self.parameter_names)} "
                             f"({', '.join(self.parameter_names)})")
        fig, axes = figure_axes(ax, size=(9.0, 6.0), nrows=2, sharex=True)
        top, bottom = axes[0], axes[1]
        k = np.arange(1, hist.shape[0] + 1)
        ref = np.abs(truth if truth is not None else hist[-1])
        ref = np.where(ref > 0, ref, 1.0)
        relative = ref.max() / ref.min() > 100
        scale = ref if relative else np.ones_like(ref)
        for j, name in enumerate(self.parameter_names):
            (line,) = top.plot(k, hist[:, j] / scale[j], lw=1.0, label=name)
            if truth is not None:
                top.axhline(truth[j] / scale[j], color=line.get_color(), ls="--", lw=1.0)
        if truth is not None:
            top.plot([], [], color="0.3", ls="--", lw=1.0, label="true θ")
        top.set_ylabel("θ̂(k) / |θ|" if relative and truth is not None else ("θ̂(k) / |θ̂(N)|" if relative else "θ̂(k)"))
        top.set_xscale("log")
        top.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        top.grid(alpha=0.3, which="both")
        eps = np.atleast_2d(self.result.eps_prior)
        for i, row in enumerate(eps):
            bottom.plot(k[: row.size], row, lw=0.5, label=f"output {i + 1}" if eps.shape[0] > 1 else "ε°(k)")
        for p in range(1, self.result.passes):
            for a in (top, bottom):
                a.axvline(p * self.result.samples, color="0.5", lw=0.6, ls=":")
        bottom.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        bottom.set_ylabel("ε°(k)")
        bottom.set_xscale("log")
        bottom.set_xlabel("sample k (all passes, logarithmic)")
        bottom.grid(alpha=0.3, which="both")
        top.set_title(f"{self.result.algorithm}: parameter and error evolution — {self.status}"[:120], fontsize="small")
        if ax is None:
            fig.tight_layout()
        return fig
