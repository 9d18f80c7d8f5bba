"""TOML model files → :class:`~greybox.statespace.ParametricStateSpace`.

Format::

    [model]
    name = "seed-2.5"
    time = "discrete"            # "discrete" or "continuous"
    Ts = 1.0                     # seconds; required when time = "continuous" (then every oscillatory mode of F
                                 # must lie below the Nyquist frequency 1/(2 Ts), else the file is refused)
    discretization = "zoh"       # "zoh" (exact, 2.4) or "euler" (first order, 2.5); continuous models only
    delay = 0                    # d, whole samples
    [parameters]                 # name = value, or a table {value, min, max, fixed, unit, description}
    theta1 = 0.6
    theta2 = { value = 2.1, min = -5, max = 5 }
    [matrices]                   # rows of numbers or expression strings
    A = [["-theta1 + theta2", "-theta3 + theta4"], [1, 0]]   # discrete: A, B, C, optional D
    # continuous: F, G, C, optional D

Every problem is an :class:`~greybox.errors.InputError` that names the file and the key. Expressions are parsed by
:mod:`greybox.expressions`, never evaluated by Python.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import casadi as ca
import numpy as np

from .errors import InputError
from .expressions import parse_expression
from .inputs import read_toml
from .limits import MAX_DELAY, MAX_DIMENSION, MAX_PARAMETERS, check_cap, check_model_work
from .parameters import Parameter, ParameterSet
from .statespace import ParametricStateSpace
from .validate import check_keys, is_real, shorten

__all__ = ["load_model", "model_from_dict", "model_to_toml"]

_TOP_KEYS = {"model", "parameters", "matrices"}
_MODEL_KEYS = {"name", "description", "time", "Ts", "discretization", "delay"}
_PARAM_KEYS = {"value", "min", "max", "fixed", "unit", "description", "prior"}
_MATRIX_KEYS = {"discrete": ("A", "B", "C", "D"), "continuous": ("F", "G", "C", "D")}


def load_model(path: str | Path) -> ParametricStateSpace:
    """Read and validate a TOML model file.

    Parameters
    ----------
    path : str or Path
        A TOML model file (see the README's "Model files").

    Returns
    -------
    ParametricStateSpace

    Raises
    ------
    InputError
        Naming the file, the section, the key or the matrix entry and token that is wrong.
    """
    doc = read_toml(path, what="TOML model file")
    return model_from_dict(doc, source=str(Path(path)))


def model_from_dict(doc: Mapping, *, source: str = "<model>") -> ParametricStateSpace:
    """Build a model from the parsed TOML document ``doc``; ``source`` names it in messages.

    Parameters
    ----------
    doc : Mapping
        The parsed TOML: ``model``, ``parameters`` and ``matrices`` tables.
    source : str
        The file name (or another label) that error messages start with.

    Returns
    -------
    ParametricStateSpace

    Raises
    ------
    InputError
        Naming the section, key, matrix entry and token that is wrong: unknown keys, wrong shapes, expressions outside
        the whitelist, non-finite nominal matrices.
    """
    check_keys(doc, _TOP_KEYS, f"{source}: top level")
    for section in ("model", "matrices"):
        if section not in doc:
            raise InputError(f"{source}: missing [{section}] section")
        if not isinstance(doc[section], Mapping):
            raise InputError(f"{source}: '{section}' must be a table")
    meta = doc["model"]
    check_keys(meta, _MODEL_KEYS, f"{source}: [model]")

    time = meta.get("time", "discrete")
    if not isinstance(time, str) or time not in _MATRIX_KEYS:
        raise InputError(f"{source}: [model] time must be \"discrete\" or \"continuous\", got {time!r}")
    if time == "continuous" and "Ts" not in meta:
        raise InputError(f"{source}: [model] Ts is required when time = \"continuous\"")
    Ts = meta.get("Ts", 1.0)
    if not is_real(Ts) or Ts <= 0:
        raise InputError(f"{source}: [model] Ts must be a positive number of seconds, got {Ts!r}")
    discretization = meta.get("discretization", "zoh")
    if discretization not in ("zoh", "euler"):
        raise InputError(f"{source}: [model] discretization must be \"zoh\" or \"euler\", got {discretization!r}")
    if time == "discrete" and "discretization" in meta:
        raise InputError(f"{source}: [model] discretization applies to continuous models only")
    delay = meta.get("delay", 0)
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise InputError(f"{source}: [model] delay must be a non-negative whole number of samples, got "
                         f"{shorten(delay)}")
    check_cap(delay, MAX_DELAY, f"{source}: [model] delay", cost="delay registers in every compiled step")
    name = meta.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise InputError(f"{source}: [model] name must be a string, got {name!r}")

    params = _parameters(doc.get("parameters", {}), source)
    symbols = {p.name: ca.SX.sym(p.name) for p in params}
    mats = doc["matrices"]
    keys = _MATRIX_KEYS[time]
    other = _MATRIX_KEYS["continuous" if time == "discrete" else "discrete"]
    for key in mats:
        if key not in keys:
            hint = f" (that is a {'continuous' if time == 'discrete' else 'discrete'}-time key)" if key in other else ""
            raise InputError(f"{source}: [matrices] unknown key {key!r}{hint}; expected {', '.join(keys)}")
    for key in keys[:3]:
        if key not in mats:
            raise InputError(f"{source}: [matrices] missing matrix {key}")
    sx = {key: _matrix(mats[key], key, symbols, source) for key in keys if key in mats}

    n = sx[keys[0]].shape[0]
    nu, ny = sx[keys[1]].shape[1], sx["C"].shape[0]
    expected = {keys[0]: (n, n), keys[1]: (n, nu), "C": (ny, n), "D": (ny, nu)}
    for key, matrix in sx.items():
        if matrix.shape != expected[key]:
            raise InputError(
                f"{source}: [matrices] {key} is {matrix.shape[0]}×{matrix.shape[1]}, expected "
                f"{expected[key][0]}×{expected[key][1]} (n = {n} states from {keys[0]}, {nu} inputs from {keys[1]}, "
                f"{ny} outputs from C)"
            )
    check_model_work(f"{source}: [matrices]", n, nu, ny, len(params), feedthrough="D" in sx)
    _check_nominal_finite(sx, symbols, params, source)
    if time == "continuous":
        _check_modes_below_nyquist(sx["F"], symbols, params, float(Ts), source)
    vector = ca.vertcat(*symbols.values()) if symbols else ca.SX(0, 1)
    return ParametricStateSpace(
        parameters=params,
        symbols=vector,
        matrices=sx,
        time=time,
        Ts=float(Ts),
        discretization=discretization,
        delay=delay,
        name=name,
        source=source,
    )


def _prior(spec: object, value: object, where: str) -> tuple[float, float]:
    """``prior = { sigma = S }`` or ``{ mean = M, sigma = S }`` (the mean defaults to the parameter's value)."""
    if not isinstance(spec, Mapping):
        raise InputError(f"{where} must be a table {{ mean = M, sigma = S }} (mean defaults to the value)")
    check_keys(spec, {"mean", "sigma"}, where)
    if "sigma" not in spec:
        raise InputError(f"{where}: missing 'sigma'")
    mean = spec.get("mean", value)
    for key, v in (("mean", mean), ("sigma", spec["sigma"])):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{where}: {key} must be a number, got {v!r}")
    if not (math.isfinite(mean) and math.isfinite(spec["sigma"]) and spec["sigma"] > 0):
        raise InputError(f"{where}: mean must be finite and sigma > 0, got mean {mean!r}, sigma {spec['sigma']!r}")
    return float(mean), float(spec["sigma"])


def _parameters(table: Mapping, source: str) -> ParameterSet:
    if not isinstance(table, Mapping):
        raise InputError(f"{source}: 'parameters' must be a table")
    check_cap(len(table), MAX_PARAMETERS, f"{source}: [parameters] count")
    params = []
    for name, spec in table.items():
        where = f"{source}: [parameters] {name}"
        if isinstance(spec, Mapping):
            check_keys(spec, _PARAM_KEYS, f"{source}: [parameters] {name}")
            if "value" not in spec:
                raise InputError(f"{where}: missing 'value'")
            kwargs = dict(spec)
        else:
            kwargs = {"value": spec}
        for key in ("value", "min", "max"):
            if key in kwargs and (isinstance(kwargs[key], bool) or not isinstance(kwargs[key], (int, float))):
                raise InputError(f"{where}: {key} must be a number, got {kwargs[key]!r}")
        for key in ("unit", "description"):
            if key in kwargs and not isinstance(kwargs[key], str):
                raise InputError(f"{where}: {key} must be a string")
        if "fixed" in kwargs and not isinstance(kwargs["fixed"], bool):
            raise InputError(f"{where}: fixed must be true or false, got {kwargs['fixed']!r}")
        if "prior" in kwargs:
            kwargs["prior"] = _prior(kwargs["prior"], kwargs["value"], f"{where}: prior")
        try:
            params.append(Parameter(name, **kwargs))
        except InputError as exc:
            raise InputError(f"{source}: [parameters] {exc}") from None
    return ParameterSet(params)


def _matrix(rows: object, key: str, symbols: Mapping[str, ca.SX], source: str) -> ca.SX:
    where = f"{source}: [matrices] {key}"
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{where}: expected a non-empty list of rows, e.g. [[1, 0], [0, 1]]")
    if not all(isinstance(r, list) for r in rows):
        raise InputError(f"{where}: expected a list of rows (lists), e.g. [[1], [0]] for a column")
    width = len(rows[0])
    if width == 0:
        raise InputError(f"{where}: rows must not be empty")
    check_cap(len(rows), MAX_DIMENSION, f"{where} rows", cost="Γ(θ) is O(n⁴) symbolic work")
    check_cap(width, MAX_DIMENSION, f"{where} columns", cost="Γ(θ) is O(n⁴) symbolic work")
    out = ca.SX.zeros(len(rows), width)
    for i, row in enumerate(rows):
        if len(row) != width:
            raise InputError(f"{where}: row {i} has {len(row)} entries, row 0 has {width}")
        for j, entry in enumerate(row):
            at = f"{where}[{i}][{j}]"
            if isinstance(entry, bool):
                raise InputError(f"{at}: expected a number or an expression string, got {entry!r}")
            if isinstance(entry, (int, float)):
                if not math.isfinite(entry):
                    raise InputError(f"{at}: value {entry!r} is not finite")
                out[i, j] = float(entry)
            elif isinstance(entry, str):
                out[i, j] = parse_expression(entry, symbols, where=at)
            else:
                raise InputError(f"{at}: expected a number or an expression string, got {type(entry).__name__}")
    return out


def _check_nominal_finite(sx: Mapping[str, ca.SX], symbols: Mapping[str, ca.SX], params: ParameterSet, source: str):
    vector = ca.vertcat(*symbols.values()) if symbols else ca.SX(0, 1)
    values = params.values()
    for key, matrix in sx.items():
        numeric = np.array(ca.Function("m", [vector], [matrix])(values), dtype=float).reshape(matrix.shape)
        bad = np.argwhere(~np.isfinite(numeric))
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise InputError(
                f"{source}: [matrices] {key}[{i}][{j}] is not finite ({numeric[i, j]}) at the nominal parameter values"
            )


def _check_modes_below_nyquist(F: ca.SX, symbols: Mapping[str, ca.SX], params: ParameterSet, Ts: float,
                               source: str) -> None:
    """Refuse a continuous model with an oscillatory mode (an eigenvalue of F at the nominal θ with imaginary part
    ω_d ≠ 0) whose frequency ω_d/2π is above the Nyquist frequency 1/(2 Ts): sampled at Ts it would alias to a lower
    frequency, and the discrete model would show a resonance the plant does not have there. A real (non-oscillatory)
    mode, however fast, is kept: it does not alias."""
    vector = ca.vertcat(*symbols.values()) if symbols else ca.SX(0, 1)
    numeric = np.array(ca.Function("F", [vector], [F])(params.values()), dtype=float).reshape(F.shape)
    if numeric.size == 0:
        return
    eigenvalues = np.linalg.eigvals(numeric)
    nyquist = 0.5 / Ts
    frequencies = np.abs(eigenvalues.imag) / (2 * np.pi)
    worst = int(np.argmax(frequencies))
    if frequencies[worst] > nyquist:
        alias = abs(frequencies[worst] - round(frequencies[worst] * Ts) / Ts)
        raise InputError(f"{source}: [matrices] F has an oscillatory mode at {frequencies[worst]:.6g} Hz, above the "
                         f"Nyquist frequency {nyquist:.6g} Hz of [model] Ts = {Ts:g} s: sampled, it would alias to "
                         f"{alias:.6g} Hz; sample faster (Ts < {0.5 / frequencies[worst]:.3g} s) or leave the mode out")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def model_to_toml(doc: dict) -> str:
    """TOML text of a model document (tables of scalars, lists and inline tables; enough for model files).

    Parameters
    ----------
    doc : dict
        Sections ``model``, ``parameters``, ``matrices`` as :func:`model_from_dict` takes them.

    Returns
    -------
    str
        TOML that :func:`load_model` reads back to the same document.

    Raises
    ------
    TypeError
        When a value has no TOML form here (only bools, numbers, strings, lists and tables).
    """
    lines = []
    for section, table in doc.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {_value(value)}" for key, value in table.items()]
        lines.append("")
    return "\n".join(lines)
