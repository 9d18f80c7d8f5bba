"""The LTI bound: what no linear controller of any order can beat, from the Youla–Kučera parametrization.

For one plant q⁻ᵈB/A with the fixed parts H_R, H_S, every stabilising controller is R = H_R (R'0 + A H_S Q),
S = H_S (S'0 − q⁻ᵈ B H_R Q) for a stable Q (:class:`~.youla.CentralSolution`), and every sensitivity function is
affine in Q. A bound |X(ω) − c(ω)| ≤ b(ω) on a grid is then a second-order cone per point, and so is the objective
**minimise t with |X(ω) − c(ω)| ≤ t·b(ω) on the objective rows** (the Youla ``slack`` objective): the optimum t* over
all stable Q is the best any LTI controller can do on that plant under those rows. Rows with a centre c are discs in
the plane of X; for X = S_yp they are the Nyquist-plane exclusion discs of :func:`margin_disc` (gain and phase
margins, conservatively).

How the number relates to the true optimum, stated once so every report can say it:

- Q is searched in a finite basis (:func:`~.youla.basis_matrix`: FIR, or discrete Laguerre functions with a pole),
  so t*(M) at M + 1 coefficients is an achievable value that decreases to the LTI optimum as M grows; it is reported
  at M/2 and M, and the difference says how far it has converged.
- The rows hold on a grid (every point of the 20 000-point verification grid with cutting planes): between grid
  points nothing is imposed, which can only make t* smaller.
- With several plants a common controller is not affine in one Q: the robust problem does no better than the
  **lowest of the plants' own optima** (each plant alone, its rows only: dropping plants or rows only enlarges the
  feasible set). What the basis reaches is a little below each optimum, so it estimates that bound from below.
- A **certified ceiling** comes from what no controller escapes: at each frequency every sensitivity is a function
  of T (:func:`pointwise_floor`), and with a delay in the loop S_yp = 1 at q⁻¹ = 0, so max |S_yp| ≥ 1
  (:func:`modulus_floor`). It ignores most of the analyticity, so it is often loose.
- Rows that hold only conservatively (the exclusion discs, the delay-margin template) shrink the feasible set: a
  bound computed with them is a bound for the problem *with those sets*, not for exact gain, phase or delay margins.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from greybox.errors import ComputationError, InputError
from greybox.results import Result
from greybox.rs import closed_loop_polynomial

from .reduction import divide_exact
from .spec import DesignSpec
from .verification import verification_grid
from .youla import CentralSolution, _Family, _solve_families

__all__ = ["BoundRow", "PlantBound", "LTIBound", "margin_disc", "central_from_controller", "plant_bound",
           "pointwise_floor", "modulus_floor", "spec_bound"]


@dataclass(frozen=True)
class BoundRow:
    """One row family of the bound's program: |X(ω) − c(ω)| ≤ b(ω) on ω, scaled by t when it is an objective row.

    Attributes
    ----------
    function : str
        Syp, Sup, Syv or Syr.
    omega : numpy.ndarray
        ω in rad/sample.
    bound : numpy.ndarray or float
        b(ω), linear (NaN or ∞: no bound at that point).
    objective : bool
        Scaled by the program's level t (minimised), or held as it is (t = 1).
    center : numpy.ndarray, complex or None
        c(ω): a disc in the plane of X instead of a disc around 0.
    label : str
        Named in the report when it binds.
    """
    function: str
    omega: np.ndarray
    bound: np.ndarray | float
    objective: bool = True
    center: np.ndarray | complex | None = None
    label: str = ""


def margin_disc(gain_db: float, phase_deg: float) -> tuple[float, float]:
    """The S_yp disc that holds a gain margin and a phase margin conservatively: |S_yp − s0| ≤ ρ.

    In the Nyquist plane the loop L = q⁻ᵈBR/(AS) must stay outside the disc centred on the real axis whose right end
    is −1/g (g the gain margin, linear) and that contains the unit circle's arc within ±φ of −1: a loop outside it
    crosses the negative real axis right of −1/g (or far left of −1) and the unit circle outside ±φ of −1. Under
    S_yp = 1/(1 + L) the outside of a disc containing −1 is the inside of a disc, so the row is convex in Q. With
    g → 1/(1 − ΔM) and φ → 2 arcsin(ΔM/2) the disc is the modulus margin's |1 + L| ≥ ΔM.

    Parameters
    ----------
    gain_db : float
        The gain margin in dB (> 0).
    phase_deg : float
        The phase margin in degrees, in (0, 90).

    Returns
    -------
    (s0, ρ)
        The centre (real) and the radius of the S_yp disc.

    Raises
    ------
    InputError
        When the margins are out of range or the phase margin is too small for the gain margin's end point (the
        arc would lie right of −1/g: cos φ ≤ 1/g).
    """
    if not (gain_db > 0 and 0 < phase_deg < 90):
        raise InputError(f"margin disc: gain margin {gain_db!r} dB must be > 0 and phase margin {phase_deg!r}° in "
                         "(0, 90)")
    inv_g, phi = 10 ** (-gain_db / 20), math.radians(phase_deg)
    gap = math.cos(phi) - inv_g
    if gap <= 0:
        raise InputError(f"margin disc: a {phase_deg:g}° phase margin reaches right of −1/g for a {gain_db:g} dB gain "
                         "margin: no disc through −1/g holds both")
    r = ((inv_g - math.cos(phi)) ** 2 + math.sin(phi) ** 2) / (2 * gap)  # the smallest such disc
    c1 = 1 - inv_g - r  # its centre in the plane of 1 + L (|c1| < r: it contains 1 + L = 0)
    return -c1 / (r * r - c1 * c1), r / (r * r - c1 * c1)


def central_from_controller(A, B, d: int, R, S, *, HR=(1.0,), HS=(1.0,), Ts: float = 1.0) -> CentralSolution:
    """A stabilising controller (R, S) with the fixed parts as the central solution of the parametrization.

    With R = H_R R'0 and S = H_S S'0, R = H_R (R'0 + A H_S Q), S = H_S (S'0 − q⁻ᵈ B H_R Q) keeps
    P = A S + q⁻ᵈ B R for every Q, and all stabilising controllers with those fixed parts are reached by stable Q.

    Parameters
    ----------
    A, B : array_like
        The plant, q⁰ term first.
    d : int
        Its delay in samples.
    R, S : array_like
        The controller, fixed parts included.
    HR, HS : array_like
        The fixed parts.
    Ts : float
        Sampling period in seconds.

    Returns
    -------
    CentralSolution

    Raises
    ------
    InputError
        When R or S does not hold its fixed part, or the closed loop is unstable.
    """
    A, B, R, S = (np.asarray(v, float) for v in (A, B, R, S))
    HR, HS = np.asarray(HR, float), np.asarray(HS, float)
    P = closed_loop_polynomial(A, B, d, R, S)
    if P.size > 1 and np.max(np.abs(np.roots(P))) >= 1:
        raise InputError("the central controller does not stabilise the plant")
    return CentralSolution(A, B, int(d), divide_exact(R, HR, name="R", factor="H_R"),
                           divide_exact(S, HS, name="S", factor="H_S"), HR, HS, P / P[0], float(Ts))


@dataclass(frozen=True, repr=False)
class PlantBound(Result):
    """The best level t of the objective rows on one plant, over Q in a basis of growing size.

    Attributes
    ----------
    name : str
        The plant.
    t : float
        The level at the largest basis (|X − c|/b ≤ t on every objective row); ``t_db`` = 20 log10 t.
    by_order : dict
        Basis order M → t at M + 1 coefficients (nested bases: t never grows with M).
    binding : str
        The objective row at the level (and any hard row within 0.1 % of its bound).
    status : str
        The solver's status at the largest basis.
    pole : float
        The Laguerre pole of the basis (0: FIR).
    Q : numpy.ndarray
        The optimal coefficients at the largest basis.
    time_s : float
        Wall time.
    floor_t : float
        The floor of t no controller of any order goes below on this plant: the larger of :func:`pointwise_floor`
        and :func:`modulus_floor` (0 when neither applies).
    """
    name: str
    t: float
    by_order: dict
    binding: str
    status: str
    pole: float
    Q: np.ndarray
    time_s: float
    floor_t: float = 0.0

    @property
    def t_db(self) -> float:
        """20 log10 t."""
        return 20 * math.log10(self.t)

    @property
    def converged_db(self) -> float:
        """20 log10 of t at the smallest basis over t at the largest (≥ 0; small means converged)."""
        values = [self.by_order[k] for k in sorted(self.by_order)]
        return 20 * math.log10(values[0] / values[-1])

    def summary(self) -> str:
        """The level in dB, per basis order, and what binds.

        Returns
        -------
        str
        """
        orders = ", ".join(f"{20 * math.log10(v):+.3f} dB at M = {k}" for k, v in sorted(self.by_order.items()))
        return f"{self.name}: t = {self.t_db:+.3f} dB ({orders}; binding: {self.binding})"

    def to_dict(self) -> dict:
        """name, t and t in dB, per basis order, binding, status, pole, time.

        Returns
        -------
        dict
        """
        return {"name": self.name, "t": self.t, "t_db": self.t_db, "floor_t": self.floor_t,
                "floor_db": 20 * math.log10(self.floor_t) if self.floor_t > 0 else None,
                "by_order": {str(k): v for k, v in sorted(self.by_order.items())}, "converged_db": self.converged_db,
                "binding": self.binding, "status": self.status, "pole": self.pole, "time_s": self.time_s}


def _families(central: CentralSolution, rows: Sequence[BoundRow]) -> tuple[list[_Family], np.ndarray]:
    """The rows as cone families on one merged grid."""
    w = np.unique(np.concatenate([np.atleast_1d(np.asarray(r.omega, float)) for r in rows]))
    responses = central.responses(w)
    families = []
    for k, row in enumerate(rows):
        om = np.atleast_1d(np.asarray(row.omega, float))
        b = np.broadcast_to(np.asarray(row.bound, float), om.shape)
        keep = np.isfinite(b)
        if np.any(b[keep] <= 0):
            raise InputError(f"bound row {row.label or row.function}: bounds must be positive")
        if not keep.any():
            continue
        index = np.searchsorted(w, om[keep])
        c0, c1 = central.affine_terms(row.function, w, responses=responses)
        c0 = c0[index]
        if row.center is not None:
            c0 = c0 - np.broadcast_to(np.asarray(row.center, complex), om.shape)[keep]
        families.append(_Family(f"{k}:{row.function}", index, c0, c1[index], b[keep], np.full(index.size, k),
                                scaled=row.objective))
    if not any(f.scaled for f in families):
        raise InputError("the bound needs at least one objective row")
    return families, w


_POINTWISE = {"Syp": (1.0, False), "Syv": (1.0, True), "Syr": (0.0, False), "Sup": (0.0, True)}


def pointwise_floor(central: CentralSolution, rows: Sequence[BoundRow]) -> float:
    """A floor on t that holds for every controller, of any order: at each frequency the four sensitivities are
    functions of T = S_yr alone (S_yp = 1 − T, S_up = T/G, S_yv = G(1 − T), G = q⁻ᵈB/A), so a row is a disc in the
    T plane around 0 (S_yr, S_up) or around 1 (S_yp, S_yv), and a T can exist only where the tightest disc around 0
    and the tightest around 1 reach each other: r0(t) + r1(t) ≥ 1. The smallest such t per grid point (bisection),
    maximised over the grid, is a lower bound on the program's t for any Q (the analyticity the program imposes is
    left out, so the floor is often loose). Rows with a centre are left out (dropping rows only lowers the floor).

    Parameters
    ----------
    central : CentralSolution
        The plant (A, B, d).
    rows : sequence of BoundRow
        The objective and constraint rows.

    Returns
    -------
    float
        The floor (0 when no grid point has rows around both 0 and 1).
    """
    from greybox.polynomials import freq_response
    from greybox.rs import delayed

    w = np.unique(np.concatenate([np.atleast_1d(np.asarray(r.omega, float)) for r in rows]))
    g = np.abs(freq_response(delayed(central.B, central.d), w) / freq_response(central.A, w))
    # per point: the tightest objective radius per t (r = t·ρ) and the tightest hard radius, around 0 and around 1
    obj = {0.0: np.full(w.size, np.inf), 1.0: np.full(w.size, np.inf)}
    hard = {0.0: np.full(w.size, np.inf), 1.0: np.full(w.size, np.inf)}
    for row in rows:
        if row.center is not None:
            continue
        om = np.atleast_1d(np.asarray(row.omega, float))
        b = np.broadcast_to(np.asarray(row.bound, float), om.shape)
        keep = np.isfinite(b)
        idx = np.searchsorted(w, om[keep])
        centre, by_g = _POINTWISE[row.function]
        gain = g[idx]
        rho = b[keep] / gain if (by_g and centre == 1.0) else b[keep] * gain if by_g else b[keep]
        target = obj if row.objective else hard
        np.minimum.at(target[centre], idx, rho)

    def reach(t):
        return np.minimum(t * obj[0.0], hard[0.0]) + np.minimum(t * obj[1.0], hard[1.0]) >= 1.0

    both = np.isfinite(obj[0.0]) | np.isfinite(obj[1.0])
    both &= (np.isfinite(obj[0.0]) | np.isfinite(hard[0.0])) & (np.isfinite(obj[1.0]) | np.isfinite(hard[1.0]))
    if not both.any():
        return 0.0
    lo, hi = np.zeros(w.size), np.full(w.size, 1e12)
    for _ in range(80):  # bisection in t, every point at once (r0 + r1 grows with t)
        mid = 0.5 * (lo + hi)
        ok = reach(mid)
        hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
    return float(np.max(np.where(both, hi, 0.0)))


def modulus_floor(central: CentralSolution, rows: Sequence[BoundRow]) -> float:
    """A floor on t from the maximum-modulus principle: with a delay in the loop (no q⁰ term in q⁻ᵈB), S_yp = A S/P is
    1 at q⁻¹ = 0 for every controller, so max_ω |S_yp| ≥ 1, and an objective row |S_yp| ≤ t·b(ω) over the whole
    circle needs t ≥ 1/max b. (The program holds the row on a grid; the peak between grid points is taken as on it.)

    Parameters
    ----------
    central : CentralSolution
        The plant.
    rows : sequence of BoundRow
        The rows; only objective rows on S_yp without a centre whose grid spans (10⁻³, π] rad/sample count.

    Returns
    -------
    float
        The floor (0 when no row qualifies or the loop has no delay).
    """
    from greybox.rs import delayed

    if abs(float(delayed(central.B, central.d)[0])) > 0:
        return 0.0
    floor = 0.0
    for row in rows:
        om = np.atleast_1d(np.asarray(row.omega, float))
        b = np.broadcast_to(np.asarray(row.bound, float), om.shape)
        if (row.function == "Syp" and row.objective and row.center is None and np.all(np.isfinite(b))
                and om.min() <= 1e-3 and om.max() >= math.pi * (1 - 1e-9)):
            floor = max(floor, 1.0 / float(np.max(b)))
    return floor


def plant_bound(central: CentralSolution, rows: Sequence[BoundRow], *, order: int = 64, pole: float = 0.0,
                name: str = "plant", method: str = "cutting") -> PlantBound:
    """minimise t over Q (``order`` + 1 coefficients, and order/2 + 1 to show convergence) with the objective rows'
    |X − c| ≤ t·b and the other rows' |X − c| ≤ b.

    Parameters
    ----------
    central : CentralSolution
        The plant, its fixed parts and a stabilising central controller (:func:`central_from_controller` or
        :meth:`CentralSolution.solve`).
    rows : sequence of BoundRow
        The objective and the constraints.
    order : int
        The basis order M (M + 1 coefficients), even, ≥ 2.
    pole : float
        The Laguerre pole of the basis (0: FIR), |pole| < 1.
    name : str
        The plant's name in reports.
    method : {"cutting", "dense"}
        As :func:`~.youla.youla_shape`.

    Returns
    -------
    PlantBound

    Raises
    ------
    InputError
        When the order or pole is out of range or a row is malformed.
    ComputationError
        When the hard rows cannot all hold (named) or the solver fails.
    """
    if order < 2 or order % 2:
        raise InputError(f"bound order must be an even integer ≥ 2, got {order!r}")
    if not abs(pole) < 1:
        raise InputError(f"bound basis pole must be inside the unit circle, got {pole!r}")
    t0 = time.perf_counter()
    families, w = _families(central, rows)
    by_order, solved = {}, None
    for M in (order // 2, order):
        solved = _solve_families(families, w, M + 1, "slack", method=method, backend="clarabel", solver="CLARABEL",
                                 tol=1e-5, pole=pole)
        if solved.ratios is None:
            hard = [r.label or r.function for r in rows if not r.objective]
            raise ComputationError(f"LTI bound on {name}: the program is {solved.status}"
                                   + (f" ({solved.failure})" if solved.failure else "")
                                   + (f"; the rows held as constraints: {', '.join(hard)}" if hard else ""))
        by_order[M] = max(float(np.max(r)) for f, r in zip(families, solved.ratios) if f.scaled)
    t = by_order[order]
    tops = []
    for f, r in zip(families, solved.ratios):
        label = rows[int(f.owner[0])].label or rows[int(f.owner[0])].function
        if (f.scaled and np.max(r) >= t * (1 - 1e-4)) or (not f.scaled and np.max(r) >= 1 - 1e-3):
            tops.append(label)
    return PlantBound(name, t, by_order, "; ".join(dict.fromkeys(tops)), solved.status, float(pole),
                      np.asarray(solved.Q, float), time.perf_counter() - t0,
                      max(pointwise_floor(central, rows), modulus_floor(central, rows)))


@dataclass(frozen=True, repr=False)
class LTIBound(Result):
    """The spec's LTI bound on the order design's objective (the smallest template margin in dB over every template
    and plant), bracketed from both sides (module docstring).

    Attributes
    ----------
    ceiling_db : float
        No controller of any order that serves every plant exceeds it: the smallest over the plants of the
        pointwise limit (:func:`pointwise_floor`), certified but often loose.
    margin_db : float
        The smallest over the plants of what each reaches **alone** with a Youla parameter of the basis (``order``):
        each plant's own LTI optimum is at least this (a larger basis adds a little: ``converged_db`` from M/2 to
        M); a controller for every plant does no better than the limiting plant's optimum.
    plants : list of PlantBound
        Each plant alone.
    order : int
        The basis order M of the largest basis.
    source : str
        The spec file.
    notes : list of str
        What the bound assumes.
    """
    margin_db: float
    ceiling_db: float
    plants: list[PlantBound]
    order: int
    source: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def limiting(self) -> PlantBound:
        """The plant with the smallest value alone."""
        return max(self.plants, key=lambda p: p.t)

    @property
    def converged_db(self) -> float:
        """How much the limiting plant's value moved from basis order M/2 to M (dB)."""
        return self.limiting.converged_db

    def fraction(self, objective_db: float) -> float | None:
        """objective_db as a fraction of ``margin_db`` (None when it is not positive).

        Parameters
        ----------
        objective_db : float
            An order design's smallest template margin.

        Returns
        -------
        float or None
        """
        return objective_db / self.margin_db if self.margin_db > 0 else None

    def summary(self) -> str:
        """The ceiling, the plants' values alone and the convergence in the basis.

        Returns
        -------
        str
        """
        ceiling = min(self.plants, key=lambda p: -p.floor_t)
        return (f"LTI bound: no controller of any order exceeds {self.ceiling_db:+.3f} dB (the ceiling, "
                f"{ceiling.name}); {self.limiting.name}, the lowest, reaches {self.margin_db:+.3f} dB on its own with a "
                f"Youla parameter of basis order {self.order} (+{self.converged_db:.3f} dB over order "
                f"{self.order // 2}: its optimum is a little higher)")

    def text(self) -> str:
        """The summary, each plant's own values, and what the bound assumes.

        Returns
        -------
        str
        """
        lines = [self.summary()]
        lines += [f"  {p.name} alone: reaches {-p.t_db:+.3f} dB, ceiling "
                  + (f"{-20 * math.log10(p.floor_t):+.3f} dB" if p.floor_t > 0 else "none")
                  + f" (binding: {p.binding})" for p in self.plants]
        lines += [f"  {note}" for note in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """margin_db, ceiling_db, the order, the convergence, the plants' values and the notes, JSON-ready.

        Returns
        -------
        dict
        """
        return {"margin_db": self.margin_db, "ceiling_db": self.ceiling_db if math.isfinite(self.ceiling_db) else None,
                "order": self.order, "converged_db": self.converged_db, "limiting": self.limiting.name,
                "plants": [{**p.to_dict(), "margin_db": -p.t_db,
                            "ceiling_db": -20 * math.log10(p.floor_t) if p.floor_t > 0 else None}
                           for p in self.plants], "notes": self.notes}


SPEC_NOTES = ["the ceiling: at each frequency every sensitivity is a function of T alone (S_yp = 1 − T, "
              "S_up = T/G), so |S_yp| ≤ a and |T| ≤ b need a + b ≥ 1 whatever the controller; and with a delay in the "
              "loop S_yp = 1 at q⁻¹ = 0, so max |S_yp| ≥ 1 (maximum modulus): the modulus-margin template can never "
              "have more than −20 log10 ΔM to spare",
              "each plant alone over every stable Youla parameter (all its templates, the margin templates "
              "included, as objective rows on the 20 000-point verification grid); a controller for every plant does "
              "no better than the lowest plant optimum, which is a little above the value reached",
              "the delay margin enters as its |S_yr| template (a sufficient condition), as in the order design",
              "Q is searched in a finite basis, so each plant's value is one that an LTI controller reaches on that "
              "plant; it grows towards the LTI optimum with the basis (the change from M/2 to M is reported)"]


def spec_bound(spec: DesignSpec, R=None, S=None, *, order: int = 64, pole: float = 0.5) -> LTIBound:
    """The LTI bound of a spec's order design (:mod:`.order_design`): maximise the smallest template margin over all
    stable Youla parameters, each plant alone; the bound is the smallest of the plants' values.

    Parameters
    ----------
    spec : DesignSpec
        The spec.
    R, S : array_like, optional
        A controller that stabilises every plant (fixed parts included), the central controller of every plant's
        parametrization: the program starts at its value (Q = 0), so each plant's value is at least what that
        controller reaches. Pass the best controller you have (``greybox design --orders`` passes the curve's
        best): without it the pole placement ([design] poles on each plant) is the central controller, and a small
        basis then reaches much less than a good fixed-order design (measured on the flexible transmission at
        M = 16: +2.37 dB against +5.15 dB from the order-12 controller). ``margin_db`` is a value reached, not a
        ceiling; the ceiling is ``ceiling_db``.
    order : int
        The basis order M of Q (also solved at M/2 to show convergence).
    pole : float
        The Laguerre pole of Q's basis (0: FIR). 0.5 was measured to converge faster than FIR on the flexible
        transmission (a 128-term FIR reaches what 64 Laguerre terms do).

    Returns
    -------
    LTIBound

    Raises
    ------
    InputError
        When the spec has no template or the controller does not stabilise a plant.
    ComputationError
        When a plant's pole placement or program fails.
    """
    from .poles import desired_polynomial

    if not spec.templates:
        raise InputError(f"{spec.source}: the LTI bound needs at least one template or margin")
    w = verification_grid()
    out = []
    for p in [spec.plant, *spec.checks]:
        if R is not None:
            try:
                central = central_from_controller(p.A, p.B, p.delay, R, S, HR=spec.HR, HS=spec.HS, Ts=p.Ts)
            except InputError as exc:
                raise InputError(f"{spec.source}: LTI bound on {p.name}: {exc}") from None
        else:
            P = desired_polynomial(spec.poles, p.Ts, p.A, where=f"{spec.source}: [design].poles")
            central, _ = CentralSolution.solve(p.A, p.B, p.delay, P, HS=spec.HS, HR=spec.HR, Ts=p.Ts)
        rows = [BoundRow(t.function, w, t.bound(w, p.Ts), label=t.label) for t in spec.templates]
        out.append(plant_bound(central, rows, order=order, pole=pole, name=p.name))
    worst = max(out, key=lambda b: b.t)
    floor = max(b.floor_t for b in out)
    ceiling = -20 * math.log10(floor) if floor > 0 else math.inf
    notes = list(SPEC_NOTES) + [f"Q's basis: {'FIR' if pole == 0 else f'Laguerre functions with pole {pole:g}'}, "
                                f"M = {order}; central controller: "
                                + ("the one given (Q = 0 is its own value)" if R is not None
                                   else "the spec's pole placement on each plant")]
    return LTIBound(-worst.t_db, ceiling, out, order, spec.source, notes)
