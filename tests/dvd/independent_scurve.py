"""An S-curve generator written independently of greybox.dvd.optics, for the fitting tests.

Gaussian-beam astigmatism in its textbook form: the two 1/e² radii along the astigmatism axes follow hyperbolas
W(Δz) = √(w0² + s²(Δz − z_line)²) with the focal lines at Δz = ∓z_a, a finite square quadrant detector of half-size h
with its split lines at 45° to those axes, and the four quadrant powers integrated by brute force on a 2-D grid;
optionally a lateral detector offset and a gain mismatch of the A+C and B+D channels.
"""

import numpy as np


def independent_quadrants(dz_um, *, z_a=5.0, slope=8.0, w0=3.0, h=50.0, dx=0.0, dy=0.0, dz0=0.0, grid=160):
    """Beam power fractions on quadrants A, B, C, D (4 × N) at dz_um (µm). The detector (half-size h, quadrant A at
    x, y > 0, counter-clockwise) may be displaced laterally by (dx, dy) µm from the beam axis; each quadrant is
    integrated on its own grid (no symmetry assumed)."""
    dz = np.asarray(dz_um, dtype=float) - dz0
    t = (np.arange(grid) + 0.5) / grid * h
    corners = {"A": (1, 1), "B": (-1, 1), "C": (-1, -1), "D": (1, -1)}
    dA = (h / grid) ** 2
    out = np.empty((4, dz.size))
    coords = []
    for sx, sy in corners.values():
        X, Y = np.meshgrid(dx + sx * t, dy + sy * t)
        coords.append(((X + Y) / np.sqrt(2), (Y - X) / np.sqrt(2)))  # u along the A–C diagonal
    for k, z in enumerate(dz):
        Wu = np.sqrt(w0**2 + (slope * (z + z_a)) ** 2)
        Wv = np.sqrt(w0**2 + (slope * (z - z_a)) ** 2)
        norm = 2 / (np.pi * Wu * Wv) * dA
        for q, (u, v) in enumerate(coords):
            out[q, k] = norm * np.exp(-2 * u**2 / Wu**2 - 2 * v**2 / Wv**2).sum()
    return out


def independent_signals(dz_um, *, gain=1.0, offset=0.0, imbalance=0.0, sum_gain=1.0, sum_offset=0.0, **optics):
    """(e_F, Σ) with a gain mismatch κ between the A+C and B+D channels: e_F = g[(1 + κ)P_AC − (1 − κ)P_BD] + offset,
    Σ = sum_gain·|g|[(1 + κ)P_AC + (1 − κ)P_BD] + sum_offset."""
    A, B, C, D = independent_quadrants(dz_um, **optics)
    ac, bd = (1 + imbalance) * (A + C), (1 - imbalance) * (B + D)
    return gain * (ac - bd) + offset, sum_gain * abs(gain) * (ac + bd) + sum_offset


def independent_scurve(dz_um, *, z_a=5.0, slope=8.0, w0=3.0, h=50.0, gain=1.0, offset=0.0, dz0=0.0, grid=160,
                       imbalance=0.0, dx=0.0, dy=0.0):
    """e_F at dz_um (µm). All lengths in µm; ``slope`` is the radius growth per µm of disc displacement."""
    return independent_signals(dz_um, z_a=z_a, slope=slope, w0=w0, h=h, gain=gain, offset=offset, dz0=dz0,
                               grid=grid, imbalance=imbalance, dx=dx, dy=dy)[0]


def true_features(**kwargs):
    """Peaks, zero crossing and slope of the noiseless curve (µm and V): a 0.05 µm grid, then 0.001 µm grids around
    each feature."""
    z = np.arange(-15.0, 15.0, 0.05) + kwargs.get("dz0", 0.0)
    e = independent_scurve(z, **kwargs)

    def refine(centre, pick):
        zz = np.linspace(centre - 0.06, centre + 0.06, 121)
        ee = independent_scurve(zz, **kwargs)
        return zz, ee, pick(ee)

    zz, ee, k = refine(z[int(np.argmax(e))], np.argmax)
    dz_max, e_max = zz[k], ee[k]
    zz, ee, k = refine(z[int(np.argmin(e))], np.argmin)
    dz_min, e_min = zz[k], ee[k]
    lo, hi = sorted((int(np.argmin(e)), int(np.argmax(e))))
    seg = e[lo : hi + 1]
    k = lo + int(np.nonzero(np.sign(seg[:-1]) != np.sign(seg[1:]))[0][0])
    guess = z[k] - e[k] * (z[k + 1] - z[k]) / (e[k + 1] - e[k])
    zz, ee, _ = refine(guess, len)
    j = int(np.nonzero(np.sign(ee[:-1]) != np.sign(ee[1:]))[0][0])
    zero = zz[j] - ee[j] * (zz[j + 1] - zz[j]) / (ee[j + 1] - ee[j])
    slope = (ee[j + 1] - ee[j]) / (zz[j + 1] - zz[j])
    return {"dz_max": dz_max, "e_max": e_max, "dz_min": dz_min, "e_min": e_min, "zero_crossing": zero,
            "slope_at_zero": slope}
