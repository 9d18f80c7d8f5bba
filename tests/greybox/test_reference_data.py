"""Exact sampling of the public SLICOT 'CD player' benchmark (120 states, 2×2): scipy and the published DC gain."""

import casadi as ca
import numpy as np
import pytest
import scipy.signal as ss

from greybox import ParameterSet, ParametricStateSpace


@pytest.fixture
def cdplayer(shared_data):
    from scipy.io import loadmat

    mat = loadmat(shared_data / "slicot_cdplayer.mat")
    return mat["A"].toarray(), np.asarray(mat["B"], dtype=float), np.asarray(mat["C"], dtype=float)


@pytest.mark.parametrize("Ts", [1e-4, 1e-3])  # ‖F·Ts‖₁ ≈ 4.4 and 44
def test_cdplayer_zoh_and_dc_gain(cdplayer, Ts):
    F, G, C = cdplayer
    model = ParametricStateSpace(parameters=ParameterSet(), symbols=ca.SX(0, 1), matrices={"F": F, "G": G, "C": C},
                                 time="continuous", Ts=Ts, name="cdplayer")
    m = model.discrete_matrices()
    Ad, Bd, *_ = ss.cont2discrete((F, G, C, np.zeros((2, 2))), Ts, method="zoh")
    assert np.linalg.norm(m.A - Ad) / np.linalg.norm(Ad) <= 1e-12
    assert np.linalg.norm(m.B - Bd) / np.linalg.norm(Bd) <= 1e-12
    # ZOH keeps the DC gain: the published G(0) ≈ [[4.6551e4, −6.74e−3], [−1.4314, −325.88]] (shared/data/README.md)
    np.testing.assert_allclose(model.dc_gain(), [[4.6551e4, -6.74e-3], [-1.4314, -325.88]], rtol=5e-4)
