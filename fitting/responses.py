"""Responses of an identified model with their uncertainty, for a grey-box model at θ̂ (SISO) and the baselines of
:mod:`greybox.fitting.baselines`:

- :func:`simulate`, :func:`step`: the response to a signal or a unit step, open loop or closed with the controller;
- :func:`bode`, :func:`step`: with ±σ bands from θ's covariance, linearised: σ² = diag(J Σ Jᵀ), J the Jacobian of
  the response (20·log10|G|, arg G, or y(k)) with respect to θ by central differences;
- :func:`output_error_covariance`: θ̂'s covariance σ̂²(JᵀJ)⁻¹ of an output-error fit, J = ∂ŷ/∂θ of the simulation.

The comparison with data (``compare``, ``predict``, ``resid``) is in :mod:`greybox.fitting.sitb`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import InputError
from greybox.polynomials import poly_mul
from greybox.record import Record
from greybox.results import Result, figure_axes
from greybox.rs import closed_loop_polynomial, delayed
from greybox.statespace import ParametricStateSpace

from .forms import as_controller
from .sitb import _excitation_and_output, _loop_text, _Plant, _prepare, _simulate, _time_axis

__all__ = ["simulate", "step", "bode", "output_error_covariance", "output_error_information", "Response", "FrequencyResponse",
           "COVARIANCE_SAMPLES"]

COVARIANCE_SAMPLES = 100_000  # output_error_covariance uses at most the last this many samples (scaled by M/N)


@dataclass(repr=False)
class Response(Result):
    """A simulated response: the input signal and the model's output.

    Attributes
    ----------
    t : numpy.ndarray
        Time (s) or sample index.
    w : numpy.ndarray
        The input (u in open loop, r in closed loop).
    y : numpy.ndarray
        The output.
    std : numpy.ndarray or None
        The linearised standard deviation of y from θ's covariance.
    label : str
        What was simulated.
    t_label : str
        The time axis' label.
    """

    t: np.ndarray
    w: np.ndarray
    y: np.ndarray
    std: np.ndarray | None = None
    label: str = ""
    t_label: str = "sample k"

    def summary(self) -> str:
        """Samples, final value, peak.

        Returns
        -------
        str
        """
        band = f", σ at the end {self.std[-1]:.3g}" if self.std is not None else ""
        return f"{self.label}: {self.y.size} samples, final {self.y[-1]:.4g}, peak {np.max(np.abs(self.y)):.4g}{band}"

    def to_dict(self) -> dict:
        """t, w, y (and std) as lists.

        Returns
        -------
        dict
        """
        out = {"label": self.label, "t": self.t.tolist(), "w": self.w.tolist(), "y": self.y.tolist()}
        if self.std is not None:
            out["std"] = self.std.tolist()
        return out

    def plot(self, ax: object = None) -> object:
        """y (with its ±σ band when known) and the input.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        fig, ax = figure_axes(ax, size=(8.0, 3.6))
        ax.plot(self.t, self.w, color="0.6", lw=0.8, ls=":", label="input")
        ax.plot(self.t, self.y, color="C0", lw=1.0, label="y")
        if self.std is not None:
            ax.fill_between(self.t, self.y - self.std, self.y + self.std, color="C0", alpha=0.25, lw=0,
                            label=f"±σ (θ's covariance;\nat most {np.max(self.std):.2g})")
        ax.set_title(self.label, fontsize="small")
        ax.set_xlabel(self.t_label)
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return fig


@dataclass(repr=False)
class FrequencyResponse(Result):
    """G(e^{jωTs}) of an identified model with the ±σ bands of its magnitude (dB) and phase (degrees) from θ's
    covariance (linearised).

    Attributes
    ----------
    f : numpy.ndarray
        Frequencies in Hz (cycles per sample when Ts is 1).
    response : numpy.ndarray
        Complex G.
    magnitude_db_std, phase_deg_std : numpy.ndarray or None
        σ of 20·log10|G| and of arg G (degrees).
    label : str
        What the response is of.
    """

    f: np.ndarray
    response: np.ndarray
    magnitude_db_std: np.ndarray | None = None
    phase_deg_std: np.ndarray | None = None
    label: str = ""

    @property
    def magnitude_db(self) -> np.ndarray:
        """20·log10|G|."""
        return 20 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """arg G in degrees, unwrapped."""
        return np.degrees(np.unwrap(np.angle(self.response)))

    def summary(self) -> str:
        """Frequencies, peak magnitude and the largest σ.

        Returns
        -------
        str
        """
        k = int(np.argmax(self.magnitude_db))
        band = (f", max σ {np.max(self.magnitude_db_std):.3g} dB / {np.max(self.phase_deg_std):.3g}°"
                if self.magnitude_db_std is not None else "")
        return f"{self.label}: {self.f.size} frequencies, peak {self.magnitude_db[k]:.3g} dB at {self.f[k]:.4g} Hz{band}"

    def to_dict(self) -> dict:
        """f, magnitude (dB), phase (°) and their σ.

        Returns
        -------
        dict
        """
        out = {"label": self.label, "f_hz": self.f.tolist(), "magnitude_db": self.magnitude_db.tolist(),
               "phase_deg": self.phase_deg.tolist()}
        if self.magnitude_db_std is not None:
            out.update(magnitude_db_std=self.magnitude_db_std.tolist(), phase_deg_std=self.phase_deg_std.tolist())
        return out

    def plot(self, ax: object = None) -> object:
        """Magnitude and phase against a logarithmic frequency axis, with the ±σ bands shaded.

        Parameters
        ----------
        ax : pair of matplotlib Axes, optional
            (magnitude, phase); a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        fig, axes = figure_axes(ax, size=(8.0, 5.5), nrows=2, sharex=True)
        top, bottom = axes[0], axes[1]
        mag, ph = self.magnitude_db, self.phase_deg
        top.semilogx(self.f, mag, color="C0", lw=1.0, label=self.label or "G")
        bottom.semilogx(self.f, ph, color="C0", lw=1.0)
        if self.magnitude_db_std is not None:
            top.fill_between(self.f, mag - self.magnitude_db_std, mag + self.magnitude_db_std, color="C0", alpha=0.25,
                             lw=0, label=f"±σ (θ's covariance; at most {np.max(self.magnitude_db_std):.2g} dB, "
                             f"{np.max(self.phase_deg_std):.2g}°)")
            bottom.fill_between(self.f, ph - self.phase_deg_std, ph + self.phase_deg_std, color="C0", alpha=0.25,
                                lw=0)
        top.set_ylabel("|G| [dB]")
        bottom.set_ylabel("arg G [°]")
        bottom.set_xlabel("f [Hz]")
        top.legend(fontsize="small", loc="lower left")
        for a in (top, bottom):
            a.grid(alpha=0.3, which="both")
        if ax is None:
            fig.tight_layout()
        return fig


def simulate(model: object, theta: object, w: object, controller: object = None, *, excitation: str | None = None,
             signal: str | None = None) -> Response:
    """The model's output to an input signal: open loop (w is u) or closed with the controller (w is r).

    Parameters
    ----------
    model : ParametricStateSpace or a baseline model
        The model.
    theta : array_like, dict, IdentificationReport, OEReport or None
        θ (ignored for a baseline).
    w : array_like or Record
        The input samples, or a record holding them.
    controller : RSController, (R, S), (R, S, Ts), control.TransferFunction or None
        The loop's controller; None for open loop.
    excitation : {"reference", "input"}, optional
        Where r enters in closed loop (default reference).
    signal : str, optional
        The signal of a record to use (default r with a controller, u without).

    Returns
    -------
    Response

    Raises
    ------
    InputError
        When the input is not a finite 1-D signal, and as :func:`compare`.
    """
    plant = _Plant(model, theta)
    K = as_controller(controller, Ts=plant.Ts)
    excitation = excitation or ("reference" if K is not None else "input")
    if isinstance(w, Record):
        Ts = w.Ts
        w = np.asarray(w.signal(signal or ("r" if K is not None else "u")), float)
    else:
        Ts = plant.Ts
        w = np.asarray(w, dtype=float)
        if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)):
            raise InputError("the input must be a non-empty 1-D array of finite samples")
    y = _simulate(plant, None, K, w, excitation)
    t, t_label = _time_axis(Ts, y.size)
    return Response(t=t, w=w, y=y, label=f"{plant.name}, {_loop_text(K, excitation)}", t_label=t_label)


def _std(jacobian: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """√diag(J Σ Jᵀ) for J of shape (outputs, d0)."""
    return np.sqrt(np.clip(np.einsum("ij,jk,ik->i", jacobian, cov, jacobian), 0.0, None))


def _jacobian(f: Callable[[np.ndarray], np.ndarray], theta: np.ndarray, cov: np.ndarray | None) -> np.ndarray:
    """Central differences of f (real or complex) at θ, step 1e-5·max(|θ_j|, σ_j, 1e-8)."""
    scale = np.maximum(np.abs(theta), np.sqrt(np.abs(np.diag(cov))) if cov is not None else 0.0)
    h = 1e-5 * np.maximum(scale, 1e-8)
    cols = []
    for j in range(theta.size):
        e = np.zeros_like(theta)
        e[j] = h[j]
        cols.append((f(theta + e) - f(theta - e)) / (2 * h[j]))
    return np.stack(cols, axis=-1)


def step(model: object, theta: object = None, controller: object = None, *, samples: int | None = None,
         covariance: ArrayLike | None = None, excitation: str = "reference") -> Response:
    """The unit-step response of the model at θ, open loop or closed with the controller (r → y), with the ±σ band
    from θ's covariance (linearised: σ² = diag(J Σ Jᵀ), J = ∂y(k)/∂θ by central differences).

    Parameters
    ----------
    model : ParametricStateSpace or a baseline model
        The model.
    theta : array_like, dict, IdentificationReport, OEReport or None
        θ, or a result holding θ̂ and its covariance.
    controller : RSController, (R, S), (R, S, Ts), control.TransferFunction or None
        Closes the loop when given.
    samples : int, optional
        Length (default: until the slowest pole has decayed to 1 %, between 20 and 10 000 samples).
    covariance : array_like, optional
        θ's covariance (d0 × d0), overriding the result's.
    excitation : {"reference", "input"}
        Where the step enters in closed loop.

    Returns
    -------
    Response
        ``std`` is None when no covariance is known.

    Raises
    ------
    InputError
        When samples is not a whole number ≥ 2, and as :func:`compare`.
    """
    plant = _Plant(model, theta, covariance)
    K = as_controller(controller, Ts=plant.Ts)
    if samples is None:
        A, B = plant.AB()
        den = A if K is None else closed_loop_polynomial(A, B, plant.d, K.R, K.S)
        roots = np.roots(den) if den.size > 1 else np.zeros(0)
        rho = float(np.max(np.abs(roots))) if roots.size else 0.0
        samples = 10_000 if rho >= 1 else int(np.clip(math.log(0.01) / math.log(max(rho, 1e-3)) + plant.d + 5, 20, 10_000))
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise InputError(f"samples must be a whole number ≥ 2, got {samples!r}")
    w = np.ones(int(samples))

    def response(th):
        return _simulate(plant, th, K, w, excitation)

    y = response(plant.theta)
    std = None
    if plant.cov is not None and plant.theta is not None:
        std = _std(_jacobian(response, plant.theta, plant.cov), plant.cov)
    t, t_label = _time_axis(plant.Ts, y.size)
    return Response(t=t, w=w, y=y, std=std, label=f"step response of {plant.name}, {_loop_text(K, excitation)}",
                        t_label=t_label)


def bode(model: object, theta: object = None, *, f: ArrayLike | None = None, covariance: ArrayLike | None = None,
         controller: object = None) -> FrequencyResponse:
    """The frequency response G(e^{j2πf·Ts}) = e^{−jωd} B/A at θ (or the closed loop r → y with a controller), with
    the ±σ bands of 20·log10|G| and arg G from θ's covariance (linearised: J = ∂ ln G/∂θ by central differences,
    d(20·log10|G|) = (20/ln 10)·Re, d(arg G) = Im).

    Parameters
    ----------
    model : ParametricStateSpace or a baseline model
        The model.
    theta : array_like, dict, IdentificationReport, OEReport or None
        θ, or a result holding θ̂ and its covariance.
    f : array_like, optional
        Frequencies in Hz (default 400 points, log-spaced from 10⁻³ of Nyquist to Nyquist).
    covariance : array_like, optional
        θ's covariance (d0 × d0), overriding the result's.
    controller : RSController, (R, S), (R, S, Ts), control.TransferFunction or None
        Gives the closed-loop response r → y, q⁻ᵈBR/P, instead of the plant's.

    Returns
    -------
    FrequencyResponse
        The σ arrays are None when no covariance is known.

    Raises
    ------
    InputError
        When a frequency is not positive and finite, and as :func:`compare`.
    """
    plant = _Plant(model, theta, covariance)
    K = as_controller(controller, Ts=plant.Ts)
    nyquist = 0.5 / plant.Ts
    f = np.logspace(math.log10(nyquist) - 3, math.log10(nyquist), 400) if f is None else np.asarray(f, float).ravel()
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise InputError("the frequencies must be positive and finite (Hz)")
    zinv = np.exp(-2j * np.pi * f * plant.Ts)

    def response(th):
        A, B = plant.AB(th)
        num, den = delayed(B, plant.d), A
        if K is not None:
            num, den = poly_mul(num, K.R), closed_loop_polynomial(A, B, plant.d, K.R, K.S)
        return np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)

    G = response(plant.theta)
    mag_std = phase_std = None
    if plant.cov is not None and plant.theta is not None:
        J = _jacobian(lambda th: np.log(response(th) / G), plant.theta, plant.cov)
        mag_std = 20 / math.log(10) * _std(J.real, plant.cov)
        phase_std = np.degrees(_std(J.imag, plant.cov))
    what = "closed loop r → y" if K is not None else "plant"
    return FrequencyResponse(f=f, response=G, magnitude_db_std=mag_std, phase_deg_std=phase_std,
                             label=f"{plant.name}, {what}")


def output_error_information(model: ParametricStateSpace, theta: ArrayLike, record: object, controller: object = None,
                             *, excitation: str | None = None, signals: tuple[str, str] | None = None,
                             samples: int = COVARIANCE_SAMPLES) -> np.ndarray:
    """θ̂'s Fisher information JᵀJ/σ̂² as an output-error estimate, the inverse of
    :func:`output_error_covariance` (which documents J, σ̂² and ``samples``); it exists when JᵀJ is singular too.

    Parameters
    ----------
    model, theta, record, controller, excitation, signals, samples
        As for :func:`output_error_covariance`.

    Returns
    -------
    numpy.ndarray
        d0 × d0 (NaN when the simulation overflows).
    """
    JtJ, sigma2 = _gauss_newton(model, theta, record, controller, excitation, signals, samples)
    return JtJ / max(sigma2, np.finfo(float).tiny)


def _gauss_newton(model, theta, record, controller, excitation, signals, samples) -> tuple[np.ndarray, float]:
    """JᵀJ and σ̂²·M/N of the output-error estimate (:func:`output_error_covariance`)."""
    plant, rec, K, excitation = _prepare(model, theta, record, controller, excitation, signals)
    _, _, w, y = _excitation_and_output(rec, K, signals, excitation)
    scale = 1.0
    if y.size > samples:
        scale = samples / y.size
        w, y = w[-samples:], y[-samples:]
    J = _jacobian(lambda th: _simulate(plant, th, K, w, excitation), plant.theta, None)
    e = y - _simulate(plant, None, K, w, excitation)
    dof = max(y.size - plant.theta.size, 1)
    return J.T @ J, scale * float(e @ e) / dof


def output_error_covariance(model: ParametricStateSpace, theta: ArrayLike, record: object, controller: object = None, *,
                            excitation: str | None = None, signals: tuple[str, str] | None = None,
                            samples: int = COVARIANCE_SAMPLES) -> np.ndarray | None:
    """θ̂'s covariance σ̂²(JᵀJ)⁻¹ as an output-error estimate: J = ∂ŷ/∂θ of the simulation (closed loop from r with a
    controller, from u without) by central differences, σ̂² = Σ ε²/(N − d0) — the asymptotic covariance of the
    output-error minimum under white output noise (the recursive laws converge to that minimum). A record longer than
    ``samples`` is represented by its last M = ``samples`` samples (simulated from rest) and the covariance scaled by
    M/N, which holds for a stationary record and keeps the cost at 2·d0 + 1 simulations of M samples.

    Parameters
    ----------
    model : ParametricStateSpace
        A SISO model.
    theta : array_like
        θ̂.
    record : Record, mapping, pandas.DataFrame, str or Path
        The data the estimate came from.
    controller : RSController, (R, S), (R, S, Ts), control.TransferFunction or None
        The loop's controller; None for open loop.
    excitation : {"reference", "input"}, optional
        Where r enters.
    signals : (str, str), optional
        The excitation and output names.
    samples : int
        M, the most samples simulated.

    Returns
    -------
    numpy.ndarray or None
        d0 × d0; None when JᵀJ is singular (θ not determined by the data).
    """
    JtJ, sigma2 = _gauss_newton(model, theta, record, controller, excitation, signals, samples)
    if not np.all(np.isfinite(JtJ)) or np.linalg.cond(JtJ) > 1e14:
        return None
    return sigma2 * np.linalg.inv(JtJ)
