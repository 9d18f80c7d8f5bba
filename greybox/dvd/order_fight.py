"""The fair fight's matched refinement at every order: the order-versus-performance curve of the RS class.

At order N the class is R = (1 + q⁻¹) R' with deg R' = N − 1 and S = (1 − q⁻¹) S' with S' monic of degree N − 1
(:func:`rs_family`; N = 3 is K_RS3's class). Each order is solved by
:func:`greybox.control_design.fixed_order.fixed_order_design` under the matched problem of
:func:`greybox.dvd.study.fair_fight` (K_act_best's nominal and worst-case modulus, gain, phase and delay margins, the
|S_up| bound, stability on every plant), started from the order-(N − 1) optimum padded as R·(1 + c q⁻¹),
S·(1 + c q⁻¹) (the same controller, with a closed-loop pole at −c) and perturbed while every plant stays stable
(:func:`greybox.control_design.order_design.padded_controller`). From order 4 on, S' is parameterised by its
reflection coefficients (always stable, so a factor common to R and S is a stable closed-loop pole) and each solve
is held in a box around its start (a trust region): both were needed, as measured (the docstring of
:func:`matched_order_curve`). The unperturbed padding is a candidate as it is (checked by the same program's final
check, :func:`~greybox.control_design.fixed_order.fixed_order_check`), so the curve never gets worse with the
order. Each order is a local optimum of its class (stable S', near its start), not a bound on what the order can do.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from greybox.control_design.fixed_order import FixedOrderResult, fixed_order_check, fixed_order_design
from greybox.control_design.order_design import padded_controller
from greybox.control_design.reduction import divide_exact
from greybox.control_design.sensitivity import Loop

from .controllers import loop_margins

__all__ = ["HR", "HS", "rs_family", "reflection_coefficients", "family_parameters", "margins_entry", "matched_order_curve",
           "matched_bound"]

HR = np.array([1.0, 1.0])  # the (1 + q⁻¹) of R: zero gain at Nyquist
HS = np.array([1.0, -1.0])  # the integrator of S


def rs_family(order: int, *, stable_s: bool = False) -> Callable:
    """The order-N RS class as a :func:`~greybox.control_design.fixed_order.fixed_order_design` family.

    Parameters
    ----------
    order : int
        N ≥ 1: R = (1 + q⁻¹)(r'_0 + … + r'_{N−1} q⁻⁽ᴺ⁻¹⁾), S = (1 − q⁻¹)(1 + s'_1 q⁻¹ + … + s'_{N−1} q⁻⁽ᴺ⁻¹⁾).
    stable_s : bool
        False: x = (r'_0, …, r'_{N−1}, s'_1, …, s'_{N−1}), N = 3 being K_RS3's class. True: S' by its reflection
        coefficients k_i = tanh z_i (Levinson's step-up recursion), x = (r'_0, …, r'_{N−1}, z_1, …, z_{N−1}): every
        S' is stable, so a factor common to R and S (which the frequency-domain rows cannot see) is a stable
        closed-loop pole. The coefficients allow an unstable near-cancelling pair, and IPOPT was measured to end
        there from a padded start.

    Returns
    -------
    callable
        x (SX, 2N − 1) ↦ (R, S) as SX columns of N + 1 coefficients.
    """
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    n = int(order)

    def family(x):
        import casadi as ca

        r = [x[k] for k in range(n)]
        if stable_s:
            s = [1]
            for k in range(n - 1):  # step-up: a ← [a, 0] + k_i [0, reversed(a)]
                ki = ca.tanh(x[n + k])
                s = [(s[j] if j < len(s) else 0) + ki * (s[len(s) - j] if j >= 1 else 0) for j in range(len(s) + 1)]
        else:
            s = [1] + [x[n + k] for k in range(n - 1)]
        R = [(r[k] if k < n else 0) + (r[k - 1] if k >= 1 else 0) for k in range(n + 1)]
        S = [(s[k] if k < n else 0) - (s[k - 1] if k >= 1 else 0) for k in range(n + 1)]
        return ca.vertcat(*R), ca.vertcat(*S)

    return family


def reflection_coefficients(a: np.ndarray) -> np.ndarray:
    """k_1, …, k_m of a monic polynomial 1 + a_1 q⁻¹ + … + a_m q⁻ᵐ (Levinson's step-down recursion; the inverse of
    :func:`rs_family`'s step-up): all |k_i| < 1 exactly when every root lies inside the unit circle.

    Raises
    ------
    ValueError
        When a |k_i| ≥ 1 (a root on or outside the unit circle).
    """
    a = np.asarray(a, float) / a[0]
    out = []
    while a.size > 1:
        k = a[-1]
        if not abs(k) < 1:
            raise ValueError(f"S' has a root on or outside the unit circle (reflection coefficient {k:.6g})")
        out.append(k)
        a = (a[:-1] - k * a[:0:-1]) / (1 - k * k)
    return np.array(out[::-1])


def family_parameters(R: np.ndarray, S: np.ndarray, *, stable_s: bool = False) -> np.ndarray:
    """x of :func:`rs_family` for a controller with the fixed parts: R' = R/(1 + q⁻¹) and S' = S/(1 − q⁻¹), both
    divided by s'_0 (the same controller with S' monic).

    Parameters
    ----------
    R, S : numpy.ndarray
        The controller, of equal degree N, q⁰ term first.
    stable_s : bool
        As :func:`rs_family` (S' must then be stable).

    Returns
    -------
    numpy.ndarray
        2N − 1 parameters.
    """
    Rp = divide_exact(np.asarray(R, float), HR, name="R", factor="1 + q⁻¹")
    Sp = divide_exact(np.asarray(S, float), HS, name="S", factor="1 − q⁻¹")
    tail = np.arctanh(reflection_coefficients(Sp)) if stable_s else Sp[1:] / Sp[0]
    return np.concatenate([Rp / Sp[0], tail])


def margins_entry(rows: Sequence) -> dict:
    """Nominal margins (``rows[0]``) and the worst over every plant, JSON-ready (an infinite margin is None).

    Parameters
    ----------
    rows : sequence of Margins
        :func:`~greybox.dvd.controllers.loop_margins` of each plant, the nominal one first.

    Returns
    -------
    dict
        ``nominal`` and ``worst`` (modulus, gain_db, phase_deg, delay_s; ``worst`` also ``stable``).
    """
    fin = lambda v: v if math.isfinite(v) else None  # noqa: E731
    return {"nominal": {"modulus": rows[0].modulus, "gain_db": fin(rows[0].gain_db), "phase_deg": fin(rows[0].phase_deg),
                        "delay_s": fin(rows[0].delay_s)},
            "worst": {"stable": all(m.stable for m in rows), "modulus": min(m.modulus for m in rows),
                      "gain_db": fin(min(m.gain_db for m in rows)), "phase_deg": fin(min(m.phase_deg for m in rows)),
                      "delay_s": fin(min(m.delay_s for m in rows))}}


_CHECK_KEYS = ("Ts", "modulus_min", "sup_max", "check_hz", "gain_margin_min_db", "phase_margin_min_deg",
               "delay_margin_min_s")


def matched_order_curve(plants: Sequence[tuple], problem: dict, start: FixedOrderResult, *, orders: Sequence[int],
                        harmonics_hz: Sequence[float], reference_syp: np.ndarray, best_relative_db: Sequence[float],
                        start_time_s: float = 0.0, start_status: str | None = None, seed: int = 0,
                        perturbation: float = 1e-7, box: float = 0.1, box_z: float = 0.5,
                        max_iter: int = 100) -> list[dict]:
    """The matched refinement at every order, each from the previous order's optimum padded.

    Parameters
    ----------
    plants : sequence of (A, B, d)
        The nominal plant first, then the uncertainty grid's.
    problem : dict
        The keyword arguments of :func:`~greybox.control_design.fixed_order.fixed_order_design` (Ts, objective,
        reference, margins, grids) of the matched refinement.
    start : FixedOrderResult
        The order-``orders[0]`` result (the fair fight's matched refinement at order 3).
    orders : sequence of int
        Consecutive increasing orders, the first one ``start``'s.
    harmonics_hz : sequence of float
        The objective's harmonics.
    reference_syp : numpy.ndarray
        |S_yp| of K_act at the harmonics (the row's ``relative_db`` is against it).
    best_relative_db : sequence of float
        K_act_best's |S_yp| relative to K_act at each harmonic, dB: ``vs_best_db`` is the smallest of
        best − row over the harmonics (positive: below K_act_best at every harmonic).
    start_time_s, start_status : optional
        What the first row reports as its time and status (``start``'s own when None).
    seed : int
        The perturbations' seed (order N draws with seed + N).
    perturbation : float
        The relative perturbation of the padded coefficients (halved until every plant is stable). R' is large and
        ill-conditioned here (|r'| ~ 50 with near-double roots): 1e-5 moved τ by up to 0.06 dB and left the start
        outside the margins, 1e-7 does not.
    box : float
        Each r'_k stays within ± ``box``·|r'_k| of the start (the largest |r'_k| × 1e-3 at least), and each
        reflection coefficient's z_k within ± ``box_z`` (each s'_k within ± ``box``·|s'_k| when the start's S' is
        not stable and S' is searched by its coefficients): a trust region. Without it IPOPT was measured to end at
        points unstable on the nominal plant (a near-cancelling pole pair of S' and zero of R at Nyquist, its
        closed-loop pole just outside the unit circle, invisible to the frequency rows).
    box_z : float
        See ``box``.
    max_iter : int
        IPOPT's iterations per solve.

    Returns
    -------
    list of dict
        Per order: ``order``, ``R``, ``S``, ``tau_db`` (worst vs K_act), ``relative_db``, ``vs_best_db``, the
        margins (:func:`margins_entry`), ``feasible``, ``status``, ``from`` (which start the row keeps), ``c``
        and ``perturbation`` (the padding), ``time_s`` (the order's solves and checks).
    """
    orders = [int(o) for o in orders]
    if any(b != a + 1 for a, b in zip(orders, orders[1:])) or start.R.size - 1 != orders[0]:
        raise ValueError(f"orders must be consecutive from the start's order {start.R.size - 1}, got {orders}")
    A, B, d = plants[0]
    Ts = problem["Ts"]
    w_h = 2 * math.pi * np.asarray(harmonics_hz, float) * Ts
    best_rel = np.asarray(best_relative_db, float)

    def row(order, result, how, time_s, **extra):
        rel = 20 * np.log10(np.abs(Loop(A, B, d, result.R, result.S, Ts).response("Syp", w_h)) / reference_syp)
        margins = [loop_margins(Ap, Bp, dp, result.R, result.S, Ts) for Ap, Bp, dp in plants]
        return {"order": order, "R": result.R.tolist(), "S": result.S.tolist(), "tau_db": float(np.max(rel)),
                "relative_db": rel.tolist(), "vs_best_db": float(np.min(best_rel - rel)), **margins_entry(margins),
                "feasible": bool(result.feasible), "status": result.status, "from": how, "time_s": time_s, **extra}

    rows = [row(orders[0], start, "the fair fight's matched refinement", start_time_s,
                **({"status": start_status} if start_status is not None else {}), c=None, perturbation=None)]
    kept = start
    for order in orders[1:]:
        t0 = time.perf_counter()
        c, size, Rc, Sc, Rt, St = padded_controller(kept.R, kept.S, plants, HR=HR, HS=HS,
                                                    rng=np.random.default_rng(seed + order), size=perturbation)
        try:  # S' by its reflection coefficients while the start's S' is stable, by its coefficients otherwise
            stable = True
            x0 = family_parameters(Rt, St, stable_s=True)
        except ValueError:
            stable = False
            x0 = family_parameters(Rt, St)
        r_abs = np.abs(x0[:order])
        tail = box_z * np.ones(order - 1) if stable else box * np.maximum(np.abs(x0[order:]), 1e-3)
        half = np.concatenate([box * np.maximum(r_abs, 1e-3 * r_abs.max()), tail])
        solved = fixed_order_design(plants, rs_family(order, stable_s=stable), x0, **problem, lbx=x0 - half,
                                    ubx=x0 + half, max_iter=max_iter)
        if solved.feasible and (solved.tau_db < kept.tau_db or not kept.feasible):
            how = ("the padded optimum perturbed (IPOPT's point rejected)" if "the start kept" in solved.status
                   else "the padded optimum perturbed, refined")
            kept = solved
        else:  # the padding itself: the previous optimum, checked again at this order
            why = fixed_order_check(plants, Rc, Sc, **{k: problem[k] for k in _CHECK_KEYS if k in problem})
            kept = dataclasses.replace(kept, x=family_parameters(Rc, Sc, stable_s=stable), R=Rc, S=Sc,
                                       feasible=why is None, status=solved.status)
            how = f"the order-{order - 1} optimum padded, as it is"
        rows.append(row(order, kept, how, time.perf_counter() - t0, status=solved.status, c=float(c),
                        perturbation=size))
    return rows


def matched_bound(plants: Sequence[tuple], problem: dict, R: np.ndarray, S: np.ndarray, *, order: int = 32,
                  pole: float = 0.9) -> dict:
    """The LTI bound of the matched problem's convex relaxation (:mod:`greybox.control_design.lti_bound`): the
    smallest τ = max_h |S_yp(ω_h)|/ref_h over every stable Youla parameter (a Laguerre basis) around (R, S), with the
    fixed parts 1 + q⁻¹ and 1 − q⁻¹, on the nominal plant alone (the objective is there only).

    Two programs: ``relaxed`` holds the nominal modulus margin and the |S_up| bound (on the verification grid): every
    controller of the matched problem meets them, so no controller of any order beats its τ (up to the basis'
    convergence). ``with_discs`` also holds the gain and phase margins by their exclusion disc
    (:func:`~greybox.control_design.lti_bound.margin_disc`) and the delay margin by its |S_yr| template: conservative
    sets, so its τ bounds the problem with those sets, not with the exact margins.

    Parameters
    ----------
    plants : sequence of (A, B, d)
        The nominal plant first (the others are not used).
    problem : dict
        The matched problem (:func:`matched_order_curve`).
    R, S : numpy.ndarray
        A controller that stabilises the nominal plant (the central solution).
    order : int
        The basis order M (reported at M/2 and M).
    pole : float
        The Laguerre pole.

    Returns
    -------
    dict
        ``relaxed`` and ``with_discs`` (:meth:`~greybox.control_design.lti_bound.PlantBound.to_dict`, ``tau_db``
        = t in dB, None when the program could not be built), ``order``, ``pole``.
    """
    from greybox.control_design.design import verification_grid
    from greybox.control_design.lti_bound import BoundRow, central_from_controller, margin_disc, plant_bound
    from greybox.errors import GreyboxError

    A, B, d = plants[0]
    Ts = problem["Ts"]
    central = central_from_controller(A, B, d, R, S, HR=HR, HS=HS, Ts=Ts)
    w = verification_grid()
    w_h = 2 * math.pi * np.asarray(problem["objective_hz"], float) * Ts
    rows = [BoundRow("Syp", w_h, np.asarray(problem["reference_syp"], float), label="the harmonics"),
            BoundRow("Syp", w, 1 / problem["modulus_min"][0], objective=False, label="modulus margin"),
            BoundRow("Sup", w, problem["sup_max"], objective=False, label="|S_up| bound")]
    out = {"order": order, "pole": pole}
    extra = []
    try:
        s0, rho = margin_disc(problem["gain_margin_min_db"][0], problem["phase_margin_min_deg"][0])
        extra.append(BoundRow("Syp", w, rho, objective=False, center=s0, label="gain and phase margin disc"))
    except (GreyboxError, KeyError):
        pass
    delay = problem.get("delay_margin_min_s", [0.0])[0]
    if delay > 0:
        gap = np.abs(1 - np.exp(-1j * w * delay / Ts))
        extra.append(BoundRow("Syr", w, np.where(gap > 0, 1 / np.maximum(gap, 1e-300), np.inf), objective=False,
                              label="delay margin template"))
    for name, these in (("relaxed", rows), ("with_discs", rows + extra)):
        try:
            bound = plant_bound(central, these, order=order, pole=pole, name="nominal plant")
            out[name] = {**bound.to_dict(), "tau_db": bound.t_db,
                         "by_order_db": {str(k): 20 * math.log10(v) for k, v in sorted(bound.by_order.items())}}
        except GreyboxError as error:
            out[name] = {"tau_db": None, "error": str(error)}
    return out
