"""A cubic Hermite table of a fitted S-curve for the focus loop: e_F and Σ from the model's exact values and AD
derivatives, so a loop step costs a lookup instead of the Gaussian model's 60-node quadrature.

The table is uniform in ξ = asinh(Δz/a) (a = :data:`ASINH_SCALE_M`): knots crowd where the curve has its features
(spacing a·h ≈ 0.07 µm at the focus for the default size) and spread out in the tails, so one table covers
Δz ∈ ±:data:`TABLE_RANGE_M` (±20 mm: far beyond any lens travel) with :data:`TABLE_KNOTS` knots. Between knots i and
i + 1, with t = (ξ − ξ_i)/h,

    f(ξ) = (2t³ − 3t² + 1) f_i + (t³ − 2t² + t) h f'_i + (−2t³ + 3t²) f_{i+1} + (t³ − t²) h f'_{i+1},

f' = df/dξ = (df/dΔz)·a·cosh ξ from CasADi AD. Outside the range the end values hold. :func:`build_table` checks the
error against the exact model on a grid 8 times finer than the knots (plus the features' neighbourhoods) and refuses a
table whose error exceeds :data:`MAX_RELATIVE_ERROR` of the curve's peak-to-peak; tables are cached per curve.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from greybox.compiled import compiled
from greybox.errors import ComputationError

from .optics import SCurveModel

__all__ = ["SCurveTable", "build_table", "table_function", "table_by_key", "hermite_basis", "TABLE_KNOTS", "TABLE_RANGE_M",
           "ASINH_SCALE_M", "MAX_RELATIVE_ERROR"]

TABLE_KNOTS = 4096
TABLE_RANGE_M = 20e-3
ASINH_SCALE_M = 2e-6
MAX_RELATIVE_ERROR = 1e-6
CHECK_REFINEMENT = 8


def hermite_basis(t):
    """The cubic Hermite basis at t ∈ [0, 1] of a cell: (h00, h10, h01, h11), the weights of f_i, h·f'_i, f_{i+1}
    and h·f'_{i+1} (numpy arrays or CasADi SX alike)."""
    return 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2


@dataclass(frozen=True)
class SCurveTable:
    """A tabulated S-curve.

    Attributes
    ----------
    vector : numpy.ndarray
        [a, ξ0, h, e_0, e'_0, Σ_0, Σ'_0, e_1, …]: 3 + 4·knots values.
    knots : int
        Number of knots.
    max_error : dict
        The largest |table − exact| on the check grid for ``e`` and ``sigma``, relative to each one's peak-to-peak.
    """

    vector: np.ndarray
    knots: int
    max_error: dict

    @property
    def key(self) -> str:
        """A digest of the table (compiled loop steps are cached by it)."""
        import hashlib

        return hashlib.sha1(self.vector.tobytes()).hexdigest()

    def evaluate(self, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(e_F, Σ) at dz (metres) from the table (numpy, for tests and plots)."""
        a, xi0, h = self.vector[:3]
        values = self.vector[3:].reshape(self.knots, 4)
        u = np.clip((np.arcsinh(np.asarray(dz, float) / a) - xi0) / h, 0.0, self.knots - 1.0)
        i = np.minimum(np.floor(u).astype(int), self.knots - 2)
        t = u - i
        h00, h10, h01, h11 = hermite_basis(t)
        v0, v1 = values[i], values[i + 1]
        e = h00 * v0[:, 0] + h10 * h * v0[:, 1] + h01 * v1[:, 0] + h11 * h * v1[:, 1]
        s = h00 * v0[:, 2] + h10 * h * v0[:, 3] + h01 * v1[:, 2] + h11 * h * v1[:, 3]
        return e, s


@lru_cache(maxsize=8)
def _values_function(kind: str) -> ca.Function:
    g = SCurveModel(kind)._graph
    f = ca.Function(f"scurve_{kind}_table_values", [g.dz, g.p],
                    [ca.vertcat(g.e, ca.jacobian(g.e, g.dz), g.sigma, ca.jacobian(g.sigma, g.dz))], ["dz", "p"],
                    ["v"])
    return compiled(f)


def _exact(kind: str, p: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """4 × N: e, de/dΔz, Σ, dΣ/dΔz at dz."""
    return np.array(_values_function(kind).map(dz.size, "serial")(dz[None, :], np.repeat(p[:, None], dz.size, axis=1)))


def build_table(model: SCurveModel, values: np.ndarray | None = None, *, knots: int = TABLE_KNOTS) -> SCurveTable:
    """The Hermite table of ``model`` at parameter ``values`` (its own by default), cached per curve.

    Raises
    ------
    ComputationError
        When the table misses :data:`MAX_RELATIVE_ERROR` (the curve has features finer than the knots resolve).
    """
    p = model.full_parameters(values)
    return _build(model.kind, tuple(float(v) for v in p), int(knots))


@lru_cache(maxsize=32)
def _build(kind: str, p_tuple: tuple, knots: int) -> SCurveTable:
    p = np.array(p_tuple)
    a = ASINH_SCALE_M
    xi_max = float(np.arcsinh(TABLE_RANGE_M / a))
    xi = np.linspace(-xi_max, xi_max, knots)
    h = float(xi[1] - xi[0])
    dz = a * np.sinh(xi)
    v = _exact(kind, p, dz)
    jac = a * np.cosh(xi)  # dΔz/dξ
    table = np.column_stack([v[0], v[1] * jac, v[2], v[3] * jac])
    vector = np.concatenate([[a, -xi_max, h], table.ravel()])
    out = SCurveTable(vector=vector, knots=knots, max_error={})
    # the check: a grid CHECK_REFINEMENT times finer in ξ, and dense around the focus (|Δz| < 30 µm)
    check = np.concatenate([a * np.sinh(np.linspace(-xi_max, xi_max, CHECK_REFINEMENT * knots)),
                            np.linspace(-30e-6, 30e-6, 6001)])
    exact = _exact(kind, p, check)
    e, s = out.evaluate(check)
    errors = {"e": float(np.max(np.abs(e - exact[0])) / max(np.ptp(exact[0]), 1e-300)),
              "sigma": float(np.max(np.abs(s - exact[2])) / max(np.ptp(exact[2]), 1e-300))}
    if max(errors.values()) > MAX_RELATIVE_ERROR:
        raise ComputationError(f"the S-curve table with {knots} knots misses the exact model by "
                               f"{max(errors.values()):.3g} of its peak-to-peak (limit {MAX_RELATIVE_ERROR:g})")
    table = SCurveTable(vector=vector, knots=knots, max_error=errors)
    _REGISTRY[table.key] = table
    return table


def table_function(table: SCurveTable) -> ca.Function:
    """dz [m] ↦ (e_F, Σ) from ``table``: the Hermite lookup as a CasADi SX Function with the table's values as
    constants (a linear interpolant at the two knots' integer indices gathers them; CasADi's generated C keeps them in
    static arrays, so a compiled loop step does a division, two lookups and a few multiply-adds)."""
    return _table_function(table.key)


_REGISTRY: dict[str, SCurveTable] = {}


def table_by_key(key: str) -> SCurveTable:
    """A table built in this process, by its :attr:`SCurveTable.key`."""
    return _REGISTRY[key]


@lru_cache(maxsize=16)
def _table_function(key: str) -> ca.Function:
    table = _REGISTRY[key]
    knots = table.knots
    a, xi0, h = (float(v) for v in table.vector[:3])
    rows = table.vector[3:].reshape(knots, 4)
    cells = np.hstack([rows[:-1], rows[1:]])  # knot i and i + 1 side by side: one gather per evaluation
    gather = ca.interpolant(f"scurve_table_{key[:12]}", "linear", [list(np.arange(knots - 1, dtype=float))],
                            cells.ravel(), {"lookup_mode": ["exact"]})  # a uniform grid: the cell by division
    dz = ca.SX.sym("dz")
    u = ca.fmin(ca.fmax((ca.asinh(dz / a) - xi0) / h, 0), knots - 1)
    i = ca.fmin(ca.floor(u), knots - 2)  # the cell; at integer arguments the interpolant returns the row itself
    t = u - i
    v = gather(i)
    v0, v1 = v[:4], v[4:]
    h00, h10, h01, h11 = hermite_basis(t)
    e = h00 * v0[0] + h10 * h * v0[1] + h01 * v1[0] + h11 * h * v1[1]
    s = h00 * v0[2] + h10 * h * v0[3] + h01 * v1[2] + h11 * h * v1[3]
    return ca.Function(f"scurve_table_{key[:12]}", [dz], [e, s], ["dz"], ["e", "sigma"])
