"""The summary behind `greybox model`: its JSON form agrees with the model's own methods, for every layout."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from greybox.modelfile import model_from_dict
from greybox.report import describe_model, plot_bode
from greybox.testing import random_model_document


@given(st.integers(0, 1000), st.integers(1, 4), st.integers(1, 2), st.integers(1, 2), st.booleans())
def test_json_layout_matches_the_model(seed, n, nu, ny, feedthrough):
    model = model_from_dict(random_model_document(n, n_inputs=nu, n_outputs=ny, feedthrough=feedthrough, seed=seed))
    data = json.loads(json.dumps(describe_model(model).to_dict(), allow_nan=False))
    A, B = model.polynomials()
    np.testing.assert_allclose(data["gamma"]["a"], A[1:], rtol=1e-15)
    if model.is_siso:
        np.testing.assert_allclose(data["gamma"]["b"], B[0, 0, 1:], rtol=1e-15)
        assert ("b0" in data["gamma"]) == feedthrough
        if feedthrough:
            assert data["gamma"]["b0"] == pytest.approx(B[0, 0, 0], rel=1e-15)
    else:
        expected = B if feedthrough else B[:, :, 1:]
        np.testing.assert_allclose(np.array(data["gamma"]["b"]), expected, rtol=1e-15)
    assert np.array(data["jacobian"]).shape == (len(model.gamma_labels), model.d0)
    assert len(data["gamma_labels"]) == len(model.gamma())
    np.testing.assert_allclose(data["A"], model.discrete_matrices().A, rtol=1e-15)
    assert (data["zeros"] is None) == (nu != ny)


def test_bode_plot_draws_every_pair():
    pytest.importorskip("matplotlib")
    model = model_from_dict(random_model_document(3, n_inputs=2, n_outputs=2, seed=4))
    fig = plot_bode(describe_model(model))
    mag, phase = fig.axes
    assert len(mag.get_lines()) == 4 + 1  # four pairs and the Nyquist marker
    # the plotted magnitude is |G| from the model's own frequency response
    line = mag.get_lines()[0]
    f, db = line.get_data()
    np.testing.assert_allclose(db, 20 * np.log10(np.abs(model.frequency_response(f)[:, 0, 0])), rtol=1e-12)
