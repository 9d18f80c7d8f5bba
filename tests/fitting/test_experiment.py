"""The experiment-design helper (issue 26) on the DVD focus actuator in its locked loop: the design keeps u under the
DAC limit (checked on the simulated design), meets the targets on a fresh simulated record (its σ measured by the
output-error information, itself tested against scipy in test_identifiability.py), and its prediction follows the
1/√N law; the record the issue starts from (0.6 s, one sample per bit) does not meet them."""

import numpy as np
import pytest
from conftest import DATA

from greybox import InputError
from greybox.fitting.experiment import design_experiment, prbs_record


@pytest.fixture(scope="module")
def loop():
    from greybox.dvd.actuator import load_actuator
    from greybox.dvd.identification import lens_controller

    model = load_actuator(DATA / "dvd_focus_actuator.toml")
    K = lens_controller(model)
    return model, (np.asarray(K.R), np.asarray(K.S))


def test_dvd_design_meets_its_targets_under_the_dac_limit(loop):
    model, K = loop
    targets = {"f0_hz": 0.05, "zeta": 0.05, "sens_mm_per_V": 0.05}
    design = design_experiment(model, K, targets=targets, noise=0.02, u_limit=5.0)
    assert design.met
    achieved = dict(zip(design.achieved.names, design.achieved.relative_std))
    for name, target in targets.items():
        assert achieved[name] <= target
        assert achieved[name] == pytest.approx(design.predicted[name], rel=0.1)  # the 1/√N law held
    rec = prbs_record(model, K, samples=design.samples, amplitude=design.amplitude, cell_samples=design.cell_samples,
                      noise=0.02, seed=1)
    assert np.max(np.abs(rec["u"])) <= 5.0
    # the record (one sample per bit, 52 920 samples) is far from it: the helper's first candidate says so
    first = next(c for c in design.candidates if c["cell_samples"] == 1)
    assert first["samples_needed"] > 20 * design.samples
    assert "targets met: yes" in design.text() and design.to_dict()["met"] is True


def test_design_refuses_unknown_parameters(loop):
    model, K = loop
    with pytest.raises(InputError, match="not a free parameter"):
        design_experiment(model, K, targets={"R_ohm": 0.1}, noise=0.02, u_limit=5.0)
    with pytest.raises(InputError, match="positive"):
        design_experiment(model, K, targets={"zeta": 0.0}, noise=0.02, u_limit=5.0)
