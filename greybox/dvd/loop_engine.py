r"""The loop engine the DVD focus and radial loops share: one compiled step run in chunks, the actuator side of a
loop, the checked inputs of a run, the judging of a run's signals and the PSD helpers.

A loop is a CasADi step (x, w, p) ↦ (x_next, y): x the state (actuator, delay line, controller history and the
sequencer's registers), w one sample of the inputs, p the constants. :class:`Layout` names the slices of the flat x
and p, so the symbolic step and the numpy packing read the same list. :func:`chunk_function` turns a step into a
chunk of :data:`CHUNK` samples (``mapaccum``) and :func:`run_chunks` runs it, natively compiled, over a whole record;
:func:`run_python_loop` calls the step once per sample (the reference of the tests and benchmarks).

:class:`ActuatorLoop` is what both loops are made of: an actuator sampled at the loop's Ts with its computation delay
and a detector slope that makes the design plant q⁻ᵈ k B/A. :class:`LoopSignals` is what both results share: the
sequencer's mode per sample, the loop's error in µm, and the one definition of "settled" and of the residual error
that both loops' procedures (:mod:`greybox.dvd.procedures`) judge by.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from greybox.compiled import bind
from greybox.errors import ComputationError, InputError
from greybox.rs import RSController
from greybox.statespace import ParametricStateSpace

__all__ = ["CHUNK", "Layout", "ActuatorLoop", "LoopSignals", "chunk_function", "run_chunks", "run_python_loop",
           "run_inputs", "run_samples", "smooth_start", "welch_psd", "psd_at", "segment_length"]

CHUNK = 4096


class Layout:
    """Named slices of one flat vector: one list of (name, size) serves the SX views and the numpy packing."""

    def __init__(self, items):
        self.slices, start = {}, 0
        for name, size in items:
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def views(self, v):
        """name → the slice of ``v`` (an SX vector) it names."""
        return {name: v[s] for name, s in self.slices.items()}

    def pack(self, **values) -> np.ndarray:
        """The flat vector of the named values (each raveled into its slice); KeyError naming a missing one."""
        out = np.zeros(self.size)
        for name, s in self.slices.items():
            if name not in values:
                raise KeyError(name)
            out[s] = np.ravel(values[name])
        return out


def chunk_function(step: ca.Function, name: str) -> ca.Function:
    """(x, w[·×CHUNK], p) ↦ (the state after the chunk, y[·×CHUNK]) for a loop step (x, w, p) ↦ (x_next, y): the
    constants p go in once (not one column per sample) and only the last state comes back, so a call converts no more
    than the chunk's signals. The focus and the radial loops run their steps through it."""
    acc = step.mapaccum(f"{name}_acc", CHUNK)
    x, w = ca.MX.sym("x", step.nnz_in(0)), ca.MX.sym("w", step.size1_in(1), CHUNK)
    p = ca.MX.sym("p", step.nnz_in(2))
    X, Y = acc(x, w, ca.repmat(p, 1, CHUNK))
    return ca.Function(name, [x, w, p], [X[:, -1], Y], ["x", "w", "p"], ["x_last", "y"])


class ActuatorLoop:
    """What the focus and radial loops share: an actuator sampled at the loop's Ts with its computation delay, and
    a detector slope ``slope_V_per_um`` (defined by the loop) that makes the design plant q⁻ᵈ k B/A.

    The studies of :mod:`greybox.dvd.study` take any loop with this interface: besides the methods below, each loop
    defines ``slope_V_per_um``, ``u_limit_V``, ``simulate(signal, *, main, capture, sequence, disc, start, noise,
    commands)`` (returning :class:`LoopSignals`), ``linearised()``, and the disc's part of its run:
    ``disturbance_um(disc, t)``, ``disturbance_amplitudes_um(disc)`` and ``measurement_noise(disc, n, seed=...)``.
    """

    actuator: ParametricStateSpace
    u_limit_V: float
    slope_V_per_um: float

    @property
    def Ts(self) -> float:
        """The sampling period, 1/fs.

        """
        return self.actuator.Ts

    @property
    def delay(self) -> int:
        """The computation delay in samples.

        """
        return self.actuator.delay

    @cached_property
    def _sampled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.actuator.discrete_matrices()
        return np.asarray(m.A), np.asarray(m.B).ravel(), np.asarray(m.C).ravel()

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A0, B0 (1-D), C0 (1-D) of the actuator sampled at Ts (evaluated once per loop)."""
        return self._sampled

    def design_plant(self, theta: dict | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """(A, B, d) of the loop q⁻ᵈ k B/A from u to minus the error signal (B with the q⁰ term first, b0 = 0), at
        actuator θ; k is the detector's slope at the lock point."""
        A, B = self.actuator.siso_polynomials(theta)
        return np.asarray(A, float), np.asarray(B, float) * self.slope_V_per_um, self.delay

    def dc_gain_um_per_V(self) -> float:
        """The actuator's DC gain, µm per volt.

        """
        A0, B0, C0 = self.matrices()
        return float(C0 @ np.linalg.solve(np.eye(A0.shape[0]) - A0, B0))

    def refuse_unstable(self, controller: RSController, *, from_file: bool, what: str) -> None:
        """Refuse to simulate with a controller that does not stabilise the linearised loop (the nonlinear run would
        only show it as a failed lock). ``what`` names the loop in the message.

        Raises
        ------
        InputError
            When a controller from a file does not stabilise the loop.
        ComputationError
            When a designed one does not.
        """
        from greybox.control_design.sensitivity import Loop

        A, B, d = self.design_plant()
        loop = Loop(A, B, d, controller.R, controller.S, self.Ts)
        if not loop.is_stable():
            radius = max(abs(p) for p in loop.closed_loop_poles())
            text = (f"{controller.name} does not stabilise the linearised {what} (closed-loop pole at |z| = "
                    f"{radius:.4f}); nothing to simulate")
            raise (InputError if from_file else ComputationError)(text)


class LoopSignals:
    """What the results of both loops share (a mixin of their frozen dataclasses): ``mode`` per sample, the loop's
    error ``error_um``, and the sequencer's codes of the capture and main controllers (``CAPTURE_MODE``,
    ``LOCKED_MODE``)."""

    CAPTURE_MODE: int
    LOCKED_MODE: int
    mode: np.ndarray
    Ts: float

    @property
    def error_um(self) -> np.ndarray:  # pragma: no cover - each loop defines its own
        """The loop's error in µm (the focus loop's defocus, the radial loop's tracking error)."""
        raise NotImplementedError

    @property
    def on_target(self) -> np.ndarray:
        """Where the loop is on its final target (every sample for the focus loop; the radial loop's final track)."""
        return np.ones(self.mode.shape, dtype=bool)

    def first(self, mode: int, after: int = 0) -> int | None:
        """The first sample at or after ``after`` in ``mode``, or None.

        """
        hits = np.nonzero(self.mode[after:] == mode)[0]
        return int(hits[0]) + after if hits.size else None

    def settled_from(self, tolerance_um: float, *, reference_um: float = 0.0, after: int = 0) -> int | None:
        """The first sample (not before ``after``) from which the loop is closed (capture or locked), on target and
        within ``tolerance_um`` of ``reference_um`` up to the end, which must be locked (integrator on); None
        otherwise."""
        closed = (self.mode == self.LOCKED_MODE) | (self.mode == self.CAPTURE_MODE)
        ok = closed & (np.abs(self.error_um - reference_um) <= tolerance_um) & self.on_target
        ok[:after] = False
        if not ok[-1] or self.mode[-1] != self.LOCKED_MODE:
            return None
        bad = np.nonzero(~ok)[0]
        return int(bad[-1]) + 1 if bad.size else 0

    def main_on_from(self, *, after: int = 0) -> int | None:
        """The first sample (not before ``after``) from which the sequencer stays in its locked mode (main controller
        and integrator on) to the end; None when the run does not end locked."""
        on = self.mode == self.LOCKED_MODE
        on[:after] = False
        if not on[-1]:
            return None
        off = np.nonzero(~on)[0]
        return int(off[-1]) + 1 if off.size else 0

    def residual(self, start: int, reference_um: float = 0.0) -> tuple[float, float]:
        """(rms, max |·|) of the error less ``reference_um`` from sample ``start`` to the end, in µm."""
        err = self.error_um[start:] - reference_um
        return float(np.sqrt(np.mean(err**2))), float(np.max(np.abs(err)))

    def verdict(self, settled: int | None, residual_window_s: float,
                reference_um: float = 0.0) -> tuple[bool, float | None, float | None]:
        """(held, rms, max |error|): held when the run settled (at sample ``settled``, None for not) at least a
        quarter of the residual window before its end; the residual over the last ``residual_window_s`` (from the
        settling at the earliest) when held, None otherwise."""
        n, window = self.mode.size, max(1, int(round(residual_window_s / self.Ts)))
        if settled is None or n - settled < window // 4:
            return False, None, None
        return (True, *self.residual(max(settled, n - window), reference_um))


def run_samples(duration_s: float, Ts: float, what: str) -> tuple[int, np.ndarray]:
    """(n, t): the samples of a run of ``duration_s`` at ``Ts`` and their times; InputError naming ``what`` when the
    run is shorter than 10 samples."""
    n = int(round(duration_s / Ts))
    if n < 10:
        raise InputError(f"{what} duration_s = {duration_s!r} is shorter than 10 samples")
    return n, np.arange(n) * Ts


def run_inputs(Ts: float, controllers, signal, what: str, **per_sample) -> tuple[np.ndarray, ...]:
    """The checked inputs of a loop run: every controller at the loop's ``Ts``, ``signal`` a non-empty finite 1-D
    array, and each of ``per_sample`` (None: zeros) finite with as many samples; returned in that order.

    Raises
    ------
    InputError
        Naming the controller, ``what`` or the per-sample input that is wrong.
    """
    for c in controllers:
        if abs(c.Ts - Ts) > 1e-9 * Ts:
            raise InputError(f"controller {c.name} has Ts = {c.Ts:g} s, the loop {Ts:g} s")
    x = np.asarray(signal, dtype=float).ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise InputError(f"{what} must be a non-empty array of finite numbers")
    out = [x]
    for name, v in per_sample.items():
        v = np.zeros(x.size) if v is None else np.asarray(v, float).ravel()
        if v.size != x.size or not np.all(np.isfinite(v)):
            raise InputError(f"{name} must have {x.size} finite samples like {what}")
        out.append(v)
    return tuple(out)


def run_chunks(runner: ca.Function, x0: np.ndarray, W: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Run the compiled chunk function over W. CasADi's buffer interface binds numpy memory to the function's inputs
    and outputs (no DM conversion, which otherwise costs more than the loop itself); plain calls where it is missing."""
    n = W.shape[1]
    out = np.empty((runner.size1_out(1), n))
    x = np.array(x0, dtype=float)
    x_next = np.empty_like(x)
    block = np.empty((W.shape[0], CHUNK), order="F")
    y = np.empty((CHUNK, runner.size1_out(1)))  # row-major CHUNK × m is CasADi's column-major m × CHUNK
    p = np.ascontiguousarray(p, dtype=float)
    evaluate = bind(runner, [x, block, p], [x_next, y])
    for start in range(0, n, CHUNK):
        m = min(CHUNK, n - start)
        block[:, :m] = W[:, start:start + m]
        if m < CHUNK:
            block[:, m:] = W[:, start + m - 1 : start + m]
        if evaluate is not None:
            evaluate()
            out[:, start:start + m] = y[:m].T
            x[:] = x_next  # a partial chunk is the last one: its padded state is not used
        else:
            X, Y = runner(x, block, p)
            out[:, start:start + m] = np.asarray(Y)[:, :m]
            x = np.asarray(X).ravel()
    return out


def run_python_loop(step: ca.Function, x0: np.ndarray, W: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The reference: the same step called once per sample from Python (slow; for tests and benchmarks)."""
    x = ca.DM(x0)
    out = np.empty((step.size1_out(1), W.shape[1]))
    pd = ca.DM(p)
    for k in range(W.shape[1]):
        x, y = step(x, ca.DM(W[:, k]), pd)
        out[:, k] = np.asarray(y).ravel()
    return out


def smooth_start(t: np.ndarray, fade_s: float) -> np.ndarray:
    """0 → 1 raised-cosine fade over [0, fade_s] (the disc deviation eased in so the loop starts in lock)."""
    if fade_s <= 0:
        return np.ones_like(t)
    return np.where(t < fade_s, 0.5 * (1 - np.cos(np.pi * np.clip(t / fade_s, 0, 1))), 1.0)


def welch_psd(x: np.ndarray, Ts: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided PSD by Welch's method (Hann window, 50 % overlap, mean removed): (f Hz, PSD units²/Hz)."""
    from scipy.signal import welch

    return welch(x, fs=1.0 / Ts, window="hann", nperseg=int(nperseg), noverlap=int(nperseg) // 2, detrend="constant")


def psd_at(f: np.ndarray, psd: np.ndarray, f_hz: float, *, bins: int = 1) -> float:
    """The PSD peak within ± ``bins`` bins of f_hz."""
    k = int(round(f_hz / (f[1] - f[0])))
    lo, hi = max(k - bins, 0), min(k + bins + 1, f.size)
    return float(np.max(psd[lo:hi]))


def segment_length(fs: float, f_rot: float, target: int = 32768) -> int:
    """A Welch segment that holds a whole number m of revolutions (harmonics on bins), with about ``target`` samples."""
    per_rev = fs / f_rot
    m = max(1, int(round(target / per_rev)))
    return int(round(m * per_rev))
