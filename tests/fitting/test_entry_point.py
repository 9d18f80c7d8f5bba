"""One entry point, identify(model, record, controller, *, algorithm=...): the multivariable law through it gives the
identifier's own estimate (MultivariableIdentifier run directly) from any record form; the excitation defaults to the
reference in closed loop for the output-error fit too (the data are generated with it there, and the fit recovers
the truth only when it assumes the same loop); identify_records runs identify on objects, in this process or in
worker processes (the model pickles), with the estimates of identify called record by record."""

import pickle
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from conftest import DATA
from test_laws import linear_two_output_model, simulate_mimo

from greybox import InputError, Record, load_controller, load_model
from greybox.fitting import PAASettings, identify
from greybox.fitting.identify import _WARNED, identify_mimo, identify_records, record_row
from greybox.fitting.mimo import MultivariableIdentifier
from greybox.fitting.oe import fit_output_error, validate_simulation
from greybox.simulation import prbs, simulate_closed_loop

TRUTH = np.array([-0.7, 1.0, 0.4])
START = [-0.3, 0.5, 0.1]
CONTROLLER = (np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[0.2, 0.1]]))


@pytest.fixture(scope="module")
def mimo_record():
    plant = linear_two_output_model(TRUTH)
    rng = np.random.default_rng(5)
    r = np.vstack([np.repeat(np.sign(rng.standard_normal(1000)), 2), np.zeros(2000)])
    y = simulate_mimo(plant, TRUTH, CONTROLLER, r) + 0.01 * rng.standard_normal((2, 2000))
    return plant, r, y


def test_the_multivariable_law_through_identify(mimo_record):
    plant, r, y = mimo_record
    settings = PAASettings(f0=10.0)
    direct = MultivariableIdentifier(plant, CONTROLLER, settings=settings).run(r, y, theta0=START)
    rec = Record({"r1": r[0], "r2": r[1], "y1": y[0], "y2": y[1]}, source="two.csv")
    by_record = identify(plant, rec, CONTROLLER, settings=settings, theta0=START)  # "mimo": the model has 2 outputs
    by_arrays = identify(plant, (r, y), CONTROLLER, algorithm="mimo", settings=settings, theta0=START)
    for report in (by_record, by_arrays):
        np.testing.assert_array_equal(report.result.theta, direct.theta)
        assert report.outputs == 2 and report.converged, report.status
    assert by_record.data == "two.csv" and by_arrays.data == "<arrays>"
    np.testing.assert_allclose(by_record.result.theta, TRUTH, atol=0.01)
    _WARNED.clear()
    with pytest.warns(DeprecationWarning, match=r"identify_mimo\(model, controller, r, y\) is deprecated"):
        old = identify_mimo(plant, CONTROLLER, r, y, settings=settings, theta0=START)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # once per process
        identify_mimo(plant, CONTROLLER, r[:, :400], y[:, :400], settings=settings, theta0=START, history=False)
    np.testing.assert_array_equal(old.result.theta, direct.theta)
    assert old.data == "<data>"
    with pytest.raises(InputError, match="an RS controller is SISO"):
        identify(plant, (r, y), ([1.0], [1.0]))
    with pytest.raises(InputError, match="the MIMO adaptation is the RLS form"):
        identify(plant, (r, y), CONTROLLER, algorithm="igm2")
    with pytest.raises(InputError, match="no signal 'r1'"):
        identify(plant, Record({"r": r[0], "y1": y[0], "y2": y[1]}), CONTROLLER)


def test_the_excitation_defaults_to_the_reference_in_closed_loop():
    """Data from the loop S u = R (r − y): the output-error fit without ``excitation`` is the fit with
    ``excitation="reference"`` and recovers θ; with the excitation assumed at the input it does not."""
    model = load_model(DATA / "seed_plant.toml")
    K = load_controller(DATA / "seed_controller.toml")
    r = prbs(600, cells=7, divider=2)
    truth = model.parameters.theta()
    y = simulate_closed_loop(model, K.R, K.S, r, excitation="reference",
                             p=0.01 * np.random.default_rng(2).standard_normal(r.size)).y
    default = fit_output_error(model, r[None], y[None], controller=(K.R, K.S))
    explicit = fit_output_error(model, r[None], y[None], controller=(K.R, K.S), excitation="reference")
    np.testing.assert_array_equal(default.theta, explicit.theta)
    np.testing.assert_allclose(default.theta, truth, atol=0.02)
    wrong = fit_output_error(model, r[None], y[None], controller=(K.R, K.S), excitation="input")
    assert np.max(np.abs(wrong.theta - truth)) > 0.1
    check = validate_simulation(model, truth, r[None], y[None], controller=(K.R, K.S))
    assert check["fit_percent"][0] > 95
    report = identify(model, {"r": r, "y": y}, K, algorithm="oe")
    np.testing.assert_array_equal(report.result.theta, default.theta)
    assert "excitation at the reference" in report.loop
    with pytest.raises(InputError, match="open loop .* excitation must be 'input'"):
        fit_output_error(model, r[None], y[None], excitation="reference")


def test_records_are_identified_as_objects_in_this_process_and_in_workers():
    model = load_model(DATA / "seed_plant.toml")
    K = load_controller(DATA / "seed_controller.toml")
    start = [0.3, 1.0, 0.0, -0.5]
    records = []
    for seed in (1, 2):
        r = prbs(1500, cells=7, divider=2)
        y = simulate_closed_loop(model, K.R, K.S, r, p=0.05 * np.random.default_rng(seed).standard_normal(r.size)).y
        records.append(Record({"r": r, "y": y}, Ts=model.Ts, source=f"rec{seed}.csv"))
    records.append((records[0]["r"], records[0]["y"][:-1]))  # a pair of unequal length: that record's error
    one_by_one = [identify(model, rec, K, theta0=start, history=False).to_dict() for rec in records[:2]]
    serial = identify_records(model, records, K, theta0=start, model_source="seed_plant.toml")
    assert [doc["theta"] for doc in serial[:2]] == [doc["theta"] for doc in one_by_one]
    assert serial[0]["data"] == "rec1.csv" and serial[0]["model"] == "seed_plant.toml"
    assert isinstance(serial[2], InputError) and record_row("bad", serial[2])["status"] == "input error"
    copy = pickle.loads(pickle.dumps(model))  # what a worker receives
    np.testing.assert_array_equal(copy.gamma_and_jacobian()[1], model.gamma_and_jacobian()[1])
    assert (copy.source, copy.Ts, copy.delay, copy.strictly_proper) == (model.source, model.Ts, model.delay, True)
    with ProcessPoolExecutor(max_workers=2) as pool:
        parallel = identify_records(model, records[:2], K, theta0=start, executor=pool)
    assert [doc["theta"] for doc in parallel] == [doc["theta"] for doc in one_by_one]
    with pytest.raises(InputError, match="one record at a time"):
        identify_records(model, records, K, algorithm="oe")
