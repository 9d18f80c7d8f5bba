"""Start values and variable scales of an S-curve fit, found from the curve itself.

The peaks and the baseline of the tails fix gain, offset and Δz0 (the midpoint of the peaks); the peak spacing fixes
the astigmatic distance through the nominal model's own peak spacing; a multi-start over the detector size (and beam
quality) covers the shape of the lobes. With a Σ signal, its offset (and gain) come from linear least squares.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from greybox.parameters import ParameterSet

from .optics import SCurveModel, default_parameters
from .scurve_io import SCurveData

__all__ = ["start_values", "variable_scales"]

SUBSAMPLE = 120  # points of the multi-start's coarse fits (and of the Σ start's least squares)
# variable scales of parameters whose nominal value is 0 (the optimiser works on x = θ / scale)
# or that may end near 0 (the gap, on its bound 0 for equal spot-width slopes)
TYPICAL_SCALE = {"detector_shift_um": 25.0, "imbalance": 0.05, "gap_mm": 20.0}


@lru_cache(maxsize=64)
def _nominal_peaks(kind: str, values: tuple[tuple[str, float], ...]) -> tuple[float, float, float, float]:
    """(dz_max, e_max, dz_min, e_min) of the model with gain 1, offset 0, Δz0 0: a grid with parabolic refinement."""
    params = default_parameters(kind).with_values(dict(values) | {"gain": 1.0, "offset": 0.0, "dz0_um": 0.0})
    grid = np.linspace(-80e-6, 80e-6, 1601) * params["astigmatism_mm"].value
    e = SCurveModel(kind, params).evaluate(grid)
    out = []
    for k in (int(np.argmax(e)), int(np.argmin(e))):
        k = min(max(k, 1), grid.size - 2)
        y0, y1, y2 = e[k - 1], e[k], e[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
        out += [grid[k] + shift * (grid[1] - grid[0]), y1 - 0.25 * (y0 - y2) * shift]
    return tuple(out)


def _moving_average(e: np.ndarray, k: int) -> np.ndarray:
    """np.convolve(e, ones(2k + 1)/(2k + 1), "same") by a cumulative sum: linear in the number of rows."""
    c = np.concatenate([[0.0], np.cumsum(e)])
    i = np.arange(e.size)
    return (c[np.minimum(i + k + 1, e.size)] - c[np.maximum(i - k, 0)]) / (2 * k + 1)


def start_values(data: SCurveData, kind: str, parameters: ParameterSet, count: int = 7) -> list[dict[str, float]]:
    """Start values from the curve's features, one dict per multi-start candidate (best guess first)."""
    e, dz = data.e, data.dz
    k = max(1, dz.size // 100)
    smooth = _moving_average(e, k) if dz.size > 10 * k else e
    inner = slice(k, dz.size - k) if dz.size > 4 * k else slice(None)
    i_max = np.argmax(smooth[inner]) + (inner.start or 0)
    i_min = np.argmin(smooth[inner]) + (inner.start or 0)
    tail = max(2, dz.size // 10)
    baseline = float(np.median(np.concatenate([e[:tail], e[-tail:]])))
    spacing = abs(dz[i_max] - dz[i_min])
    height = float(smooth[i_max] - smooth[i_min])
    centre = 0.5 * (dz[i_max] + dz[i_min])
    sign = 1.0 if dz[i_max] > dz[i_min] else -1.0
    current = parameters.as_dict()
    h_values = [current["detector_half_um"] * f for f in (1.0, 0.6, 1.7, 0.35, 2.8, 0.8, 1.3)]
    m2_values = [current["beam_quality"] * f for f in (1.0, 1.6, 1.0, 2.2, 1.0, 1.3, 0.8)]
    starts = []
    for h, m2 in list(zip(h_values, m2_values))[:count]:
        h = float(np.clip(h, parameters["detector_half_um"].min, parameters["detector_half_um"].max))
        m2 = float(np.clip(m2, parameters["beam_quality"].min, parameters["beam_quality"].max))
        optics = {n: v for n, v in current.items() if n not in ("gain", "offset", "dz0_um")}
        optics.update(detector_half_um=h, beam_quality=m2)
        dz_max, e_max, dz_min, e_min = _nominal_peaks(kind, tuple(sorted(optics.items())))
        nominal_spacing = abs(dz_max - dz_min)
        nominal_height = e_max - e_min
        start = dict(current)
        start["detector_half_um"] = h
        start["beam_quality"] = m2
        start["astigmatism_mm"] = current["astigmatism_mm"] * spacing / nominal_spacing
        start["gain"] = sign * height / nominal_height
        start["offset"] = baseline
        start["dz0_um"] = (centre - 0.5 * (dz_max + dz_min) * spacing / nominal_spacing) / 1e-6
        if data.sigma is not None and not (parameters["sum_offset"].fixed and parameters["sum_gain"].fixed):
            _sum_start(start, data, kind, parameters)
        starts.append(start)
    return starts


def _sum_start(start: dict, data: SCurveData, kind: str, parameters: ParameterSet) -> None:
    """sum_offset (and a free sum_gain) by linear least squares of Σ on the start's beam fraction on the detector."""
    sub = np.unique(np.linspace(0, data.dz.size - 1, min(SUBSAMPLE, data.dz.size)).round().astype(int))
    fraction = SCurveModel(kind, parameters.with_values({**start, "imbalance": 0.0})).evaluate_all(data.dz[sub])[1]
    basis = abs(start["gain"]) * fraction
    y = data.sigma[sub]
    if not parameters["sum_gain"].fixed:
        coef, *_ = np.linalg.lstsq(np.column_stack([basis, np.ones_like(basis)]), y, rcond=None)
        lo, hi = parameters["sum_gain"].min, parameters["sum_gain"].max
        start["sum_gain"] = float(np.clip(coef[0], lo, hi))
    start["sum_offset"] = float(np.mean(y - start["sum_gain"] * basis))


def variable_scales(free_names, start: dict, data: SCurveData) -> np.ndarray:
    """Scales that make every optimisation variable O(1): |start value|, except the offsets (the signal's span), Δz0
    (the data's peak spacing, in µm), and the detector shift and imbalance (typical values), which may start at 0."""
    out = []
    for name in free_names:
        if name == "offset":
            out.append(max(float(np.ptp(data.e)), 1e-12))
        elif name == "sum_offset":
            out.append(max(float(np.ptp(data.sigma)) if data.sigma is not None else 1.0, 1e-12))
        elif name == "dz0_um":
            out.append(max(abs(data.dz[np.argmax(data.e)] - data.dz[np.argmin(data.e)]) / 1e-6, 1e-3))
        else:
            out.append(max(abs(start[name]), TYPICAL_SCALE.get(name, 1e-12)))
    return np.array(out)
