"""The DVD focus actuator: a voice coil parametrized by resonance f0, damping ζ and DC sensitivity.

    m z'' + c z' + k z = K_f i,    L i' + R i = u    →    z'' = −ω0² z − 2ζω0 z' + ω0²·sens·v_i,   τ v_i' = u − v_i,

with ω0 = 2π f0 = √(k/m), ζ = c / (2√(km)), sens = K_f / (R k) (mm/V at DC), τ = L/R and v_i = R i. The model is a
TOML model file (``data/dvd_focus_actuator.toml``) with parameters ``f0_hz``, ``zeta``, ``sens_mm_per_V``, ``R_ohm``
and ``L_uH``; its output is the lens position in µm. :func:`load_actuator` reads it at the loop's sampling period and
computation delay; :func:`uncertainty_set` gives the corner and centre points of a relative uncertainty box.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from greybox.errors import InputError
from greybox.inputs import read_toml
from greybox.modelfile import model_from_dict
from greybox.statespace import ParametricStateSpace

__all__ = ["load_actuator", "uncertainty_set", "REQUIRED"]

REQUIRED = ("f0_hz", "zeta", "sens_mm_per_V")


def load_actuator(path: str | Path, *, Ts: float | None = None, delay: int | None = None,
                  theta: Mapping[str, float] | None = None) -> ParametricStateSpace:
    """The actuator model of ``path``, sampled at ``Ts`` with ``delay`` whole samples (the file's when None).

    Parameters
    ----------
    path : str or Path
        The actuator model file.
    Ts : float, optional
        The loop's sampling period (the file's when None).
    delay : int, optional
        The computation delay in samples (the file's when None).
    theta : mapping, optional
        Parameter overrides.

    Returns
    -------
    ParametricStateSpace

    Raises
    ------
    InputError
        When the file is not a continuous SISO model with f0_hz, zeta and sens_mm_per_V, or theta names an unknown
        parameter.
    """
    path = Path(path)
    doc = copy.deepcopy(read_toml(path, what="TOML actuator model"))
    meta = doc.get("model")
    if isinstance(meta, dict):
        if Ts is not None:
            meta["Ts"] = float(Ts)
        if delay is not None:
            meta["delay"] = int(delay)
    model = model_from_dict(doc, source=str(path))
    missing = [name for name in REQUIRED if name not in model.parameters]
    if missing:
        raise InputError(f"{path}: an actuator model needs the parameters {', '.join(REQUIRED)}; missing "
                         f"{', '.join(missing)}")
    if model.time != "continuous" or not model.is_siso:
        raise InputError(f"{path}: the actuator must be a continuous-time SISO model (voltage in, position out)")
    if theta:
        for key in theta:
            if key not in model.parameters:
                raise InputError(f"{path}: no parameter {key!r} (theta)")
        model = model.with_parameters(model.parameters.with_values(dict(theta)))
    return model


def uncertainty_set(model: ParametricStateSpace, relative: Mapping[str, float], *, points: int = 3) -> list[dict]:
    """θ dicts on a grid over nominal·(1 ± relative[name]): ``points`` values per parameter (points ≥ 2 includes the
    corners; odd ``points`` includes the nominal value). The nominal point comes first.

    Parameters
    ----------
    model : ParametricStateSpace
        The actuator.
    relative : mapping
        Parameter → relative half-range in [0, 1).
    points : int
        Values per parameter, at least 2.

    Returns
    -------
    list of dict
        The nominal point first, then the grid.

    Raises
    ------
    InputError
        When points < 2, a parameter is unknown or a range is out of [0, 1).
    """
    if points < 2:
        raise InputError(f"robustness points must be at least 2, got {points}")
    nominal = model.parameters.as_dict()
    axes = []
    for name, rel in relative.items():
        if name not in nominal:
            raise InputError(f"robustness: the actuator has no parameter {name!r}")
        if not 0 <= rel < 1:
            raise InputError(f"robustness: the relative range of {name} must be in [0, 1), got {rel!r}")
        axes.append([(name, nominal[name] * (1 + s)) for s in np.linspace(-rel, rel, points)])
    grid = [dict(combo) for combo in itertools.product(*axes)]
    nominal_point = {name: nominal[name] for name in relative}
    return [nominal_point] + [g for g in grid if g != nominal_point]
