"""The wave-optics S-curve reference (greybox.dvd.wave): an untruncated Gaussian beam against its closed form (the
complex beam parameter and the Gaussian quadrant integral), the large-detector limit, Parseval, the quadrature's
convergence, the Gaussian model where both describe the same beam, and bad input."""

import math
from dataclasses import replace

import numpy as np
import pytest

from greybox import InputError
from greybox.dvd.optics import SCurveModel, default_parameters, gaussian_quadrant_fraction
from greybox.dvd.wave import WaveOptics, gaussian_radii, pupil_nodes, wave_scurve, with_sampling

GAUSSIAN = WaveOptics(truncate=False, defocus="paraxial", fill=1.0)


def test_an_untruncated_gaussian_beam_is_the_closed_form():
    dz = np.array([-12.0, -5.5, -2.0, 0.0, 1.0, 5.5, 12.0])
    curve = wave_scurve(dz, GAUSSIAN)
    wx, wy = gaussian_radii(GAUSSIAN, dz)
    h = GAUSSIAN.detector_half_um
    # quadrant A has the x axis on its diagonal, B the y axis (the ellipse's axes swapped)
    pa = np.array([float(gaussian_quadrant_fraction(a, b, h)) for a, b in zip(wx, wy)])
    pb = np.array([float(gaussian_quadrant_fraction(b, a, h)) for a, b in zip(wx, wy)])
    assert np.max(np.abs(curve.quadrants[:, 0] - pa)) < 1e-6
    assert np.max(np.abs(curve.quadrants[:, 1] - pb)) < 1e-6
    assert np.allclose(curve.quadrants[:, 0], curve.quadrants[:, 2], atol=1e-9)  # point symmetry: A = C, B = D
    assert np.allclose(curve.quadrants[:, 1], curve.quadrants[:, 3], atol=1e-9)
    # the radii themselves, by the complex beam parameter through the defocus lens and each plane's ray matrix:
    # 1/q0 = −P − iλ/(π w_p²), q = (A q0 + B)/(C q0 + D), w² = −λ/(π Im 1/q)
    lam, wp = 650e-9, GAUSSIAN.fill * GAUSSIAN.pupil_radius_m
    fo, fs, da, g = 3e-3, 20e-3, 1e-3, 20e-3
    fx, fy = fs - da / 2, fs + da / 2
    L = 2 * fx * fy / (fx + fy)
    for k, z in enumerate(dz):
        q0 = 1 / (-(1 / fo - 1 / (fo + 2 * z * 1e-6)) - 1j * lam / (math.pi * wp**2))
        for f, w in ((fx, wx[k]), (fy, wy[k])):
            A, B, C, D = 1 - L / f, g * (1 - L / f) + L, -1 / f, 1 - g / f
            q = (A * q0 + B) / (C * q0 + D)
            assert abs(w * 1e-6 - math.sqrt(-lam / (math.pi * (1 / q).imag))) < 1e-9 * w * 1e-6


@pytest.mark.slow
def test_a_large_detector_gives_the_arctangent_and_all_the_power():
    dz = np.array([-3.0, -1.0, 1.0, 3.0])  # spots of 20 to 70 µm: nothing beyond the detector's 250 µm
    big = replace(GAUSSIAN, detector_half_um=250.0, panel_um=5.0)
    curve = wave_scurve(dz, big)
    wx, wy = gaussian_radii(big, dz)
    assert np.allclose(curve.focus_error / curve.sum, 4 / math.pi * np.arctan(wx / wy) - 1, atol=1e-6)
    assert np.allclose(curve.sum, 1.0, atol=1e-6)  # Parseval: the detector collects the beam
    truncated = wave_scurve(dz, replace(WaveOptics(), detector_half_um=250.0, panel_um=5.0))
    assert np.all(truncated.sum > 0.995) and np.all(truncated.sum <= 1 + 1e-9)  # only far diffraction rings missed


@pytest.mark.slow
def test_doubling_the_sampling_changes_e_f_by_less_than_1e_4_of_its_peak():
    dz = np.linspace(-15.0, 15.0, 13)
    for optics in (WaveOptics(), WaveOptics(fill=0.7, zernike={"spherical": 0.05, "coma_x": 0.05}, gap_um=4.0,
                                            spot_offset_um=(2.0, -1.0), imbalance=0.03)):
        base = wave_scurve(dz, optics).focus_error
        fine = wave_scurve(dz, with_sampling(optics, 2.0, 15.0)).focus_error
        assert np.max(np.abs(fine - base)) < 1e-4 * np.max(np.abs(base))
    assert pupil_nodes(WaveOptics(), 15.0) == 122 and pupil_nodes(WaveOptics(), 30.0) > 122


def test_the_gaussian_model_describes_the_same_beam_within_its_one_waist_approximation():
    # the model's waist λL/(πa) against the beam's λB_x/(πa), λB_y/(πa): 0.11 % of the peak (measured 0.00095 V)
    dz = np.linspace(-15.0, 15.0, 9)
    wave = wave_scurve(dz, GAUSSIAN)
    model, total, _ = SCurveModel("gaussian", default_parameters("gaussian")).evaluate_all(dz * 1e-6)
    assert np.max(np.abs(wave.focus_error - model)) < 2e-3 * np.max(np.abs(model))
    assert np.max(np.abs(wave.sum - total)) < 1e-3
    # a truncated pupil and the exact defocus are what the model leaves out: far more than that
    real = wave_scurve(dz, WaveOptics())
    assert np.max(np.abs(real.focus_error - model)) > 0.03


def test_an_ideal_pickup_is_zero_in_focus_and_the_electrical_output_applies():
    optics = replace(WaveOptics(), gain=0.8, offset=0.02, dz0_um=0.5, imbalance=0.04)
    curve = wave_scurve(np.array([0.5, 5.5]), optics)
    plain = wave_scurve(np.array([0.0, 5.0]), WaveOptics())
    ac, bd = plain.quadrants[:, 0] + plain.quadrants[:, 2], plain.quadrants[:, 1] + plain.quadrants[:, 3]
    assert abs(plain.focus_error[0]) < 1e-4  # the detector at the circle of least confusion
    assert np.allclose(curve.focus_error, 0.8 * (1.04 * ac - 0.96 * bd) + 0.02, atol=1e-12)
    assert np.allclose(curve.voltages().sum(axis=1), curve.sum, atol=1e-12)


@pytest.mark.parametrize("doc, fragment", [({"zernike": {"trefoil": 0.1}}, "unknown Zernike term 'trefoil'"),
                                           ({"gap_um": 120.0}, "gap_um"), ({"NA": 1.2}, "NA"),
                                           ({"colour": 1}, "unknown key 'colour'"),
                                           ({"defocus": "approximate"}, "defocus"),
                                           ({"pupil_samples": 5}, "pupil_samples")])
def test_bad_optics_are_named(doc, fragment):
    with pytest.raises(InputError, match=fragment):
        WaveOptics.from_mapping(doc, where="ref.toml: [optics]")
    with pytest.raises(InputError, match="finite"):
        wave_scurve(np.array([0.0, np.nan]))
