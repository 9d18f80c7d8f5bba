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
from greybox.polynomials import poly_add, poly_mul, poly_sub

from .bezout import delayed
from .sensitivity import evaluate
from .templates import Template

__all__ = ["YoulaResult", "youla_shape", "OBJECTIVES", "affine_terms"]

OBJECTIVES = ("slack", "min_sup", "min_syp", "min_q")


@dataclass(frozen=True)
class YoulaResult:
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
        return {"order": int(self.Q.size - 1) if self.Q.size else 0, "Q": self.Q.tolist(), "objective": self.objective,
                "t": self.t, "value": self.value, "status": self.status, "solve_time_s": self.solve_time_s,
                "binding": self.binding}


def controller(A, B, d, R0p, S0p, HR, HS, Q) -> tuple[np.ndarray, np.ndarray]:
    """R and S for the Youla parameter Q (all q⁰ term first)."""
    Q = np.atleast_1d(np.asarray(Q, dtype=float))
    R = poly_mul(HR, poly_add(R0p, poly_mul(A, HS, Q)))
    S = poly_mul(HS, poly_sub(S0p, poly_mul(delayed(B, d), HR, Q)))
    return R, S


def affine_terms(function: str, A, B, d, R0p, S0p, HR, HS, P, omega):
    """c0(ω), c1(ω) with X(ω) = c0 + c1·Q(e^{−jω}) for one sensitivity function."""
    z = np.exp(-1j * omega)
    qB = delayed(B, d)
    a, b, hr, hs, p = (evaluate(x, z) for x in (A, qB, HR, HS, P))
    r0, s0 = evaluate(R0p, z), evaluate(S0p, z)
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
    A, B, d: int, R0p, S0p, HR, HS, P, Ts: float, templates: list[Template], *, order: int, objective: str = "slack",
    band_hz: tuple[float, float] | None = None, omega: np.ndarray | None = None, solver: str = "CLARABEL",
) -> YoulaResult:
    """Solve the shaping program for an FIR Q of order ``order`` (order + 1 coefficients)."""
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
        stacked = np.vstack([templates[k].bound(w, Ts) for k in members])
        mask = np.any(np.isfinite(stacked), axis=0)
        if not mask.any():
            continue
        filled = np.where(np.isfinite(stacked[:, mask]), stacked[:, mask], np.inf)
        b = filled.min(axis=0)
        owner = np.array(members)[filled.argmin(axis=0)]
        c0, c1 = affine_terms(function, A, B, d, R0p, S0p, HR, HS, P, w[mask])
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
        f = w / (2 * math.pi * Ts)
        sel = (f >= lo) & (f <= hi)
        if not sel.any():
            raise InputError(f"[design] objective_band_hz {band_hz} holds no grid frequency")
        c0, c1 = affine_terms("Sup" if objective == "min_sup" else "Syp", A, B, d, R0p, S0p, HR, HS, P, w[sel])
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
                probe = youla_shape(A, B, d, R0p, S0p, HR, HS, P, Ts, templates, order=order, objective="slack",
                                    omega=w, solver=solver)
                hint = f"; the binding template is {probe.binding} (slack t = {probe.t:.3g})"
            except ComputationError:
                pass
        raise ComputationError(f"Youla program is {status}{hint}")
    Q = np.asarray(q.value, dtype=float)
    R, S = controller(A, B, d, R0p, S0p, HR, HS, Q)
    return YoulaResult(Q=Q, R=R, S=S, objective=objective, t=None if t is None else float(t.value),
                       value=float(problem.value), status=status,
                       solve_time_s=float(stats_time) if stats_time is not None else elapsed, binding=binding)

