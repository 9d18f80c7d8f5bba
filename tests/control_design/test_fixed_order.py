"""Fixed-order controller optimisation (control_design.fixed_order) on the DVD focus loop, coarse versions.

References: a brute-force grid over the lead-lag's five parameters on the same coarse problem (the optimum may not be
worse than the best grid point); scipy.signal.bilinear for the Tustin lead-lag; the Youla-and-reduction K_RS3 as the
start that the refinement may never worsen; margins recomputed independently from R and S.
"""

import itertools
import math

import casadi as ca
import numpy as np
import pytest
import scipy.signal as sig
from conftest import DATA

from greybox.control_design.fixed_order import fixed_order_design, tustin_lead_lag
from greybox.control_design.sensitivity import Loop
from greybox.dvd.actuator import load_actuator, uncertainty_set
from greybox.dvd.controllers import designed_controller, standard_controller
from greybox.dvd.focus_loop import FocusLoop
from greybox.dvd.optics import SCurveModel

HARMONICS = np.array([15.0, 30.0, 45.0, 60.0])


@pytest.fixture(scope="module")
def problem():
    loop = FocusLoop(load_actuator(DATA / "dvd_focus_actuator.toml"), SCurveModel("gaussian"))
    A, B, d = loop.design_plant()
    Ts = loop.Ts
    corners = [t for t in uncertainty_set(loop.actuator, {"f0_hz": 0.2, "sens_mm_per_V": 0.3}, points=2)]
    plants = [(A, B, d)] + [loop.design_plant(t) for t in corners]
    std = standard_controller(A, B, d, Ts)
    ref = np.abs(Loop(A, B, d, std.controller.R, std.controller.S, Ts).response("Syp", 2 * np.pi * HARMONICS * Ts))
    info = std.continuous
    x_act = np.log([info["K"], *(2 * np.pi * info[k] for k in ("f_i_hz", "f_z_hz", "f_p_hz", "f_f_hz"))])
    grid = np.logspace(2, math.log10(0.499 / Ts), 80)
    return dict(loop=loop, plants=plants, Ts=Ts, std=std, ref=ref, x_act=x_act, grid=grid,
                mods=[0.5] + [0.25] * (len(plants) - 1), sup=10 ** (36.2 / 20))


def worst_ratio_db(p, R, S):
    A, B, d = p["plants"][0]
    syp = np.abs(Loop(A, B, d, R, S, p["Ts"]).response("Syp", 2 * np.pi * HARMONICS * p["Ts"]))
    return float(20 * np.log10(np.max(syp / p["ref"])))


def meets(p, R, S, grid_hz):
    w = 2 * np.pi * grid_hz * p["Ts"]
    for (A, B, d), dm in zip(p["plants"], p["mods"]):
        loop = Loop(A, B, d, R, S, p["Ts"])
        if not loop.is_stable() or np.min(np.abs(1 + loop.open_loop(w))) < dm:
            return False
    A, B, d = p["plants"][0]
    return float(np.max(np.abs(Loop(A, B, d, R, S, p["Ts"]).response("Sup", w)))) <= p["sup"]


def test_tustin_lead_lag_is_scipy_bilinear(problem):
    p = problem
    x = ca.SX.sym("x", 5)
    R, S = (ca.Function("f", [x], [v]) for v in tustin_lead_lag(x, Ts=p["Ts"], prewarp_hz=2000.0))
    np.testing.assert_allclose(np.array(R(p["x_act"])).ravel(), p["std"].controller.R, rtol=1e-10)
    np.testing.assert_allclose(np.array(S(p["x_act"])).ravel(), p["std"].controller.S, rtol=1e-10, atol=1e-12)
    K, wi, wz, wp, wf = np.exp(p["x_act"])
    num = K * np.polymul([1.0, wi], [1 / wz, 1.0])
    den = np.polymul(np.polymul([1.0, 0.0], [1 / wp, 1.0]), [1 / wf, 1.0])
    wc = 2 * math.pi * 2000.0
    b, a = sig.bilinear(num, den, fs=wc / math.tan(wc * p["Ts"] / 2) / 2)
    np.testing.assert_allclose(np.array(R(p["x_act"])).ravel(), b / a[0], rtol=1e-9)


@pytest.mark.slow
def test_best_tuned_lead_lag_is_no_worse_than_a_brute_force_grid(problem):
    p = problem
    family = lambda x: tustin_lead_lag(x, Ts=p["Ts"], prewarp_hz=2000.0)  # noqa: E731
    best = fixed_order_design(p["plants"], family, p["x_act"], Ts=p["Ts"], objective_hz=HARMONICS,
                              reference_syp=p["ref"], modulus_min=p["mods"], sup_max=p["sup"], grid_hz=p["grid"],
                              check_hz=p["grid"], slack=0.0)
    assert best.feasible and meets(p, best.R, best.S, p["grid"])
    assert best.tau_db == pytest.approx(worst_ratio_db(p, best.R, best.S), abs=1e-6)
    # the coarse brute force: five values per parameter around the rule's tuning (± a factor 2, in logs)
    x = ca.SX.sym("x", 5)
    fR, fS = (ca.Function("f", [x], [v]) for v in family(x))
    grid_best = math.inf
    for offsets in itertools.product(np.log([0.5, 0.71, 1.0, 1.41, 2.0]), repeat=5):
        xs = p["x_act"] + np.array(offsets)
        R, S = np.array(fR(xs)).ravel(), np.array(fS(xs)).ravel()
        if meets(p, R, S, p["grid"]):
            grid_best = min(grid_best, worst_ratio_db(p, R, S))
    assert math.isfinite(grid_best)
    assert best.tau_db <= grid_best + 1e-6, (best.tau_db, grid_best)


def test_refinement_of_the_designed_controller_is_never_worse(problem):
    p = problem
    A, B, d = p["plants"][0]
    krs = designed_controller(A, B, d, p["Ts"], p["std"].controller).controller
    Rp = np.polydiv(krs.R[::-1], [1.0, 1.0])[0][::-1]  # R = (1 + q⁻¹) R'
    Sp = np.polydiv(krs.S[::-1], [-1.0, 1.0])[0][::-1]  # S = (1 − q⁻¹) S' (highest power of q⁻¹ first here)

    def family(x):
        r = x[0:3]
        s = ca.vertcat(1, x[3:5])
        return (ca.vertcat(r[0], r[0] + r[1], r[1] + r[2], r[2]), ca.vertcat(s[0], s[1] - s[0], s[2] - s[1], -s[2]))

    x0 = np.concatenate([Rp, Sp[1:]])
    start_ok = meets(p, krs.R, krs.S, p["grid"])
    res = fixed_order_design(p["plants"], family, x0, Ts=p["Ts"], objective_hz=HARMONICS, reference_syp=p["ref"],
                             modulus_min=p["mods"], sup_max=p["sup"], grid_hz=p["grid"], check_hz=p["grid"])
    assert res.start_tau_db == pytest.approx(worst_ratio_db(p, krs.R, krs.S), abs=1e-6)
    if start_ok:  # a start that meets the constraints is never worsened
        assert res.tau_db <= res.start_tau_db + 1e-12
    if not np.array_equal(res.R, krs.R):  # accepted: it meets every constraint, recomputed independently
        assert res.feasible and meets(p, res.R, res.S, p["grid"])
        assert abs(np.sum(res.S)) < 1e-12 and abs(np.polyval(res.R[::-1], -1.0)) < 1e-9  # H_S, H_R kept
    else:
        assert res.feasible == start_ok
    # the result protocol (issue #24): one-line repr, str = report, to_dict, plot whose |S_yp| is python-control's
    assert "\n" not in repr(res) and len(repr(res)) <= 300 and f"{res.tau_db:+.3f}" in repr(res)
    assert str(res) == res.text() and res.to_dict()["R"] == res.R.tolist()
    line = res.plot().axes[0].get_lines()[0]
    control = pytest.importorskip("control")
    f = line.get_xdata()
    n = max(A.size, B.size + d)
    G = control.tf(np.pad(np.concatenate([np.zeros(d), B]), (0, n - B.size - d)), np.pad(A, (0, n - A.size)), p["Ts"])
    L = G * control.tf(np.pad(res.R, (0, max(0, res.S.size - res.R.size))),
                       np.pad(res.S, (0, max(0, res.R.size - res.S.size))), p["Ts"])
    S_yp = control.feedback(control.tf([1.0], [1.0], p["Ts"]), L)
    np.testing.assert_allclose(line.get_ydata(), 20 * np.log10(np.abs(S_yp(np.exp(2j * np.pi * f * p["Ts"])))),
                               atol=1e-6)


def _rs3(x):
    r, s = x[0:3], ca.vertcat(1, x[3:5])
    return (ca.vertcat(r[0], r[0] + r[1], r[1] + r[2], r[2]), ca.vertcat(s[0], s[1] - s[0], s[2] - s[1], -s[2]))


def test_gain_and_phase_margins_hold_exactly_when_required(problem):
    """Required gain and phase margins above the start's own: the result meets them on an independent fine grid
    (margins recomputed there, 60 000 points), is stable on every plant, and still beats the reference."""
    from greybox.control_design.sensitivity import margins

    p = problem
    std = p["std"].controller
    Rp = np.polydiv(std.R[::-1], [1.0, 1.0])[0][::-1]
    Sp = np.polydiv(std.S[::-1], [-1.0, 1.0])[0][::-1]
    x0 = np.concatenate([Rp / Sp[0], Sp[1:] / Sp[0]])
    fine = np.linspace(1e-5, np.pi, 60000)
    start = [margins(Loop(A, B, d, std.R, std.S, p["Ts"]), fine) for A, B, d in p["plants"]]
    gm = [min(m.gain_db for m in start) + 1.0] * len(p["plants"])
    pm = [start[0].phase_deg - 5.0] + [min(m.phase_deg for m in start)] * (len(p["plants"]) - 1)
    res = fixed_order_design(p["plants"], _rs3, x0, Ts=p["Ts"], objective_hz=HARMONICS, reference_syp=p["ref"],
                             modulus_min=p["mods"], sup_max=p["sup"],
                             grid_hz=np.logspace(2, math.log10(0.499 / p["Ts"]), 200),
                             gain_margin_min_db=gm, phase_margin_min_deg=pm)
    assert res.feasible, res.status
    assert res.tau_db < 0  # better than K_act at every harmonic, with more gain margin than K_act has
    for (A, B, d), g, ph in zip(p["plants"], gm, pm):
        m = margins(Loop(A, B, d, res.R, res.S, p["Ts"]), fine)
        assert m.stable and m.gain_db >= g - 1e-3 and m.phase_deg >= ph - 1e-3
    with pytest.raises(Exception, match="one finite value per plant"):
        fixed_order_design(p["plants"], _rs3, x0, Ts=p["Ts"], objective_hz=HARMONICS, reference_syp=p["ref"],
                           modulus_min=p["mods"], sup_max=p["sup"], grid_hz=p["grid"], gain_margin_min_db=[1.0])


def test_fixed_order_check_agrees_with_an_independent_check(problem):
    """fixed_order_check (the design's final check for a given controller) against `meets` (stability by the
    closed-loop roots, min|1 + L| and max|S_up| on the same grid), for K_act as it is, with a modulus margin above its
    own, and with its gain × 50 (unstable)."""
    from greybox.control_design.fixed_order import fixed_order_check

    p = problem
    K = p["std"].controller
    kw = dict(Ts=p["Ts"], sup_max=p["sup"], check_hz=p["grid"])
    assert meets(p, K.R, K.S, p["grid"]) == (fixed_order_check(p["plants"], K.R, K.S, modulus_min=p["mods"], **kw)
                                             is None)
    own = min(np.abs(1 + Loop(*p["plants"][0], K.R, K.S, p["Ts"]).open_loop(2 * np.pi * p["grid"] * p["Ts"])))
    why = fixed_order_check(p["plants"], K.R, K.S, modulus_min=[own * 1.01] + p["mods"][1:], **kw)
    assert why is not None and why.startswith("modulus margin") and why.endswith("on plant 0 between grid points")
    assert fixed_order_check(p["plants"], 50 * K.R, K.S, modulus_min=p["mods"], **kw).startswith("unstable on plant")
