"""The forms a user hands to identification and validation, made into one each: a :class:`greybox.record.Record`
(from a Record, a mapping of arrays, a pandas DataFrame or a CSV path), an RS controller (from an
:class:`greybox.rs.RSController`, ``(R, S)``, ``(R, S, Ts)``, a discrete python-control or scipy system, a
controller file, or None for open loop), a state-space controller ``(A_c, B_c, C_c, D_c)`` for the MIMO law, the
place of the excitation (:func:`loop_excitation`: the reference unless told otherwise, the plant input in open loop)
and θ with its covariance (from an array, a dict by name, or a report that holds them)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from greybox.errors import InputError
from greybox.record import Record
from greybox.rs import RSController, load_controller
from greybox.statespace import ParametricStateSpace

__all__ = ["as_record", "as_controller", "as_state_space", "is_state_space", "loop_excitation", "rs_state_space",
           "theta_and_covariance", "same_period"]

EXCITATIONS = ("reference", "input")


def same_period(a: float | None, b: float | None) -> bool:
    """Two sampling periods agree (relative 1e-9), or one is not known."""
    return a is None or b is None or abs(a - b) <= 1e-9 * max(abs(a), abs(b))


def as_record(record: object, Ts: float | None = None) -> Record:
    """A :class:`Record` from a Record, a mapping name → samples, a pandas DataFrame or a CSV path.

    Parameters
    ----------
    record : Record, mapping, pandas.DataFrame, str or Path
        The data.
    Ts : float, optional
        The sampling period to give a mapping or DataFrame without one (the model's), and to check a Record's against.

    Returns
    -------
    Record

    Raises
    ------
    InputError
        When the record is of no known form, or its Ts differs from ``Ts``.
    """
    if isinstance(record, Record):
        rec = record
    elif isinstance(record, Mapping):
        rec = Record(record, Ts=Ts)
    elif isinstance(record, (str, Path)):
        rec = Record.from_csv(record)
    elif type(record).__name__ == "DataFrame":
        rec = Record.from_dataframe(record, Ts=None)
    else:
        raise InputError(f"record must be a greybox.Record, a mapping of signals, a pandas DataFrame or a CSV path, "
                         f"got {type(record).__name__}")
    if not same_period(rec.Ts, Ts):
        raise InputError(f"{rec.source}: the record's Ts = {rec.Ts:.6g} s differs from the model's {Ts:.6g} s")
    return rec


def as_controller(controller: object, Ts: float | None = None, *, name: str = "K") -> RSController | None:
    """An :class:`RSController` (or None for open loop) from any controller form.

    Parameters
    ----------
    controller : RSController, tuple (R, S) or (R, S, Ts), control.TransferFunction/StateSpace, scipy.signal.dlti,
        str or Path, or None
        The controller e ↦ u (polynomials in q⁻¹, q⁰ term first; a system in z, discrete); a file is read by
        :func:`greybox.rs.load_controller`; None is open loop.
    Ts : float, optional
        The model's sampling period: given to (R, S), checked against every other form.
    name : str
        The controller's name for messages.

    Returns
    -------
    RSController or None

    Raises
    ------
    InputError
        When the form is not known, the polynomials are not valid, the system is continuous or not SISO, or its Ts
        differs from ``Ts``.
    """
    if controller is None:
        return None
    if isinstance(controller, RSController):
        K = controller
    elif isinstance(controller, (str, Path)):
        K = load_controller(controller, Ts=Ts)
    elif isinstance(controller, (tuple, list)):
        if len(controller) not in (2, 3):
            raise InputError(f"a controller tuple is (R, S) or (R, S, Ts), got {len(controller)} items")
        R, S = controller[0], controller[1]
        period = controller[2] if len(controller) == 3 else (Ts if Ts is not None else 1.0)
        K = RSController(name, R, S, period)
    elif hasattr(controller, "dt") or type(controller).__module__.startswith(("control", "scipy")):
        from greybox.interop import controller_from_system

        K = controller_from_system(controller, name=name)
    else:
        raise InputError(f"controller must be an RSController, (R, S), (R, S, Ts), a discrete control.TransferFunction "
                         f"or None (open loop), got {type(controller).__name__}")
    if abs(K.S[0]) < 1e-12:
        raise InputError(f"controller {K.name}: s0 must not be 0")
    if not same_period(K.Ts, Ts):
        raise InputError(f"controller {K.name}: Ts = {K.Ts:.6g} s differs from the model's {Ts:.6g} s")
    return K


def loop_excitation(excitation: str | None, closed_loop: bool) -> str:
    """Where the excitation enters the loop: the reference by default (the seed's closed-loop output-error scheme,
    S u = R (r − y)); in open loop the only excitation is the plant input u.

    Parameters
    ----------
    excitation : {"reference", "input"} or None
        As given; None for the default.
    closed_loop : bool
        A controller closes the loop.

    Returns
    -------
    str
        "reference" or "input".

    Raises
    ------
    InputError
        When ``excitation`` is not one of them, or open loop is asked with the excitation at the reference.
    """
    if excitation is None:
        return "reference" if closed_loop else "input"
    if excitation not in EXCITATIONS:
        raise InputError(f"excitation must be 'reference' or 'input', got {excitation!r}")
    if not closed_loop and excitation != "input":
        raise InputError("open loop (controller=None) takes the input u: excitation must be 'input'")
    return excitation


def is_state_space(controller: object) -> bool:
    """The controller is given in state space: a tuple ``(A_c, B_c, C_c, D_c)`` (what the MIMO law takes)."""
    return isinstance(controller, (tuple, list)) and len(controller) == 4


def rs_state_space(R: object, S: object) -> tuple:
    """An RS controller u = (R/S) e in state space (A_c, B_c, C_c, D_c), by :func:`scipy.signal.tf2ss`.

    Parameters
    ----------
    R, S : array_like
        Polynomials in q⁻¹, q⁰ term first.

    Returns
    -------
    tuple of numpy.ndarray
    """
    import scipy.signal as ss

    R, S = np.asarray(R, dtype=float).ravel(), np.asarray(S, dtype=float).ravel()
    n = max(R.size, S.size)
    return ss.tf2ss(np.pad(R, (0, n - R.size)), np.pad(S, (0, n - S.size)))


def as_state_space(controller: object, model: ParametricStateSpace) -> tuple:
    """The controller e ↦ u in state space for the MIMO law: ``(A_c, B_c, C_c, D_c)`` as given, or an RS controller
    (any form of :func:`as_controller`) of a SISO model converted by :func:`rs_state_space`.

    Parameters
    ----------
    controller : tuple (A_c, B_c, C_c, D_c), or an RS controller form (SISO model)
        The controller.
    model : ParametricStateSpace
        The model (its outputs and inputs).

    Returns
    -------
    tuple of numpy.ndarray

    Raises
    ------
    InputError
        When an RS controller is given for a model with several inputs or outputs, or the matrices are not numeric.
    """
    if is_state_space(controller):
        try:
            return tuple(np.atleast_2d(np.asarray(v, dtype=float)) for v in controller)
        except (TypeError, ValueError):
            raise InputError("a state-space controller (A_c, B_c, C_c, D_c) needs numeric matrices") from None
    if not model.is_siso:
        raise InputError("an RS controller is SISO; give a state-space controller (A_c, B_c, C_c, D_c) for a model "
                         f"with {model.n_outputs} outputs and {model.n_inputs} inputs")
    K = as_controller(controller, Ts=model.Ts)
    return rs_state_space(K.R, K.S)


def theta_and_covariance(model: ParametricStateSpace, theta: object,
                         covariance: object = None) -> tuple[np.ndarray, np.ndarray | None]:
    """θ (the free parameters, in the model's order) and its covariance, from an array, a dict by name, None (the
    model's values) or a result that holds them (an identification or output-error report or result).

    Parameters
    ----------
    model : ParametricStateSpace
        The model θ belongs to.
    theta : array_like, dict, IdentificationReport, OEReport, OEResult or None
        θ, or a result carrying θ̂ (and its covariance).
    covariance : array_like, optional
        Overrides the result's covariance (d0 × d0).

    Returns
    -------
    theta : numpy.ndarray
    covariance : numpy.ndarray or None

    Raises
    ------
    InputError
        When θ or the covariance has the wrong size, a name is unknown, or a value is not finite.
    """
    cov = None
    holder = getattr(theta, "result", None) if not isinstance(theta, (Mapping, np.ndarray, list, tuple)) else None
    if holder is not None or hasattr(theta, "theta_std"):
        source = theta
        cov = getattr(source, "covariance", None)
        result = holder if holder is not None else source
        if cov is None and getattr(result, "theta_std", None) is not None:  # OEResult: std and correlation
            std = np.asarray(result.theta_std, float)
            corr = np.asarray(result.correlation, float)
            cov = corr * np.outer(std, std) if np.all(np.isfinite(std)) else None
        theta = np.asarray(result.theta, float)
    if theta is None:
        theta = model.parameters.theta()
    elif isinstance(theta, Mapping):
        unknown = [k for k in theta if k not in model.parameters.free_names]
        if unknown:
            raise InputError(f"θ names {unknown[0]!r}, not a free parameter of the model "
                             f"({', '.join(model.parameters.free_names)})")
        theta = model.parameters.with_values({k: float(v) for k, v in theta.items()}).theta()
    theta = np.asarray(theta, dtype=float).ravel()
    if theta.size != model.d0 or not np.all(np.isfinite(theta)):
        raise InputError(f"θ must be {model.d0} finite values ({', '.join(model.parameters.free_names)}), got "
                         f"{theta.size}")
    if covariance is not None:
        cov = covariance
    if cov is not None:
        cov = np.asarray(cov, dtype=float)
        if cov.shape != (model.d0, model.d0) or not np.all(np.isfinite(cov)):
            raise InputError(f"the covariance of θ must be a finite {model.d0}×{model.d0} matrix, got shape {cov.shape}")
    return theta, cov
