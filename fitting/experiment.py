"""Experiment design for closed-loop identification: the PRBS excitation that brings each parameter's Cramér–Rao σ
below a target, then checked by simulating it.

For a SISO model in closed loop with an RS controller, the excitation is a PRBS at r (or at u) of amplitude a, bit
length c samples (cells register cells) and N samples, with white noise of rms σ_p on the measured output. For each
bit length c of ``cell_samples`` the amplitude is the largest that keeps the plant input within the DAC limit
(|u| ≤ ``u_limit``; u is linear in a, so one simulation at a = 1 gives it, with a 10 % margin for the noise's share),
and the record's information per sample is measured on a probe record of ``probe`` samples (at least 40 bits)
(:func:`~greybox.fitting.responses.output_error_information` of a simulated noisy record: J by central differences of
the simulated loop, σ̂² the residual variance at θ). For a stationary record the Cramér–Rao σ scale as 1/√N, so the
duration that meets every target is N = 1.2·M·max_i (σ_i(M)/target_i)² (M the probe's length; a 20 % margin). The
design is the bit length needing the shortest record (ties: the longer bit, gentler on the actuator), capped at
``max_samples``; it is then simulated at its own length with a fresh noise realisation and its identifiability
measured (``achieved``): the check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from greybox.errors import InputError
from greybox.statespace import ParametricStateSpace

from .identifiability import Identifiability, identifiability
from .responses import output_error_information

__all__ = ["ExperimentDesign", "design_experiment", "prbs_record"]


@dataclass(repr=False)
class ExperimentDesign:
    """A PRBS design and its check.

    Attributes
    ----------
    cell_samples : int
        Samples per PRBS bit.
    amplitude : float
        The PRBS's amplitude (units of the excitation).
    samples : int
        N.
    seconds : float
        N·Ts.
    targets : dict
        The relative σ asked for, per parameter.
    predicted : dict
        The relative σ predicted from the probe record, scaled to N.
    achieved : Identifiability
        The identifiability of the design simulated at its own length.
    met : bool
        Every achieved relative σ is at most its target.
    candidates : list of dict
        Per bit length: amplitude, the samples needed, the probe's relative σ.
    """

    cell_samples: int
    amplitude: float
    samples: int
    seconds: float
    targets: dict
    predicted: dict
    achieved: Identifiability
    met: bool
    candidates: list = field(default_factory=list)

    def text(self) -> str:
        """The design, the prediction and the check."""
        pct = lambda v: f"{100 * v:.3g} %"  # noqa: E731
        lines = [f"PRBS: {self.cell_samples} sample(s) per bit, amplitude {self.amplitude:.4g}, {self.samples} samples "
                 f"({self.seconds:.4g} s); targets met: {'yes' if self.met else 'NO'}"]
        for name, target in self.targets.items():
            i = self.achieved.names.index(name)
            lines.append(f"  {name:<16} target {pct(target)}, predicted {pct(self.predicted[name])}, achieved "
                         f"{pct(self.achieved.relative_std[i])}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The JSON."""
        return {"cell_samples": self.cell_samples, "amplitude": self.amplitude, "samples": self.samples,
                "seconds": self.seconds, "targets": self.targets, "predicted": self.predicted, "met": self.met,
                "achieved": self.achieved.to_dict(), "candidates": self.candidates}


def prbs_record(model: ParametricStateSpace, controller: tuple, *, samples: int, amplitude: float, cell_samples: int,
                noise: float, cells: int = 11, excitation: str = "reference", seed: int = 0) -> dict:
    """A simulated closed-loop record (r, u, y) with a PRBS excitation and white noise p of rms ``noise`` on y.

    Parameters
    ----------
    model : ParametricStateSpace
        The SISO plant, at its parameter values.
    controller : (R, S)
        The RS controller.
    samples, amplitude, cell_samples, cells : int, float, int, int
        The PRBS.
    noise : float
        rms of the output noise.
    excitation : {"reference", "input"}
        Where the PRBS enters.
    seed : int
        Seed of the noise.

    Returns
    -------
    dict
        ``r``, ``u``, ``y`` (1-D arrays).
    """
    from greybox.simulation import prbs, simulate_closed_loop

    r = amplitude * prbs(samples, cells=cells, divider=cell_samples)
    p = noise * np.random.default_rng(seed).standard_normal(samples)
    run = simulate_closed_loop(model, controller[0], controller[1], r, excitation=excitation, p=p)
    return {"r": np.asarray(run.r), "u": np.asarray(run.u), "y": np.asarray(run.y)}


def design_experiment(model: ParametricStateSpace, controller: tuple, *, targets: dict, noise: float,
                      u_limit: float, cell_samples=(1, 4, 16, 64, 256, 1024), cells: int = 11,
                      excitation: str = "reference", probe: int = 20000, max_samples: int = 2_000_000,
                      seed: int = 0) -> ExperimentDesign:
    """The PRBS (bit length, amplitude under the DAC limit, duration) that brings each parameter's Cramér–Rao σ below
    its target, checked by simulation (see the module's docstring).

    Parameters
    ----------
    model : ParametricStateSpace
        The SISO plant at the θ the design is for.
    controller : (R, S)
        The loop's RS controller.
    targets : dict
        Relative σ per free parameter (0.05 = 5 %); parameters not named have no target.
    noise : float
        rms of the white noise on the measured output.
    u_limit : float
        The largest |u| the DAC allows.
    cell_samples : sequence of int
        The bit lengths tried.
    cells : int
        The PRBS register length (period (2^cells − 1)·bit).
    excitation : {"reference", "input"}
        Where the PRBS enters.
    probe : int
        Samples of the probe record per bit length.
    max_samples : int
        The longest record considered.
    seed : int
        Seed of the noise (the check uses seed + 1).

    Returns
    -------
    ExperimentDesign

    Raises
    ------
    InputError
        For an unknown parameter, a target or limit that is not positive.
    """
    names = model.parameters.free_names
    for name, value in targets.items():
        if name not in names:
            raise InputError(f"targets: {name!r} is not a free parameter ({', '.join(names)})")
        if not (isinstance(value, (int, float)) and value > 0):
            raise InputError(f"targets: {name} must be a positive relative σ, got {value!r}")
    if not (u_limit > 0 and noise > 0):
        raise InputError(f"u_limit and noise must be positive, got {u_limit!r} and {noise!r}")
    theta = model.parameters.theta()
    index = {n: i for i, n in enumerate(names)}
    candidates, best = [], None
    for c in cell_samples:
        length = max(int(probe), 40 * int(c))  # at least 40 bits
        unit = prbs_record(model, controller, samples=length, amplitude=1.0, cell_samples=int(c), noise=0.0,
                           cells=cells, excitation=excitation)
        peak = float(np.max(np.abs(unit["u"])))
        amplitude = 0.9 * u_limit / peak if peak > 0 else math.inf
        rec = prbs_record(model, controller, samples=length, amplitude=amplitude, cell_samples=int(c), noise=noise,
                          cells=cells, excitation=excitation, seed=seed)
        info = output_error_information(model, theta, {"r": rec["r"], "y": rec["y"]}, controller,
                                        excitation=excitation)
        rel = identifiability(info, theta, names).relative_std
        ratio = max((rel[index[n]] / t) ** 2 for n, t in targets.items())
        needed = int(math.ceil(1.2 * length * ratio)) if math.isfinite(ratio) else None  # 20 % margin
        candidates.append({"cell_samples": int(c), "amplitude": amplitude, "samples_needed": needed,
                           "probe_relative_std": dict(zip(names, map(float, rel)))})
        if needed is not None and (best is None or needed <= best[0]):
            best = (needed, int(c), amplitude, rel, length)
    if best is None:
        raise InputError("no bit length determines the targeted parameters (their information is zero)")
    needed, c, amplitude, rel, length = best
    N = int(min(max(needed, length), max_samples))
    predicted = {n: float(rel[index[n]] * math.sqrt(length / N)) for n in targets}
    rec = prbs_record(model, controller, samples=N, amplitude=amplitude, cell_samples=c, noise=noise, cells=cells,
                      excitation=excitation, seed=seed + 1)
    info = output_error_information(model, theta, {"r": rec["r"], "y": rec["y"]}, controller, excitation=excitation,
                                    samples=N)
    achieved = identifiability(info, theta, names, source="Cramér–Rao bound of the simulated design")
    met = all(achieved.relative_std[index[n]] <= t for n, t in targets.items())
    return ExperimentDesign(cell_samples=c, amplitude=float(amplitude), samples=N, seconds=N * model.Ts,
                            targets=dict(targets), predicted=predicted, achieved=achieved, met=met,
                            candidates=candidates)
