"""The DaISy CD-player arm (issue 26): the grey-box models data/cd_arm.toml and data/cd_arm_compact.toml fitted from
their files' values by the default strategy, against N4SID (nfoursid) and least-squares ARX computed here. The record is
the shipped data/cd_arm_daisy.dat."""

import importlib.util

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


def test_the_baselines_are_the_issues_numbers(example):
    pytest.importorskip("nfoursid")
    ut, yt, uv, yv = example.records()
    np.testing.assert_allclose(example.n4sid(ut, yt, uv, yv, 2)[0], [70.3, 78.4], atol=0.05)  # issue 26's table
    np.testing.assert_allclose(example.n4sid(ut, yt, uv, yv, 4)[0], [71.9, 80.2], atol=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("path, fits, cost", [("cd_arm.toml", [73.3, 84.2], 0.03664),
                                              ("cd_arm_compact.toml", [74.4, 84.6], None)])
def test_the_default_strategy_from_the_files_values(example, path, fits, cost):
    """What docs/cd_arm.md quotes: each grey box fitted from its own file's values by the default strategy, by training
    cost alone, beats N4SID (n = 2, 4) and ARX on y2 with fewer parameters than an order-6 black box (28), and ends
    within the budget. Issue 26's goal (y1 ≥ 76.0) is not met: the lowest training cost validates lower on y1 than
    worse local optima do (docs/cd_arm.md)."""
    import time

    from greybox.fitting.oe import validate_simulation

    ut, yt, uv, yv = example.records()
    t0 = time.perf_counter()
    model, result = example.grey_box(ut, yt, path)
    seconds = time.perf_counter() - t0
    check = validate_simulation(model, result.theta, uv, yv, estimate_x0=True)["fit_percent"]
    assert model.d0 < 28 and result.strategy["ran"] == 18 and not result.strategy["interrupted"]
    if not result.strategy["cut_short"]:  # on a loaded machine the budget may cut a phase: then only the bound holds
        np.testing.assert_allclose(check, fits, atol=0.15)
        if cost is not None:
            assert result.cost == pytest.approx(cost, rel=2e-3)
    assert seconds < 120 + 20  # the budget (100 s) and the set-up; the CLI's 120 s is measured in docs/cd_arm.md
    assert check[1] > 83.0 and check[1] > 80.2 + 2  # N4SID n = 4 on y2
    arx_fits, _ = example.arx(ut, yt, uv, yv)
    assert check[1] > arx_fits[1]
