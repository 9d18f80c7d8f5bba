"""A nonlinear grey-box model (:mod:`greybox.nonlinear`) in its loop, sample by sample as the loop runs: open loop
(w = u), or closed by a known linear controller — an RS controller S u = T r − R y (SISO) or a discrete
state-space controller e ↦ u — with an optional saturation ±u_max and an optional one-sample computation delay.

The loop's step (s, w, θ) ↦ (s_next, y) is one CasADi Function (the plant's step, the controller's recursion, the
clip); :mod:`.shooting` fits θ through it. At sample k:

- with ``delay = 1`` the plant gets u(k) = the controller's output computed at k − 1; y(k) = g(x(k), u(k)); the
  controller computes u_c(k) from y(k) and r(k), clipped to ±u_max, applied at k + 1;
- with ``delay = 0`` the controller's u(k) is computed from y(k) and applied at once: y must not depend on u then (an
  algebraic loop; refused).

The saturation is the exact clip min(max(u_c, −u_max), u_max), not a smooth imitation: the loop is simulated as it
runs, and the cost stays continuous in θ (piecewise smooth; the derivative of a clipped sample is 0, exact almost
everywhere). A smooth saturation would bias θ wherever the record saturates. An RS controller's memory of past
inputs holds the applied (clipped) values, as one implemented with the saturation inside its loop does (no wind-up);
a state-space controller's state runs on e whatever the clip does (it winds up, as such a controller does).

Controller files are TOML ``[controller]`` with R, S (and T, u_max, delay, Ts; :func:`greybox.rs.load_controller`
with ``running=True``), or A, B, C, D (a state-space controller e ↦ u, with the same u_max and delay keys).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from greybox.errors import InputError
from greybox.inputs import read_document
from greybox.nonlinear import NonlinearModel
from greybox.polynomials import as_poly
from greybox.rs import load_controller
from greybox.validate import is_real

__all__ = ["KnownController", "read_known_controller", "loop_step"]


@dataclass(frozen=True)
class KnownController:
    """A known linear controller as it runs.

    Attributes
    ----------
    kind : {"rs", "ss"}
    R, S, T : numpy.ndarray or None
        RS polynomials in q⁻¹, q⁰ first (T None: T = R, or T = S with the excitation at the input).
    A, B, C, D : numpy.ndarray or None
        A state-space controller e ↦ u.
    u_max : numpy.ndarray or None
        The saturation per input (None: none).
    delay : int
        0 or 1 sample of computation delay.
    source : str
        The file.
    """

    kind: str
    R: np.ndarray | None = None
    S: np.ndarray | None = None
    T: np.ndarray | None = None
    A: np.ndarray | None = None
    B: np.ndarray | None = None
    C: np.ndarray | None = None
    D: np.ndarray | None = None
    u_max: np.ndarray | None = None
    delay: int = 0
    source: str = "<controller>"

    def describe(self) -> str:
        """One line: the kind, T, the saturation and the delay."""
        what = ("RS controller" + (" with its own T" if self.T is not None else "")) if self.kind == "rs" else \
            "state-space controller"
        sat = f", saturated at ±{', '.join(f'{v:g}' for v in self.u_max)}" if self.u_max is not None else ""
        return f"{what} {self.source}{sat}{', one-sample delay' if self.delay else ''}"


def _running_keys(doc: dict, path: str, m: int) -> tuple[np.ndarray | None, int]:
    u_max = doc.get("u_max")
    if u_max is not None:
        values = u_max if isinstance(u_max, list) else [u_max]
        if len(values) not in (1, m) or not all(is_real(v) and not isinstance(v, bool) and v > 0 for v in values):
            raise InputError(f"{path}: [controller] u_max must be a positive number (or {m}, one per input), "
                             f"got {u_max!r}")
        u_max = np.broadcast_to(np.asarray(values, float), (m,)).copy()
    delay = doc.get("delay", 0)
    if delay not in (0, 1) or isinstance(delay, bool):
        raise InputError(f"{path}: [controller] delay must be 0 or 1 (samples of computation delay), got {delay!r}")
    return u_max, int(delay)


def read_known_controller(path: str | Path, model: NonlinearModel) -> KnownController:
    """Read a controller file for a nonlinear model's loop (module docstring).

    Parameters
    ----------
    path : str or Path
        TOML ``[controller]`` R, S (T, u_max, delay, Ts), or A, B, C, D (u_max, delay).
    model : NonlinearModel
        The plant: its inputs, outputs and Ts.

    Returns
    -------
    KnownController

    Raises
    ------
    InputError
        Naming the file and key.
    """
    from .io import read_state_space_controller

    path = Path(path)
    m, p = len(model.inputs), int(model.g.shape[0])
    doc = read_document(path, what="controller file")
    table = doc.get("controller") if isinstance(doc, dict) else None
    if not isinstance(table, dict):
        raise InputError(f"{path}: missing [controller] table (R, S or A, B, C, D)")
    u_max, delay = _running_keys(table, str(path), m)
    if "D" in table:
        if "Ts" in table and is_real(table["Ts"]) and abs(float(table["Ts"]) - model.Ts) > 1e-9 * model.Ts:
            raise InputError(f"{path}: Ts = {table['Ts']:g} s, but the model samples at {model.Ts:g} s")
        A, B, C, D = read_state_space_controller(path, p, m)
        return KnownController("ss", A=A, B=B, C=C, D=D, u_max=u_max, delay=delay, source=str(path))
    if m != 1 or p != 1:
        raise InputError(f"{path}: an RS controller is SISO; give [controller] A, B, C, D for this {p}-output, "
                         f"{m}-input model")
    rs = load_controller(path, Ts=model.Ts, running=True)
    return KnownController("rs", R=rs.R, S=rs.S, T=rs.T, u_max=u_max, delay=delay, source=str(path))


def _shift(history, newest):
    """[newest; history without its oldest] (an SX slice that leaves nothing is 1 × 0, which vertcat counts as a row)."""
    if history.numel() == 0:
        return ca.SX(0, 1)
    return newest if history.numel() == 1 else ca.vertcat(newest, history[: history.numel() - 1])


def _clip(u, u_max):
    return u if u_max is None else ca.fmin(ca.fmax(u, -ca.DM(u_max)), ca.DM(u_max))


def loop_step(model: NonlinearModel, controller: KnownController | None, excitation: str) -> tuple[ca.Function, int]:
    """The loop's step (s, w, θ_free) ↦ (s_next, y), the fixed parameters at their values.

    Parameters
    ----------
    model : NonlinearModel
    controller : KnownController or None
        None for open loop (w = u).
    excitation : {"reference", "input"}
        Where w enters in closed loop: at the reference (S u = T r − R y, T = R by default; e = r − y) or added to
        the controller's output (T = S).

    Returns
    -------
    step : casadi.Function
        SX, (s, w, θ_free) ↦ (s_next, y); s = [plant x; controller memory; the pending input].
    size : int
        The loop state's size (the plant's states first).

    Raises
    ------
    InputError
        When the controller does not fit the model or the loop is algebraic.
    """
    n, m, p = len(model.states), len(model.inputs), int(model.g.shape[0])
    params = model.parameters
    theta = ca.SX.sym("theta", len(params.free_index))
    full = ca.SX(ca.DM(params.values()))
    for k, i in enumerate(params.free_index):
        full[int(i)] = theta[k]
    plant = model.step
    output = ca.Function("g", [model.x, model.u, model.theta], [model.g])
    if controller is None:
        x, w = ca.SX.sym("x", n), ca.SX.sym("w", m)
        x_next, y = plant(x, w, full)
        return ca.Function("open_loop", [x, w, theta], [x_next, y], ["s", "w", "theta"], ["s_next", "y"]), n
    if controller.delay == 0 and ca.depends_on(model.g, model.u):
        raise InputError(f"{model.source}: y depends on the input and {controller.source} has no delay: an algebraic "
                         "loop; give the controller delay = 1")
    if controller.kind == "rs":
        R, S = as_poly(controller.R, name="R"), as_poly(controller.S, name="S")
        if controller.T is not None and excitation == "input":
            raise InputError(f"{controller.source}: T sets how the reference enters; the excitation at the input "
                             "(--excitation input) is S u = S r − R y, without T")
        T = as_poly(controller.T, name="T") if controller.T is not None else (R if excitation == "reference" else S)
        sizes = (R.size - 1, S.size - 1, T.size - 1)
        w_rows = 1
    else:
        Ac, Bc, Cc, Dc = (np.atleast_2d(v) for v in (controller.A, controller.B, controller.C, controller.D))
        sizes = (Ac.shape[0] if Ac.size else 0,)
        w_rows = p if excitation == "reference" else m
    pending = m if controller.delay else 0
    size = n + sum(sizes) + pending
    s, w = ca.SX.sym("s", size), ca.SX.sym("w", w_rows)
    x = s[:n]
    memory = s[n : size - pending] if sum(sizes) else ca.SX(0, 1)
    if controller.delay:
        u_in = s[size - pending :]
        x_next, y = plant(x, u_in, full)
    else:
        y = output(x, ca.SX.zeros(m), full)
    if controller.kind == "rs":
        nR, nS, _ = sizes
        yh, uh, rh = memory[:nR], memory[nR : nR + nS], memory[nR + nS :]
        u_c = (T[0] * w[0] + sum(T[i] * rh[i - 1] for i in range(1, T.size)) - R[0] * y[0]
               - sum(R[i] * yh[i - 1] for i in range(1, R.size)) - sum(S[i] * uh[i - 1] for i in range(1, S.size))) / S[0]
        u = _clip(u_c, controller.u_max)
        memory_next = ca.vertcat(_shift(yh, y[0]), _shift(uh, u), _shift(rh, w[0]))
    else:
        e = (w - y) if excitation == "reference" else -y
        xc = memory
        u_c = (ca.mtimes(ca.DM(Cc), xc) if xc.numel() else ca.SX.zeros(m)) + ca.mtimes(ca.DM(Dc), e)
        u = _clip(u_c + (w if excitation == "input" else 0), controller.u_max)
        memory_next = ca.mtimes(ca.DM(Ac), xc) + ca.mtimes(ca.DM(Bc), e) if xc.numel() else ca.SX(0, 1)
    if controller.delay:
        s_next = ca.vertcat(x_next, memory_next, u)
    else:
        x_next, _ = plant(x, u, full)
        s_next = ca.vertcat(x_next, memory_next)
    return ca.Function("closed_loop", [s, w, theta], [s_next, y], ["s", "w", "theta"], ["s_next", "y"]), size
