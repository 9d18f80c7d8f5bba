"""The DVD focus actuator identified in its locked loop: the record a drive can take while it plays.

The focus loop is locked with K_act (:func:`greybox.dvd.controllers.standard_controller` on the loop's design plant).
K_act acts on the focus error e_F = k_s (r − z), k_s the S-curve's slope at its zero crossing, so *as seen from the
lens position* z (µm, the actuator model's output) it is the RS controller S u = (k_s R)(r − z). A PRBS enters at the
reference r (in µm) and the lens position is read with white noise p:

    y = q⁻ᵈ B R_z / P · r + A S / P · p,      R_z = k_s R,   P = A S + q⁻ᵈ B R_z,

the seed's closed loop (2.15) with the output disturbance p ("Contributions on identification in closed-loop and
control design (application to DVD players)", §2.2). The record is simulated with scipy's ``lfilter`` on those two
transfer functions, independently of the identification code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from greybox.rs import RSController
from greybox.statespace import ParametricStateSpace

__all__ = ["LockedLoopRecord", "lens_controller", "locked_loop_record"]

DATA = Path(__file__).resolve().parents[2] / "data"


@dataclass(frozen=True)
class LockedLoopRecord:
    """A simulated locked-loop record: r, y (µm), u (V), the controller seen from the lens, and the true θ."""

    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    controller: RSController
    theta: dict
    Ts: float

    def columns(self) -> dict:
        """The record as CSV columns r, y, u."""
        return {"r": self.r, "y": self.y, "u": self.u}


def lens_controller(actuator: ParametricStateSpace) -> RSController:
    """K_act of the focus loop around ``actuator`` as seen from the lens position: (k_s R, S).

    Parameters
    ----------
    actuator : ParametricStateSpace
        The actuator model (its Ts and delay are the loop's).

    Returns
    -------
    RSController
    """
    from .controllers import standard_controller
    from .focus_loop import FocusLoop
    from .optics import SCurveModel

    loop = FocusLoop(actuator, SCurveModel("gaussian"))
    A, B, d = loop.design_plant()
    K = standard_controller(A, B, d, loop.Ts).controller
    return RSController("K_act (lens)", np.asarray(K.R) * loop.slope_V_per_um, np.asarray(K.S), loop.Ts,
                        f"K_act seen from the lens position: R × k_s = {loop.slope_V_per_um:.6g} V/µm")


def locked_loop_record(actuator: ParametricStateSpace | str | Path | None = None, *, samples: int = 52920,
                       amplitude_um: float = 1.0, cell_samples: int = 1, cells: int = 11, noise_um: float = 0.02,
                       seed: int = 0) -> LockedLoopRecord:
    """The locked focus loop driven by a PRBS at r, the lens position read with white noise.

    Parameters
    ----------
    actuator : ParametricStateSpace, str or Path, optional
        The actuator model (data/dvd_focus_actuator.toml by default), at its own values.
    samples : int
        N (52 920 is 0.6 s at 88.2 kHz).
    amplitude_um : float
        The PRBS's amplitude ±a at r, µm.
    cell_samples : int
        Samples per PRBS bit.
    cells : int
        The PRBS register length.
    noise_um : float
        rms of the white noise p on the lens position, µm.
    seed : int
        Seed of the noise.

    Returns
    -------
    LockedLoopRecord
    """
    from scipy.signal import lfilter

    from greybox.simulation import prbs

    from .actuator import load_actuator

    if actuator is None or isinstance(actuator, (str, Path)):
        actuator = load_actuator(DATA / "dvd_focus_actuator.toml" if actuator is None else actuator)
    K = lens_controller(actuator)
    A, Bq = (np.asarray(v, float) for v in actuator.siso_polynomials())  # B with its q⁰ term (0) first
    d = actuator.delay
    dB = np.concatenate([np.zeros(d), Bq])
    R, S = np.asarray(K.R, float), np.asarray(K.S, float)
    AS, BR = np.convolve(A, S), np.convolve(dB, R)
    n = max(AS.size, BR.size)
    P = np.pad(AS, (0, n - AS.size)) + np.pad(BR, (0, n - BR.size))
    r = amplitude_um * prbs(samples, cells=cells, divider=cell_samples)
    p = noise_um * np.random.default_rng(seed).standard_normal(samples)
    y = lfilter(BR, P, r) + lfilter(AS, P, p)
    u = lfilter(R, S, r - y)
    theta = dict(zip(actuator.parameters.free_names, actuator.parameters.theta().tolist()))
    return LockedLoopRecord(r=r, y=y, u=u, controller=K, theta=theta, Ts=actuator.Ts)
