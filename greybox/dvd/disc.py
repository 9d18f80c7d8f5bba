"""The disc seen by the focus and radial loops: vertical deviation, eccentricity, layers and measurement noise.

Vertical deviation (axial run-out) of a spinning disc, at the rotation frequency f_rot and its harmonics,

    z_d(t) = a Σ_h c_h sin(2π h f_rot t + φ_h),        h = 1, 2, ...,

with relative harmonic amplitudes c_h (c_1 = 1) and the scale a chosen so that max_t |z_d(t)| = ``deviation_um``, the
worst case z_d,max over one revolution (0.5 mm at the outer edge for the worst-case disc). Run-out is dominated by the
once-per-revolution warp of the clamped disc; the higher harmonics come from its shape and are an order of magnitude
smaller (defaults 10 %, 5 % and 2.5 % for h = 2, 3, 4: an assumption, not a measurement). Eccentricity gives the
radial deviation x_t(t) = e Σ_h c'_h sin(2π h f_rot t + φ_h) / max|·| for the radial (tracking) loop, peak
``eccentricity_um``: the offset of the track spiral's centre from the spindle is once per revolution; the harmonics
c'_h (defaults 5 %, 2 %, 1 %: an assumption) stand for the tracks' out-of-roundness. A dual-layer disc has a second
reflecting layer ``layer_spacing_um`` further away (about 55 µm for DVD), each layer with its own reflectivity. The
focus-error noise is white and Gaussian with ``noise_rms_V`` volts rms at the sampling rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from greybox.errors import InputError
from greybox.validate import real

__all__ = ["Disc"]


def _check(name: str, value, *, positive=False, nonnegative=False) -> float:
    return real(value, f"disc {name}", positive=positive, nonnegative=nonnegative)


@dataclass(frozen=True)
class Disc:
    """A disc: run-out, eccentricity, layers and noise (lengths in µm, frequencies in Hz).

    Parameters
    ----------
    f_rot_hz : float
        Rotation frequency (15 Hz and 33 Hz for the worst-case cases of the DVD study).
    deviation_um : float
        Peak vertical deviation max |z_d| over one revolution; 0 for a flat disc.
    harmonics : tuple of float
        Relative amplitudes c_h of harmonics h = 1, 2, ... (c_1 is the fundamental).
    phases_deg : tuple of float, optional
        Phases φ_h; by default the fixed, uneven set 20°·(h − 1)·h: 0°, 40°, 120°, 240° for h = 1..4, so that the
        harmonics do not line up.
    eccentricity_um : float
        Peak radial run-out max |x_t| over one revolution (for the radial loop).
    eccentricity_harmonics : tuple of float
        Relative amplitudes c'_h of the eccentricity's harmonics (c'_1 the fundamental), phases as for ``harmonics``.
    layers : int
        1 or 2 reflecting layers.
    layer_spacing_um : float
        Distance between the layers of a dual-layer disc.
    reflectivity : (float, float)
        Relative reflectivity of each layer.
    noise_rms_V : float
        White FE noise.
    present : bool
        False: no disc at all (no reflected light).
    name : str
        A label for reports.

    Raises
    ------
    InputError
        When a length, frequency, harmonic or the layer count is not valid.
    """

    f_rot_hz: float = 15.0
    deviation_um: float = 500.0
    harmonics: tuple[float, ...] = (1.0, 0.10, 0.05, 0.025)
    phases_deg: tuple[float, ...] | None = None
    eccentricity_um: float = 50.0
    eccentricity_harmonics: tuple[float, ...] = (1.0, 0.05, 0.02, 0.01)
    layers: int = 1
    layer_spacing_um: float = 55.0
    reflectivity: tuple[float, float] = (1.0, 1.0)
    noise_rms_V: float = 0.002
    present: bool = True
    name: str = field(default="disc", compare=False)

    def __post_init__(self):
        _check("f_rot_hz", self.f_rot_hz, nonnegative=True)
        _check("deviation_um", self.deviation_um, nonnegative=True)
        _check("eccentricity_um", self.eccentricity_um, nonnegative=True)
        _check("layer_spacing_um", self.layer_spacing_um, positive=True)
        _check("noise_rms_V", self.noise_rms_V, nonnegative=True)
        for name in ("harmonics", "eccentricity_harmonics"):
            c = getattr(self, name)
            if not c or any(not math.isfinite(v) or v < 0 for v in c):
                raise InputError(f"disc {name} must be a non-empty list of non-negative numbers, got {c!r}")
        if self.phases_deg is not None and len(self.phases_deg) < max(len(self.harmonics),
                                                                       len(self.eccentricity_harmonics)):
            raise InputError(f"disc phases_deg has {len(self.phases_deg)} entries, fewer than the harmonics")
        if self.layers not in (1, 2):
            raise InputError(f"disc layers must be 1 or 2, got {self.layers!r}")
        if len(self.reflectivity) != 2 or any(not 0 <= r <= 10 for r in self.reflectivity):
            raise InputError(f"disc reflectivity must be two numbers in [0, 10], got {self.reflectivity!r}")
        if self.deviation_um > 0 and self.f_rot_hz == 0:
            raise InputError("a disc with vertical deviation needs f_rot_hz > 0")

    def with_(self, **changes) -> Disc:
        """A copy with some fields changed.

        """
        return replace(self, **changes)

    @property
    def phases(self) -> np.ndarray:
        """The phases φ_h in radians (as many as the longer of the two harmonic lists)."""
        if self.phases_deg is not None:
            return np.radians(np.asarray(self.phases_deg, dtype=float))
        h = np.arange(max(len(self.harmonics), len(self.eccentricity_harmonics)))
        return np.radians(20.0 * h * (h + 1) % 360.0)

    def _shape(self, t: np.ndarray, harmonics) -> np.ndarray:
        c = np.asarray(harmonics, dtype=float)
        h = np.arange(1, c.size + 1)
        return np.sin(2 * np.pi * self.f_rot_hz * np.multiply.outer(t, h) + self.phases[:c.size]) @ c

    def _scale(self, peak: float, harmonics) -> float:
        """The factor that makes max |Σ c_h sin(…)| over a revolution ``peak`` (found on a 20 000-point revolution)."""
        if peak == 0 or not np.any(harmonics) or self.f_rot_hz == 0:
            return 0.0
        one_turn = np.linspace(0.0, 1.0 / self.f_rot_hz, 20000, endpoint=False)
        return peak / float(np.max(np.abs(self._shape(one_turn, harmonics))))

    @property
    def scale_um(self) -> float:
        """a such that max |z_d| over a revolution is ``deviation_um``."""
        return self._scale(self.deviation_um, self.harmonics)

    def harmonic_amplitudes_um(self) -> np.ndarray:
        """Amplitudes a·c_h of the vertical deviation's harmonics h = 1, 2, ..., in µm."""
        return self.scale_um * np.asarray(self.harmonics, dtype=float)

    def eccentricity_amplitudes_um(self) -> np.ndarray:
        """Amplitudes of the eccentricity's harmonics h = 1, 2, ..., in µm."""
        return self._scale(self.eccentricity_um, self.eccentricity_harmonics) * np.asarray(
            self.eccentricity_harmonics, dtype=float)

    def vertical_deviation(self, t) -> np.ndarray:
        """z_d(t) in µm at times t (seconds)."""
        t = np.asarray(t, dtype=float)
        scale = self.scale_um
        return np.zeros_like(t) if scale == 0 else scale * self._shape(t, self.harmonics)

    def radial_deviation(self, t) -> np.ndarray:
        """x_t(t) in µm at times t: the eccentricity and its harmonics, for the radial loop."""
        t = np.asarray(t, dtype=float)
        scale = self._scale(self.eccentricity_um, self.eccentricity_harmonics)
        return np.zeros_like(t) if scale == 0 else scale * self._shape(t, self.eccentricity_harmonics)

    def layer_offsets_um(self) -> tuple[float, float]:
        """The height of each layer relative to layer 0 (0 and the spacing).

        """
        return (0.0, self.layer_spacing_um)

    def layer_reflectivities(self) -> tuple[float, float]:
        """Reflectivity of layer 0 and 1: zero for a missing layer, both zero when there is no disc."""
        if not self.present:
            return (0.0, 0.0)
        return (float(self.reflectivity[0]), float(self.reflectivity[1]) if self.layers == 2 else 0.0)

    def noise(self, n: int, *, seed: int = 0) -> np.ndarray:
        """n samples of the focus-error noise (V), reproducible for a given seed."""
        if self.noise_rms_V <= 0:
            return np.zeros(int(n))
        return np.random.default_rng(seed).normal(0.0, self.noise_rms_V, size=int(n))
