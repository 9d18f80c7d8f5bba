"""Unit and property tests of the #31 validation: the controller-vs-u check behind the identify verdict, the record
columns (repeated names, k, t), the DVD configuration ranges, the design spec's band, the continuous model's modes
against Nyquist, the codegen full scale and the controller file's keys. Each reference is independent of the code
under test: a closed form, a predicate written out here, or a simulation by another module."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from greybox.errors import InputError

R0, S0 = [0.8659, -1.2763, 0.5204], [1, -0.6283, -0.3717]


def seed_loop(samples=1500, excitation="reference"):
    from greybox.modelfile import load_model
    from greybox.simulation import prbs, simulate_closed_loop
    model = load_model(Path(__file__).resolve().parents[2] / "data" / "seed_plant.toml")
    r = prbs(samples, cells=7, divider=2)
    run = simulate_closed_loop(model, R0, S0, r, p=0.05 * np.random.default_rng(0).standard_normal(samples),
                               excitation=excitation)
    return model, r, run.y, run.u


LOOP = seed_loop()


@pytest.fixture
def loop():
    return LOOP


# -- the controller against the record's u ------------------------------------------------------------------------

def test_the_record_controller_matches_its_u(loop):
    from greybox.fitting.identify import controller_match

    _, r, y, u = loop
    match = controller_match(R0, S0, r, y, u)
    assert match["passed"] and match["mismatch"] < 1e-8


@given(st.floats(-5, 5).filter(lambda g: abs(g - 1) > 1e-3))
def test_a_scaled_R_gives_the_closed_form_mismatch(g):
    # v = S u − g R e = (1 − g) R e on the record, so ρ = |1 − g| / max(1, |g|) (std(S u) = std(R e))
    from greybox.fitting.identify import controller_match

    _, r, y, u = LOOP
    match = controller_match(np.multiply(g, R0), S0, r, y, u)
    assert match["mismatch"] == pytest.approx(abs(1 - g) / max(1.0, abs(g)), rel=1e-6, abs=1e-8)
    assert match["passed"] == (abs(1 - g) / max(1.0, abs(g)) <= 0.05)



def test_input_excitation_uses_its_own_law():
    from greybox.fitting.identify import controller_match

    _, r, y, u = seed_loop(excitation="input")
    assert controller_match(R0, S0, r, y, u, excitation="input")["mismatch"] < 1e-8
    assert not controller_match(R0, S0, r, y, u, excitation="reference")["passed"]


def test_offsets_do_not_count(loop):
    from greybox.fitting.identify import controller_match

    _, r, y, u = loop
    assert controller_match(R0, S0, r - r.mean(), y - y.mean(), u + 3.0)["mismatch"] < 1e-8


def test_the_verdict_names_a_controller_that_does_not_match(loop):
    from greybox.fitting.identify import identify

    model, r, y, u = loop
    wrong = identify(model, {"r": r, "y": y, "u": u}, ([40.0, -30.0], [1.0, -1.0]), covariance=False)
    assert wrong.status.startswith("not converged") and "does not match the record's u" in wrong.status
    assert wrong.checks["controller"]["mismatch"] > 0.5
    right = identify(model, {"r": r, "y": y, "u": u}, (R0, S0), covariance=False)
    assert right.checks["controller"]["passed"] and "does not match" not in right.status
    without_u = identify(model, {"r": r, "y": y}, ([40.0, -30.0], [1.0, -1.0]), covariance=False)
    assert "controller" not in without_u.checks  # no u, no check (and no claim)


# -- record columns -----------------------------------------------------------------------------------------------

@given(st.floats(-1e6, 1e6), st.floats(1e-6, 1e3), st.integers(3, 400))
def test_a_uniform_time_column_printed_to_6_digits_is_accepted(t0, Ts, n):
    from greybox.record import check_time_column

    t = np.array([float(f"{t0 + k * Ts:.6g}") for k in range(n)])
    if np.max(np.abs(t - (t0 + Ts * np.arange(n)))) > 0.005 * Ts:
        return  # 6 digits do not resolve one step at this offset: not a uniform record as printed
    assert check_time_column(t, "t") == pytest.approx(Ts, rel=0.02)


@given(st.integers(5, 300), st.data())
def test_one_time_off_the_grid_by_more_than_1_percent_is_refused(n, data):
    from greybox.record import check_time_column

    t = np.arange(n, dtype=float)
    k = data.draw(st.integers(1, n - 2))
    t[k] += data.draw(st.sampled_from([-1, 1])) * data.draw(st.floats(0.02, 0.9))
    with pytest.raises(InputError, match="not uniformly spaced"):
        check_time_column(t, "t")


@given(st.floats(0.1, 10), st.floats(0.1, 10))
def test_a_time_step_other_than_Ts_is_refused(step, Ts):
    from greybox.record import check_time_column

    t = step * np.arange(50)
    if abs(step - Ts) > 1.1e-3 * Ts:
        with pytest.raises(InputError, match="the model samples at"):
            check_time_column(t, "t", Ts)
    elif abs(step - Ts) < 0.9e-3 * Ts:
        check_time_column(t, "t", Ts)


@given(st.permutations(list(range(12))), st.integers(-5, 5))
def test_the_sample_index_must_count(order, start):
    from greybox.record import check_sample_index

    k = np.array(order, dtype=float) + start
    if list(order) == sorted(order):
        check_sample_index(k, "k")
    else:
        with pytest.raises(InputError, match="must count the samples"):
            check_sample_index(k, "k")


names = st.sampled_from(["r", "y", "u", "k", "t", "r1", "y1", "x"])


@given(st.lists(names, min_size=2, max_size=6), st.booleans())
def test_csv_records_with_a_repeated_column_are_refused(tmp_path_factory, header, upper):
    from greybox.fitting.io import read_closed_loop_csv

    header = [h.upper() if upper and i % 2 else h for i, h in enumerate(header)]
    folder = tmp_path_factory.mktemp("csv")
    rows = "".join(",".join(str((j + 1) * (i % 3 - 1) + j) for j in range(len(header))) + "\n" for i in range(40))
    path = folder / "rec.csv"
    path.write_text(",".join(header) + "\n" + rows)
    repeated = len({h.lower() for h in header}) < len(header)
    try:
        read_closed_loop_csv(path)
    except InputError as exc:
        if repeated:
            assert "appears twice" in str(exc)
        return
    assert not repeated, header


# -- the DVD configuration's ranges -------------------------------------------------------------------------------

@given(st.sampled_from([(s, k) for s, keys in __import__("greybox.dvd.config", fromlist=["RANGES"]).RANGES.items()
                        for k in keys]),
       st.one_of(st.floats(-1e308, 1e308), st.floats(-1e4, 1e4)))
def test_a_config_value_is_accepted_only_in_its_range(entry, value):
    from greybox.dvd.config import RANGES, SCHEMA, pickup_config_from_dict

    section, key = entry
    low, high = RANGES[section][key]
    doc = {"focus": {"actuator": "a.toml", "scurve": {"parameters": {"gain": 1.0}}}}
    table = doc
    for part in section.split("."):  # [focus.startup] is the table "startup" inside [focus]
        table = table.setdefault(part, {})
    table[key] = value
    try:
        config = pickup_config_from_dict(doc)
    except InputError as exc:
        if not low <= value <= high:
            assert f"[{section}] {key}" in str(exc) and "accepted range" in str(exc) or "positive" in str(exc) \
                or "non-negative" in str(exc)
        return
    assert low <= value <= high and SCHEMA[section][key]
    assert config[section][key] == value


def test_fade_longer_than_the_run_is_refused():
    from greybox.dvd.config import pickup_config_from_dict

    doc = {"focus": {"actuator": "a.toml", "scurve": {"parameters": {"gain": 1.0}}, "jump": {"fade_s": 0.05}}}
    with pytest.raises(InputError, match=r"\[focus.jump\] fade_s"):
        pickup_config_from_dict(doc)  # duration_s defaults to 0.05
    doc["focus"]["jump"]["fade_s"] = 0.049
    pickup_config_from_dict(doc)


def test_a_slow_fs_is_named_as_the_cause():
    from greybox.dvd.config import pickup_config_from_dict

    doc = {"sampling": {"fs_hz": 44100.0}, "focus": {"actuator": "a.toml", "scurve": {"parameters": {"gain": 1.0}}}}
    with pytest.raises(InputError, match=r"\[sampling\] fs_hz = 44100 is too slow.*at least 64865 Hz"):
        pickup_config_from_dict(doc)  # 8000 µm/s · 6 / 0.74 µm = 64 865 Hz


# -- the design spec ----------------------------------------------------------------------------------------------

@given(st.floats(-20, 20), st.floats(-20, 20))
def test_the_objective_band_is_ordered_and_below_nyquist(f1, f2):
    from greybox.control_design.spec import spec_from_dict

    doc = {"plant": {"Ts": 0.05, "A": [1, -0.5], "B": [1.0]},
           "design": {"poles": [{"z": 0.5}], "objective": "min_sup", "objective_band_hz": [f1, f2]}}
    ok = 0 <= f1 < f2 <= 10.0  # Nyquist of Ts = 0.05 s
    try:
        spec = spec_from_dict(doc)
    except InputError as exc:
        assert not ok and "objective_band_hz" in str(exc)
        return
    assert ok and spec.objective_band_hz == (f1, f2)


@given(st.one_of(st.text(max_size=5), st.integers(), st.floats(), st.none(), st.lists(st.booleans(), max_size=2)))
def test_integrator_is_a_bool(value):
    from greybox.control_design.spec import spec_from_dict

    doc = {"plant": {"Ts": 0.05, "A": [1, -0.5], "B": [1.0]}, "design": {"poles": [{"z": 0.5}], "integrator": value}}
    with pytest.raises(InputError, match=r"\[design\].integrator"):
        spec_from_dict(doc)


# -- a continuous model's modes -----------------------------------------------------------------------------------

@given(st.floats(10, 20000), st.floats(0.001, 0.9))
def test_an_oscillatory_mode_above_nyquist_is_refused(f0, zeta):
    from greybox.modelfile import model_from_dict

    w = 2 * math.pi * f0
    doc = {"model": {"time": "continuous", "Ts": 1e-3},
           "matrices": {"F": [[0, 1], [-w * w, -2 * zeta * w]], "G": [[0], [1]], "C": [[w * w, 0]]}}
    damped = f0 * math.sqrt(1 - zeta * zeta)  # the imaginary part of the poles, in Hz
    if damped > 500 * (1 + 1e-9):
        with pytest.raises(InputError, match="above the Nyquist frequency 500 Hz"):
            model_from_dict(doc)
    elif damped < 500 * (1 - 1e-9):
        model_from_dict(doc)


def test_a_fast_real_mode_is_kept():
    from greybox.modelfile import model_from_dict

    doc = {"model": {"time": "continuous", "Ts": 1e-3}, "matrices": {"F": [[-1e5]], "G": [[1]], "C": [[1e5]]}}
    assert model_from_dict(doc).n_states == 1


# -- codegen and controller files ---------------------------------------------------------------------------------

@given(st.floats(1e-300, 1e300), st.floats(1e-300, 1e300))
def test_the_full_scale_ratio_is_bounded(e, u):
    from greybox.control_design.codegen import realise

    ratio = e / u
    if 1e-12 <= ratio <= 1e12:
        real = realise(R0, S0, 1.0, full_scale=(e, u))
        assert real.full_scale == (e, u)
    else:
        with pytest.raises(InputError, match="E_FS/U_FS"):
            realise(R0, S0, 1.0, full_scale=(e, u))


@given(st.text(alphabet="abcdefghijklmnopqrstuvwxyzRSTD_", min_size=1, max_size=6))
def test_a_controller_file_key_outside_the_schema_is_refused(tmp_path_factory, key):
    from greybox.rs import CONTROLLER_KEYS, load_controller

    path = tmp_path_factory.mktemp("k") / "k.toml"
    extra = "" if key in ("R", "S") else f'{key} = "x"\n' if key in ("name", "description") else f"{key} = 1.0\n"
    path.write_text(f"[controller]\nR = {R0}\nS = {S0}\n{extra}")
    if key in CONTROLLER_KEYS:
        assert list(load_controller(path).R) == R0
    else:
        with pytest.raises(InputError, match=f"unknown key '{key}'"):
            load_controller(path)


# -- an infeasible Youla template is named ------------------------------------------------------------------------

def test_the_template_that_makes_the_youla_program_fail_is_named():
    from greybox.control_design.design import design
    from greybox.control_design.spec import spec_from_dict
    from greybox.errors import ComputationError

    doc = {"plant": {"Ts": 0.05, "delay": 2, "A": [1, -1.5, 0.7], "B": [1.0, 0.5]},
           "design": {"HS": [1, -1], "poles": [{"frequency_hz": 1.9, "damping": 0.8}], "youla_order": 6,
                      "objective": "min_q"},
           "template": [{"function": "Sup", "upper_db": 20.0, "f_min_hz": 3.0, "name": "roll-off"},
                        {"function": "Syp", "upper_db": -200.0, "f_max_hz": 0.2, "name": "impossible"}]}
    with pytest.raises(ComputationError) as info:
        design(spec_from_dict(doc))
    message = str(info.value)
    assert "binding template is impossible" in message and "roll-off" not in message
    assert "Try another solver" not in message


def test_a_controller_that_destabilises_the_known_plant_is_refused_by_the_quantisation_report():
    from greybox.control_design.quantisation import Plant, analyse
    from greybox.rs import loop_is_stable

    plant = Plant("design plant", [1, -1.5, 0.7], [0, 1.0, 0.5], 2)
    assert not loop_is_stable(plant.A, plant.B, plant.d, [-5.0], [1.0])  # the reference: P = A S + q⁻ᵈ B R
    with pytest.raises(InputError, match="does not stabilise the plant 'design plant'"):
        analyse([-5.0], [1.0], 0.05, [plant])
