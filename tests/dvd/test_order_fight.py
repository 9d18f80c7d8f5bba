"""The fair fight's order curve (greybox.dvd.order_fight): the order-N RS class, the padded start, and every row's
margins recomputed independently (numpy on a fine grid, closed-loop roots by np.roots)."""

import json
import math

import casadi as ca
import numpy as np
import pytest
from conftest import DATA, ROOT

from greybox.control_design.order_design import padded_controller
from greybox.dvd.order_fight import HR, HS, family_parameters, reflection_coefficients, rs_family
from greybox.dvd.study import _rs3_family


def _evaluate(family, n, x):
    xs = ca.SX.sym("x", n)
    f = ca.Function("f", [xs], list(family(xs)))
    return [np.array(v).ravel() for v in f(x)]


def test_order_3_family_is_the_fair_fights_rs3_family():
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.standard_normal(5) * 10
        for a, b in zip(_evaluate(_rs3_family, 5, x), _evaluate(rs_family(3), 5, x)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("order", [1, 2, 4, 6, 8])
def test_family_has_the_fixed_parts_and_its_parameters_round_trip(order):
    """R(−1) = 0, S(1) = 0, s0 = 1 (numpy polyval); family_parameters inverts the family; stable_s gives a stable S'."""
    rng = np.random.default_rng(order)
    for stable in (False, True):
        x = rng.standard_normal(2 * order - 1)
        R, S = _evaluate(rs_family(order, stable_s=stable), x.size, x)
        assert R.size == S.size == order + 1 and S[0] == 1.0
        assert abs(np.polyval(R[::-1], -1.0)) < 1e-12 and abs(np.polyval(S[::-1], 1.0)) < 1e-12
        np.testing.assert_allclose(family_parameters(R, S, stable_s=stable), x, atol=1e-10)
        if stable and order > 1:
            Sp = np.polydiv(S[::-1], HS[::-1])[0][::-1]  # S' in q⁻¹
            assert np.max(np.abs(np.roots(Sp))) < 1


def test_reflection_coefficients_closed_form_and_unstable_refused():
    # 1 + a1 q⁻¹ + a2 q⁻²: k2 = a2, k1 = a1/(1 + a2) (Levinson's step-down by hand)
    a1, a2 = -1.2, 0.5
    np.testing.assert_allclose(reflection_coefficients(np.array([1.0, a1, a2])), [a1 / (1 + a2), a2], rtol=1e-14)
    with pytest.raises(ValueError, match="outside"):
        reflection_coefficients(np.array([1.0, -2.5, 1.0]))  # roots 2 and 0.5


def _plants():
    A = np.array([1.0, -1.6, 0.8])
    return [(A, np.array([0.0, 0.1, 0.05]), 1), (A, np.array([0.0, 0.13, 0.06]), 1),
            (np.array([1.0, -1.5, 0.7]), np.array([0.0, 0.08, 0.05]), 1)]


def _closed_loop_roots(A, B, d, R, S):
    """Roots in z of P = A S + q⁻ᵈ B R (B with its q⁰ term first, as the package keeps it)."""
    AS, qBR = np.convolve(A, S), np.convolve(np.concatenate([np.zeros(d), B]), R)
    n = max(AS.size, qBR.size)
    return np.roots(np.pad(AS, (0, n - AS.size)) + np.pad(qBR, (0, n - qBR.size)))


def test_padded_controller_is_the_same_controller_with_one_more_closed_loop_pole():
    """R(1 + c q⁻¹)/S(1 + c q⁻¹) has the frequency response of R/S; the closed-loop roots gain −c (numpy)."""
    R = np.convolve(HR, [0.1, -0.075])  # stabilises the three plants (roots within 0.971)
    S = np.convolve(HS, [1.0, -0.5])
    plants = _plants()
    c, size, Rc, Sc, Rt, St = padded_controller(R, S, plants, HR=HR, HS=HS, rng=np.random.default_rng(3))
    assert 0.2 <= abs(c) <= 0.6 and size is not None
    z = np.exp(1j * np.linspace(1e-3, math.pi, 4001))
    k = lambda R, S: np.polyval(R[::-1], 1 / z) / np.polyval(S[::-1], 1 / z)  # noqa: E731
    np.testing.assert_allclose(k(Rc, Sc), k(R, S), rtol=1e-12)
    np.testing.assert_allclose(k(Rt, St), k(R, S), rtol=1e-4)  # perturbed by 1e-5 relative
    for A, B, d in plants:
        before = np.sort_complex(np.concatenate([_closed_loop_roots(A, B, d, R, S), [-c]]))
        np.testing.assert_allclose(np.sort_complex(_closed_loop_roots(A, B, d, Rc, Sc)), before, atol=1e-8)
        assert np.max(np.abs(_closed_loop_roots(A, B, d, Rt, St))) < 1


def _independent_margins(A, B, d, R, S, Ts, n=400_000):
    """Stability, ΔM = min|1 + L|, gain, phase and delay margins from L = q⁻ᵈBR/(AS) on a dense linear grid (numpy
    only: sign changes, linear interpolation of the crossing)."""
    w = np.linspace(1e-5 * math.pi, math.pi, n)
    zi = np.exp(-1j * w)
    L = (zi ** d * np.polyval(B[::-1], zi) * np.polyval(R[::-1], zi)
         / (np.polyval(A[::-1], zi) * np.polyval(S[::-1], zi)))
    modulus = float(np.min(np.abs(1 + L)))
    g = np.abs(L) - 1
    idx = np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]
    pms, delays = [], []
    for i in idx:
        t = g[i] / (g[i] - g[i + 1])
        wc, Lc = w[i] + t * (w[i + 1] - w[i]), L[i] + t * (L[i + 1] - L[i])
        pm = (math.degrees(math.pi + np.angle(Lc)) + 180.0) % 360.0 - 180.0
        pms.append(pm)
        if pm > 0:
            delays.append(math.radians(pm) / (wc / Ts))
    im = L.imag
    gains = []
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        t = im[i] / (im[i] - im[i + 1])
        Lp = L[i] + t * (L[i + 1] - L[i])
        if Lp.real < 0:
            gains.append(abs(20 * math.log10(abs(Lp.real))))
    if L[-1].real < 0:
        gains.append(abs(20 * math.log10(abs(L[-1].real))))
    stable = bool(np.max(np.abs(_closed_loop_roots(A, B, d, R, S))) < 1)
    return {"stable": stable, "modulus": modulus, "gain_db": min(gains) if gains else None,
            "phase_deg": min(pms, key=abs) if pms else None, "delay_s": min(delays) if delays else None}


def _check_rows_against_independent_margins(rows, plants, Ts, harmonics_hz, reference_syp):
    previous = None
    for row in rows:
        R, S = np.asarray(row["R"]), np.asarray(row["S"])
        assert R.size == S.size == row["order"] + 1
        ms = [_independent_margins(A, B, d, R, S, Ts) for A, B, d in plants]
        assert all(m["stable"] for m in ms) == row["worst"]["stable"] and row["feasible"]
        for scope, values in (("nominal", ms[:1]), ("worst", ms)):
            assert row[scope]["modulus"] == pytest.approx(min(m["modulus"] for m in values), rel=1e-5)
            assert row[scope]["gain_db"] == pytest.approx(min(m["gain_db"] for m in values), abs=1e-3)
            assert row[scope]["phase_deg"] == pytest.approx(min(m["phase_deg"] for m in values), abs=1e-3)
            assert row[scope]["delay_s"] == pytest.approx(min(m["delay_s"] for m in values), rel=1e-4)
        A, B, d = plants[0]
        zi = np.exp(-2j * math.pi * np.asarray(harmonics_hz) * Ts)
        a_s = np.polyval(A[::-1], zi) * np.polyval(S[::-1], zi)
        syp = np.abs(a_s / (a_s + zi ** d * np.polyval(B[::-1], zi) * np.polyval(R[::-1], zi)))
        assert row["tau_db"] == pytest.approx(float(np.max(20 * np.log10(syp / reference_syp))), abs=1e-6)
        if previous is not None:  # never worse with the order
            assert row["tau_db"] <= previous["tau_db"] + 1e-6  # dB: the padding, recomputed
            assert row["vs_best_db"] >= previous["vs_best_db"] - 1e-6
        previous = row


def _focus_plants(radial=False):
    from greybox.dvd.actuator import uncertainty_set
    from greybox.dvd.case_study import setup

    chosen = setup(DATA / "dvd_pickup.toml", loop="radial" if radial else "focus")
    cfg, loop = chosen.config, chosen.loop
    thetas = uncertainty_set(loop.actuator, cfg.uncertainty_box, points=cfg["robustness"]["points"])
    return chosen, [loop.design_plant()] + [loop.design_plant(t) for t in thetas[1:]]


@pytest.mark.slow
def test_curve_on_the_focus_loop_never_worse_and_its_margins_recomputed():
    """A short curve (orders 3..5, three plants, K_act's own margins as the matched problem, K_act as the order-3
    start): never worse with the order, every row's margins and τ recomputed with numpy."""
    from greybox.control_design.fixed_order import fixed_order_design
    from greybox.control_design.sensitivity import Loop
    from greybox.dvd.controllers import loop_margins
    from greybox.dvd.order_fight import matched_bound, matched_order_curve

    setup, plants = _focus_plants()
    plants = plants[:3]
    loop, K = setup.loop, setup.standard.controller
    Ts = loop.Ts
    harmonics = np.array([15.0 * k for k in range(1, 5)])
    w_h = 2 * math.pi * harmonics * Ts
    A, B, d = plants[0]
    ref = np.abs(Loop(A, B, d, K.R, K.S, Ts).response("Syp", w_h))
    rows = [loop_margins(*p, K.R, K.S, Ts) for p in plants]
    sup = float(np.max(np.abs(Loop(A, B, d, K.R, K.S, Ts).response("Sup", np.linspace(1e-4, math.pi, 20000)))))
    worst = lambda key: min(getattr(m, key) for m in rows)  # noqa: E731
    problem = dict(Ts=Ts, objective_hz=harmonics, reference_syp=ref, modulus_min=[rows[0].modulus] + [worst("modulus")] * 2,
                   sup_max=2 * sup, grid_hz=np.logspace(2, math.log10(0.499 / Ts), 150),
                   gain_margin_min_db=[rows[0].gain_db] + [worst("gain_db")] * 2,
                   phase_margin_min_deg=[rows[0].phase_deg] + [worst("phase_deg")] * 2,
                   delay_margin_min_s=[rows[0].delay_s] + [worst("delay_s")] * 2)
    start = fixed_order_design(plants, rs_family(3), family_parameters(K.R, K.S), **problem, max_iter=100)
    assert start.feasible
    curve = matched_order_curve(plants, problem, start, orders=[3, 4, 5], harmonics_hz=harmonics, reference_syp=ref,
                                best_relative_db=np.zeros(harmonics.size))
    assert [r["order"] for r in curve] == [3, 4, 5]
    _check_rows_against_independent_margins(curve, plants, Ts, harmonics, ref)
    for row in curve[1:]:
        if "as it is" in row["from"]:  # the padding kept: the previous row's controller, one order up
            assert row["tau_db"] == pytest.approx(curve[row["order"] - 4]["tau_db"], abs=1e-6)
    # the LTI bound: Q = 0 (the start itself) is in the basis, the relaxation drops rows, the bases are nested
    bound = matched_bound(plants, problem, start.R, start.S, order=16)
    relaxed, discs = bound["relaxed"], bound["with_discs"]
    assert relaxed["tau_db"] <= discs["tau_db"] + 1e-3 <= curve[0]["tau_db"] + 2e-3
    for b in (relaxed, discs):
        assert b["by_order_db"]["16"] <= b["by_order_db"]["8"] + 1e-3


def _case_study():
    path = ROOT / "docs" / "dvd_case_study" / "case_study.json"
    return json.loads(path.read_text())


@pytest.mark.parametrize("radial", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["focus", "radial"])
def test_the_reported_curve_rows_recomputed(radial):
    """The committed case study's order curves: every row's margins, τ and the never-worse property checked against
    numpy on the plants rebuilt from the configuration."""
    from greybox.control_design.sensitivity import Loop

    data = _case_study()
    ff = data["radial"]["fair_fight"] if radial else data["fair_fight"]
    assert "order_curve" in ff, "the case study JSON predates the order curve"
    setup, plants = _focus_plants(radial)
    K = setup.standard.controller
    A, B, d = plants[0]
    Ts = setup.loop.Ts
    harmonics = np.asarray(ff["harmonics_hz"])
    ref = np.abs(Loop(A, B, d, K.R, K.S, Ts).response("Syp", 2 * math.pi * harmonics * Ts))
    _check_rows_against_independent_margins(ff["order_curve"], plants, Ts, harmonics, ref)
    best = next(c for c in ff["controllers"] if c["name"] == "K_act_best")
    for row in ff["order_curve"]:
        assert row["vs_best_db"] == pytest.approx(min(b - r for b, r in zip(best["relative_db"], row["relative_db"])))


def test_the_reports_verdict_is_computed_from_the_curve():
    from greybox.dvd.report import _order_curve

    margins = {"nominal": {"modulus": 0.5, "gain_db": 10.0, "phase_deg": 30.0, "delay_s": 4e-5},
               "worst": {"modulus": 0.3, "gain_db": 6.0, "phase_deg": 17.0, "delay_s": 2e-5, "stable": True}}
    best = {"name": "K_act_best", **margins}
    row = lambda order, vs, **kw: {"order": order, "tau_db": -9 - vs, "vs_best_db": vs, "feasible": True,  # noqa: E731
                                   "from": "the padded optimum perturbed, refined", **margins, **kw}
    ff = {"time_s": {"order_curve": 1.0}, "order_curve": [row(3, 0.08), row(4, 0.5), row(5, 0.9)]}
    assert "not met: the best, order 5, is 0.90 dB below K_act_best at its worst harmonic and misses by 0.10 dB" \
        in _order_curve(ff, best)[-1]
    lower = {**margins, "worst": {**margins["worst"], "phase_deg": 16.0}}
    ff["order_curve"] += [row(6, 1.2, **lower), row(7, 1.3)]
    assert "met from order 7, 1.30 dB below K_act_best" in _order_curve(ff, best)[-1]


@pytest.mark.parametrize("radial", [False, True], ids=["focus", "radial"])
def test_the_fair_fights_constraint_sentence_names_who_misses_them(radial):
    """K_act (the rule's tuning) is not optimised: the report must not say it meets the others' margins when its
    worst ΔM is below the grid's bound (focus: 0.288 < 0.29); the committed page carries the same sentence."""
    from greybox.dvd.report import _fair_fight

    data = _case_study()
    ff = data["radial"]["fair_fight"] if radial else data["fair_fight"]
    c = ff["constraints"]
    first = _fair_fight(ff, "TE" if radial else "e_F")[0]
    opening = first[:first.index("K_RS3's own")]
    misses = [x["name"] for x in ff["controllers"]
              if x["nominal"]["modulus"] < c["modulus_min"] or x["worst"]["modulus"] < c["box_modulus_min"]]
    assert misses == ([] if radial else ["K_act"])
    for name in misses:
        assert f"except {name} (the rule's tuning" in opening
    if not misses:
        assert opening.startswith("Every controller below is held")
    assert opening in (ROOT / "docs" / "dvd_case_study.md").read_text()
