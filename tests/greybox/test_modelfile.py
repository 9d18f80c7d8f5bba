"""TOML model files: round trips and every kind of malformed file, each an InputError naming the file and key."""

import tomllib

import numpy as np
import pytest
from conftest import DATA
from hypothesis import given
from hypothesis import strategies as st

from greybox import InputError
from greybox.modelfile import load_model, model_from_dict
from greybox.testing import random_model_document, to_toml

SEED = (DATA / "seed_plant.toml").read_text()


def write(tmp_path, text, name="m.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@given(st.integers(0, 10_000), st.integers(1, 4), st.sampled_from(["continuous", "discrete"]))
def test_toml_round_trip(seed, n, time):
    """document → TOML text → parsed → model: same Γ as the model built from the document directly."""
    doc = random_model_document(n, time=time, seed=seed)
    text = to_toml(doc)
    assert tomllib.loads(text) == doc
    np.testing.assert_array_equal(model_from_dict(tomllib.loads(text)).gamma(), model_from_dict(doc).gamma())


def test_parameter_tables(tmp_path):
    text = SEED.replace("theta3 = -0.5", 'theta3 = { value = -0.5, min = -1, max = 0, fixed = true, unit = "V" }')
    model = load_model(write(tmp_path, text))
    assert model.parameters.free_names == ("theta1", "theta2", "theta4")
    assert model.parameters["theta3"].unit == "V"
    assert model.jacobian().shape == (4, 3)


BAD = [
    # (replace this, with that, message fragment)
    ('name = "seed-2.5"', 'name = "seed-2.5"\ncolour = "red"', "[model] has unknown key 'colour'"),
    ("[matrices]", "[matrices]\nE = [[1]]", "[matrices] unknown key 'E'"),
    ("[matrices]", "[matrices]\nF = [[1, 0], [0, 1]]", "(that is a continuous-time key)"),
    ('B = [[1], [0]]', "", "[matrices] missing matrix B"),
    ('B = [[1], [0]]', "B = [[1], [0], [2]]", "[matrices] B is 3×1, expected 2×1"),
    ('B = [[1], [0]]', "B = [1, 0]", "expected a list of rows"),
    ('B = [[1], [0]]', "B = [[1, 2], [0]]", "row 1 has 1 entries, row 0 has 2"),
    ('B = [[1], [0]]', "B = []", "expected a non-empty list of rows"),
    ('B = [[1], [0]]', 'B = [[1], [0]]\nD = [[0, 1]]', "[matrices] D is 1×2, expected 1×1"),
    ('B = [[1], [0]]', 'B = [["theta9"], [0]]', "[matrices] B[0][0]: undefined name 'theta9'"),
    ('B = [[1], [0]]', 'B = [["log(theta3)"], [0]]', "[matrices] B[0][0] is not finite"),
    ('B = [[1], [0]]', 'B = [[nan], [0]]', "[matrices] B[0][0]: value nan is not finite"),
    ('B = [[1], [0]]', 'B = [[inf], [0]]', "[matrices] B[0][0]: value inf is not finite"),
    ('B = [[1], [0]]', 'B = [[true], [0]]', "B[0][0]: expected a number or an expression string"),
    ('B = [[1], [0]]', 'B = [["__import__(\'os\')"], [0]]', "B[0][0]: call of '__import__'"),
    ("theta1 = 0.6", "theta1 = nan", "theta1: value must be finite"),
    ("theta1 = 0.6", 'theta1 = "0.6"', "theta1: value must be a number"),
    ("theta1 = 0.6", "theta1 = { min = 0 }", "theta1: missing 'value'"),
    ("theta1 = 0.6", "theta1 = { value = 0.6, step = 1 }", "[parameters] theta1 has unknown key 'step'"),
    ("theta1 = 0.6", "theta1 = { value = 9, max = 5 }", "outside [min, max]"),
    ("theta1 = 0.6", "theta1 = { value = 0.6, fixed = 1 }", "fixed must be true or false"),
    ("theta1 = 0.6", "pi = 0.6", "reserved"),
    ('time = "discrete"', 'time = "hybrid"', "[model] time must be"),
    ('time = "discrete"', 'time = "continuous"', "(that is a discrete-time key)"),
    ("Ts = 1.0", "Ts = -1.0", "[model] Ts must be a positive number"),
    ("Ts = 1.0", "Ts = nan", "[model] Ts must be a positive number"),
    ("delay = 0", "delay = 1.5", "[model] delay must be a non-negative whole number"),
    ("delay = 0", "delay = -1", "[model] delay must be a non-negative whole number"),
    ("delay = 0", 'delay = 0\ndiscretization = "zoh"', "discretization applies to continuous models only"),
    ("[matrices]", "[matrix]", "top level has unknown key 'matrix'"),
    ("Ts = 1.0", "Ts = 1.0\nTs = 2.0", "invalid TOML"),
]


@pytest.mark.parametrize("old, new, message", BAD, ids=[b[2][:40] for b in BAD])
def test_malformed_model_files(tmp_path, old, new, message):
    assert old in SEED
    path = write(tmp_path, SEED.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_model(path)
    text = str(info.value)
    assert text.startswith(str(path)), text
    assert message in text, text


def test_continuous_needs_ts(tmp_path):
    doc = random_model_document(2, time="continuous")
    del doc["model"]["Ts"]
    with pytest.raises(InputError, match="Ts is required"):
        model_from_dict(doc, source="x.toml")


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_model(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="is a directory"):
        load_model(tmp_path)
    path = tmp_path / "latin1.toml"
    path.write_bytes("name = 'caf\xe9'".encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8"):
        load_model(path)


def test_model_file_is_not_modified(tmp_path):
    path = write(tmp_path, SEED)
    before = path.read_bytes()
    load_model(path).gamma()
    assert path.read_bytes() == before
