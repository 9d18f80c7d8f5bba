"""Sensitivity shaping by the Youla–Kučera parametrization, as a convex program solved with clarabel through cvxpy.

With a central solution R'0, S'0 of the Bezout equation and an FIR Q(q⁻¹) = q0 + q1 q⁻¹ + ... + q_nQ q⁻ⁿQ:

    R = H_R (R'0 + A H_S Q),        S = H_S (S'0 − q⁻ᵈ B H_R Q),

so A S + q⁻ᵈ B R = P for every Q: the closed-loop poles stay those of P, and every sensitivity function is affine in
the coefficients q, X(ω) = c0(ω) + c1(ω) Σ_k q_k e^{−jωk}. A template |X| ≤ b on a frequency grid is then a second-order
cone per grid point, written as one vectorised constraint on the 2×N stack of real and imaginary parts.

Objectives: ``slack`` (default) minimises t with every template scaled by t — t ≤ 1 means every template is met and
the report names the binding one; ``min_sup`` / ``min_syp`` minimise max |S_up| / |S_yp| over a band with the templates
as hard constraints; ``min_q`` minimises ‖q‖₂ subject to the templates. ``youla_order = 0`` is pole placement alone.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from greybox.errors import ComputationError, InputError
from greybox.polynomials import as_poly, freq_response, poly_add, poly_mul, poly_sub
from greybox.rs import delayed

from .bezout import BezoutSolution, solve_bezout
from .templates import Template

__all__ = ["CentralSolution", "YoulaResult", "youla_shape", "OBJECTIVES"]

OBJECTIVES = ("slack", "min_sup", "min_syp", "min_q")


@dataclass(frozen=True)
class YoulaResult:
    """The solution of a Youla program: Q, the controller R, S, the objective, its value and the solver's report.

    Attributes
    ----------
    Q : numpy.ndarray
        FIR coefficients q0 … q_nQ.
    R, S : numpy.ndarray
        The controller, fixed parts included.
    objective : str
        The objective that was minimised.
    t : float or None
        The template scale of ``slack`` (t ≤ 1: all met).
    value : float
        The objective's optimal value.
    status : str
        cvxpy's status.
    solve_time_s : float
        The solver's time.
    binding : str or None
        The template(s) at the worst level.
    """
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    objective: str
    t: float | None
    value: float
    status: str
    solve_time_s: float
    binding: str | None

    def to_dict(self) -> dict:
        """order, Q, objective, t, value, status, solve time and the binding template.

        """
        return {"order": int(self.Q.size - 1) if self.Q.size else 0, "Q": self.Q.tolist(), "objective": self.objective,
                "t": self.t, "value": self.value, "status": self.status, "solve_time_s": self.solve_time_s,
                "binding": self.binding}


@dataclass(frozen=True)
class CentralSolution:
    """The central controller R'0, S'0 of the Bezout equation with everything the Youla–Kučera parametrization needs.

    R = H_R (R'0 + A H_S Q) and S = H_S (S'0 − q⁻ᵈ B H_R Q) give A S + q⁻ᵈ B R = P for every Q.

    Parameters
    ----------
    A, B : numpy.ndarray
        Plant polynomials in q⁻¹, q⁰ term first (A monic, B with its b0).
    d : int
        Plant delay in samples.
    R0p, S0p : numpy.ndarray
        R'0 and S'0, the minimal-degree Bezout solution without the fixed parts.
    HR, HS : numpy.ndarray
        Fixed parts H_R and H_S.
    P : numpy.ndarray
        The closed-loop polynomial, which does not change with Q.
    Ts : float
        Sampling period in seconds.
    """

    A: np.ndarray
    B: np.ndarray
    d: int
    R0p: np.ndarray
    S0p: np.ndarray
    HR: np.ndarray
    HS: np.ndarray
    P: np.ndarray
    Ts: float

    @classmethod
    def solve(cls, A, B, d: int, P, *, HS=(1.0,), HR=(1.0,), Ts: float = 1.0) -> tuple[CentralSolution, BezoutSolution]:
        """Solve A S' H_S + q⁻ᵈ B R' H_R = P (:func:`~control_design.bezout.solve_bezout`) and wrap the result.

        Parameters
        ----------
        A, B : array_like
            Plant polynomials, q⁰ term first.
        d : int
            Plant delay in samples.
        P : array_like
            Desired closed-loop polynomial, P[0] = 1.
        HS, HR : array_like
            Fixed parts of S and R.
        Ts : float
            Sampling period in seconds.

        Returns
        -------
        central : CentralSolution
        bezout : BezoutSolution
            The Bezout solution itself (condition number and warnings).

        Raises
        ------
        InputError
            As :func:`~control_design.bezout.solve_bezout`.
        """
        bez = solve_bezout(A, B, d, P, HS=HS, HR=HR)
        central = cls(as_poly(A, name="A"), as_poly(B, name="B"), int(d), bez.R_prime, bez.S_prime,
                      as_poly(HR, name="HR"), as_poly(HS, name="HS"), bez.P, float(Ts))
        return central, bez

    def controller(self, Q) -> tuple[np.ndarray, np.ndarray]:
        """R and S for the Youla parameter Q (all q⁰ term first, fixed parts included)."""
        Q = np.atleast_1d(np.asarray(Q, dtype=float))
        R = poly_mul(self.HR, poly_add(self.R0p, poly_mul(self.A, self.HS, Q)))
        S = poly_mul(self.HS, poly_sub(self.S0p, poly_mul(delayed(self.B, self.d), self.HR, Q)))
        return R, S

    def affine_terms(self, function: str, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """c0(ω), c1(ω) with X(ω) = c0 + c1·Q(e^{−jω}) for one sensitivity function X at ω (rad/sample)."""
        a, b, hr, hs, p, r0, s0 = (freq_response(x, omega) for x in
                                   (self.A, delayed(self.B, self.d), self.HR, self.HS, self.P, self.R0p, self.S0p))
        if function == "Syp":
            return a * hs * s0 / p, -a * hs * b * hr / p
        if function == "Sup":
            return -a * hr * r0 / p, -a * hr * a * hs / p
        if function == "Syv":
            return b * hs * s0 / p, -b * hs * b * hr / p
        if function == "Syr":
            return b * hr * r0 / p, b * hr * a * hs / p
        raise InputError(f"unknown sensitivity function {function!r}")


def youla_shape(
    central: CentralSolution, templates: list[Template], *, order: int, omega: np.ndarray, objective: str = "slack",
    band_hz: tuple[float, float] | None = None, solver: str = "CLARABEL",
) -> YoulaResult:
    """Solve the shaping program for an FIR Q of order ``order`` (order + 1 coefficients).

    Parameters
    ----------
    central : CentralSolution
        The plant, fixed parts, P and the central controller.
    templates : list of Template
        Bounds on the sensitivity functions, enforced on ``omega``.
    order : int
        Order nQ of Q.
    omega : numpy.ndarray
        Design frequencies in rad/sample.
    objective : {"slack", "min_sup", "min_syp", "min_q"}
        See the module docstring.
    band_hz : (float, float), optional
        The band of ``min_sup`` and ``min_syp``, in Hz.
    solver : str
        A cvxpy conic solver (clarabel by default; SCS in the benchmark).

    Returns
    -------
    YoulaResult
        Q, R, S, the objective's value, the solver's status and time, and the binding template.

    Raises
    ------
    InputError
        When the objective is unknown or its band is missing or empty.
    ComputationError
        When the program is infeasible or the solver fails; the message names the binding template.
    """
    import cvxpy as cp

    if objective not in OBJECTIVES:
        raise InputError(f"[design] objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if objective in ("min_sup", "min_syp") and band_hz is None:
        raise InputError(f"[design] objective = {objective!r} needs objective_band_hz = [f_min, f_max]")
    w = np.asarray(omega, dtype=float)
    nq = order + 1
    E = np.exp(-1j * np.outer(w, np.arange(nq)))  # Q(e^{−jω}) = E q
    q = cp.Variable(nq)
    t = cp.Variable(nonneg=True) if objective == "slack" else None
    rows_re, rows_im, consts_re, consts_im, bounds, owners = [], [], [], [], [], []
    # templates on the same function merge into one cone per grid point with the tighter bound: for every objective
    # |X| ≤ t·b1 and |X| ≤ t·b2 is |X| ≤ t·min(b1, b2), so the program is the same with fewer cones
    for function in dict.fromkeys(tpl.function for tpl in templates):
        members = [k for k, tpl in enumerate(templates) if tpl.function == function]
        stacked = np.vstack([templates[k].bound(w, central.Ts) for k in members])
        mask = np.any(np.isfinite(stacked), axis=0)
        if not mask.any():
            continue
        filled = np.where(np.isfinite(stacked[:, mask]), stacked[:, mask], np.inf)
        b = filled.min(axis=0)
        owner = np.array(members)[filled.argmin(axis=0)]
        c0, c1 = central.affine_terms(function, w[mask])
        M = c1[:, None] * E[mask]
        rows_re.append(M.real), rows_im.append(M.imag), consts_re.append(c0.real), consts_im.append(c0.imag)
        bounds.append(b), owners.append(owner)
    constraints = []
    if rows_re:
        Mre, Mim = np.vstack(rows_re), np.vstack(rows_im)
        c_re, c_im = np.concatenate(consts_re), np.concatenate(consts_im)
        bound = np.concatenate(bounds)
        # scale each cone by its bound: ‖X/b‖ ≤ t (or ≤ 1), better conditioned than b spanning decades
        X = cp.vstack([(Mre @ q + c_re) / bound, (Mim @ q + c_im) / bound])
        level = t * np.ones(bound.size) if t is not None else np.ones(bound.size)
        # cp.SOC(level, X, axis=0): one 3-dimensional cone per grid point, with no auxiliary variables
        constraints.append(cp.SOC(level, X, axis=0))
    if objective == "slack":
        goal = t
    elif objective == "min_q":
        goal = cp.norm(q, 2)
    else:
        lo, hi = band_hz
        f = w / (2 * math.pi * central.Ts)
        sel = (f >= lo) & (f <= hi)
        if not sel.any():
            raise InputError(f"[design] objective_band_hz {band_hz} holds no grid frequency")
        c0, c1 = central.affine_terms("Sup" if objective == "min_sup" else "Syp", w[sel])
        M = c1[:, None] * E[sel]
        s = cp.Variable()
        constraints.append(cp.norm(cp.vstack([M.real @ q + c0.real, M.imag @ q + c0.imag]), 2, axis=0) <= s)
        goal = s
    problem = cp.Problem(cp.Minimize(goal), constraints)
    t0 = time.perf_counter()
    try:
        problem.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise ComputationError(f"Youla program: solver {solver} failed ({exc})") from None
    elapsed = time.perf_counter() - t0
    stats_time = getattr(problem.solver_stats, "solve_time", None)
    status = str(problem.status)
    binding = None
    if rows_re and q.value is not None:
        ratio = np.hypot(Mre @ q.value + c_re, Mim @ q.value + c_im) / bound
        owner = np.concatenate(owners)
        # every template that reaches the worst level (to 1e-4 relative) binds; the tightest first
        per_template = {int(k): float(np.max(ratio[owner == k])) for k in np.unique(owner)}
        top = max(per_template.values())
        tied = sorted((k for k, v in per_template.items() if v >= top * (1 - 1e-4)), key=lambda k: -per_template[k])
        binding = "; ".join(templates[k].label for k in tied)
    if status not in ("optimal", "optimal_inaccurate"):
        hint = ""
        if objective != "slack":
            try:  # which template stops it: the slack problem always has a solution
                probe = youla_shape(central, templates, order=order, objective="slack", omega=w, solver=solver)
                hint = f"; the binding template is {probe.binding} (slack t = {probe.t:.3g})"
            except ComputationError:
                pass
        raise ComputationError(f"Youla program is {status}{hint}")
    Q = np.asarray(q.value, dtype=float)
    R, S = central.controller(Q)
    return YoulaResult(Q=Q, R=R, S=S, objective=objective, t=None if t is None else float(t.value),
                       value=float(problem.value), status=status,
                       solve_time_s=float(stats_time) if stats_time is not None else elapsed, binding=binding)

