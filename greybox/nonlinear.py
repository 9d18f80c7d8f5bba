"""Nonlinear grey-box models x' = f(x, u, θ), y = g(x, u, θ) (or x(k+1) = f(x(k), u(k), θ)) from TOML files.

Format::

    [model]
    name = "friction axis"
    time = "continuous"          # or "discrete"
    Ts = 0.001                   # seconds: the sampling period (the input is held over each sample)
    integrator = "rk4"           # continuous only: "rk4" (fixed step, `substeps` per sample) or "cvodes"
    substeps = 4                 # rk4 steps per sample
    [parameters]                 # as in linear model files: name = value or {value, min, max, fixed, unit, ...}
    M = { value = 95.0, min = 1.0, max = 1000.0, unit = "kg" }
    [inputs]
    names = ["u"]
    [states]
    names = ["q", "v"]
    x0 = [0.0, 0.0]              # numbers (optional, zeros by default)
    [dynamics]
    dx = ["v", "(35.15*u - Fv*v - Fc*tanh(v/1e-3))/M"]     # continuous; discrete models give x_next
    y = ["q"]

Expressions use the safe language of :mod:`greybox.expressions` over the parameters, states and inputs. The
dynamics must be differentiable (the fits and the linearisation take derivatives): ``abs`` is refused there, with
its smooth replacement named — ``sqrt(x**2 + eps**2)`` for |x|, ``tanh(x/eps)`` for sign(x) (eps small against the
signal's scale, e.g. a speed of 1e-3 m/s for Coulomb friction). Every problem is an
:class:`~greybox.errors.InputError` naming the file and the key; expressions are parsed, never evaluated by Python.

Integration over one sample, input held (zero-order hold): ``rk4`` is the classical fourth-order Runge–Kutta method
with ``substeps`` steps (error O((Ts/substeps)⁴), tested); ``cvodes`` is SUNDIALS' variable-step BDF through CasADi
(relative and absolute tolerance 1e-12), the reference when the dynamics are stiff.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .errors import ComputationError, InputError
from .expressions import parse_expression
from .inputs import read_toml
from .limits import MAX_DIMENSION, MAX_RECORD, MAX_SUBSTEPS, check_cap
from .modelfile import _parameters
from .parameters import ParameterSet
from .results import Result
from .validate import check_keys, is_real

__all__ = ["NonlinearModel", "load_nonlinear", "nonlinear_from_dict", "is_nonlinear_file", "INTEGRATORS"]

INTEGRATORS = ("rk4", "cvodes")
_TOP_KEYS = {"model", "parameters", "inputs", "states", "dynamics"}
_MODEL_KEYS = {"name", "description", "time", "Ts", "integrator", "substeps"}
_SMOOTH = {"abs": "sqrt(x**2 + eps**2) for |x|, or tanh(x/eps) for sign(x)"}


def is_nonlinear_file(doc: Mapping) -> bool:
    """Whether a parsed model file describes a nonlinear model (it has a ``[dynamics]`` table)."""
    return isinstance(doc, Mapping) and "dynamics" in doc


def _names(table: object, key: str, source: str) -> list[str]:
    where = f"{source}: [{key}] names"
    if not isinstance(table, Mapping) or "names" not in table:
        raise InputError(f"{where}: missing (a list of names, e.g. names = [\"u\"])")
    names = table["names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) and n.isidentifier() for n in names):
        raise InputError(f"{where}: must be a non-empty list of identifiers, got {names!r}")
    if len(set(names)) != len(names):
        raise InputError(f"{where}: repeated name in {names!r}")
    check_cap(len(names), MAX_DIMENSION, where)
    return names


def _smooth(text: object, symbols: Mapping[str, ca.SX], where: str) -> ca.SX:
    """An expression of the dynamics: parsed by the safe language, non-differentiable functions refused."""
    if isinstance(text, bool):
        raise InputError(f"{where}: expected a number or an expression string, got {text!r}")
    if isinstance(text, (int, float)):
        if not math.isfinite(text):
            raise InputError(f"{where}: value {text!r} is not finite")
        return ca.SX(float(text))
    expr = parse_expression(text, symbols, where=where, names="parameters, states and inputs")
    for node in ast.walk(ast.parse(text.strip(), mode="eval")):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _SMOOTH:
            raise InputError(f"{where}: {node.func.id}() is not differentiable at 0, and the fits need derivatives; "
                             f"use {_SMOOTH[node.func.id]} with a small eps")
    return expr


def _vector(rows: object, key: str, size: int | None, symbols, source: str) -> ca.SX:
    where = f"{source}: [dynamics] {key}"
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{where}: expected a non-empty list of expressions")
    if size is not None and len(rows) != size:
        raise InputError(f"{where} has {len(rows)} entries, expected {size} (one per state)")
    check_cap(len(rows), MAX_DIMENSION, where)
    return ca.vertcat(*(_smooth(e, symbols, f"{where}[{i}]") for i, e in enumerate(rows)))


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


@dataclass(frozen=True, repr=False)
class NonlinearModel(Result):
    """A nonlinear grey-box model: its symbolic dynamics, output, parameters and sampling.

    Attributes
    ----------
    name : str
    parameters : ParameterSet
        θ with values, bounds and the free set.
    states, inputs : list of str
        Names, in order.
    x, u, theta : casadi.SX
        The symbols (column vectors).
    f : casadi.SX
        dx/dt (continuous) or x(k+1) (discrete).
    g : casadi.SX
        The outputs y.
    time : {"continuous", "discrete"}
    Ts : float
        Sampling period in seconds.
    integrator : {"rk4", "cvodes"}
        Continuous models only.
    substeps : int
        rk4 steps per sample.
    x0 : numpy.ndarray
        The initial state.
    source : str
        The file.
    """
    name: str
    parameters: ParameterSet
    states: list
    inputs: list
    x: ca.SX
    u: ca.SX
    theta: ca.SX
    f: ca.SX
    g: ca.SX
    time: str
    Ts: float
    integrator: str
    substeps: int
    x0: np.ndarray
    source: str = "<model>"

    @property
    def n_states(self) -> int:
        """The number of states."""
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        """The number of inputs."""
        return len(self.inputs)

    @property
    def n_outputs(self) -> int:
        """The number of outputs."""
        return int(self.g.shape[0])

    def summary(self) -> str:
        """States, inputs, outputs, parameters and the integration.

        Returns
        -------
        str
        """
        how = (f"{self.integrator}" + (f", {self.substeps} substeps" if self.integrator == "rk4" else "")
               if self.time == "continuous" else "discrete")
        return (f"nonlinear model {self.name!r}: {_count(len(self.states), 'state')} ({', '.join(self.states)}), "
                f"{_count(len(self.inputs), 'input')} ({', '.join(self.inputs)}), {_count(self.g.shape[0], 'output')}, "
                f"{len(self.parameters)} parameters, Ts = {self.Ts:g} s, {how}")

    def to_dict(self) -> dict:
        """name, states, inputs, outputs, parameters (values), time, Ts, integrator, substeps, x0.

        Returns
        -------
        dict
        """
        return {"name": self.name, "states": list(self.states), "inputs": list(self.inputs),
                "outputs": int(self.g.shape[0]), "parameters": {p.name: p.value for p in self.parameters},
                "time": self.time, "Ts": self.Ts, "integrator": self.integrator, "substeps": self.substeps,
                "x0": self.x0.tolist()}

    def _theta(self, theta) -> np.ndarray:
        values = self.parameters.values() if theta is None else np.asarray(theta, float).ravel()
        if values.size != self.theta.shape[0]:
            raise InputError(f"{self.source}: θ has {values.size} values, the model {self.theta.shape[0]} parameters")
        return values

    @cached_property
    def step(self) -> ca.Function:
        """(x, u, θ) ↦ (x(k+1), y(k)): one sample, the input held (module docstring)."""
        y = ca.Function("y", [self.x, self.u, self.theta], [self.g])
        if self.time == "discrete":
            x_next = ca.Function("f", [self.x, self.u, self.theta], [self.f])(self.x, self.u, self.theta)
        elif self.integrator == "rk4":
            f = ca.Function("f", [self.x, self.u, self.theta], [self.f])
            h, xk = self.Ts / self.substeps, self.x
            for _ in range(self.substeps):
                k1 = f(xk, self.u, self.theta)
                k2 = f(xk + h / 2 * k1, self.u, self.theta)
                k3 = f(xk + h / 2 * k2, self.u, self.theta)
                k4 = f(xk + h * k3, self.u, self.theta)
                xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x_next = xk
        else:
            p = ca.vertcat(self.u, self.theta)
            F = ca.integrator("F", "cvodes", {"x": self.x, "p": p, "ode": self.f}, 0.0, self.Ts,
                              {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 100000})
            x_next = F(x0=self.x, p=p)["xf"]
        return ca.Function("step", [self.x, self.u, self.theta], [x_next, y(self.x, self.u, self.theta)],
                           ["x", "u", "theta"], ["x_next", "y"])

    def simulate(self, u: ArrayLike, theta: ArrayLike | None = None, x0: ArrayLike | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Simulate over a record of inputs.

        Parameters
        ----------
        u : array_like
            (N, inputs) or (N,) for one input: u(0) … u(N−1), each held over its sample.
        theta : array_like, optional
            θ (the model's values by default).
        x0 : array_like, optional
            The initial state (the model's ``x0`` by default).

        Returns
        -------
        y : numpy.ndarray
            (N, outputs): y(k) = g(x(k), u(k), θ).
        x : numpy.ndarray
            (N + 1, states): x(0) … x(N).

        Raises
        ------
        InputError
            On wrong shapes or non-finite inputs.
        ComputationError
            When the state leaves the finite numbers (the model blows up).
        """
        U = np.asarray(u, float)
        U = U.reshape(-1, 1) if U.ndim == 1 else U
        if U.ndim != 2 or U.shape[1] != len(self.inputs) or U.shape[0] == 0:
            raise InputError(f"{self.source}: u must be (samples, {len(self.inputs)}), got {np.shape(u)}")
        check_cap(U.shape[0], MAX_RECORD, f"{self.source}: simulated samples")
        if not np.all(np.isfinite(U)):
            raise InputError(f"{self.source}: u has NaN or infinite values")
        th = self._theta(theta)
        start = self.x0 if x0 is None else np.asarray(x0, float).ravel()
        if start.size != len(self.states) or not np.all(np.isfinite(start)):
            raise InputError(f"{self.source}: x0 must be {len(self.states)} finite numbers, got {start.tolist()}")
        runner = self.step.mapaccum("run", U.shape[0], [0], [0])
        X, Y = runner(start, U.T, th)
        X, Y = np.array(X, float).T, np.array(Y, float).T
        states = np.vstack([start, X])
        bad = np.flatnonzero(~np.all(np.isfinite(states), axis=1))
        if bad.size:
            raise ComputationError(f"{self.source}: the state is not finite from sample {int(bad[0])} on (the model "
                                   "blows up with these parameters or inputs)")
        return Y, states

    def linearize(self, x_op: ArrayLike, u_op: ArrayLike, theta: ArrayLike | None = None) -> dict:
        """The linear model at an operating point, as a linear model file's document.

        Continuous models give F = ∂f/∂x, G = ∂f/∂u (the same time and Ts, zoh); discrete ones A, B; both C = ∂g/∂x,
        D = ∂g/∂u, exact by CasADi's derivatives. The point need not be an equilibrium (then the linear model
        describes deviations around a moving point and f(x_op, u_op) is reported in the description).

        Parameters
        ----------
        x_op, u_op : array_like
            The operating point.
        theta : array_like, optional
            θ (the model's values by default).

        Returns
        -------
        dict
            ``[model]`` and ``[matrices]`` tables: :func:`greybox.modelfile.model_from_dict` reads it,
            :func:`greybox.modelfile.model_to_toml` writes it.
        """
        xo, uo = np.asarray(x_op, float).ravel(), np.asarray(u_op, float).ravel()
        if xo.size != len(self.states) or uo.size != len(self.inputs):
            raise InputError(f"{self.source}: the operating point needs {len(self.states)} states and "
                             f"{len(self.inputs)} inputs, got {xo.size} and {uo.size}")
        th = self._theta(theta)
        jac = ca.Function("linearisation", [self.x, self.u, self.theta],
                          [ca.jacobian(self.f, self.x), ca.jacobian(self.f, self.u), ca.jacobian(self.g, self.x),
                           ca.jacobian(self.g, self.u), self.f])
        F, G, C, D, f0 = (np.array(v, float) for v in jac(xo, uo, th))
        if not all(np.all(np.isfinite(m)) for m in (F, G, C, D)):
            raise ComputationError(f"{self.source}: the linearisation is not finite at that operating point")
        keys = ("F", "G") if self.time == "continuous" else ("A", "B")
        drift = float(np.max(np.abs(f0 if self.time == "continuous" else f0.ravel() - xo))) if f0.size else 0.0
        model = {"name": f"{self.name} linearised", "time": self.time, "Ts": self.Ts,
                 "description": f"linearised at x = {xo.tolist()}, u = {uo.tolist()} "
                                f"({'an equilibrium' if drift < 1e-12 else f'not an equilibrium: |drift| {drift:.3g}'})"}
        if self.time == "continuous":
            model["discretization"] = "zoh"
        return {"model": model, "matrices": {keys[0]: F.tolist(), keys[1]: G.tolist(), "C": C.tolist(),
                                             "D": D.tolist()}}


def nonlinear_from_dict(doc: Mapping, *, source: str = "<model>") -> NonlinearModel:
    """Build a nonlinear model from a parsed TOML document (module docstring).

    Parameters
    ----------
    doc : Mapping
        ``[model]``, ``[parameters]``, ``[inputs]``, ``[states]``, ``[dynamics]``.
    source : str
        The file, for messages.

    Returns
    -------
    NonlinearModel

    Raises
    ------
    InputError
        Naming the table, key and entry that is wrong.
    """
    check_keys(doc, _TOP_KEYS, f"{source}: top level")
    for section in ("model", "inputs", "states", "dynamics"):
        if section not in doc:
            raise InputError(f"{source}: missing [{section}] section")
        if not isinstance(doc[section], Mapping):
            raise InputError(f"{source}: '{section}' must be a table")
    meta = doc["model"]
    check_keys(meta, _MODEL_KEYS, f"{source}: [model]")
    time = meta.get("time", "continuous")
    if time not in ("continuous", "discrete"):
        raise InputError(f"{source}: [model] time must be \"continuous\" or \"discrete\", got {time!r}")
    if "Ts" not in meta:
        raise InputError(f"{source}: [model] Ts is required (the sampling period, seconds)")
    Ts = meta["Ts"]
    if not is_real(Ts) or not Ts > 0:
        raise InputError(f"{source}: [model] Ts must be a positive number of seconds, got {Ts!r}")
    integrator = meta.get("integrator", "rk4")
    if integrator not in INTEGRATORS:
        raise InputError(f"{source}: [model] integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if time == "discrete" and ("integrator" in meta or "substeps" in meta):
        raise InputError(f"{source}: [model] integrator and substeps apply to continuous models only")
    substeps = meta.get("substeps", 1)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= MAX_SUBSTEPS:
        raise InputError(f"{source}: [model] substeps must be a whole number in 1..{MAX_SUBSTEPS}, got {substeps!r}")
    name = meta.get("name", Path(source).stem)
    params = _parameters(doc.get("parameters", {}), source)
    inputs, states = _names(doc["inputs"], "inputs", source), _names(doc["states"], "states", source)
    check_keys(doc["inputs"], {"names"}, f"{source}: [inputs]")
    check_keys(doc["states"], {"names", "x0"}, f"{source}: [states]")
    taken = {}
    for kind, names in (("parameter", [p.name for p in params]), ("input", inputs), ("state", states)):
        for n in names:
            if n in taken:
                raise InputError(f"{source}: {n!r} is both a {taken[n]} and a{'n' if kind == 'input' else ''} {kind}")
            taken[n] = kind
    sym = {p.name: ca.SX.sym(p.name) for p in params}
    xs, us = {n: ca.SX.sym(n) for n in states}, {n: ca.SX.sym(n) for n in inputs}
    symbols = {**sym, **xs, **us}
    dyn = doc["dynamics"]
    key = "dx" if time == "continuous" else "x_next"
    wrong = "x_next" if time == "continuous" else "dx"
    if wrong in dyn:
        raise InputError(f"{source}: [dynamics] {wrong} is for {'discrete' if wrong == 'x_next' else 'continuous'}"
                         f" models; this one is {time} (use {key})")
    check_keys(dyn, {key, "y"}, f"{source}: [dynamics]")
    for k in (key, "y"):
        if k not in dyn:
            raise InputError(f"{source}: [dynamics] missing {k}")
    f = _vector(dyn[key], key, len(states), symbols, source)
    g = _vector(dyn["y"], "y", None, symbols, source)
    x0 = doc["states"].get("x0", [0.0] * len(states))
    if (not isinstance(x0, list) or len(x0) != len(states)
            or not all(is_real(v) and not isinstance(v, bool) and math.isfinite(v) for v in x0)):
        raise InputError(f"{source}: [states] x0 must be {len(states)} finite numbers, got {x0!r}")
    x, u = ca.vertcat(*xs.values()), ca.vertcat(*us.values())
    theta = ca.vertcat(*sym.values()) if sym else ca.SX(0, 1)
    model = NonlinearModel(str(name), params, states, inputs, x, u, theta, f, g, time, float(Ts), integrator,
                           substeps, np.asarray(x0, float), source)
    # non-finite at the start: f and g at x0, u = 0, the nominal θ
    values = ca.Function("start", [x, u, theta], [f, g])(model.x0, np.zeros(len(inputs)), params.values())
    for label, v in zip((key, "y"), values):
        arr = np.array(v, float).ravel()
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise InputError(f"{source}: [dynamics] {label}[{int(bad[0])}] is not finite at x0, u = 0 and the nominal "
                             "parameter values")
    return model


def load_nonlinear(path: str | Path) -> NonlinearModel:
    """Read a nonlinear model file (module docstring).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    NonlinearModel

    Raises
    ------
    InputError
        On an unreadable file or any problem in it, naming the key.
    """
    return nonlinear_from_dict(read_toml(path, what="model file"), source=str(path))
