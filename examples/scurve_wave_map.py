"""Where the Gaussian S-curve model is enough
===========================================

Its best fit against the wave-optics reference, noise-free.

For a grid of the beam's fill of the pupil (the truncation: the beam's 1/e² radius over the pupil radius; ∞ is a
uniformly filled pupil) and of the detector's half-size h, the reference curve (greybox.dvd.wave, exact defocus, no
aberration, 201 points on ±20 µm) is fitted by ``fit_scurve`` with its defaults (e_F and Σ, free set chosen by the
F-test), and the table gives the fit's rms residual of e_F as a percentage of the curve's peak, with the fitted
beam quality M² (1 for a diffraction-limited beam). Ours: a reconstruction to map the model's error, no measurement.

Run from the project root: python examples/scurve_wave_map.py (about 3 minutes on 2 cores; 7 measured with
other jobs running).
"""

import math

import numpy as np

from greybox.dvd.scurve_fit import fit_scurve
from greybox.dvd.wave import WaveOptics, wave_scurve

FILLS = (0.6, 0.8, 1.0, 1.5, math.inf)
HALVES = (30.0, 50.0, 80.0)


def main() -> None:
    dz = np.linspace(-20.0, 20.0, 201)
    print("| fill \\ h | " + " | ".join(f"{h:g} µm" for h in HALVES) + " |")
    print("|---|" + "---|" * len(HALVES))
    for fill in FILLS:
        cells = []
        for h in HALVES:
            curve = wave_scurve(dz, WaveOptics(fill=fill, detector_half_um=h))
            fit = fit_scurve(dz, curve.focus_error, unit="um", sum=curve.sum)
            peak = float(np.max(np.abs(curve.focus_error)))
            m2 = float(fit.parameters["beam_quality"])
            cells.append(f"{100 * fit.rms_residual / peak:.2f} % (M² {m2:.2f})")
        print(f"| {fill:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
