"""The laws (2.26)–(2.30) of the thesis summary as written, the guard, the stable-gain warning, and the verdict on
the shipped record (identification issue §1–2, documentation issue #25).

References: closed forms of the a posteriori errors for linear Γ = Mθ (IGM-2: ε = ε°/(1 + α1‖Γ'θᵀφ‖²); MIMO (2.30):
ε = (I + ΦᵀF(k)Φ)⁻¹ε°), numpy.linalg.eigvalsh for the guard λmax(F(k)) < f0/α, the plain numpy loop `run_numpy`
(test_paa.py), RLS-2 for the one-output MIMO law, and this project's own measurements on data/seed_record.csv (this
project's reconstruction of the §2.5 experiment: the thesis summary gives the plant's structure and Γ(θ), no θ, no
θ̂(0), no controller, no record and no gains), the numbers docs/identification.md states."""

import importlib.util
import re

import casadi as ca
import numpy as np
import pytest
import scipy.signal as ss
from conftest import DATA, ROOT

from greybox import ComputationError, InputError, Parameter, ParameterSet, ParametricStateSpace, Record
from greybox.fitting.identify import identify
from greybox.fitting.mimo import MultivariableIdentifier
from greybox.fitting.paa import (
    GAIN_SAFETY,
    ClosedLoopIdentifier,
    PAASettings,
    check_record,
    exceeds_guard,
    gain_bound,
    run_numpy,
)
from greybox.modelfile import load_model
from greybox.simulation import prbs, simulate_closed_loop

R = np.array([0.8659, -1.2763, 0.5204])
S = np.array([1, -0.6283, -0.3717])
START = np.array([0.3, 1.0, 0.0, -0.5])
TRUTH = np.array([0.6, 2.1, -0.5, -1.2])


def _seed_example():
    spec = importlib.util.spec_from_file_location("seed_2_5", ROOT / "examples" / "seed_2_5.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def seed_record():
    """This project's §2.5 record, regenerated: PRBS (7 cells, divider 2), 3000 samples, white output noise 0.05."""
    model = load_model(DATA / "seed_plant.toml")
    r = _seed_example().prbs(3000)
    y = simulate_closed_loop(model, R, S, r, p=0.05 * np.random.default_rng(0).standard_normal(r.size)).y
    return model, r, y


@pytest.mark.parametrize("alpha", [0.01, 0.02])
def test_gm2_as_written_converges_at_small_gains(seed_record, alpha):
    model, r, y = seed_record
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="gm2", alpha=alpha))
    res = ident.run(r, y, theta0=START, theta_true=TRUTH)
    assert res.distance[-1] < 0.03 < 0.5 * res.distance[0]
    bound = gain_bound(ident, r, y, START)
    assert not bound["exceeded"] and not bound["caution"]


def test_gm2_diverges_at_0_1_and_the_gain_bound_says_so_first(seed_record):
    model, r, y = seed_record
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="gm2", alpha=0.1))
    bound = gain_bound(ident, r, y, START)
    assert 0.02 < bound["bound"] < 0.1 and bound["exceeded"] and bound["gain"] == "alpha"
    with pytest.raises(ComputationError, match=r"gm2: θ̂ diverged at sample \d+"):
        ident.run(r, y, theta0=START)


def shipped_record():
    rec = Record.from_csv(DATA / "seed_record.csv", Ts=1.0)
    return np.array(rec.signal("r")), np.array(rec.signal("y"))


@pytest.mark.parametrize("alpha, sample", [(0.05, 62), (0.07, 33), (0.09, 31)])
def test_gm2_diverges_below_the_estimate_and_the_caution_covers_it(alpha, sample):
    """The table of docs/identification.md: on data/seed_record.csv from θ̂(0) = [0.3, 1, 0, −0.5] the one-sample
    estimate is 0.093, yet GM-2 diverges at 0.05, 0.07 and 0.09 (at the samples named); each is above 1/GAIN_SAFETY of
    the estimate, so identify() names the caution in its error."""
    model = load_model(DATA / "seed_plant.toml")
    r, y = shipped_record()
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="gm2", alpha=alpha))
    bound = gain_bound(ident, r, y, START)
    assert bound["bound"] == pytest.approx(0.093, abs=5e-4) and alpha < bound["bound"]
    assert bound["caution"] and not bound["exceeded"]
    assert bound["caution_above"] == pytest.approx(bound["bound"] / GAIN_SAFETY, rel=1e-12)
    with pytest.raises(ComputationError, match=rf"gm2: θ̂ diverged at sample {sample} .*alpha = {alpha:g} is above "
                       r"1/3 of the stable-gain estimate 0.09\d* from the record, which is not a divergence threshold"):
        identify(model, (r, y), (R, S), theta0=START, settings=PAASettings(algorithm="gm2", alpha=alpha), history=False)


def test_gm2_caution_is_a_warning_when_it_does_not_diverge():
    """α = 0.04: above 0.093/3, it does not diverge on the shipped record; the report carries the warning."""
    model = load_model(DATA / "seed_plant.toml")
    r, y = shipped_record()
    report = identify(model, (r, y), (R, S), theta0=START, settings=PAASettings(algorithm="gm2", alpha=0.04),
                      history=False, covariance=False)
    assert any("alpha = 0.04 is above 1/3 of the stable-gain estimate" in w for w in report.warnings)
    default = identify(model, (r, y), (R, S), theta0=START, settings=PAASettings(algorithm="gm2"), history=False,
                       covariance=False)
    assert not any("stable-gain estimate" in w for w in default.warnings)


def other_records():
    """Five more records of the §2.5 test plant and controller (3000 samples, output noise 0.05)."""
    model = load_model(DATA / "seed_plant.toml")
    for seed in (1, 2, 3):
        r = _seed_example().prbs(3000)
        yield f"noise seed {seed}", r, simulate_closed_loop(model, R, S, r, p=0.05 * np.random.default_rng(seed)
                                                             .standard_normal(r.size)).y
    for cells, divider in ((9, 1), (5, 3)):
        r = prbs(3000, cells=cells, divider=divider)
        yield f"PRBS {cells}/{divider}", r, simulate_closed_loop(model, R, S, r, p=0.05 * np.random.default_rng(0)
                                                                  .standard_normal(r.size)).y


# (record, law, gain, θ̂(0), the sample where it diverged): the smallest measured diverging gain of each record,
# from START and from the truth (docs/identification.md, "Stable gains")
DIVERGING = [("noise seed 1", "gm2", 0.05, "start", 62), ("noise seed 2", "gm2", 0.05, "start", 74),
             ("noise seed 3", "gm2", 0.05, "start", 90), ("PRBS 9/1", "gm2", 0.06, "start", 22),
             ("PRBS 5/3", "gm2", 0.035, "start", 169), ("PRBS 9/1", "gm2", 0.06, "truth", 223),
             ("noise seed 1", "gm2", 0.08, "truth", 2289), ("PRBS 5/3", "gm2", 0.08, "truth", 148),
             ("PRBS 9/1", "igm1", 0.6, "start", 2408), ("PRBS 5/3", "igm1", 0.6, "start", 2183)]


@pytest.mark.slow
def test_every_measured_divergence_is_above_the_caution():
    """The safety factor covers every measured divergence: the smallest diverging gain of each record is above
    1/GAIN_SAFETY of that record's estimate, and the run diverges near the sample measured here (within 1 %: the
    instant is sensitive to round-off)."""
    model = load_model(DATA / "seed_plant.toml")
    records = {name: (r, y) for name, r, y in other_records()}
    ratios = []
    for name, law, gain, start, sample in DIVERGING:
        r, y = records[name]
        key = "alpha" if law == "gm2" else "alpha1"
        ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm=law, **{key: gain}))
        theta0 = START if start == "start" else TRUTH
        bound = gain_bound(ident, r, y, theta0)
        assert bound["caution"], (name, law, gain, bound)
        ratios.append(gain / bound["bound"])
        with pytest.raises(ComputationError, match=r"at sample (\d+) ") as caught:
            ident.run(r, y, theta0=theta0, history=False)
        # a divergence amplifies round-off: the sample moves by a few between BLAS builds and thread counts
        # (2408 here, 2405 in CI for PRBS 9/1 with igm1)
        found = int(re.search(r"at sample (\d+) ", str(caught.value)).group(1))
        assert abs(found - sample) <= max(3, 0.01 * sample), (name, law, gain, found, sample)
    assert min(ratios) == pytest.approx(0.385, abs=0.005) and min(ratios) > 1 / GAIN_SAFETY


def test_igm1_gain_bound_is_the_closed_form_over_the_record(seed_record):
    """α1 < 2 min_k (1 + α2‖φ‖²)/‖Γ'θᵀφ‖², φ the measured regressor (2.18) with u from the controller."""
    model, r, y = seed_record
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="igm1", alpha1=0.05, alpha2=0.5))
    u = ss.lfilter(R, S, r) - ss.lfilter(R, S, y)
    M = model.jacobian(START)
    ratios = []
    for k in range(2, r.size):
        phi = np.array([-y[k], -y[k - 1], u[k], u[k - 1]])
        ratios.append((1 + 0.5 * phi @ phi) / np.sum((M.T @ phi) ** 2))
    assert gain_bound(ident, r, y, START)["bound"] == pytest.approx(2 * min(ratios), rel=1e-9)


def test_igm2_a_posteriori_error_closed_form(seed_record):
    """Linear Γ = Mθ: ŷ(k+1) = Γ(θ̂(k+1))ᵀφ = ŷ° + α1 gᵀg ε°/(1 + α1 gᵀg), so ε = ε°/(1 + α1‖Γ'θᵀφ‖²)."""
    model, r, y = seed_record
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="igm2", alpha1=0.3))
    steps = 200
    X, O = ident.step.mapaccum("m", steps)(ident.initial_state(START), np.vstack([r[:steps], y[:steps]]))
    X = np.hstack([ident.initial_state(START)[:, None], np.array(X)])
    O = np.array(O)
    M = model.jacobian(START)
    lo_y, lo_u = ident._offsets["yh"][0], ident._offsets["uh"][0]
    for k in range(5, steps):
        phi = np.concatenate([-X[lo_y : lo_y + 2, k], X[lo_u : lo_u + 2, k]])
        g2 = np.sum((M.T @ phi) ** 2)
        assert O[1, k] == pytest.approx(O[0, k] / (1 + 0.3 * g2), rel=1e-9, abs=1e-13)


def linear_two_output_model(values):
    """x(k+1) = −θ1 x + u, y = [θ2, θ3]ᵀ x: Γ = [a1, b1(1), b1(2)] = [θ1, θ2, θ3], linear and square."""
    t1, t2, t3 = (ca.SX.sym(n) for n in ("t1", "t2", "t3"))
    params = ParameterSet([Parameter(n, v) for n, v in zip(("t1", "t2", "t3"), values)])
    return ParametricStateSpace(parameters=params, symbols=ca.vertcat(t1, t2, t3),
                                matrices={"A": ca.reshape(-t1, 1, 1), "B": ca.DM([[1]]), "C": ca.vertcat(t2, t3)},
                                time="discrete", delay=0)


def test_mimo_a_posteriori_error_is_the_seed_formula():
    """(2.30) with λ1 = λ2 = 1 and linear Γ: ε(k+1) = (I + ΦᵀF(k)Φ)⁻¹ ε°(k+1), F(k) and Φ(k) read from the state."""
    truth = np.array([-0.7, 1.0, 0.4])
    plant = linear_two_output_model(truth)
    K = np.array([[0.2, 0.1]])
    controller = (np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), K)
    rng = np.random.default_rng(4)
    N = 120
    r = np.vstack([np.sign(rng.standard_normal(N)), np.zeros(N)])
    y_true = simulate_mimo(plant, truth, controller, r) + 0.01 * rng.standard_normal((2, N))
    ident = MultivariableIdentifier(plant, controller, settings=PAASettings(schedule="decreasing", f0=5.0,
                                                                             rcond=1e-14))
    x0 = ident.initial_state(np.array([-0.3, 0.5, 0.1]))
    X, O = ident.step.mapaccum("m", N)(x0, np.vstack([r, y_true]))
    X = np.hstack([x0[:, None], np.array(X)])
    O = np.array(O)
    lo, hi = ident._offsets["F"]
    for k in range(3, N):
        F = X[lo:hi, k].reshape(3, 3, order="F")
        yh = X[slice(*ident._offsets["yh"]), k].reshape(1, 2, order="F")
        uh = X[slice(*ident._offsets["uh"]), k].reshape(1, 1, order="F")
        Phi = np.array(ca.DM(ident._regressor(ca.DM(yh), ca.DM(uh))))
        expected = np.linalg.solve(np.eye(2) + Phi.T @ F @ Phi, O[:2, k])
        np.testing.assert_allclose(O[2:4, k], expected, rtol=1e-7, atol=1e-12)


def simulate_mimo(plant, theta, controller, r):
    from greybox.fitting.oe import LoopSimulator

    return LoopSimulator(plant, controller, "reference", r.shape[1]).simulate_numeric(theta, r)


@pytest.mark.parametrize("settings", [PAASettings(lambda2=0.5), PAASettings(schedule="constant_trace", f0=0.01),
                                      PAASettings(schedule="constant", lambda1=0.995, lambda2=1.5, f0=100.0)])
def test_one_output_mimo_is_rls2_with_every_schedule(seed_record, settings):
    model, r, y = seed_record
    siso = ClosedLoopIdentifier(model, R, S, settings=settings).run(r[:800], y[:800], theta0=START)
    controller = ss.tf2ss(R, S)
    mimo = MultivariableIdentifier(model, controller, settings=settings).run(r[None, :800], y[None, :800],
                                                                              theta0=START)
    # the controller runs as a state-space realisation here and as S û = R(r − ŷ) there: round-off differs
    np.testing.assert_allclose(mimo.theta, siso.theta, rtol=1e-6, atol=1e-9)
    assert mimo.final_eps_rms == pytest.approx(siso.final_eps_rms, rel=1e-6)


def test_divergence_names_the_same_sample_whatever_the_chunk(seed_record):
    model, r, y = seed_record
    ident = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm="gm2", alpha=0.1))
    samples = set()
    for chunk in (7, 64, 8192):
        with pytest.raises(ComputationError) as info:
            ident.run(r, y, theta0=START, chunk=chunk)
        samples.add(str(info.value).split("at sample ")[1].split()[0])
    assert len(samples) == 1
    thetas, _ = run_numpy(ident, r[:200], y[:200], theta0=START)
    with np.errstate(all="ignore"):
        bad = ~np.isfinite(thetas).all(axis=1) | (np.linalg.norm(thetas, axis=1) > 1e6 * (1 + np.linalg.norm(START)))
    assert int(samples.pop()) == int(np.argmax(bad))


def test_bounds_are_respected_during_adaptation_and_reported(seed_record, tmp_path):
    """θ2 is 2.1 in the truth; with max = 2 the projection holds it there at every sample (as the numpy loop does),
    the report counts the samples and the verdict names the bound."""
    _, r, y = seed_record
    text = (DATA / "seed_plant.toml").read_text().replace("theta2 = { value = 2.1, min = -5, max = 5 }",
                                                         "theta2 = { value = 1.0, min = -5, max = 2 }")
    (tmp_path / "bounded.toml").write_text(text)
    model = load_model(tmp_path / "bounded.toml")
    ident = ClosedLoopIdentifier(model, R, S)
    res = ident.run(r, y, theta0=START)
    assert res.theta_history[:, 1].max() <= 2.0 and res.theta[1] == 2.0
    assert res.bound_hits["theta2"] > 100 and set(res.bound_hits) == {"theta2"}
    np.testing.assert_allclose(res.theta_history[:500], run_numpy(ident, r[:500], y[:500], theta0=START)[0],
                               rtol=1e-9, atol=1e-10)
    report = identify(model, (r, y), (R, S), theta0=START)
    assert "θ̂ ends on a bound of the model file: theta2 = 2" in report.status
    assert any("held at a bound of theta2" in w for w in report.warnings)


def test_verdict_names_each_failed_check(seed_record):
    model, r, y = seed_record
    good = identify(model, (r, y), (R, S), theta0=START)
    assert good.converged and good.checks["settled"]["passed"] and good.checks["uncorrelation"]["passed"]
    stalled = identify(model, (r, y), (R, S), theta0=START, settings=PAASettings(algorithm="gm2n", alpha1=0.5))
    assert stalled.status.startswith("not converged: uncorrelation test failed, max |RN| 0.65")
    moving = identify(model, (r[:1000], y[:1000]), (R, S), theta0=START, settings=PAASettings(algorithm="igm2",
                                                                                         alpha1=0.005))
    assert "θ̂ has not settled" in moving.status and not moving.checks["settled"]["passed"]
    assert moving.checks["settled"]["drift"] > 0.01
    # the final ε° rms is over the last pass and the same with or without histories
    light = identify(model, (r, y), (R, S), theta0=START, history=False)
    assert light.result.final_eps_rms == good.result.final_eps_rms
    assert light.result.final_eps_rms == pytest.approx(np.sqrt(np.mean(good.result.eps_prior ** 2)), rel=1e-12)


def test_mimo_verdict_when_theta_does_not_move():
    """A tiny F(0) leaves θ̂ at θ̂(0): settled and in D_s, but the uncorrelation test fails, so not converged."""
    truth = np.array([-0.7, 1.0, 0.4])
    plant = linear_two_output_model(truth)
    controller = (np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[0.2, 0.1]]))
    rng = np.random.default_rng(5)
    r = np.vstack([np.repeat(np.sign(rng.standard_normal(1000)), 2), np.zeros(2000)])
    y = simulate_mimo(plant, truth, controller, r) + 0.01 * rng.standard_normal((2, 2000))
    stuck = identify(plant, (r, y), controller, algorithm="mimo", theta0=[-0.3, 0.5, 0.1], settings=PAASettings(f0=1e-9))
    assert stuck.checks["settled"]["passed"] and not stuck.converged
    assert "uncorrelation test failed" in stuck.status
    good = identify(plant, (r, y), controller, algorithm="mimo", theta0=[-0.3, 0.5, 0.1], settings=PAASettings(f0=10.0))
    assert good.converged, good.status
    np.testing.assert_allclose(good.result.theta, truth, atol=0.01)


def test_excitation_order_is_checked():
    k = np.arange(1000.0)
    with pytest.raises(InputError, match="persistently exciting of order 2 only"):
        check_record(np.sin(0.2 * k), 4, 5, 1, order=4)
    with pytest.raises(InputError, match="persistently exciting of order 3 only"):
        check_record(1 + np.sin(0.2 * k), 4, 5, 1, order=4)
    check_record(1 + np.sin(0.2 * k) + np.sin(1.1 * k), 4, 5, 1, order=4)  # order 5: enough
    two = np.vstack([np.sign(np.sin(0.37 * k**1.3)), np.zeros_like(k)])  # a zero channel beside an exciting one
    check_record(two, 4, 5, 1, order=4)


def test_rls2_matches_the_hand_written_c_loop(tmp_path):
    """benchmarks/limits/rls2_seed.c, the same law written plainly in C (Γ = Mθ, J⁺ = M⁻¹), compiled with cc: the
    final θ̂ agrees with the compiled CasADi recursion (whose J⁺ carries a 1e-8 regularisation)."""
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path / "rls2_seed"
    subprocess.run([cc, "-O2", "-o", str(exe), str(ROOT / "benchmarks" / "limits" / "rls2_seed.c")], check=True)
    model = load_model(DATA / "seed_plant.toml")
    rng = np.random.default_rng(8)
    r = np.repeat(np.sign(rng.standard_normal(10_000)), 2)
    y = simulate_closed_loop(model, R, S, r, p=0.05 * rng.standard_normal(r.size)).y
    np.concatenate([r, y]).tofile(tmp_path / "rec.bin")
    s = PAASettings()
    out = subprocess.run([str(exe), str(tmp_path / "rec.bin"), str(r.size), str(s.f0), str(s.lambda1), str(s.lambda0),
                          str(s.lambda2), str(s.guard), *map(str, START)], capture_output=True, text=True, check=True)
    theta_c = np.array(out.stdout.split()[:4], dtype=float)
    ours = ClosedLoopIdentifier(model, R, S, settings=s).run(r, y, theta0=START, history=False)
    np.testing.assert_allclose(ours.theta, theta_c, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("algorithm", ["rls2", "igm1", "igm2", "gm2", "gm2n"])
def test_every_default_gets_close_to_theta_on_the_record(seed_record, algorithm):
    """The documented defaults (PAASettings) end near θ on the §2.5 record from θ̂(0) = [0.3, 1, 0, −0.5], one pass —
    the parametric distance only; what the verdict says is the next test."""
    model, r, y = seed_record
    res = ClosedLoopIdentifier(model, R, S, settings=PAASettings(algorithm=algorithm)).run(r, y, theta0=START,
                                                                                          theta_true=TRUTH)
    assert res.distance[-1] < 0.03 and res.distance[-1] < 0.05 * res.distance[0]


# The verdict of every default on data/seed_record.csv, one pass, as docs/identification.md states it:
# (θ̂(0), law) → (converged, settled, uncorrelation passed, drift in %, max |RN|)
VERDICTS = {
    ("start", "rls2"): (True, True, True, 0.0743, 0.0017),
    ("start", "igm1"): (False, False, True, 1.16, 0.0283),
    ("start", "igm2"): (False, False, True, 1.37, 0.0201),
    ("start", "gm2"): (False, False, False, 1.06, 0.0481),
    ("start", "gm2n"): (False, False, True, 1.18, 0.0284),
    ("file", "rls2"): (True, True, True, 0.0743, 0.0017),
    ("file", "igm1"): (True, True, True, 0.841, 0.0174),
    ("file", "igm2"): (False, True, False, 0.822, 0.0459),
    ("file", "gm2"): (False, True, False, 0.759, 0.0506),
    ("file", "gm2n"): (True, True, True, 0.640, 0.0271),
}


@pytest.mark.parametrize("start, algorithm", list(VERDICTS))
def test_the_verdict_of_every_default_on_the_shipped_record(start, algorithm):
    """Not "every default converges": from θ̂(0) = [0.3, 1, 0, −0.5] only RLS-2 is converged by the tool's own verdict
    after one pass; from the model file's values (the θ that generated the record) RLS-2, IGM-1 and GM-2N are, and
    IGM-2 and GM-2 fail the uncorrelation test. The numbers are the ones `greybox identify` prints (3 digits)."""
    model = load_model(DATA / "seed_plant.toml")
    converged, settled, uncorrelated, drift, rn = VERDICTS[start, algorithm]
    rec = Record.from_csv(DATA / "seed_record.csv", Ts=1.0)
    report = identify(model, rec, (R, S), algorithm=algorithm, theta0=START if start == "start" else None,
                      history=False, covariance=False)
    c = report.checks
    assert (report.converged, c["settled"]["passed"], c["uncorrelation"]["passed"]) == (converged, settled,
                                                                                        uncorrelated)
    assert float(f"{100 * c['settled']['drift']:.3g}") == pytest.approx(drift, rel=1e-9)
    assert c["uncorrelation"]["max_rn"] == pytest.approx(rn, abs=5e-5)
    assert c["uncorrelation"]["threshold"] == pytest.approx(2.17 / np.sqrt(3000)) and c["in_Ds"]
    assert report.status == "converged" if converged else report.status.startswith("not converged: ")


def test_the_guard_is_lambda_max_not_the_trace():
    """The guard F(k)⁻¹ > αF(0)⁻¹ of (2.30) is λmax(F(k+1)) < f0/α. A case where it differs from tr F < dim·f0/α (the
    old, up to dim times looser, test): constant forgetting λ1 = 0.9 with a PRBS that stops after 60 samples winds F
    up in the directions the constant r no longer excites. F(k+1) read from the compiled step's state equals the update
    chosen with numpy.linalg.eigvalsh at every sample, the guard acts at samples where the trace test would not, and
    λmax(F) stays below f0/α throughout; run_numpy (its own eigvalsh) gives the same θ̂(k)."""
    model = load_model(DATA / "seed_plant.toml")
    N = 400
    r = np.concatenate([prbs(60, cells=5), np.ones(N - 60)])
    y = simulate_closed_loop(model, R, S, r).y
    s = PAASettings(schedule="constant", lambda1=0.9, f0=1.0, guard=0.01)
    limit = s.f0 / s.guard
    ident = ClosedLoopIdentifier(model, R, S, settings=s)
    x0 = ident.initial_state(START)
    X, O = ident.step.mapaccum("m", N)(x0, np.vstack([r, y]))
    X = np.hstack([x0[:, None], np.array(X)])
    lo, hi = ident._offsets["F"]
    ly, lu = ident._offsets["yh"][0], ident._offsets["uh"][0]
    acted = looser = 0
    for k in range(N):
        F = X[lo:hi, k].reshape(4, 4, order="F")
        assert np.linalg.eigvalsh(F)[-1] < limit
        phi = np.concatenate([-X[ly : ly + 2, k], X[lu : lu + 2, k]])
        Fp = F @ phi
        forgetting = (F - np.outer(Fp, Fp) / (s.lambda1 + phi @ Fp)) / s.lambda1
        plain = F - np.outer(Fp, Fp) / (1 + phi @ Fp)
        breaks = np.linalg.eigvalsh(forgetting)[-1] >= limit
        acted += breaks
        looser += breaks and np.trace(forgetting) <= 4 * limit
        expected = plain if breaks else forgetting
        np.testing.assert_allclose(X[lo:hi, k + 1].reshape(4, 4, order="F"), expected, rtol=1e-12,
                                   atol=1e-12 * np.abs(expected).max())
    assert acted > 100 and looser == acted  # every sample it acted at, the trace test would have let through
    thetas, _ = run_numpy(ident, r, y, theta0=START)
    np.testing.assert_allclose(thetas, np.array(O)[2:, :].T, rtol=1e-10, atol=1e-12)


def test_exceeds_guard_against_eigvalsh():
    """exceeds_guard (LDLᵀ pivots) against numpy.linalg.eigvalsh on random symmetric matrices whose λmax straddles the
    limit, sizes 1–6, including ones where tr F < m·limit but λmax > limit."""
    rng = np.random.default_rng(11)
    for m in range(1, 7):
        X = ca.SX.sym("F", m, m)
        f = ca.Function("g", [X], [exceeds_guard(lambda i, j, X=X: X[i, j], m, 10.0)])
        straddles = 0
        for _ in range(300):
            Q, _ = np.linalg.qr(rng.standard_normal((m, m)))
            F = Q @ np.diag(rng.uniform(-2, 12, m)) @ Q.T
            F = (F + F.T) / 2
            top = np.linalg.eigvalsh(F)[-1]
            if abs(top - 10) < 1e-9:
                continue
            assert bool(f(F)) == (top >= 10), (m, top)
            straddles += top > 10 and np.trace(F) < m * 10
        assert m == 1 or straddles > 20


@pytest.mark.parametrize("excitation", ["reference", "input"])
def test_fixed_predictor_of_the_mimo_law_is_the_loop_simulator(excitation):
    """The MIMO identifier with F(0) ≈ 0 keeps θ̂ fixed, so its a priori predictions on y = 0 are −ŷ of the loop at θ:
    the identifier's own recursion against fitting.oe.LoopSimulator (the validation's predictor)."""
    from greybox.fitting.oe import LoopSimulator

    truth = np.array([-0.7, 1.0, 0.4])
    plant = linear_two_output_model(truth)
    controller = (np.array([[0.5]]), np.array([[0.3, -0.2]]), np.array([[0.4]]), np.array([[0.2, 0.1]]))
    rows = 2 if excitation == "reference" else 1
    r = np.random.default_rng(6).standard_normal((rows, 400))
    ident = MultivariableIdentifier(plant, controller, excitation=excitation, settings=PAASettings(f0=1e-300))
    eps = ident.run(r, np.zeros((2, 400)), theta0=truth).eps_prior
    y_hat = LoopSimulator(plant, controller, excitation, 400).simulate_numeric(truth, r)
    np.testing.assert_allclose(-eps, y_hat, atol=1e-12)
