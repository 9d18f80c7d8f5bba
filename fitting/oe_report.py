"""The output-error fit's results and their validation: :class:`OEResult` (the fit's numbers), the NRMSE fit
100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) per output (:func:`fit_percent`), validation by simulation from the input (or excitation)
alone with x0 by least squares on the validation data when asked (ŷ is affine in x0; :func:`validate_simulation`),
the ``compare`` figure, the report :class:`OEReport` (text, JSON, figure) and the training/validation split of a
record (:func:`split_record`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import InputError
from greybox.results import Estimate, Result
from greybox.statespace import ParametricStateSpace

from .forms import loop_excitation
from .oe_simulator import LoopSimulator

__all__ = ["OEResult", "OEReport", "fit_percent", "bound_warnings", "validate_simulation", "simulation_summary",
           "json_validation", "compare_figure", "split_record", "start_landscape", "training_source"]


def fit_percent(y: ArrayLike, y_hat: ArrayLike) -> list[float]:
    """NRMSE fit per output: 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖).

    Parameters
    ----------
    y, y_hat : array_like
        Measured and simulated outputs, p × N (or N).

    Returns
    -------
    list of float
    """
    y, y_hat = np.atleast_2d(np.asarray(y, float)), np.atleast_2d(np.asarray(y_hat, float))
    out = []
    for a, b in zip(y, y_hat):
        spread = np.linalg.norm(a - a.mean())
        out.append(float(100 * (1 - np.linalg.norm(a - b) / spread)) if spread > 0 else -math.inf)
    return out


def bound_warnings(parameters, theta: ArrayLike) -> list[str]:
    """The warning that θ̂ ended on a bound of the model file, naming those parameters (none when inside).

    Parameters
    ----------
    parameters : ParameterSet
        The free parameters' names and bounds.
    theta : array_like
        θ̂ (the free parameters).

    Returns
    -------
    list of str
    """
    lower, upper = parameters.bounds()
    on_bound = [name for name, v, lo, hi in zip(parameters.free_names, np.asarray(theta, float), lower, upper)
                if (np.isfinite(lo) and abs(v - lo) <= 1e-7 * max(1, abs(lo)))
                or (np.isfinite(hi) and abs(v - hi) <= 1e-7 * max(1, abs(hi)))]
    return ["θ̂ is on a bound of the model file: " + ", ".join(on_bound)] if on_bound else []


@dataclass(repr=False)
class OEResult(Result):
    """The outcome of an output-error fit (one-line ``repr``; ``str`` the fit's numbers).

    Attributes
    ----------
    theta : numpy.ndarray
        θ̂.
    theta_std : numpy.ndarray
        Standard errors, √diag(σ̂²(JᵀWJ)⁻¹) (NaN where JᵀWJ is singular).
    correlation : numpy.ndarray
        Correlation matrix of θ̂.
    x0 : numpy.ndarray or None
        The estimated initial state.
    cost : float
        ½ Σ w e² / N at θ̂.
    rms : list of float
        rms error per output on the training data.
    fit_percent : list of float
        NRMSE fit per output on the training data.
    y_hat : numpy.ndarray
        ŷ on the training data, p × N.
    starts : list of dict
        Per start: θ(0), the final cost, IPOPT's status and iterations.
    status : str
        "converged" when IPOPT converged, JᵀWJ is non-singular and the record determines every parameter (see
        ``identifiability``), else "not converged: …".
    solver_status : str
        IPOPT's return status of the best start.
    iterations : int
        IPOPT's iterations of the best start.
    seconds : float
        Wall time of all starts.
    warnings : list of str
        Notes (parameters on a bound, poorly determined directions).
    strategy : dict or None
        With ``strategy="auto"``: ``name``, ``planned`` (descents) and ``ran`` (starts), ``reached_best`` (starts
        whose cost is within ``tie_relative`` of the best), ``time_budget_s``, ``cut_short`` (the phases the budget
        cut), ``interrupted`` and ``polish`` (what IPOPT did from the winner).
    identifiability : Identifiability or None
        What the record determines (:func:`greybox.fitting.identifiability.identifiability` of JᵀWJ/σ̂²).
    names : list of str or None
        The free parameters' names (θ1, θ2, … when not given).
    """

    theta: np.ndarray
    theta_std: np.ndarray
    correlation: np.ndarray
    x0: np.ndarray | None
    cost: float
    rms: list
    fit_percent: list
    y_hat: np.ndarray
    starts: list
    status: str
    solver_status: str
    iterations: int
    seconds: float
    warnings: list = field(default_factory=list)
    strategy: dict | None = None
    identifiability: object = None
    names: list | None = None

    @property
    def converged(self) -> bool:
        """IPOPT converged and θ̂ is determined."""
        return self.status == "converged"

    @property
    def covariance(self) -> np.ndarray | None:
        """θ̂'s covariance, the correlation scaled by the standard errors (None where one is undetermined)."""
        std = np.asarray(self.theta_std, float)
        return np.asarray(self.correlation, float) * np.outer(std, std) if np.all(np.isfinite(std)) else None

    def summary(self) -> str:
        """Parameters, training fit, IPOPT status and the verdict on one line.

        Returns
        -------
        str
        """
        fits = ", ".join(f"{v:.1f} %" for v in self.fit_percent)
        return f"{self.theta.size} parameters, training fit {fits}, IPOPT {self.solver_status}, {self.status}"

    def text(self) -> str:
        """The summary and θ̂ ± σ.

        Returns
        -------
        str
        """
        return "\n".join([self.summary()] + [f"  {name:<16} = {v: .8g} ± {s:.3g}" for name, v, s in
                                              zip(self.parameter_names, self.theta, self.theta_std)])

    @property
    def parameter_names(self) -> list[str]:
        """``names``, or θ1, θ2, … when the fit was not given them."""
        return list(self.names) if self.names else [f"θ{i + 1}" for i in range(self.theta.size)]

    def to_dict(self) -> dict:
        """theta, theta_std, correlation, x0, cost, rms, fit_percent, samples, starts, solver_status, iterations,
        seconds, status, warnings, strategy, identifiability, keyed by the parameters' names (undetermined standard
        errors are null).

        Returns
        -------
        dict
        """
        names = self.parameter_names
        finite = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731 - undetermined: null in the JSON
        return {"samples": int(self.y_hat.shape[1]), "theta": dict(zip(names, map(float, self.theta))),
                "theta_std": dict(zip(names, map(finite, self.theta_std))),
                "correlation": {"names": names,
                                "matrix": [[finite(v) for v in row] for row in np.asarray(self.correlation)]},
                "x0": None if self.x0 is None else np.asarray(self.x0).tolist(), "cost": self.cost, "rms": self.rms,
                "fit_percent": self.fit_percent, "starts": _json_finite(self.starts),
                "solver_status": self.solver_status, "iterations": self.iterations, "seconds": self.seconds,
                "status": self.status, "warnings": self.warnings, "strategy": self.strategy,
                "identifiability": None if self.identifiability is None else self.identifiability.to_dict()}


def validate_simulation(model: ParametricStateSpace, theta: ArrayLike, w: ArrayLike, y: ArrayLike, *,
                        controller: tuple | None = None, excitation: str | None = None, estimate_x0: bool = False,
                        source: str = "<validation>") -> dict:
    """Validation by simulation from the excitation alone: NRMSE fit per output, x0 by least squares on these data
    when ``estimate_x0`` (zero otherwise), the residual autocorrelation with its 2.17/√N bound.

    Parameters
    ----------
    model : ParametricStateSpace
        The model.
    theta : array_like
        θ̂.
    w, y : array_like
        Excitation (rows × N) and outputs (p × N) of the validation data.
    controller : None or tuple
        The loop (see :class:`~greybox.fitting.oe_simulator.LoopSimulator`).
    excitation : {"reference", "input"}, optional
        Where w enters in closed loop (:func:`~greybox.fitting.forms.loop_excitation`: the reference by default; the
        input in open loop).
    estimate_x0 : bool
        Estimate x0 on these data.
    source : str
        Where the data came from.

    Returns
    -------
    dict
        ``data``, ``samples``, ``fit_percent``, ``rms``, ``x0``, ``residual_autocorrelation`` (lags 1…20 per output,
        ``bound``) and, for the plot, ``y`` and ``y_hat`` (not JSON: :func:`json_validation` drops them).
    """
    w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
    sim = LoopSimulator(model, controller, loop_excitation(excitation, controller is not None), y.shape[1])
    theta = np.asarray(theta, float)
    x0 = sim.initial_state(theta, w, y) if estimate_x0 else None
    return simulation_summary(y, sim.simulate_numeric(theta, w, x0), source, x0)


TRAINING = " (training)"  # the validation source's suffix when the "validation" is the training record itself


def training_source(data: str) -> str:
    """The validation source of a simulation on the training record (no held-out data): ``data (training)``; the
    report then leaves the line out, as it would repeat the training fit.

    Parameters
    ----------
    data : str
        The training record.

    Returns
    -------
    str
    """
    return f"{data}{TRAINING}"


def simulation_summary(y: ArrayLike, y_hat: ArrayLike, source: str, x0: ArrayLike | None = None) -> dict:
    """The validation dict of a simulation ŷ against y (any model, linear or not): NRMSE fit and rms per output, the
    residual autocorrelation (lags 1…20) with its 2.17/√N bound, and y, ŷ for the plot.

    Parameters
    ----------
    y, y_hat : array_like
        Measured and simulated outputs, p × N.
    source : str
        Where the data came from.
    x0 : array_like, optional
        The initial state used (reported).

    Returns
    -------
    dict
        As :func:`validate_simulation`.
    """
    y, y_hat = np.atleast_2d(np.asarray(y, float)), np.atleast_2d(np.asarray(y_hat, float))
    e = y - y_hat
    lags = min(20, y.shape[1] - 1)
    acf = []
    for row in e:
        c = row - row.mean()
        denom = float(c @ c) or 1.0
        acf.append([float(c[i:] @ c[:-i] / denom) for i in range(1, lags + 1)])
    return {"data": source, "samples": int(y.shape[1]), "fit_percent": fit_percent(y, y_hat),
            "rms": np.sqrt(np.mean(e**2, axis=1)).tolist(), "x0": None if x0 is None else np.asarray(x0).tolist(),
            "residual_autocorrelation": {"lags": list(range(1, lags + 1)), "values": acf,
                                         "bound": 2.17 / math.sqrt(y.shape[1])},
            "y": y, "y_hat": y_hat}


def start_landscape(model: ParametricStateSpace, result: OEResult, w: ArrayLike | None, y: ArrayLike | None, *,
                    controller: tuple | None = None, excitation: str | None = None,
                    estimate_x0: bool = False) -> list[dict]:
    """Every start of a fit with its training cost and, when validation data are given, the validation fit of the
    point it ended at: the landscape a user sees. Only the training cost chose the winner.

    Parameters
    ----------
    model : ParametricStateSpace
        The model.
    result : OEResult
        The fit (its ``starts``).
    w, y : array_like or None
        The validation data (None: no validation column).
    controller, excitation, estimate_x0
        As for :func:`validate_simulation`.

    Returns
    -------
    list of dict
        Per start, by increasing cost: ``origin``, ``cost``, ``status``, ``iterations``, ``validation_fit`` (None
        without validation data or where the simulation fails).
    """
    rows = []
    for i, run in enumerate(result.starts):
        fit = None
        if w is not None and "theta" in run and math.isfinite(run["cost"]):
            try:
                with np.errstate(all="ignore"):
                    fit = validate_simulation(model, run["theta"], w, y, controller=controller, excitation=excitation,
                                              estimate_x0=estimate_x0)["fit_percent"]
                fit = fit if all(math.isfinite(v) for v in fit) else None
            except (ArithmeticError, np.linalg.LinAlgError, RuntimeError):
                fit = None
        rows.append({"origin": run.get("origin", f"start {i + 1}"), "cost": float(run["cost"]),
                     "status": run.get("status", ""), "iterations": run.get("iterations"), "validation_fit": fit})
    return sorted(rows, key=lambda r: r["cost"] if math.isfinite(r["cost"]) else math.inf)


def json_validation(validation: dict | None) -> dict | None:
    """The validation dict without its signal arrays.

    Parameters
    ----------
    validation : dict or None
        From :func:`validate_simulation`.

    Returns
    -------
    dict or None
    """
    return None if validation is None else {k: v for k, v in validation.items() if k not in ("y", "y_hat")}


_BESIDE = {"fontsize": "small", "loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}  # off the traces


def compare_figure(validation: dict, title: str = "", ax: object = None):
    """The ``compare`` analogue: measured against simulated per output (fit % in the legend, beside the axes: the
    traces fill them), and the residual autocorrelation with its bound.

    Parameters
    ----------
    validation : dict
        From :func:`validate_simulation`.
    title : str
        The figure's title.
    ax : sequence of p + 1 matplotlib Axes, optional
        Where to draw; a new figure when None.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from greybox.results import figure_axes

    y, y_hat = validation["y"], validation["y_hat"]
    p = y.shape[0]
    new = ax is None
    fig, axes = figure_axes(ax, size=(11.5, 2.4 * (p + 1)), nrows=p + 1, squeeze=False)
    axes = np.ravel(axes)
    for i in range(p):
        ax = axes[i]
        ax.plot(y[i], lw=0.8, color="0.3", label=f"measured y{i + 1 if p > 1 else ''}")
        ax.plot(y_hat[i], lw=0.8, color="C1", label=f"simulated: fit {validation['fit_percent'][i]:.1f} %")
        ax.legend(**_BESIDE)
        ax.grid(alpha=0.3)
        ax.set_ylabel(f"y{i + 1}" if p > 1 else "y")
    axes[p - 1].set_xlabel(f"sample ({validation['data']})")
    acf = validation["residual_autocorrelation"]
    ax = axes[p]
    for i, values in enumerate(acf["values"]):
        ax.stem(np.array(acf["lags"]) + 0.15 * i, values, linefmt=f"C{i}-", markerfmt=f"C{i}o", basefmt=" ",
                label=f"residual {i + 1}")
    ax.axhline(acf["bound"], color="k", ls="--", lw=0.8)
    ax.axhline(-acf["bound"], color="k", ls="--", lw=0.8, label="±2.17/√N")
    ax.set_xlabel("lag")
    ax.set_ylabel("autocorrelation")
    ax.legend(**_BESIDE)
    ax.grid(alpha=0.3)
    if title:
        axes[0].set_title(title, fontsize="small")
    if new:
        fig.tight_layout()
    return fig


def _json_finite(value):
    """``value`` with every non-finite float (a start whose simulation overflowed: cost inf) as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_finite(v) for v in value]
    return value


@dataclass(repr=False)
class OEReport(Result):
    """An output-error fit with its validation: a one-line ``repr``, ``str`` = :meth:`text`, ``theta`` as
    :class:`~greybox.results.Estimate` values, ``to_dict()`` (the JSON of ``greybox identify --algorithm oe``) and
    ``plot()``.

    Attributes
    ----------
    model, data : str
        Sources.
    names : tuple of str
        The free parameters.
    result : OEResult
        The fit.
    loop : str
        "open loop" or a description of the controller.
    validation : dict or None
        From :func:`validate_simulation` (the training data's own when no validation data were given).
    landscape : list of dict or None
        From :func:`start_landscape` (the CLI gives it for ``--strategy auto``).
    """

    model: str
    data: str
    names: tuple
    result: OEResult
    loop: str
    validation: dict | None = None
    landscape: list | None = None

    @property
    def status(self) -> str:
        """The fit's status."""
        return self.result.status

    @property
    def converged(self) -> bool:
        """IPOPT converged and θ̂ is determined."""
        return self.result.converged

    @property
    def covariance(self) -> np.ndarray | None:
        """θ̂'s covariance (:attr:`OEResult.covariance`)."""
        return self.result.covariance

    @property
    def theta(self) -> dict:
        """θ̂ by parameter name, each an :class:`~greybox.results.Estimate` with its standard error."""
        return {n: Estimate(float(v), float(s)) for n, v, s in zip(self.names, self.result.theta, self.result.theta_std)}

    def summary(self) -> str:
        """Loop, fits and status on one line.

        Returns
        -------
        str
        """
        r = self.result
        theta = ", ".join(f"{n}={float(v):.4g}" for n, v in list(zip(self.names, r.theta))[:5])
        fits = ", ".join(f"{v:.1f} %" for v in (self.validation or {}).get("fit_percent", r.fit_percent))
        return f"oe, {self.loop}, θ̂ = [{theta}{', …' if len(self.names) > 5 else ''}], fit {fits}, {self.status}"

    def to_dict(self) -> dict:
        """model, data, algorithm, loop, theta, theta_std, correlation, x0, fit_percent (training), validation,
        starts, solver_status, iterations, seconds, status, warnings (undetermined standard errors are null)."""
        result = dataclasses.replace(self.result, names=list(self.names))
        out = {"model": self.model, "data": self.data, "algorithm": "oe", "loop": self.loop, **result.to_dict()}
        out.update(validation=json_validation(self.validation), landscape=_json_finite(self.landscape))
        return out

    def text(self) -> str:
        """θ̂ ± σ, the fits, the status."""
        r = self.result
        fits = ", ".join(f"{v:.1f} %" for v in r.fit_percent)
        lines = [f"{self.data}: output-error fit ({self.loop}), {len(r.starts)} start(s), IPOPT {r.solver_status} "
                 f"in {r.iterations} iterations, {r.seconds:.2f} s; status {r.status}"]
        if r.strategy is not None:
            st = r.strategy
            cut = (f"; the {' and '.join(st['cut_short'])} hit the {st['time_budget_s']:g} s budget (a faster "
                   "machine may find more)") if st["cut_short"] else ""
            lines.append(f"  strategy auto: {st['ran']} starts{' (interrupted)' if st['interrupted'] else ''}, "
                         f"{st['reached_best']} reached the best training cost within {100 * st['tie_relative']:g} %"
                         f"{cut}; polish: {st['polish']}")
        lines.append(f"  training fit {fits}")
        if self.validation is not None and not str(self.validation["data"]).endswith(TRAINING):
            v = self.validation  # (on the training record itself it repeats the training fit: not a validation)
            lines.append(f"  validation fit ({v['data']}, {v['samples']} samples): "
                         + ", ".join(f"{x:.1f} %" for x in v["fit_percent"]))
        lines += [f"  {name:<16} = {value: .8g} ± {std:.3g}" for name, value, std in zip(self.names, r.theta,
                                                                                       r.theta_std)]
        if r.identifiability is not None:
            lines.append(r.identifiability.text())
        if self.landscape:
            shown = any(row["validation_fit"] is not None for row in self.landscape)
            lines.append("  starts by training cost (the lowest wins" + ("; validation is shown, never used):" if shown
                                                                       else "):"))
            unstable = [row for row in self.landscape if not math.isfinite(row["cost"])]
            for row in self.landscape:
                if not math.isfinite(row["cost"]):
                    continue
                fit = "—" if row["validation_fit"] is None else ", ".join(f"{v:.1f} %" for v in row["validation_fit"])
                lines.append(f"    {row['cost']:<12.6g} " + (f"validation {fit:<18} " if shown else "")
                             + f"{row['origin']} ({row['status']})")
            if unstable:
                lines.append(f"    {len(unstable)} start(s) not finite (the model overflows on the record there): "
                             + ", ".join(row["origin"] for row in unstable))
        return "\n".join(lines)

    def plot(self, ax: object = None) -> object:
        """The compare figure of the validation (or training) data.

        Parameters
        ----------
        ax : sequence of p + 1 matplotlib Axes, optional
            Where to draw; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        return compare_figure(self.validation, f"output-error fit — {self.status}", ax)


def split_record(w: ArrayLike, y: ArrayLike, *, fraction: float | None = None, validation: tuple | None = None,
                 remove_means: bool = False) -> tuple:
    """Training and validation records: the last ``fraction`` held out, or a separate validation record; with
    ``remove_means`` the training means of w and y are subtracted from both.

    Parameters
    ----------
    w, y : array_like
        Excitation (rows × N) and outputs (p × N).
    fraction : float, optional
        The held-out part: a fraction in (0, 1), or a whole number ≥ 1 of samples.
    validation : tuple (w2, y2), optional
        A separate validation record.
    remove_means : bool
        Subtract the training means.

    Returns
    -------
    (w_train, y_train, w_val, y_val) : tuple of numpy.ndarray (the last two None without validation data)

    Raises
    ------
    InputError
        When the fraction is out of range or leaves fewer than 10 samples on a side.
    """
    w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
    wv = yv = None
    if fraction is not None:
        whole = isinstance(fraction, (int, float)) and fraction >= 1 and float(fraction).is_integer()
        if not (isinstance(fraction, (int, float)) and (0 < fraction < 1 or whole)):
            raise InputError(f"validate must be a fraction in (0, 1) or a whole number of samples, got {fraction!r}")
        cut = w.shape[1] - int(fraction) if whole else int(round(w.shape[1] * (1 - fraction)))
        if cut < 10 or w.shape[1] - cut < 10:
            held = f"{int(fraction)} samples" if whole else f"fraction {fraction:g}"
            raise InputError(f"validate {held} leaves {cut} training and {w.shape[1] - cut} validation samples of "
                             f"{w.shape[1]}; at least 10 each are needed")
        w, y, wv, yv = w[:, :cut], y[:, :cut], w[:, cut:], y[:, cut:]
    elif validation is not None:
        wv, yv = (np.atleast_2d(np.asarray(v, float)) for v in validation)
        if wv.shape[0] != w.shape[0] or yv.shape[0] != y.shape[0]:
            raise InputError(f"the validation record has {wv.shape[0]} excitation and {yv.shape[0]} output rows, the "
                             f"training record {w.shape[0]} and {y.shape[0]}")
    if remove_means:
        mw, my = w.mean(axis=1, keepdims=True), y.mean(axis=1, keepdims=True)
        w, y = w - mw, y - my
        if wv is not None:
            wv, yv = wv - mw, yv - my
    return w, y, wv, yv
