"""Where the Gaussian S-curve model is enough, and where the pupil model takes over
===================================================================================

Their best fits against the wave-optics reference, noise-free.

For a grid of the beam's fill of the pupil (the truncation: the beam's 1/e² radius over the pupil radius; ∞ is a
uniformly filled pupil) and of the detector's half-size h, the reference curve (greybox.dvd.wave, exact defocus, no
aberration, 201 points on ±20 µm) is fitted by ``fit_scurve`` with its defaults on e_F alone (free set chosen by
the F-test; a noise-free Σ would be weighted by 1/σ of no noise, an arbitrary weight) once with the Gaussian
model (``model="gaussian"``, the default before issue 30) and once with
``model="auto"`` (the default: the Gaussian or the pupil model, whichever core fit has the smaller cost). Each cell
gives the rms residual of e_F as a percentage of the curve's peak, the fitted astigmatism's error (truth 1 mm) and
the fitted beam quality M² (1 for a diffraction-limited beam; "p" marks the pupil model chosen). Ours: a
reconstruction to map the models' error, no measurement.

Run from the project root: python examples/scurve_wave_map.py [--plot docs/scurve_wave_map.png] (about 5 minutes on
2 cores).
"""

import argparse
import math

import numpy as np

from greybox.dvd.scurve_fit import fit_scurve
from greybox.dvd.wave import WaveOptics, wave_scurve

FILLS = (0.6, 0.8, 1.0, 1.5, math.inf)
HALVES = (30.0, 50.0, 80.0)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--plot", metavar="PNG")
    args = parser.parse_args()
    dz = np.linspace(-20.0, 20.0, 201)
    rms = {"gaussian": np.zeros((len(FILLS), len(HALVES))), "auto": np.zeros((len(FILLS), len(HALVES)))}
    print("| fill \\ h | " + " | ".join(f"{h:g} µm: gaussian | auto" for h in HALVES) + " |")
    print("|---|" + "---|---|" * len(HALVES))
    for i, fill in enumerate(FILLS):
        cells = []
        for j, h in enumerate(HALVES):
            curve = wave_scurve(dz, WaveOptics(fill=fill, detector_half_um=h))
            peak = float(np.max(np.abs(curve.focus_error)))
            for model in ("gaussian", "auto"):
                fit = fit_scurve(dz, curve.focus_error, unit="um", model=model)
                rms[model][i, j] = 100 * fit.rms_residual / peak
                astig = 100 * (float(fit.parameters["astigmatism_mm"]) - 1.0)
                mark = "p, " if fit.kind == "pupil" else ""
                m2 = float(fit.parameters["beam_quality"])
                cells.append(f"{rms[model][i, j]:.2f} % ({mark}Δa {astig:+.1f} %, M² {m2:.2f})")
        print(f"| {fill:g} | " + " | ".join(cells) + " |", flush=True)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True)
        top = max(float(v.max()) for v in rms.values())
        for ax, (model, values) in zip(axes, rms.items()):
            image = ax.imshow(values, vmin=0, vmax=top, cmap="viridis", aspect="auto")
            for (i, j), v in np.ndenumerate(values):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w" if v < 0.6 * top else "k", fontsize=8)
            ax.set_xticks(range(len(HALVES)), [f"{h:g}" for h in HALVES])
            ax.set_yticks(range(len(FILLS)), [f"{f:g}" for f in FILLS])
            ax.set_xlabel("detector half-size h (µm)")
            ax.set_title(f"model={model}: rms of e_F, % of peak", fontsize="medium")
        axes[0].set_ylabel("fill (beam radius / pupil radius)")
        fig.colorbar(image, ax=axes, shrink=0.9)
        fig.savefig(args.plot, dpi=110)


if __name__ == "__main__":
    main()
