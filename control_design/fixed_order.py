"""Fixed-order controller optimisation on frequency grids (CasADi + IPOPT, exact derivatives).

A controller family x ↦ (R(x), S(x)) (polynomials in q⁻¹ as CasADi SX coefficient vectors, q⁰ term first) is tuned
for a set of plants q⁻ᵈⁱBᵢ/Aᵢ (the first one nominal). On the unit circle every sensitivity is a ratio of
polynomials affine in the coefficients, so with Pᵢ = Aᵢ S + q⁻ᵈⁱ Bᵢ R the constraints are smooth in x:

- modulus margin ≥ ΔMᵢ on plant i:   |Aᵢ S|² ≤ |Pᵢ|² / ΔMᵢ²          (ΔM = 1/max|S_yp|)
- |S_up| ≤ b on the nominal plant:   |A₀ R|² ≤ b² |P₀|²
- the objective, at the frequencies ω_h:  |S_yp(ω_h)| ≤ τ·ref_h, minimise τ

each side divided by |P|² of the start controller at that frequency, so every row is O(1). ref_h is a reference
|S_yp| (another controller's), so τ in dB is the worst improvement over it across the ω_h. The grids make the
margins approximate between points and say nothing about stability: :func:`fixed_order_design` checks the result on
a fine grid and by the closed-loop roots of every plant, and reports what holds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.errors import ComputationError
from greybox.interrupt import deferred_interrupt, stop_callback
from greybox.polynomials import freq_response
from greybox.rs import closed_loop_polynomial, delayed

__all__ = ["FixedOrderResult", "fixed_order_design", "tustin_lead_lag"]


@dataclass(frozen=True)
class FixedOrderResult:
    """The optimised controller and what holds for it.

    Attributes
    ----------
    x : numpy.ndarray
        The family's parameters.
    R, S : numpy.ndarray
        The controller.
    tau_db : float
        20 log10 τ: the worst |S_yp(ω_h)|/ref_h over the objective frequencies (negative: better than the reference
        everywhere), evaluated from R and S.
    start_tau_db : float
        The same for the start controller.
    feasible : bool
        Every margin and bound holds on the check grid and every plant's closed loop is stable.
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT iterations.
    time_s : float
        Wall time.
    """

    x: np.ndarray
    R: np.ndarray
    S: np.ndarray
    tau_db: float
    start_tau_db: float
    feasible: bool
    status: str
    iterations: int
    time_s: float


def _on_circle(coeffs: ca.SX, omega: np.ndarray) -> tuple[ca.SX, ca.SX]:
    """Re and Im of p(e^{−jω}) = Σ p_k e^{−jωk} for symbolic coefficients p, at every ω (column vectors)."""
    k = np.arange(coeffs.numel())
    C, S = np.cos(np.outer(omega, k)), -np.sin(np.outer(omega, k))
    return ca.mtimes(ca.DM(C), coeffs), ca.mtimes(ca.DM(S), coeffs)


def _cmul(a: np.ndarray, re: ca.SX, im: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(a.re + j a.im)·(re + j im) for numeric complex a (vector) and symbolic re, im."""
    return a.real * re - a.imag * im, a.real * im + a.imag * re


def _levels(plants, R, S, omega):
    """|A S|, |A R| and |P| of every plant at ω for numeric R, S."""
    r, s = freq_response(R, omega), freq_response(S, omega)
    out = []
    for A, B, d in plants:
        a, qb = freq_response(A, omega), freq_response(delayed(B, d), omega)
        out.append((np.abs(a * s), np.abs(a * r), np.abs(a * s + qb * r)))
    return out


def _tau_db(plant, R, S, omega_h, reference):
    a_s, _, p = _levels([plant], R, S, omega_h)[0]
    return float(20 * np.log10(np.max(a_s / p / reference)))


def fixed_order_design(plants: Sequence[tuple], family: Callable[[ca.SX], tuple[ca.SX, ca.SX]], x0: ArrayLike, *,
                       Ts: float, objective_hz: ArrayLike, reference_syp: ArrayLike, modulus_min: Sequence[float],
                       sup_max: float, grid_hz: ArrayLike,
                       lbx: ArrayLike | None = None, ubx: ArrayLike | None = None,
                       check_hz: ArrayLike | None = None, max_iter: int = 300,
                       slack: float = 0.01) -> FixedOrderResult:
    """Minimise the worst |S_yp(ω_h)|/ref_h over ``objective_hz`` under the margins of the module docstring.

    Parameters
    ----------
    plants : sequence of (A, B, d)
        The nominal plant first, then the others (an uncertainty set).
    family : callable
        x (SX, n×1) ↦ (R, S) as SX coefficient column vectors in q⁻¹.
    x0 : array_like
        The start (a controller that meets the constraints, ideally).
    Ts : float
        Sampling period in seconds.
    objective_hz : array_like
        The objective's frequencies (the disc's harmonics).
    reference_syp : array_like
        |S_yp| of the reference controller at ``objective_hz``.
    modulus_min : sequence of float
        ΔM required on each plant (same length as ``plants``).
    sup_max : float
        The bound on |S_up| of the nominal plant (linear, not dB).
    grid_hz : array_like
        Where the margins and the |S_up| bound are imposed.
    lbx, ubx : array_like, optional
        Bounds on x.
    check_hz : array_like, optional
        The fine grid of the final check (20 000 log-spaced points to Nyquist by default).
    max_iter : int
        IPOPT iterations at most.
    slack : float
        The grid constraints are tightened by this fraction (ΔM(1 + slack), b(1 − slack)) so that the margins still
        hold between grid points, where the check takes them as given.

    Returns
    -------
    FixedOrderResult
        The optimum, or the start when IPOPT's point is worse or violates the checks (``status`` says so).

    Raises
    ------
    ComputationError
        When the family does not give R and S.
    """
    t0 = time.perf_counter()
    x0 = np.asarray(x0, dtype=float).ravel()
    n = x0.size
    x = ca.SX.sym("x", n)
    R_sym, S_sym = family(x)
    if R_sym.numel() < 1 or S_sym.numel() < 1:
        raise ComputationError("fixed-order design: the family returned empty polynomials")
    fR, fS = ca.Function("R", [x], [R_sym]), ca.Function("S", [x], [S_sym])
    R0, S0 = np.array(fR(x0)).ravel(), np.array(fS(x0)).ravel()
    w_grid = 2 * math.pi * np.asarray(grid_hz, float) * Ts
    w_obj = 2 * math.pi * np.asarray(objective_hz, float) * Ts
    ref = np.asarray(reference_syp, float).ravel()
    tau = ca.SX.sym("tau")
    rows = []
    Rr, Ri = _on_circle(R_sym, w_grid)
    Sr, Si = _on_circle(S_sym, w_grid)
    levels0 = _levels(plants, R0, S0, w_grid)
    for i, ((A, B, d), dm) in enumerate(zip(plants, modulus_min)):
        a, qb = freq_response(A, w_grid), freq_response(delayed(B, d), w_grid)
        asr, asi = _cmul(a, Sr, Si)
        qbr, qbi = _cmul(qb, Rr, Ri)
        pr, pi = asr + qbr, asi + qbi
        scale = levels0[i][2] ** 2
        P2 = (pr**2 + pi**2) / scale
        rows.append((asr**2 + asi**2) / scale - P2 / (dm * (1 + slack)) ** 2)  # |A S|² ≤ |P|²/ΔM²
        if i == 0:
            arr, ari = _cmul(a, Rr, Ri)
            rows.append((arr**2 + ari**2) / scale - (sup_max * (1 - slack)) ** 2 * P2)  # |A R|² ≤ b²|P|²
    a0, qb0 = (freq_response(v, w_obj) for v in (plants[0][0], delayed(plants[0][1], plants[0][2])))
    Ror, Roi = _on_circle(R_sym, w_obj)
    Sor, Soi = _on_circle(S_sym, w_obj)
    asr, asi = _cmul(a0, Sor, Soi)
    qbr, qbi = _cmul(qb0, Ror, Roi)
    syp2 = (asr**2 + asi**2) / ((asr + qbr) ** 2 + (asi + qbi) ** 2)
    rows.append(syp2 / ref**2 - tau)  # τ bounds the squared ratio
    g = ca.vertcat(*rows)
    start_tau_db = _tau_db(plants[0], R0, S0, w_obj, ref)
    lb = -np.inf * np.ones(n) if lbx is None else np.asarray(lbx, float)
    ub = np.inf * np.ones(n) if ubx is None else np.asarray(ubx, float)
    interrupt = deferred_interrupt()
    stop = stop_callback(n + 1, g.numel(), 0, interrupt)  # kept referenced while IPOPT runs
    solver = ca.nlpsol("fixed_order", "ipopt", {"x": ca.vertcat(x, tau), "f": tau, "g": g},
                       {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
                        "ipopt.tol": 1e-9, "iteration_callback": stop})
    with interrupt:
        sol = solver(x0=np.concatenate([x0, [10 ** (start_tau_db / 10)]]), lbx=np.concatenate([lb, [0.0]]),
                     ubx=np.concatenate([ub, [np.inf]]), ubg=0.0)
    stats = solver.stats()
    xs = np.array(sol["x"]).ravel()[:n]
    R1, S1 = np.array(fR(xs)).ravel(), np.array(fS(xs)).ravel()
    check = np.asarray(check_hz, float) if check_hz is not None else np.logspace(0, math.log10(0.4999 / Ts), 20000)
    w_check = 2 * math.pi * check * Ts

    def violation(R, S) -> str | None:
        """Why (R, S) fails the final check, or None."""
        for i, (A, B, d) in enumerate(plants):
            if not np.all(np.abs(np.roots(closed_loop_polynomial(A, B, d, R, S))) < 1):
                return f"unstable on plant {i}"
        levels = _levels(plants, R, S, w_check)
        for i, ((a_s, _, p), dm) in enumerate(zip(levels, modulus_min)):
            m = float(np.min(p / np.maximum(a_s, 1e-300)))
            if m < dm:
                return f"modulus margin {m:.4f} < {dm:g} on plant {i} between grid points"
        sup = float(np.max(levels[0][1] / levels[0][2]))
        return None if sup <= sup_max else f"|S_up| {20 * math.log10(sup):.2f} dB above its bound"

    status = str(stats.get("return_status"))
    finite = bool(np.all(np.isfinite(xs)))
    tau1 = _tau_db(plants[0], R1, S1, w_obj, ref) if finite else math.inf
    why = violation(R1, S1) if finite else "non-finite parameters"
    if why is None and tau1 < start_tau_db:
        return FixedOrderResult(xs, R1, S1, tau1, start_tau_db, True, status, int(stats.get("iter_count", 0)),
                                time.perf_counter() - t0)
    reason = why or f"its τ {tau1:.3f} dB is not below the start's {start_tau_db:.3f} dB"
    return FixedOrderResult(x0, R0, S0, start_tau_db, start_tau_db, violation(R0, S0) is None,
                            f"{status}; the start kept: IPOPT's point {reason}", int(stats.get("iter_count", 0)),
                            time.perf_counter() - t0)


def tustin_lead_lag(x: ca.SX, *, Ts: float, prewarp_hz: float) -> tuple[ca.SX, ca.SX]:
    """K (s + ω_i)/s · (1 + s/ω_z)/(1 + s/ω_p) · 1/(1 + s/ω_f) by Tustin (s = c(1 − q⁻¹)/(1 + q⁻¹), prewarped at
    ``prewarp_hz``) for x = (ln K, ln ω_i, ln ω_z, ln ω_p, ln ω_f): R and S of degree 3, H_S = 1 − q⁻¹ and H_R = 1 + q⁻¹
    included, normalised so that s0 = 1 (a numeric x gives the same R, S as scipy.signal.bilinear)."""
    wc = 2 * math.pi * prewarp_hz
    c = wc / math.tan(wc * Ts / 2)
    K, wi, wz, wp, wf = (ca.exp(x[k]) for k in range(5))

    def lin(a, b):  # a s + b → (a c + b) + (b − a c) q⁻¹
        return [a * c + b, b - a * c]

    def mul(p, q):
        out = [0] * (len(p) + len(q) - 1)
        for i, pi in enumerate(p):
            for j, qj in enumerate(q):
                out[i + j] = out[i + j] + pi * qj
        return out

    R = mul(mul([K * v for v in lin(1, wi)], lin(1 / wz, 1)), [1, 1])  # the numerator's (1 + q⁻¹): degree 3
    S = mul(mul([c, -c], lin(1 / wp, 1)), lin(1 / wf, 1))
    s0 = S[0]
    return ca.vertcat(*[r / s0 for r in R]), ca.vertcat(*[s / s0 for s in S])
