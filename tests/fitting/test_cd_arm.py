"""The DaISy CD-player arm (identification issue §4): the grey-box model data/cd_arm.toml, refitted from its stored
estimate, against N4SID (nfoursid, the test-only reference) and least-squares ARX computed here. The record is
the shipped data/cd_arm_daisy.dat."""

import importlib.util
import json

import numpy as np
import pytest
from conftest import ROOT

DATA = ROOT / "data" / "cd_arm_daisy.dat"  # shipped (data/README.md)
SHARED = ROOT.parent / "shared" / "data" / "daisy_cd_player_arm.dat"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("cd_arm", ROOT / "examples" / "cd_arm.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not SHARED.exists(), reason="../shared/data is not here")
def test_the_shipped_record_is_the_daisy_file():
    assert DATA.read_bytes() == SHARED.read_bytes()


def test_the_daisy_reader_and_the_split(example):
    ut, yt, uv, yv = example.records()
    raw = np.loadtxt(DATA)
    assert ut.shape == (2, 1500) and uv.shape == (2, 548)
    np.testing.assert_allclose(ut, raw[:1500, :2].T - raw[:1500, :2].mean(axis=0)[:, None])
    np.testing.assert_allclose(yv, raw[1500:, 2:].T - raw[:1500, 2:].mean(axis=0)[:, None])


def test_grey_box_beats_n4sid_and_arx_with_fewer_parameters(example):
    pytest.importorskip("nfoursid")
    from greybox.fitting.oe import validate_simulation

    ut, yt, uv, yv = example.records()
    model, result = example.grey_box(ut, yt, staged=False)
    assert result.converged
    fits = validate_simulation(model, result.theta, uv, yv, estimate_x0=True)["fit_percent"]
    stored = json.loads((ROOT / "docs" / "cd_arm_estimate.json").read_text())
    assert set(stored) == set(model.parameters.free_names) and model.d0 == 24 < 28  # order 6 black box with D: 28
    baselines = [example.n4sid(ut, yt, uv, yv, 2), example.n4sid(ut, yt, uv, yv, 4), example.arx(ut, yt, uv, yv)]
    np.testing.assert_allclose(baselines[0][0], [70.3, 78.4], atol=0.05)  # the numbers
    np.testing.assert_allclose(baselines[1][0], [71.9, 80.2], atol=0.05)
    for base_fits, _count in baselines:
        assert all(g > b for g, b in zip(fits, base_fits))
    np.testing.assert_allclose(fits, [76.1, 83.4], atol=0.1)  # docs/cd_arm.md's table
