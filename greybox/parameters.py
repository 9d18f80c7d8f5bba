"""Named physical parameters: value, bounds and a fixed flag; conversion between θ vectors and dicts.

The full parameter vector p holds every parameter in file order. The free-parameter vector θ holds the d0 parameters that
are not fixed, in the same order. Estimation and the Jacobian Γ'θ work on θ; the fixed parameters keep their values.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, replace

import numpy as np

from .errors import InputError
from .validate import shorten

__all__ = ["Parameter", "ParameterSet", "RESERVED_NAMES"]

# Names that the expression language gives a meaning of its own; a parameter may not take them.
RESERVED_NAMES = frozenset({"pi", "exp", "log", "sqrt", "sin", "cos", "tan", "atan", "tanh", "abs"})


@dataclass(frozen=True)
class Parameter:
    """One physical parameter.

    Parameters
    ----------
    name : str
        A Python identifier that is not reserved (``pi`` and the function names of the expression language).
    value : float
        Nominal (or current) value.
    min, max : float
        Bounds, ``-inf`` and ``inf`` by default. ``min <= value <= max`` must hold.
    fixed : bool
        A fixed parameter is not part of θ: it keeps its value and has no column in Γ'θ.
    unit, description : str
        Free text, for reports.
    prior : (float, float) or None
        A Gaussian prior (mean, σ) on the parameter, in its units: the output-error fit adds ((θ − mean)/σ)² to its
        cost (a MAP estimate), the recursive laws start from the mean with F(0) set from σ.
    """

    name: str
    value: float
    min: float = -math.inf
    max: float = math.inf
    fixed: bool = False
    unit: str = ""
    description: str = ""
    prior: tuple | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier() or self.name.startswith("__"):
            raise InputError(f"parameter name {self.name!r} is not a valid identifier")
        if self.name in RESERVED_NAMES:
            raise InputError(f"parameter name {self.name!r} is reserved by the expression language")
        for field in ("value", "min", "max"):
            raw = getattr(self, field)
            if isinstance(raw, bool) or not isinstance(raw, (int, float, np.integer, np.floating)):
                raise InputError(f"parameter {self.name}: {field} must be a number, got {shorten(raw)}")
            try:
                object.__setattr__(self, field, float(raw))
            except OverflowError:
                raise InputError(f"parameter {self.name}: {field} = {shorten(raw)} is too large") from None
        if not math.isfinite(self.value):
            raise InputError(f"parameter {self.name}: value must be finite, got {self.value}")
        if math.isnan(self.min) or math.isnan(self.max):
            raise InputError(f"parameter {self.name}: bounds must not be NaN")
        if not self.min < self.max:
            raise InputError(f"parameter {self.name}: min ({self.min:g}) must be below max ({self.max:g})")
        if not self.min <= self.value <= self.max:
            raise InputError(
                f"parameter {self.name}: value {self.value:g} lies outside [min, max] = [{self.min:g}, {self.max:g}]"
            )
        if not isinstance(self.fixed, bool):
            raise InputError(f"parameter {self.name}: fixed must be true or false, got {self.fixed!r}")
        if self.prior is not None:
            try:
                mean, sigma = (float(v) for v in self.prior)
            except (TypeError, ValueError):
                raise InputError(f"parameter {self.name}: prior must be (mean, sigma), got {shorten(self.prior)}") from None
            if not (math.isfinite(mean) and math.isfinite(sigma) and sigma > 0):
                raise InputError(f"parameter {self.name}: prior needs a finite mean and sigma > 0, got {self.prior!r}")
            object.__setattr__(self, "prior", (mean, sigma))


class ParameterSet:
    """An ordered collection of :class:`Parameter` with θ ↔ dict conversions.

    Parameters
    ----------
    parameters : iterable of Parameter
        Unique names; the order is the order of θ and of Γ'θ's columns.

    Raises
    ------
    InputError
        When two parameters share a name.

    Examples
    --------
    >>> ps = ParameterSet([Parameter("k", 2.0), Parameter("m", 1.0, fixed=True)])
    >>> ps.free_names, ps.theta()
    (('k',), array([2.]))
    >>> ps.with_theta([3.0]).as_dict()
    {'k': 3.0, 'm': 1.0}
    """

    def __init__(self, parameters: Iterable[Parameter] = ()):
        self._params = tuple(parameters)
        seen: set[str] = set()
        for p in self._params:
            if not isinstance(p, Parameter):
                raise TypeError(f"expected Parameter, got {type(p).__name__}")
            if p.name in seen:
                raise InputError(f"parameter {p.name!r} is defined twice")
            seen.add(p.name)
        self._index = {p.name: i for i, p in enumerate(self._params)}

    # -- container protocol -------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self) -> Iterator[Parameter]:
        return iter(self._params)

    def __getitem__(self, name: str) -> Parameter:
        try:
            return self._params[self._index[name]]
        except KeyError:
            raise InputError(f"unknown parameter {name!r}; known: {', '.join(self.names) or '(none)'}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __repr__(self) -> str:
        return f"ParameterSet({self.as_dict()!r}, free={list(self.free_names)!r})"

    # -- views ----------------------------------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """All parameter names, in order.

        """
        return tuple(p.name for p in self._params)

    @property
    def free_names(self) -> tuple[str, ...]:
        """The names of the free parameters (the entries of θ), in order.

        """
        return tuple(p.name for p in self._params if not p.fixed)

    @property
    def free_index(self) -> np.ndarray:
        """Positions of the free parameters in the full vector p (θ = p[free_index])."""
        return np.array([i for i, p in enumerate(self._params) if not p.fixed], dtype=int)

    @property
    def d0(self) -> int:
        """Number of free parameters, the length of θ."""
        return len(self.free_index)

    def values(self) -> np.ndarray:
        """The full vector p, every parameter in order."""
        return np.array([p.value for p in self._params], dtype=float)

    def theta(self) -> np.ndarray:
        """The free-parameter vector θ."""
        return self.values()[self.free_index]

    def bounds(self, *, free_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds, of the free parameters only (the default) or of all.

        """
        ps = [p for p in self._params if not (free_only and p.fixed)]
        return np.array([p.min for p in ps]), np.array([p.max for p in ps])

    def as_dict(self) -> dict[str, float]:
        """Every parameter's value by name.

        """
        return {p.name: p.value for p in self._params}

    # -- conversions ---------------------------------------------------------------------------------------------------
    def full_vector(self, theta: np.ndarray | Mapping[str, float] | None = None) -> np.ndarray:
        """The full vector p for a θ given as a free vector (length d0), a dict by name (any subset), or None."""
        p = self.values()
        if theta is None:
            return p
        if isinstance(theta, Mapping):
            for name, value in theta.items():
                p[self._index_of(name)] = _finite(name, value)
            return p
        vec = np.asarray(theta, dtype=float).reshape(-1)
        if vec.shape[0] != self.d0:
            raise InputError(f"θ has {vec.shape[0]} entries, expected d0 = {self.d0} ({', '.join(self.free_names)})")
        if not np.all(np.isfinite(vec)):
            raise InputError(f"θ has non-finite entries: {vec.tolist()}")
        p[self.free_index] = vec
        return p

    def priors(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, σ) of the free parameters' priors; a parameter without one has σ = inf (its mean is its value)."""
        free = [p for p in self._params if not p.fixed]
        mean = np.array([p.prior[0] if p.prior else p.value for p in free], dtype=float)
        sigma = np.array([p.prior[1] if p.prior else math.inf for p in free], dtype=float)
        return mean, sigma

    def with_values(self, values: Mapping[str, float]) -> ParameterSet:
        """A copy with new values by name. Bounds are checked."""
        new = list(self._params)
        for name, value in values.items():
            new[self._index_of(name)] = replace(new[self._index_of(name)], value=_finite(name, value))
        return ParameterSet(new)

    def with_theta(self, theta: np.ndarray) -> ParameterSet:
        """A copy with the free parameters set from the vector θ."""
        p = self.full_vector(np.asarray(theta, dtype=float))
        return self.with_values({name: p[i] for i, name in enumerate(self.names)})

    def with_fixed(self, fixed: Mapping[str, bool]) -> ParameterSet:
        """A copy in which the named parameters are fixed (True) or freed (False)."""
        new = list(self._params)
        for name, flag in fixed.items():
            new[self._index_of(name)] = replace(new[self._index_of(name)], fixed=bool(flag))
        return ParameterSet(new)

    def _index_of(self, name: str) -> int:
        if name not in self._index:
            raise InputError(f"unknown parameter {name!r}; known: {', '.join(self.names) or '(none)'}")
        return self._index[name]


def _finite(name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"parameter {name}: value {value!r} is not a number") from None
    if not math.isfinite(x):
        raise InputError(f"parameter {name}: value must be finite, got {value!r}")
    return x
