"""Hypothesis fuzzing of every reader: whatever the document, a reader returns its typed object or raises InputError
naming the file or key; nothing else escapes (no TypeError, KeyError, OverflowError, RecursionError …).

The default profile tries a few dozen documents per reader; ``HYPOTHESIS_PROFILE=thorough`` tries 1000.
"""

import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from greybox.errors import InputError

scalars = (st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.integers(-3, 12)
           | st.floats(allow_nan=True, allow_infinity=True) | st.floats(-10, 10) | st.text(max_size=12)
           | st.sampled_from(["a", "theta1", "0.5", "-a + 1", "exp(a)", "__import__('os')", "1e400", "pi", "Syp"]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(
    st.text(max_size=8), inner, max_size=4), max_leaves=25)


def document(sections: dict[str, list[str]]):
    """Dicts whose section and key names are mostly the valid ones, with values of any shape."""
    keys = {name: st.sampled_from(names) | st.text(max_size=6) for name, names in sections.items()}
    section = st.sampled_from(list(sections)) | st.text(max_size=6)

    @st.composite
    def build(draw):
        doc = {}
        for _ in range(draw(st.integers(0, len(sections) + 1))):
            name = draw(section)
            table = draw(st.dictionaries(keys.get(name, st.text(max_size=6)), values, max_size=6))
            doc[name] = table if draw(st.booleans()) or not table else draw(values)
        return doc

    return build()


def only_input_errors(call) -> None:
    try:
        call()
    except InputError:
        pass


FUZZ = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large], deadline=None)

MODEL = {"model": ["name", "time", "Ts", "discretization", "delay"], "parameters": ["a", "b", "theta1"],
         "matrices": ["A", "B", "C", "D", "F", "G"]}
SPEC = {"plant": ["Ts", "delay", "A", "B", "model", "theta", "name", "check"],
        "design": ["HS", "HR", "integrator", "internal_model", "nyquist_opening", "notches", "poles", "youla_order",
                   "robust", "objective", "objective_band_hz", "reduce_to", "grid_points", "robust_iterations"],
        "margins": ["modulus", "delay_s"], "template": ["function", "upper_db", "f_min_hz", "f_max_hz"],
        "robustness": ["method", "points", "samples", "seed", "parameters"]}


@FUZZ
@given(document(MODEL))
def test_model_documents(doc):
    from greybox.modelfile import model_from_dict

    only_input_errors(lambda: model_from_dict(doc, source="fuzz.toml"))


@FUZZ
@given(document(SPEC))
def test_design_specs(doc):
    from greybox.control_design.spec import spec_from_dict

    only_input_errors(lambda: spec_from_dict(doc, source="fuzz.toml", base=Path(tempfile.gettempdir())))


@FUZZ
@given(st.data())
def test_focus_configs(data):
    from greybox.dvd.config import SCHEMA, SUBSECTIONS, pickup_config_from_dict

    # the top-level sections; [focus] and [radial] also hold their subsections' names ([focus.scurve] is "scurve")
    doc = data.draw(document({name: list(keys) + list(SUBSECTIONS.get(name, ())) for name, keys in SCHEMA.items()
                              if "." not in name}))
    only_input_errors(lambda: pickup_config_from_dict(doc, source="fuzz.toml"))


@FUZZ
@given(values, st.sampled_from([".json", ".toml"]))
def test_controller_files(value, suffix):
    from greybox.modelfile import model_to_toml
    from greybox.rs import load_controller

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"k{suffix}"
        if suffix == ".json":
            path.write_text(json.dumps(value, allow_nan=True))
        else:
            try:
                path.write_text(model_to_toml({"controller": value}) if isinstance(value, dict) else f"x = {value!r}")
            except TypeError:
                path.write_text("[controller]\nR = [1]\n")
        only_input_errors(lambda: load_controller(path, Ts=1.0))


cells = st.sampled_from(["1", "-2.5", "0", "1e3", "nan", "inf", "x", "", " 3 ", "1_0", "1" * 200, "0x10", "--1"])
headers = st.lists(st.sampled_from(["r", "y", "u", "r1", "r2", "y1", "y2", "dz_um", "dz_nm", "dz", "e_F", "VA", "VB",
                                    "VC", "VD", "t", "k", "x"]), min_size=0, max_size=5)


@FUZZ
@given(headers, st.lists(st.lists(cells, max_size=6), max_size=30), st.binary(max_size=20))
def test_csv_readers(header, rows, noise):
    from greybox.dvd.scurve_io import read_scurve_csv
    from greybox.fitting.io import read_closed_loop_csv

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "f.csv"
        text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows)
        path.write_bytes(text.encode() + (noise if noise[:1] == b"#" else b""))
        only_input_errors(lambda: read_closed_loop_csv(path))
        only_input_errors(lambda: read_scurve_csv(path))


arrays = st.one_of(
    st.integers(0, 4).flatmap(lambda n: st.just(np.eye(n) * 0.5)),
    st.just(np.array([["a"]])), st.just(np.ones((2, 2, 2))), st.just(np.array([1 + 1j])), st.just(np.array([np.nan])),
    st.lists(st.floats(-5, 5), min_size=0, max_size=6).map(np.array), st.just(np.array(True)), st.just(np.array(-1.0)),
)


@FUZZ
@given(st.dictionaries(st.sampled_from(["A", "B", "C", "D", "dt", "Ts", "x"]), arrays, max_size=6))
def test_state_space_files(mats):
    from greybox.inputs import read_state_space

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "s.npz"
        np.savez(path, **mats)
        only_input_errors(lambda: read_state_space(path))


@FUZZ
@given(st.text(max_size=200))
def test_toml_text(text):
    from greybox.modelfile import load_model

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "m.toml"
        path.write_text(text)
        only_input_errors(lambda: load_model(path))
