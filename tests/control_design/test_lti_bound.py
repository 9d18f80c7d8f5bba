"""The LTI bound (control_design.lti_bound): a closed-form H∞ optimum, an independently written cone program (cvxpy
on numpy convolution matrices), the Laguerre basis against scipy.signal, the exclusion disc's geometry, and no
fixed-order controller above the bound."""

import math

import numpy as np
import pytest
import scipy.signal
from conftest import DATA

from greybox import ComputationError, InputError
from greybox.control_design.design import design, verification_grid
from greybox.control_design.lti_bound import (
    BoundRow,
    central_from_controller,
    margin_disc,
    modulus_floor,
    plant_bound,
    pointwise_floor,
    spec_bound,
)
from greybox.control_design.spec import load_spec
from greybox.control_design.youla import CentralSolution, basis_matrix


def test_one_unstable_pole_reaches_the_nevanlinna_pick_optimum():
    # y = q⁻¹/(1 − p q⁻¹) u, p = 1.5: in x = q⁻¹, S_yp(0) = 1 and S_yp(1/p) = 0, so min ‖S_yp‖∞ = p (one Blaschke
    # factor), whatever the controller's order
    p = 1.5
    central, _ = CentralSolution.solve([1.0, -p], [1.0], 1, [1.0], Ts=1.0)
    w = verification_grid()
    for pole in (0.0, 0.4):
        bound = plant_bound(central, [BoundRow("Syp", w, 1.0, label="|S_yp|")], order=32, pole=pole)
        assert abs(bound.t_db - 20 * math.log10(p)) < 2e-3, (pole, bound.t_db)
        assert bound.t >= p * (1 - 1e-6)  # never below the optimum: every Q is a real controller
        assert bound.by_order[16] >= bound.by_order[32] * (1 - 1e-9)  # nested bases
    # the optimal Q is a controller: its |S_yp| computed from R, S by numpy reaches the level
    R, S = central.controller(plant_bound(central, [BoundRow("Syp", w, 1.0)], order=32).Q)
    z = np.exp(-1j * w)
    a, qb = 1 - p * z, z
    syp = np.abs(a * np.polyval(S[::-1], z) / (a * np.polyval(S[::-1], z) + qb * np.polyval(R[::-1], z)))
    assert abs(20 * math.log10(syp.max()) - 20 * math.log10(p)) < 2e-3


def test_the_program_matches_an_independent_cvxpy_formulation():
    cp = pytest.importorskip("cvxpy")
    spec = load_spec(DATA / "flexible_transmission.toml")
    plant, M = spec.plant, 12
    P = np.convolve([1, -0.3], [1, -0.3])
    central, bez = CentralSolution.solve(plant.A, plant.B, plant.delay, np.convolve(P, [1, -1.2, 0.5]),
                                         HS=spec.HS, HR=spec.HR, Ts=plant.Ts)
    w = np.linspace(1e-3, math.pi, 600)
    rows = [BoundRow(t.function, w, t.bound(w, plant.Ts), label=t.label) for t in spec.templates]
    ours = plant_bound(central, rows, order=M, method="dense")
    # the same program from scratch: R = H_R(R'0 + A H_S Q), S = H_S(S'0 − q⁻ᵈ B H_R Q) as coefficient matrices,
    # every sensitivity from them on the grid, one cone per point and template
    qB = np.concatenate([np.zeros(plant.delay), plant.B])

    def conv_matrix(c, n):  # c * q for q of n coefficients, as a matrix
        out = np.zeros((len(c) + n - 1, n))
        for k in range(n):
            out[k: k + len(c), k] = c
        return out

    def pad(v, n):
        return np.concatenate([v, np.zeros(n - len(v))])

    HR, HS = spec.HR, spec.HS
    Rq, Sq = conv_matrix(np.convolve(HR, np.convolve(plant.A, HS)), M + 1), \
        -conv_matrix(np.convolve(HS, np.convolve(qB, HR)), M + 1)
    R0, S0 = np.convolve(HR, bez.R_prime), np.convolve(HS, bez.S_prime)
    n = max(Rq.shape[0], Sq.shape[0], R0.size, S0.size)
    Rq, Sq = np.vstack([Rq, np.zeros((n - Rq.shape[0], M + 1))]), np.vstack([Sq, np.zeros((n - Sq.shape[0], M + 1))])
    R0, S0 = pad(R0, n), pad(S0, n)
    E = np.exp(-1j * np.outer(w, np.arange(n)))
    z = np.exp(-1j * w)
    a, b = np.polyval(plant.A[::-1], z), np.polyval(qB[::-1], z)
    Pw = a * (E @ S0) + b * (E @ R0)
    q, t = cp.Variable(M + 1), cp.Variable()
    cons = []
    for tpl in spec.templates:
        bound = tpl.bound(w, plant.Ts)
        keep = np.isfinite(bound)
        num, num_q = {"Syp": (a * (E @ S0), a[:, None] * (E @ Sq)), "Sup": (a * (E @ R0), a[:, None] * (E @ Rq)),
                      "Syr": (b * (E @ R0), b[:, None] * (E @ Rq))}[tpl.function]
        with np.errstate(invalid="ignore"):  # NaN bounds outside the band, dropped by keep
            c0 = (num / Pw / bound)[keep]
            c1 = (num_q / (Pw * bound)[:, None])[keep]
        cons.append(cp.SOC(t * np.ones(keep.sum()), cp.vstack([c1.real @ q + c0.real, c1.imag @ q + c0.imag]), axis=0))
    cp.Problem(cp.Minimize(t), cons).solve(solver="CLARABEL")
    assert abs(ours.t - t.value) < 1e-5 * t.value, (ours.t, t.value)


def test_the_laguerre_basis_is_scipys_laguerre_functions():
    w = np.linspace(0.01, 3.0, 50)
    a = 0.6
    E = basis_matrix(w, 5, a)
    assert np.allclose(E[:, 0], 1.0)
    for k in range(1, 5):
        # √(1 − a²) q⁻¹ (q⁻¹ − a)^{k−1} / (1 − a q⁻¹)^k in powers of q⁻¹ (scipy's freqz convention)
        num = np.convolve([0, math.sqrt(1 - a * a)], _power([-a, 1], k - 1))
        den = _power([1, -a], k)
        _, h = scipy.signal.freqz(num, den, worN=w)
        assert np.allclose(E[:, k], h, atol=1e-12)
    assert np.allclose(basis_matrix(w, 4, 0.0), np.exp(-1j * np.outer(w, np.arange(4))))


def _power(p, k):
    out = np.array([1.0])
    for _ in range(k):
        out = np.convolve(out, p)
    return out


def test_the_margin_disc_keeps_the_loop_outside_the_nyquist_disc():
    gain_db, phase_deg = 8.0, 35.0
    s0, rho = margin_disc(gain_db, phase_deg)
    g, phi = 10 ** (gain_db / 20), math.radians(phase_deg)
    # the S_yp disc's boundary is, in the L plane (L = 1/S − 1), a circle through −1/g centred on the real axis
    edge = s0 + rho * np.exp(1j * np.linspace(0, 2 * math.pi, 400, endpoint=False))
    L = 1 / edge - 1
    centre = (L.real.max() + L.real.min()) / 2
    radius = (L.real.max() - L.real.min()) / 2
    assert np.allclose(np.abs(L - centre), radius, rtol=1e-9)
    assert abs(L.real.max() + 1 / g) < 1e-9
    # a loop crossing the unit circle at 180° − φ is on the disc's edge; closer to −1 (a smaller phase margin) it is
    # excluded (its S_yp outside the S_yp disc), farther it is allowed
    def distance(angle):
        return abs(1 / (1 + np.exp(1j * angle)) - s0) / rho
    assert abs(distance(math.pi - phi) - 1) < 1e-9
    assert distance(math.pi - 0.8 * phi) > 1 and distance(math.pi - 1.3 * phi) < 1
    # the modulus margin is the special case |1 + L| ≥ ΔM
    dm = 0.5
    s0, rho = margin_disc(-20 * math.log10(1 - dm), math.degrees(2 * math.asin(dm / 2)))
    assert abs(s0) < 1e-9 and abs(rho - 1 / dm) < 1e-9
    with pytest.raises(InputError, match="phase margin"):
        margin_disc(1.0, 80.0)


@pytest.mark.slow
def test_no_fixed_order_controller_beats_the_bound_on_the_flexible_transmission():
    spec = load_spec(DATA / "flexible_transmission.toml")
    result = design(spec.__class__(**{**spec.__dict__, "order": 6}))
    bound = spec_bound(spec, order=32)  # each plant from its own pole placement, not from that controller
    for check, own in zip([result.nominal, *result.checks], bound.plants):
        margin = min(-t.worst_db for t in check.templates)
        assert margin <= -own.t_db + 1e-6, (check.name, margin, -own.t_db)
    assert bound.margin_db == min(-p.t_db for p in bound.plants)
    assert result.fixed_order["objective_db"] <= bound.margin_db
    # from the controller itself: Q = 0 is its own value, so each plant's bound is at least what it reaches
    seeded = spec_bound(spec, result.R, result.S, order=16)
    for check, own in zip([result.nominal, *result.checks], seeded.plants):
        assert -own.t_db >= min(-t.worst_db for t in check.templates) - 1e-6
    text = seeded.text()
    assert "LTI bound" in text and "alone" in text and seeded.to_dict()["limiting"] in text


def test_bad_bound_inputs_are_named():
    central, _ = CentralSolution.solve([1.0, -0.5], [1.0], 1, [1.0], Ts=1.0)
    w = np.linspace(0.1, 3, 10)
    with pytest.raises(InputError, match="even"):
        plant_bound(central, [BoundRow("Syp", w, 1.0)], order=5)
    with pytest.raises(InputError, match="objective row"):
        plant_bound(central, [BoundRow("Syp", w, 1.0, objective=False)], order=4)
    with pytest.raises(InputError, match="stabilise"):
        central_from_controller([1.0, -0.5], [1.0], 1, [3.0], [1.0])
    # a hard row that no controller meets: S_yp(∞) = 1 for a delayed plant, so |S_yp| ≤ 0.5 everywhere is infeasible
    fine = verification_grid()
    with pytest.raises(ComputationError, match="LTI bound on plant"):
        plant_bound(central, [BoundRow("Syp", fine, 0.5, objective=False), BoundRow("Sup", fine, 10.0)], order=4)


def test_the_pointwise_floor_is_the_brute_force_minimum_over_t():
    # one frequency, |S_yp| ≤ t·a and |S_up| ≤ t·b: the smallest t for which some T meets both, by a search over T
    central, _ = CentralSolution.solve([1.0, -0.5], [0.4], 1, [1.0, -0.2], Ts=1.0)
    w = np.array([0.7])
    g = abs(0.4 * np.exp(-0.7j) / (1 - 0.5 * np.exp(-0.7j)))
    a, b = 1.6, 0.9
    floor = pointwise_floor(central, [BoundRow("Syp", w, a), BoundRow("Sup", w, b)])
    re, im = np.meshgrid(np.linspace(-0.5, 1.5, 801), np.linspace(-1, 1, 801))
    T = re + 1j * im
    brute = np.min(np.maximum(np.abs(1 - T) / a, np.abs(T) / (g * b)))
    assert abs(floor - brute) < 3e-3 * brute
    # a hard |S_up| ≤ b row: T within b·|G| of 0, so t ≥ (1 − b|G|)/a
    hard = pointwise_floor(central, [BoundRow("Syp", w, a), BoundRow("Sup", w, b, objective=False)])
    assert abs(hard - (1 - b * g) / a) < 1e-9
    # and the program never goes below it
    fine = verification_grid()
    rows = [BoundRow("Syp", fine, a), BoundRow("Sup", fine, b)]
    bound = plant_bound(central, rows, order=16)
    assert bound.t >= bound.floor_t * (1 - 1e-9)
    # the maximum-modulus floor: S_yp = 1 at q⁻¹ = 0 (a delayed loop), so max |S_yp| ≥ 1 and t ≥ 1/a
    assert modulus_floor(central, rows) == pytest.approx(1 / a)
    assert bound.floor_t == max(pointwise_floor(central, rows), 1 / a)
    # no delay in the loop (b0 ≠ 0): S_yp(q⁻¹ = 0) = 1/(1 + b0 r0/s0) is free, no such floor
    direct, _ = CentralSolution.solve([1.0, -0.5], [0.4, 0.2], 0, [1.0, -0.2], Ts=1.0)
    assert modulus_floor(direct, rows) == 0.0
