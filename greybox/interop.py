"""python-control and scipy, both ways.

Out of greybox:

- :func:`model_to_statespace` / :func:`model_to_dlti`: a model at θ as a discrete ``control.StateSpace`` or
  ``scipy.signal.dlti``, the input delay d realised as d extra states (registers u(k−1) … u(k−d));
- :func:`polynomials_to_tf` / :func:`polynomials_to_dlti`: q⁻ᵈ B/A as a transfer function in z;
- :func:`controller_to_tf`: an RS controller R/S as a ``control.TransferFunction``.

Into greybox:

- :func:`plant_from_system`: a SISO ``control.TransferFunction`` / ``StateSpace`` or ``scipy.signal.dlti`` / ``lti``
  → (A, B, d, Ts) in the project's convention (A monic, B with its q⁰ term, the delay apart); a continuous-time
  system is sampled at the given Ts by exact zero-order hold (:func:`sample_zoh`);
- :func:`plant_table`: the same as a design spec's ``[plant]`` table (``B`` = [b1, b2, …]);
- :func:`model_document` / :func:`model_from_system`: a state-space system → a model-file document (TOML with
  :func:`greybox.modelfile.model_to_toml`) or the :class:`~greybox.statespace.ParametricStateSpace` itself, with no
  free θ; a continuous-time system stays continuous (``time = "continuous"``, F, G, C, D) and is sampled exactly
  (ZOH) at the given Ts;
- :func:`sample_zoh`: a continuous-time system's exact ZOH matrices at Ts (the Van Loan exponential of
  :mod:`greybox.sampling`);
- :func:`controller_from_system`: a discrete SISO controller → :class:`~greybox.rs.RSController`.

python-control is optional: it is imported inside the functions that need it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .polynomials import z_coefficients
from .rs import RSController

if TYPE_CHECKING:  # pragma: no cover
    import control
    from scipy import signal

    from .statespace import ParametricStateSpace, ThetaLike

__all__ = ["model_to_statespace", "model_to_dlti", "polynomials_to_tf", "polynomials_to_dlti", "controller_to_tf",
           "plant_from_system", "plant_table", "model_document", "model_from_system", "controller_from_system",
           "sample_zoh", "is_continuous"]


def _control():
    try:
        import control
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("this conversion needs python-control: pip install control") from exc
    return control


def _augmented(model: ParametricStateSpace, theta: ThetaLike) -> tuple[np.ndarray, ...]:
    """A, B, C, D of the model with the input delay realised as d·nu register states."""
    m = model.discrete_matrices(theta)
    n, nu, ny, d = model.n_states, model.n_inputs, model.n_outputs, model.delay
    if d == 0:
        return m.A, m.B, m.C, m.D
    size = n + d * nu
    A = np.zeros((size, size))
    B = np.zeros((size, nu))
    A[:n, :n] = m.A
    A[:n, n + (d - 1) * nu:] = m.B  # x(k+1) = A0 x(k) + B0 u(k−d), the oldest register
    B[n:n + nu] = np.eye(nu)  # the newest register takes u(k)
    for k in range(1, d):
        A[n + k * nu:n + (k + 1) * nu, n + (k - 1) * nu:n + k * nu] = np.eye(nu)
    C = np.zeros((ny, size))
    C[:, :n] = m.C
    D = np.zeros((ny, nu))
    C[:, n + (d - 1) * nu:] += m.D  # y(k) = C0 x(k) + D0 u(k−d)
    return A, B, C, D


def model_to_statespace(model: ParametricStateSpace, theta: ThetaLike = None) -> control.StateSpace:
    """The sampled model at θ as a discrete python-control ``StateSpace`` (dt = Ts), delay included.

    Parameters
    ----------
    model : ParametricStateSpace
        Any model (continuous models are sampled as the model file says).
    theta : array_like or dict, optional
        Parameter values; the model's own by default.

    Returns
    -------
    control.StateSpace
        n + d·nu states: the model's, then the delay registers.

    Raises
    ------
    ImportError
        When python-control is not installed.
    """
    control = _control()
    A, B, C, D = _augmented(model, theta)
    return control.ss(A, B, C, D, model.Ts)


def model_to_dlti(model: ParametricStateSpace, theta: ThetaLike = None) -> signal.StateSpace:
    """The sampled model at θ as ``scipy.signal.dlti`` in state-space form (dt = Ts), delay included.

    Parameters
    ----------
    model : ParametricStateSpace
        Any model.
    theta : array_like or dict, optional
        Parameter values; the model's own by default.

    Returns
    -------
    scipy.signal.StateSpace
        A discrete system with n + d·nu states.
    """
    from scipy import signal

    A, B, C, D = _augmented(model, theta)
    return signal.dlti(A, B, C, D, dt=model.Ts)


def polynomials_to_tf(A: object, B: object, d: int = 0, Ts: float = 1.0) -> control.TransferFunction:
    """python-control ``TransferFunction`` of q⁻ᵈ B(q⁻¹)/A(q⁻¹) with sampling period Ts.

    Parameters
    ----------
    A, B : array_like
        Polynomials in q⁻¹, q⁰ term first.
    d : int
        Delay in samples.
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    control.TransferFunction

    Raises
    ------
    InputError
        When a polynomial or the delay is not valid.
    ImportError
        When python-control is not installed.
    """
    control = _control()
    num, den = z_coefficients(A, B, d)
    return control.TransferFunction(num, den, float(Ts))


def polynomials_to_dlti(A: object, B: object, d: int = 0, Ts: float = 1.0) -> signal.TransferFunction:
    """``scipy.signal.dlti`` of q⁻ᵈ B(q⁻¹)/A(q⁻¹) with sampling period Ts.

    Parameters
    ----------
    A, B : array_like
        Polynomials in q⁻¹, q⁰ term first.
    d : int
        Delay in samples.
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    scipy.signal.TransferFunction
        A discrete transfer function in z.

    Raises
    ------
    InputError
        When a polynomial or the delay is not valid.
    """
    from scipy import signal

    num, den = z_coefficients(A, B, d)
    return signal.dlti(num, den, dt=float(Ts))


def controller_to_tf(controller: RSController) -> control.TransferFunction:
    """An RS controller R/S as a discrete python-control ``TransferFunction`` (dt = Ts).

    Parameters
    ----------
    controller : RSController
        The controller S u = R e.

    Returns
    -------
    control.TransferFunction
        R(z⁻¹)/S(z⁻¹) in powers of z.

    Raises
    ------
    ImportError
        When python-control is not installed.
    """
    return controller.to_transfer_function()


def _dt(system) -> object:
    """The sampling period a python-control or scipy system declares (None, True, 0 or a float)."""
    from scipy import signal

    if isinstance(system, signal.dlti):
        return system.dt
    if isinstance(system, signal.lti):
        return 0
    return getattr(system, "dt", None)


def is_continuous(system: object) -> bool:
    """Whether a python-control or scipy system is continuous-time (dt = 0 or None, a ``scipy.signal.lti``).

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace, scipy.signal.lti or scipy.signal.dlti
        The system.

    Returns
    -------
    bool
        True for continuous time; False for a discrete system (dt > 0 or ``True``).
    """
    dt = _dt(system)
    return dt is None or (dt is not True and dt == 0)


def _state_space(system, what: str) -> tuple[np.ndarray, ...]:
    """A, B, C, D (2-D float arrays) and dt of a python-control or scipy system (any time base)."""
    from scipy import signal

    if isinstance(system, (signal.dlti, signal.lti)):
        ss = system.to_ss()
        A, B, C, D = ss.A, ss.B, ss.C, ss.D
    else:
        control = _control()
        if not isinstance(system, (control.TransferFunction, control.StateSpace)):
            raise InputError(f"{what}: expected a control.TransferFunction, control.StateSpace or scipy.signal "
                             f"lti/dlti, got {type(system).__name__}")
        ss = control.ss(system)
        A, B, C, D = ss.A, ss.B, ss.C, ss.D
    A, B, C, D = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (A, B, C, D))
    if not all(np.all(np.isfinite(x)) for x in (A, B, C, D)):
        raise InputError(f"{what}: the system has non-finite coefficients")
    return A, B, C, D, _dt(system)


def _positive_Ts(Ts: object, what: str) -> float:
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float, np.floating, np.integer)) or not np.isfinite(Ts) \
            or Ts <= 0:
        raise InputError(f"{what}: Ts must be a positive number of seconds, got {Ts!r}")
    return float(Ts)


def _discrete_period(system, Ts: float | None, what: str) -> float:
    """The sampling period of a discrete system: its dt, or ``Ts`` when it declares none (dt = True); a ``Ts`` that
    contradicts its dt is refused."""
    dt = _dt(system)
    if dt is True:
        if Ts is None:
            raise InputError(f"{what}: the system is discrete with an unspecified sampling period (dt = True): give Ts")
        return _positive_Ts(Ts, what)
    if Ts is not None and abs(float(dt) - float(Ts)) > 1e-12 * float(Ts):
        raise InputError(f"{what}: the system is discrete with dt = {dt!r}, not the Ts = {Ts!r} given")
    return float(dt)


def sample_zoh(system: object, Ts: float, *, what: str = "system") -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                              np.ndarray]:
    """The exact zero-order-hold sampling of a continuous-time system at Ts: A0 = e^{F·Ts}, B0 = ∫₀^Ts e^{F·s} ds G,
    C and D unchanged (the Van Loan exponential of :func:`greybox.sampling.zoh_numeric`).

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace or scipy.signal.lti
        A continuous-time system (MIMO allowed).
    Ts : float
        Sampling period in seconds.
    what : str
        The system's name in error messages.

    Returns
    -------
    A0, B0, C, D : numpy.ndarray
        The discrete state-space matrices (the realisation python-control's ``ss`` gives the system).

    Raises
    ------
    InputError
        When the system is discrete, has no states, or Ts is not positive.
    ComputationError
        When the exponential is not finite (‖F·Ts‖ too large).
    """
    from .sampling import zoh_numeric

    Ts = _positive_Ts(Ts, what)
    F, G, C, D, _ = _state_space(system, what)
    if not is_continuous(system):
        raise InputError(f"{what}: sample_zoh needs a continuous-time system, got dt = {_dt(system)!r}")
    if F.size == 0 or F.shape[0] == 0:
        return np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D
    A0, B0 = zoh_numeric(F, G, Ts)
    return A0, B0, C, D


def _siso_z(system, what: str, Ts: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """num, den (descending powers of z, trimmed) and dt of a SISO system from python-control or scipy; a
    continuous-time one is sampled at Ts by exact ZOH first."""
    from scipy import signal

    if is_continuous(system):
        if Ts is None:
            raise InputError(f"{what}: a discrete system with a sampling period is needed (got a continuous-time "
                             "system): give Ts to sample it by exact zero-order hold")
        A0, B0, C, D = sample_zoh(system, Ts, what=what)
        if B0.shape[1] != 1 or C.shape[0] != 1:
            raise InputError(f"{what}: expected a SISO system, got {C.shape[0]} outputs and {B0.shape[1]} inputs")
        if A0.size:
            nums, den = signal.ss2tf(A0, B0, C, D)
            num = np.asarray(nums, dtype=float).ravel()
        else:
            num, den = D.ravel(), np.ones(1)
        return _checked_tf(num, np.asarray(den, dtype=float), float(Ts), what)
    dt = _discrete_period(system, Ts, what)
    if isinstance(system, signal.dlti) or isinstance(system, signal.lti):
        tf = system.to_tf()
        num, den = np.atleast_1d(np.squeeze(tf.num)), np.atleast_1d(np.squeeze(tf.den))
        if np.ndim(tf.num) > 1 and np.shape(tf.num)[0] > 1:
            raise InputError(f"{what}: expected a SISO system, got {np.shape(tf.num)[0]} outputs")
    else:
        control = _control()
        if not isinstance(system, (control.TransferFunction, control.StateSpace)):
            raise InputError(f"{what}: expected a control.TransferFunction, control.StateSpace or scipy.signal.dlti, "
                             f"got {type(system).__name__}")
        if system.ninputs != 1 or system.noutputs != 1:
            raise InputError(f"{what}: expected a SISO system, got {system.noutputs} outputs and {system.ninputs} "
                             "inputs")
        nums, dens = control.tfdata(system)
        num, den = np.asarray(nums[0][0], dtype=float), np.asarray(dens[0][0], dtype=float)
    return _checked_tf(num, den, dt, what)


def _checked_tf(num, den, dt: float, what: str) -> tuple[np.ndarray, np.ndarray, float]:
    """num, den trimmed of leading zeros, finite and causal."""
    num, den = np.trim_zeros(np.asarray(num, float), "f"), np.trim_zeros(np.asarray(den, float), "f")
    if den.size == 0 or not np.all(np.isfinite(den)) or not np.all(np.isfinite(num)):
        raise InputError(f"{what}: the transfer function has no denominator or non-finite coefficients")
    if num.size == 0:
        num = np.zeros(1)
    if num.size > den.size:
        raise InputError(f"{what}: the system is not causal (numerator degree {num.size - 1} > denominator degree "
                         f"{den.size - 1})")
    return num, den, float(dt)


def plant_from_system(system: object, *, Ts: float | None = None,
                      what: str = "system") -> tuple[np.ndarray, np.ndarray, int, float]:
    """A SISO system as the plant q⁻ᵈ B/A of the design layer; a continuous-time one sampled at Ts by exact ZOH.

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace, scipy.signal.dlti or scipy.signal.lti
        A causal SISO system: discrete (dt > 0; Ts, when given, must agree) or continuous-time (Ts required; sampled
        exactly, as ``control.sample_system(system, Ts, "zoh")``).
    Ts : float, optional
        The sampling period for a continuous-time system (seconds).
    what : str
        The system's name in error messages.

    Returns
    -------
    A : numpy.ndarray
        Monic denominator in q⁻¹, [1, a1, …, an].
    B : numpy.ndarray
        Numerator in q⁻¹ with its q⁰ term: [0, b1, …] for a strictly proper plant, the pure delay taken out.
    d : int
        Delay in samples beyond the one sample of a strictly proper plant (relative degree − 1, or 0 when biproper).
    Ts : float
        Sampling period in seconds.

    Raises
    ------
    InputError
        When the system is continuous without Ts, discrete with another dt, not SISO, not causal, or not finite.
    ImportError
        When a python-control system is given and python-control is not installed.
    """
    num, den, Ts = _siso_z(system, what, Ts)
    if np.any(num):
        # ZOH sampling leaves round-off (1e-17) where the discrete numerator has exact zeros: drop them
        num = np.trim_zeros(np.where(np.abs(num) > 1e-14 * np.abs(num).max(), num, 0.0), "f")
    n, m = den.size - 1, num.size - 1
    A = den / den[0]
    relative = n - m
    d = max(relative - 1, 0)
    B = np.concatenate([np.zeros(relative - d), num / den[0]])
    if not np.any(B):
        raise InputError(f"{what}: the numerator is zero: the plant has no input")
    return A, B, d, Ts


def plant_table(system: object, *, Ts: float | None = None, name: str = "design plant") -> dict:
    """A SISO system as a design spec's ``[plant]`` table: Ts, delay, A = [1, a1, …] and B = [b1, b2, …].

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace, scipy.signal.dlti or scipy.signal.lti
        A strictly proper discrete SISO system, or a continuous-time one (sampled at Ts by exact ZOH).
    Ts : float, optional
        The sampling period for a continuous-time system.
    name : str
        The plant's name in the spec.

    Returns
    -------
    dict
        Ready for ``greybox.control_design.spec_from_dict({"plant": table, ...})`` or for writing as TOML.

    Raises
    ------
    InputError
        When the system is not strictly proper (the spec's B starts at b1) or not a valid SISO system.
    """
    A, B, d, Ts = plant_from_system(system, Ts=Ts)
    if B[0] != 0:
        raise InputError("the plant has a direct feedthrough (b0 ≠ 0); a design spec's B starts at b1")
    return {"name": name, "Ts": Ts, "delay": int(d), "A": A.tolist(), "B": B[1:].tolist()}


def model_document(system: object, *, Ts: float | None = None, name: str = "imported") -> dict:
    """A state-space system as a model-file document with numeric matrices and no parameters.

    Parameters
    ----------
    system : control.StateSpace, control.TransferFunction, scipy.signal.dlti or scipy.signal.lti
        A discrete system, or a continuous-time one with ``Ts`` (MIMO allowed for state-space input).
    Ts : float, optional
        For a continuous-time system: the sampling period. The document is then ``time = "continuous"`` with F, G,
        C, D and ``discretization = "zoh"``, so the model is sampled exactly at Ts.
    name : str
        The model's name.

    Returns
    -------
    dict
        ``{"model": {...}, "matrices": {...}}``; write it with :func:`greybox.modelfile.model_to_toml`, load it with
        :func:`greybox.modelfile.model_from_dict`.

    Raises
    ------
    InputError
        When the system is continuous without Ts, discrete with another dt, has no states, or is not a supported
        type.
    """
    A, B, C, D, dt = _state_space(system, "system")
    continuous = is_continuous(system)
    if continuous:
        if Ts is None:
            raise InputError("a continuous-time system needs Ts (seconds) to become a sampled model (exact ZOH)")
        dt = _positive_Ts(Ts, "system")
    else:
        dt = _discrete_period(system, Ts, "system")
    if A.size == 0:
        raise InputError("the system has no states; a model file needs at least one")
    meta = {"name": name, "time": "continuous" if continuous else "discrete", "Ts": float(dt), "delay": 0}
    if continuous:
        meta["discretization"] = "zoh"
        doc = {"model": meta, "matrices": {"F": A.tolist(), "G": B.tolist(), "C": C.tolist()}}
    else:
        doc = {"model": meta, "matrices": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()}}
    if np.any(D):
        doc["matrices"]["D"] = D.tolist()
    return doc


def model_from_system(system: object, *, Ts: float | None = None, name: str = "imported") -> ParametricStateSpace:
    """A python-control or scipy system as a :class:`~greybox.statespace.ParametricStateSpace` with no free θ; a
    continuous-time system stays a continuous model, sampled exactly (ZOH) at Ts.

    Parameters
    ----------
    system : control.StateSpace, control.TransferFunction, scipy.signal.dlti or scipy.signal.lti
        The system (MIMO allowed).
    Ts : float, optional
        The sampling period (required for a continuous-time system).
    name : str
        The model's name.

    Returns
    -------
    ParametricStateSpace
        ``model.discrete_matrices()`` are the system's (discrete) or its exact ZOH sampling at Ts (continuous).

    Raises
    ------
    InputError
        As :func:`model_document`.
    """
    from .modelfile import model_from_dict

    return model_from_dict(model_document(system, Ts=Ts, name=name), source=f"<{name}>")


def controller_from_system(system: object, *, name: str = "K", Ts: float | None = None) -> RSController:
    """A causal discrete SISO controller (e ↦ u) as an RS controller, S normalised to s0 = 1.

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace or scipy.signal.dlti
        The controller K(z).
    name : str
        The controller's name.
    Ts : float, optional
        The sampling period, for a continuous-time controller (sampled by exact ZOH) or one with dt = True.

    Returns
    -------
    RSController
        R and S in q⁻¹, q⁰ term first, with the system's dt as Ts.

    Raises
    ------
    InputError
        When the system is continuous, not SISO or not causal.
    """
    num, den, Ts = _siso_z(system, "controller", Ts)
    n, m = den.size - 1, num.size - 1
    S = den / den[0]
    R = np.concatenate([np.zeros(n - m), num / den[0]])
    return RSController(name, R, S, Ts, "from a python-control/scipy system")
