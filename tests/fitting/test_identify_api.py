"""identify(model, record, controller, ...): every controller form gives the estimate of the old positional form, the
forms it cannot use are refused with a message, and the report follows greybox.results (one-line repr — it was 11 kB
and equal to str —, θ̂ as Estimate values with the standard error of an independent output-error fit, a plot whose θ̂
transient is visible, with the legend beside the data and the true θ dashed)."""

import json

import numpy as np
import pytest

from greybox import InputError, RSController, load_model
from greybox.fitting import IdentificationReport, identify
from greybox.fitting.oe import OEReport, fit_output_error
from greybox.interop import controller_to_tf
from greybox.record import Record
from greybox.results import REPR_MAX, Estimate
from greybox.simulation import prbs, simulate_closed_loop

R = np.array([0.8659, -1.2763, 0.5204])
S = np.array([1, -0.6283, -0.3717])
START = [0.3, 1.0, 0.0, -0.5]
TRUTH = np.array([0.6, 2.1, -0.5, -1.2])
ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def loop():
    model = load_model(ROOT / "data" / "seed_plant.toml")
    r = prbs(3000, cells=7, divider=2)
    sim = simulate_closed_loop(model, R, S, r, p=0.05 * np.random.default_rng(0).standard_normal(r.size))
    return model, r, sim.y, sim.u


@pytest.fixture(scope="module")
def old(loop):
    """The deprecated positional form: it still works, and says once that it is deprecated."""
    from greybox.fitting.identify import _WARNED

    model, r, y, _ = loop
    _WARNED.clear()
    with pytest.warns(DeprecationWarning, match=r"identify\(model, R, S, r, y\) is deprecated"):
        report = identify(model, R, S, r, y, theta0=START)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # once: the second call is silent
        identify(model, R, S, r[:600], y[:600], theta0=START, history=False, covariance=False)
    return report


def test_every_controller_form_gives_the_old_forms_estimate(loop, old):
    model, r, y, _ = loop
    rec = Record({"r": r, "y": y}, Ts=model.Ts)
    forms = [(R, S), (R, S, 1.0), RSController("K", R, S, 1.0), controller_to_tf(RSController("K", R, S, 1.0))]
    for form in forms:
        report = identify(model, rec, form, theta0=START)
        np.testing.assert_allclose(report.result.theta, old.result.theta, rtol=1e-9, atol=1e-12)
    by_name = identify(model, {"r": r, "y": y}, (R, S), theta0=START, algorithm="rls2")
    np.testing.assert_allclose(by_name.result.theta, old.result.theta, rtol=1e-9, atol=1e-12)
    arrays = identify(model, (r, y), (R, S), theta0=START)  # a pair of arrays (w, y) is a record too
    np.testing.assert_array_equal(arrays.result.theta, by_name.result.theta)
    assert arrays.data == "<arrays>"
    assert np.allclose(old.result.theta, TRUTH, atol=0.01)


def test_forms_that_cannot_work_are_refused(loop):
    model, r, y, _ = loop
    rec = Record({"r": r, "y": y}, Ts=model.Ts)
    with pytest.raises(InputError, match="controller=None .open loop. is for algorithm='oe'"):
        identify(model, rec, None)
    with pytest.raises(InputError, match=r"controller K: Ts = 0.5 s differs from the model's 1 s"):
        identify(model, rec, (R, S, 0.5))
    with pytest.raises(InputError, match=r"the record's Ts = 0.001 s differs from the model's 1 s"):
        identify(model, Record({"r": r, "y": y}, Ts=1e-3), (R, S))
    with pytest.raises(InputError, match=r"no signal 'r'; the record has w, y"):
        identify(model, Record({"w": r, "y": y}), (R, S))
    with pytest.raises(InputError, match="algorithm='igm2' but the settings are for 'rls2'"):
        from greybox.fitting import PAASettings

        identify(model, rec, (R, S), algorithm="igm2", settings=PAASettings())
    with pytest.raises(InputError, match="controller must be an RSController"):
        identify(model, rec, 3.0)
    assert identify(model, Record({"w": r, "y": y}), (R, S), signals=("w", "y"), theta0=START).converged


def test_report_protocol_and_standard_errors_against_an_output_error_fit(loop, old):
    model, r, y, _ = loop
    line = repr(old)
    assert "\n" not in line and len(line) <= REPR_MAX and "converged" in line and "rls2" in line
    assert str(old) == old.text() and str(old) != line and "±" in str(old)
    theta = old.theta
    assert all(isinstance(v, Estimate) for v in theta.values())
    # the reference: IPOPT's output-error fit of the same closed loop and its σ̂²(JᵀWJ)⁻¹ (CasADi AD, not differences)
    oe = fit_output_error(model, r[None, :], y[None, :], controller=(R, S), excitation="reference", weights="equal")
    np.testing.assert_allclose([v.std for v in theta.values()], oe.theta_std, rtol=0.05)
    np.testing.assert_allclose([float(v) for v in theta.values()], oe.theta, atol=3 * np.max(oe.theta_std))
    doc = json.loads(json.dumps(old.to_dict()))
    assert doc["theta"]["theta1"] == pytest.approx(float(theta["theta1"]))
    assert doc["theta_std"]["theta1"] == pytest.approx(theta["theta1"].std)


def test_plot_shows_the_transient_the_truth_and_keeps_the_legend_off_the_data(loop):
    model, r, y, _ = loop
    report = identify(model, Record({"r": r, "y": y}), (R, S), theta0=START, theta_true=TRUTH)
    fig = report.plot()
    top = fig.axes[0]
    assert top.get_xscale() == "log"  # the first 1 % of the samples spans a third of the axis
    dashed = [line for line in top.get_lines() if line.get_linestyle() == "--" and len(line.get_xdata()) == 2]
    np.testing.assert_allclose(sorted(line.get_ydata()[0] for line in dashed), sorted(TRUTH))
    fig.canvas.draw()
    legend = top.get_legend().get_window_extent()
    assert legend.x0 >= top.get_window_extent().x1  # beside the axes, over no data
    with pytest.raises(InputError, match="no θ̂.k. history"):
        identify(model, {"r": r, "y": y}, (R, S), theta0=START, history=False).plot()
    with pytest.raises(InputError, match="theta_true has 2 values"):
        report.plot(theta_true=[1.0, 2.0])


def test_open_loop_output_error_through_the_same_call(loop):
    model, _, _, _ = loop
    rng = np.random.default_rng(3)
    u = rng.standard_normal(600)
    y = simulate_closed_loop(model, [0.0], [1.0], u, excitation="input").y + 0.01 * rng.standard_normal(600)
    report = identify(model, Record({"u": u, "y": y}), None, algorithm="oe")
    assert isinstance(report, OEReport)
    np.testing.assert_allclose(report.result.theta, TRUTH, atol=0.02)
    for line in (repr(report), repr(report.result)):  # both were dataclass reprs holding every array
        assert "\n" not in line and len(line) <= REPR_MAX
    assert str(report) == report.text() and isinstance(report.theta["theta1"], Estimate)
    np.testing.assert_allclose([v.std for v in report.theta.values()], report.result.theta_std)
    with pytest.raises(InputError, match="starts: options of algorithm='oe' only"):
        identify(model, {"r": u, "y": y}, (R, S), starts=2)


def test_identification_report_is_a_result():
    from greybox.results import Result

    assert issubclass(IdentificationReport, Result)


def test_theta0_and_algorithm_misuse_are_input_errors_naming_what_is_expected():
    """θ̂(0) of the wrong size, unknown names or NaN, and an unknown algorithm: one clear InputError before any work
    (were a numpy broadcast ValueError, a float() TypeError and a 'θ̂ diverged at sample 0' ComputationError)."""
    import greybox
    from greybox.errors import InputError
    from greybox.fitting import identify

    data = ROOT / "data"
    model = greybox.load_model(data / "seed_plant.toml")
    rec = greybox.Record.from_csv(data / "seed_record.csv", Ts=model.Ts)
    K = greybox.load_controller(data / "seed_controller.toml")
    with pytest.raises(InputError, match=r"θ must be 4 finite values \(theta1, theta2, theta3, theta4\), got 2"):
        identify(model, rec, K, theta0=[0.3, 1.0])
    with pytest.raises(InputError, match="'nope', not a free parameter"):
        identify(model, rec, K, theta0={"nope": 1.0})
    with pytest.raises(InputError, match="finite"):
        identify(model, rec, K, theta0=[float("nan"), 1.0, 0.0, -0.5])
    with pytest.raises(InputError, match=r"rls2, igm1, igm2, gm2, gm2n .*'mimo' .* or 'oe'"):
        identify(model, rec, K, algorithm="nope")
    # a dict by name sets those entries and leaves the others at the model file's values
    by_name = identify(model, rec, K, theta0={"theta1": 0.3}, history=False, covariance=False)
    full = identify(model, rec, K, theta0=[0.3, *model.parameters.theta()[1:]], history=False, covariance=False)
    np.testing.assert_array_equal(np.asarray(by_name.result.theta), np.asarray(full.result.theta))
