"""The focus loop's Hermite table of the S-curve against the exact model over the whole range, and the loop run on
the table against the loop run on the exact model."""

import numpy as np
import pytest
from conftest import DATA

from greybox.dvd.actuator import load_actuator
from greybox.dvd.controllers import standard_controller
from greybox.dvd.disc import Disc
from greybox.dvd.focus_loop import FocusLoop
from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.scurve_table import MAX_RELATIVE_ERROR, TABLE_RANGE_M, build_table, table_function


@pytest.mark.parametrize("kind, values", [
    ("gaussian", {}),
    ("gaussian", {"detector_half_um": 30.0, "beam_quality": 2.5, "imbalance": 0.04, "offset": 0.0}),
])
def test_table_against_the_exact_model_over_the_whole_range(kind, values):
    model = SCurveModel(kind, default_parameters(kind).with_values(values))
    table = build_table(model)
    rng = np.random.default_rng(1)
    dz = np.concatenate([rng.uniform(-TABLE_RANGE_M, TABLE_RANGE_M, 20_000), rng.uniform(-40e-6, 40e-6, 20_000)])
    e_exact, s_exact, _ = model.evaluate_all(dz)
    e, s = table.evaluate(dz)
    assert np.max(np.abs(e - e_exact)) <= MAX_RELATIVE_ERROR * np.ptp(e_exact)
    assert np.max(np.abs(s - s_exact)) <= MAX_RELATIVE_ERROR * np.ptp(s_exact)
    # the CasADi lookup that the compiled loop step runs is the same table
    f = table_function(table)
    for z in dz[:200:20]:
        got = f(z)
        assert float(got[0]) == pytest.approx(float(table.evaluate(np.array([z]))[0][0]), abs=1e-12)
        assert float(got[1]) == pytest.approx(float(table.evaluate(np.array([z]))[1][0]), abs=1e-12)
    assert build_table(model) is table  # built once per curve


def test_a_curve_with_kinks_is_refused_and_the_loop_runs_it_exactly():
    """The uniform-ellipse model has kinks where an ellipse vertex crosses the detector edge: no cubic follows them
    to 1e-6 with 4096 knots, so the table is refused and the loop evaluates the model itself."""
    from greybox.errors import ComputationError

    model = SCurveModel("analytical")
    with pytest.raises(ComputationError, match="misses the exact model"):
        build_table(model)
    loop = FocusLoop(load_actuator(DATA / "dvd_focus_actuator.toml"), model)
    assert loop.table is None and loop.step_kind == "analytical"


def test_loop_on_the_table_equals_the_loop_on_the_exact_model():
    loop = FocusLoop(load_actuator(DATA / "dvd_focus_actuator.toml"), SCurveModel("gaussian"))
    assert loop.scurve_table and loop.step_kind.startswith("table:") and not loop.exact().scurve_table
    A, B, d = loop.design_plant()
    K = standard_controller(A, B, d, loop.Ts).controller
    disc = Disc(f_rot_hz=33.0, deviation_um=150.0)
    n = 20_000
    zd = disc.vertical_deviation(np.arange(n) * loop.Ts)
    noise = 2e-3 * np.random.default_rng(0).standard_normal(n)
    fast = loop.simulate(zd, main=K, disc=disc, noise=noise)
    exact = loop.exact().simulate(zd, main=K, disc=disc, noise=noise)
    ptp = np.ptp(SCurveModel("gaussian").evaluate(np.linspace(-20e-6, 20e-6, 2001)))
    assert np.max(np.abs(fast.e - exact.e)) <= 10 * MAX_RELATIVE_ERROR * ptp
    np.testing.assert_array_equal(fast.mode, exact.mode)
