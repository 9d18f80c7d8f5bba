"""The linear output-error fit by the generic shooting NLP (fitting.oe_shooting) against the linear fit's own NLP
(fitting.oe, an independent graph: mapaccum of the loop, AD Jacobian): the same θ̂ and σ on the shipped seed record,
by single and by multiple shooting."""

from pathlib import Path

import numpy as np
import pytest

from greybox.fitting.io import read_closed_loop_csv
from greybox.fitting.oe import fit_output_error
from greybox.fitting.oe_shooting import fit_output_error_shooting
from greybox.modelfile import load_model
from greybox.rs import load_controller

DATA = Path(__file__).resolve().parents[2] / "data"




@pytest.mark.parametrize("shooting, segments", [("single", None), ("multiple", 6)])
def test_the_shooting_fit_is_the_linear_fit(shooting, segments):
    model = load_model(DATA / "seed_plant.toml")
    K = load_controller(DATA / "seed_controller.toml", Ts=model.Ts)
    data = read_closed_loop_csv(DATA / "seed_record.csv", Ts=model.Ts)
    reference = fit_output_error(model, data.r[None, :], data.y[None, :], controller=(K.R, K.S))
    ours = fit_output_error_shooting(model, data.r[None, :], data.y[None, :], controller=(K.R, K.S),
                                     shooting=shooting, segments=segments)
    assert ours.converged and reference.converged
    assert np.max(np.abs(ours.theta / reference.theta - 1)) < 1e-6
    assert np.max(np.abs(ours.theta_std / reference.theta_std - 1)) < 1e-4


def test_the_result_names_its_parameters_in_text_and_json():
    """An OEResult (linear and shooting fits alike) prints and serialises θ by the model file's names."""
    import json

    model = load_model(DATA / "seed_plant.toml")
    K = load_controller(DATA / "seed_controller.toml")
    data = read_closed_loop_csv(DATA / "seed_record.csv")
    for result in (fit_output_error(model, data.r[None, :], data.y[None, :], controller=(K.R, K.S)),
                   fit_output_error_shooting(model, data.r[None, :], data.y[None, :], controller=(K.R, K.S))):
        doc = json.loads(json.dumps(result.to_dict()))
        assert list(doc["theta"]) == list(model.parameters.free_names) == result.parameter_names
        assert doc["theta"]["theta1"] == pytest.approx(float(result.theta[0]))
        assert "  theta2           = " in str(result)
