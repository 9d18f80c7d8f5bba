"""The S-curve path's result objects follow greybox.results (issue #24): a one-line repr (≤ 300 characters; the fit's
was 30 kB, and str was repr), str = the text report, to_dict() (the CLI's JSON), plot(ax=None) → Figure (a file
name is a TypeError saying to call savefig; it was an AttributeError), fitted parameters that are floats with .std
(float(fit.parameters["gain"]) was a TypeError)."""

import json
import math
import pickle
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from greybox.dvd import (  # noqa: E402
    BatchResult,
    SCurveModel,
    StructureSelection,
    default_parameters,
    fit_files,
    fit_scurve,
    read_scurve_csv,
)
from greybox.parameters import ParameterSet  # noqa: E402
from greybox.results import REPR_MAX, Estimate  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "scurve_example.csv"


@pytest.fixture(scope="module")
def fit():
    return fit_scurve(read_scurve_csv(EXAMPLE))


def one_line(obj):
    text = repr(obj)
    assert "\n" not in text and len(text) <= REPR_MAX, text
    return text


def test_repr_is_one_line_and_str_is_the_report(fit):
    text = one_line(fit)
    assert text.startswith("<SCurveFit: gaussian, 401 points of scurve_example.csv") and "gain 0.8" in text
    assert str(fit) == fit.text() != repr(fit)
    assert str(fit).splitlines()[0].startswith(f"{EXAMPLE}: gaussian S-curve fit, 401 points")
    assert "features:" in str(fit) and "zero crossing" in str(fit)


def test_parameters_are_floats_with_std(fit):
    gain = fit.parameters["gain"]
    assert isinstance(gain, Estimate) and isinstance(gain, float)
    assert float(gain) == fit.to_dict()["parameters"]["gain"] == gain.value
    assert gain.std == fit.std_errors["gain"] > 0
    assert gain.unit == "V" and gain.name == "gain" and not gain.fixed
    fixed = fit.parameters["wavelength_nm"]
    assert fixed.fixed and math.isnan(fixed.std) and float(fixed) == 650.0
    assert f"{gain:.3f}" == f"{float(gain):.3f}" and 2 * gain == 2 * float(gain)
    assert {p.name: float(p) for p in fit.parameters} == fit.parameters.as_dict()
    estimates = fit.parameters.estimates()
    assert estimates["gain"].std == gain.std and math.isnan(estimates["NA"].std)


def test_parameters_still_drive_the_model(fit):
    """The fitted set is still a ParameterSet: the model built from it reproduces the fitted curve."""
    assert isinstance(fit.parameters, ParameterSet)
    again = SCurveModel(fit.kind, fit.parameters).evaluate(fit.data.dz)
    np.testing.assert_allclose(again, fit.fitted, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fit.model.evaluate(fit.data.dz), fit.fitted, rtol=1e-9, atol=1e-12)
    moved = fit.parameters.with_values({"gain": 1.0})  # a plain ParameterSet
    assert moved["gain"].value == 1.0 and float(fit.parameters["gain"]) != 1.0


def test_to_dict_is_the_json_and_round_trips(fit):
    document = json.loads(json.dumps(fit.to_dict()))
    assert document["parameters"] == fit.parameters.as_dict()
    assert document["std_errors"] == fit.std_errors
    assert document["structure"] == list(fit.structure)
    assert document["units"] == {p.name: p.unit for p in default_parameters("gaussian")}


def test_plot_returns_the_figure_and_takes_axes(fit):
    fig = fit.plot()
    assert isinstance(fig, matplotlib.figure.Figure) and len(fig.axes) == 2
    plt.close(fig)
    fig, ax = plt.subplots()
    assert fit.plot(ax) is fig and len(ax.lines) >= 3
    plt.close(fig)
    fig, axes = plt.subplots(2, 1)
    assert fit.plot(axes) is fig and axes[1].get_ylabel() == "residual (V)"
    with pytest.raises(ValueError, match="give one Axes"):
        fit.plot([axes[0], axes[1], axes[1]])
    plt.close(fig)
    with pytest.raises(TypeError, match=r"savefig\('f.png'\)"):
        fit.plot("f.png")
    with pytest.raises(TypeError, match="savefig"):
        fit.plot(Path("f.png"))


def test_pickle_keeps_the_estimates(fit):
    again = pickle.loads(pickle.dumps(fit))
    assert float(again.parameters["gain"]) == float(fit.parameters["gain"])
    assert again.parameters["gain"].std == fit.parameters["gain"].std


def test_features_are_a_result(fit):
    f = fit.features
    text = one_line(f)
    assert "zero crossing" in text and "µm" in text
    assert str(f) == f.text() and "lock-on range" in str(f)
    assert f.to_dict(1e-6)["dz_max"] == pytest.approx(f.dz_max / 1e-6)
    fig = f.plot(model=fit.model)
    assert isinstance(fig, matplotlib.figure.Figure)
    plt.close(fig)
    with pytest.raises(TypeError, match="savefig"):
        f.plot("features.png")


def test_structure_selection_is_a_result_and_a_list(fit):
    s = fit.structure
    assert isinstance(s, StructureSelection) and isinstance(s, list)
    one_line(s)
    assert [d["parameter"] for d in s] == ["beam_quality", "imbalance", "gap_mm", "detector_shift_um"]
    assert s.kept == [d["parameter"] for d in s if d["kept"]] and "imbalance" in s.kept
    assert str(s).startswith("free set chosen from the data") and "imbalance" in str(s)
    assert s.to_dict()["decisions"] == json.loads(json.dumps(list(s)))
    fig = s.plot()
    assert isinstance(fig, matplotlib.figure.Figure)
    plt.close(fig)
    assert StructureSelection() == [] and repr(StructureSelection()) == "<StructureSelection: no optional parameter tried>"


def test_batch_rows_are_a_result(tmp_path):
    good = tmp_path / "good.csv"
    good.write_bytes(EXAMPLE.read_bytes())
    bad = tmp_path / "bad.csv"
    bad.write_text("z;e_F\n1;2\n")
    out = tmp_path / "out"
    out.mkdir()
    rows = fit_files([good, bad], out_dir=out, free=["astigmatism_mm", "detector_half_um", "gain", "offset", "dz0_um"])
    assert isinstance(rows, BatchResult) and isinstance(rows, list) and len(rows) == 2
    assert rows.counts == {"ok": 1, "input error": 1}
    text = one_line(rows)
    assert text.startswith("<BatchResult: 2 files: 1 ok, 1 input error")
    assert "missing Δz column" in str(rows) and "semicolon-separated" in str(rows)
    assert rows.to_dict()["rows"][0]["status"] == "ok"
    fig = rows.plot()
    assert isinstance(fig, matplotlib.figure.Figure)
    plt.close(fig)


def test_plot_title_stays_inside_the_figure_for_a_long_source(tmp_path):
    long = tmp_path / ("pickup_line_3_station_B_lot_2026_12_" * 2 + "scurve.csv")
    long.write_bytes(EXAMPLE.read_bytes())
    fig = fit_scurve(read_scurve_csv(long)).plot()
    fig.canvas.draw()
    box = fig.axes[0].title.get_window_extent(fig.canvas.get_renderer())
    assert box.x0 >= 0 and box.x1 <= fig.bbox.width, (box, fig.bbox.width)
    plt.close(fig)
