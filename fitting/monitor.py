"""A recursive identification run over a record: the record's checks, the result, and the bookkeeping of a chunked run.

:func:`check_record` refuses a record that cannot identify θ (no or too little excitation, too short, too long);
:class:`RunMonitor` keeps what a run reports (ε° and ε over the last pass, θ̂ over the settle window, the divergence
and D_s checks that name the sample) while :func:`fold_record` runs the step over the record in chunks through
:class:`greybox.compiled.ChunkRunners`; :class:`PAAResult` is the outcome. Shared by the SISO and MIMO laws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import ChunkRunners
from greybox.errors import ComputationError, InputError
from greybox.limits import MAX_PASS_SAMPLES, check_cap
from greybox.statespace import ParametricStateSpace
from greybox.validate import shorten

__all__ = ["PAAResult", "RunMonitor", "fold_record", "accumulators", "check_record", "excitation_rank",
           "predictor_memory", "bound_hits", "SETTLE_FRACTION", "OUTSIDE_DS_CHUNKS", "PE_TOLERANCE"]

OUTSIDE_DS_CHUNKS = 3  # D_s is checked at every chunk end (8192 samples); three in a row outside is divergence
PE_TOLERANCE = 1e-9  # relative eigenvalue below which the excitation's autocorrelation matrix is singular
SETTLE_FRACTION = 0.25  # θ̂ has settled when it moves little over this last part of the last pass


def predictor_memory(n: int, d: int, R: ArrayLike, S: ArrayLike) -> int:
    """Samples the SISO predictor keeps: the delay, ŷ(k) … ŷ(k−ny+1) and û(k) … û(k−nu+1) (the ``memory`` of
    :func:`check_record`).

    Parameters
    ----------
    n, d : int
        Model order and delay.
    R, S : array_like
        The controller.

    Returns
    -------
    int
    """
    return d + max(n, np.size(R)) + max(n + d, np.size(S))


def check_record(r: np.ndarray, d0: int, memory: int, passes: int, *, order: int | None = None) -> None:
    """Refuse a record that cannot identify θ: no excitation, shorter than the predictor's memory, or too long to run.

    Parameters
    ----------
    r : numpy.ndarray
        The excitation, 1-D or one row per channel.
    d0 : int
        The number of free parameters.
    memory : int
        Samples the predictor needs before its regressor is full (delay, histories).
    passes : int
        Passes over the record.
    order : int, optional
        The order of persistent excitation θ needs (min(d0, dim Γ), each sinusoid counting 2 and a constant 1):
        the autocorrelation matrix of r(k) … r(k−L+1), L = order lags of every channel stacked, must have
        rank of at least ``order`` (relative tolerance :data:`PE_TOLERANCE`). None checks only for constant channels.

    Raises
    ------
    InputError
        When every channel of r is constant (and d0 > 1), r is not persistently exciting of ``order``, the record
        is not longer than ``memory``, passes < 1, or passes × N exceeds :data:`greybox.limits.MAX_PASS_SAMPLES`.
    """
    r = np.atleast_2d(r)
    N = r.shape[1]
    if isinstance(passes, bool) or int(passes) != passes or passes < 1:
        raise InputError(f"passes must be a whole number of at least 1, got {passes!r}")
    check_cap(N * int(passes), MAX_PASS_SAMPLES, "passes × record length")
    if N <= memory:
        raise InputError(f"the record has {N} samples, not more than the predictor's memory of {memory} (delay and "
                         "histories): nothing would be identified")
    names = "r" if r.shape[0] == 1 else ", ".join(f"r{i + 1}" for i in range(r.shape[0]))
    if d0 > 1 and np.all(np.ptp(r, axis=1) == 0):
        raise InputError(f"column {names} is constant ({shorten(r[:, 0].tolist())}) over all {N} samples: no "
                         f"excitation (persistently exciting of order 1, and d0 = {d0} parameters need more)")
    if order is None or order <= 1:
        return
    rank, size = excitation_rank(r, order)
    if rank < order:
        raise InputError(f"column {names} is persistently exciting of order {rank} only (rank of its {size} × {size} "
                         f"autocorrelation matrix), and θ ({d0} parameters) needs order {order}: add excitation "
                         "(a PRBS, or more sinusoids)")


def excitation_rank(r: np.ndarray, lags: int) -> tuple[int, int]:
    """The numerical rank of the autocorrelation matrix of [r(k) … r(k−lags+1)] (channels stacked, not centred: a
    constant counts as order 1) and its size.

    Parameters
    ----------
    r : numpy.ndarray
        channels × N.
    lags : int
        L.

    Returns
    -------
    rank, size : int
    """
    r = np.atleast_2d(np.asarray(r, dtype=float))
    c, N = r.shape
    if N <= lags:
        return 0, c * lags
    # E[r(k−i) r(k−j)ᵀ] from the lagged products: O(c² L N)
    rows = np.vstack([r[:, lags - 1 - i : N - i] for i in range(lags)])
    G = rows @ rows.T / rows.shape[1]
    eig = np.linalg.eigvalsh(G)
    top = float(eig[-1])
    return int(np.sum(eig > PE_TOLERANCE * top)) if top > 0 else 0, G.shape[0]


def bound_hits(model: ParametricStateSpace, counts: np.ndarray) -> dict[str, int]:
    """The samples at which each free parameter was held at a bound, for the ones that were.

    Parameters
    ----------
    model : ParametricStateSpace
        The model.
    counts : numpy.ndarray
        Per free parameter, the number of samples the projection was active.

    Returns
    -------
    dict
    """
    return {name: int(c) for name, c in zip(model.parameters.free_names, np.round(counts)) if c > 0}


@dataclass
class PAAResult:
    """The outcome of a recursive identification run.

    Attributes
    ----------
    algorithm : str
        The adaptation law's name.
    theta : numpy.ndarray
        The final θ̂.
    gamma : numpy.ndarray
        Γ(θ̂).
    samples, passes : int
        Record length and passes over it.
    eps_prior : numpy.ndarray or None
        ε°(k) over all passes (with ``history=True``); p × (passes·N) for a MIMO run.
    theta_history : numpy.ndarray or None
        θ̂(k), one row per sample (with ``history=True``).
    distance : numpy.ndarray or None
        ‖θ̂(k) − θ‖ when the true θ was given.
    final_eps_rms : float
        rms of ε°(k) over the last pass (all outputs), with or without histories.
    final_eps_post_rms : float
        rms of the a posteriori ε(k) (2.25) over the last pass.
    drift : float
        How far θ̂ still moves at the end: max ‖θ̂(k) − θ̂(N)‖ / ‖θ̂(N)‖ over the last :data:`SETTLE_FRACTION` of
        the last pass.
    bound_hits : dict
        Samples at which the projection onto the model file's bounds was active, per parameter (hit ones only).
    warnings : list of str
        Notes of the run.
    law_state : dict
        The law's own state blocks at the end (RLS-2: ``F``, the adaptation gain F(N), column-major), by name.
    """

    algorithm: str
    theta: np.ndarray
    gamma: np.ndarray
    samples: int
    passes: int
    eps_prior: np.ndarray | None
    theta_history: np.ndarray | None
    distance: np.ndarray | None
    final_eps_rms: float
    final_eps_post_rms: float = math.nan
    drift: float = math.nan
    bound_hits: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    law_state: dict = field(default_factory=dict)


class RunMonitor:
    """What a chunked run keeps while it folds: ε° and ε over the last pass, θ̂ over the settle window, the
    divergence checks that name the sample, and the histories when asked for. Shared by the SISO and MIMO runs.

    Parameters
    ----------
    name : str
        The algorithm, for messages.
    N, passes, d0 : int
        Record length, passes and free parameters.
    start_norm : float
        1 + ‖θ̂(0)‖ (θ̂ beyond 10⁶ times this is divergence).
    in_Ds : callable
        θ̂ ↦ bool.
    history : bool
        Keep ε°(k) and θ̂(k) for every sample.
    """

    def __init__(self, name: str, N: int, passes: int, d0: int, start_norm: float, in_Ds, history: bool):
        self.name, self.N, self.passes, self.d0, self.start_norm = name, N, passes, d0, start_norm
        self.in_Ds, self.history = in_Ds, history
        self.window = max(int(math.ceil(SETTLE_FRACTION * N)), 1)
        self.eps_hist: list = []
        self.theta_hist: list = []
        self.settle: list = []
        self.sums = np.zeros(3)  # Σ‖ε°‖², Σ‖ε‖² over the last pass, max ‖θ̂‖² (the step's own accumulators)
        self.outputs = 1
        self.outside = 0  # consecutive chunk ends with the estimated loop outside D_s
        self.left_at: int | None = None  # first sample of the current run of outside checks
        self.last_inside: np.ndarray | None = None

    def chunk(self, p: int, begin: int, eps_prior: np.ndarray, eps_post: np.ndarray, thetas: np.ndarray,
              theta_before: np.ndarray) -> None:
        """Take one folded chunk: ε° and ε (outputs × m), θ̂(k) (d0 × m), θ̂ before the chunk."""
        with np.errstate(over="ignore", invalid="ignore"):
            bad = ~np.all(np.isfinite(thetas), axis=0) | (np.linalg.norm(thetas, axis=0) > 1e6 * self.start_norm)
        if bad.any():
            k = p * self.N + begin + int(np.argmax(bad))
            raise ComputationError(f"{self.name}: θ̂ diverged at sample {k} (non-finite or exploding); try a smaller "
                                   "gain (alpha, alpha1, f0) or more forgetting control")
        m = thetas.shape[1]
        if p == self.passes - 1 and begin + m > self.N - self.window:
            self.settle.append(thetas[:, max(self.N - self.window - begin, 0):])
        if self.history:
            self.eps_hist.append(eps_prior)
            self.theta_hist.append(thetas.T)
        end = p * self.N + begin + m
        if self.in_Ds(thetas[:, -1]):
            self.outside, self.left_at = 0, None
            return
        if self.outside == 0:
            self.left_at = p * self.N + begin + self._first_outside(np.column_stack([theta_before, thetas]))
        self.outside += 1
        if self.outside >= OUTSIDE_DS_CHUNKS:
            raise ComputationError(f"{self.name}: the estimated closed loop left D_s (unstable) at sample {self.left_at} "
                                   f"and stayed outside to sample {end}; try a smaller gain")

    def _first_outside(self, thetas: np.ndarray) -> int:
        """The first sample of the chunk after which θ̂ stays outside D_s (bisection: column 0 is θ̂ before it)."""
        lo, hi = 0, thetas.shape[1] - 1  # in_Ds(lo) assumed, not in_Ds(hi)
        if not self.in_Ds(thetas[:, 0]):
            return 0
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if self.in_Ds(thetas[:, mid]) else (lo, mid)
        return hi - 1

    def end_of_pass(self, p: int, theta: np.ndarray) -> None:
        """The D_s check at the end of a pass."""
        if not self.in_Ds(theta):
            where = f"at sample {self.left_at}" if self.left_at is not None else f"by the end of pass {p + 1}"
            raise ComputationError(f"{self.name}: the estimated closed loop left D_s (unstable) {where} and is outside "
                                   f"it at the end of pass {p + 1} (sample {(p + 1) * self.N}); try a smaller gain")

    def drift(self, theta: np.ndarray) -> float:
        """max ‖θ̂(k) − θ̂(N)‖ / ‖θ̂(N)‖ over the settle window."""
        window = np.hstack(self.settle) if self.settle else theta[:, None]
        scale = max(float(np.linalg.norm(theta)), 1e-12)
        return float(np.max(np.linalg.norm(window - theta[:, None], axis=0)) / scale)

    def rms(self) -> tuple[float, float]:
        """rms ε° and ε over the last pass."""
        n = max(self.N * self.outputs, 1)
        return math.sqrt(self.sums[0] / n), math.sqrt(self.sums[1] / n)

    def in_window(self, p: int, begin: int, end: int) -> bool:
        """The chunk overlaps the settle window of the last pass (its θ̂(k) are kept)."""
        return p == self.passes - 1 and end > self.N - self.window

    def light_ok(self, theta: np.ndarray, peak: float) -> bool:
        """After a chunk whose per-sample outputs were not read: True when nothing needs them (θ̂ finite, below the
        divergence bound, inside D_s); False asks for them."""
        with np.errstate(over="ignore", invalid="ignore"):
            fine = bool(np.all(np.isfinite(theta)) and peak <= (1e6 * self.start_norm) ** 2)
        if not fine or not self.in_Ds(theta):
            return False
        self.outside, self.left_at = 0, None
        return True


def accumulators(eps_prior, eps_post, theta_new, acc):
    """The step's running Σ‖ε°‖², Σ‖ε‖² and max ‖θ̂‖² (symbolic), so that a chunk folded without per-sample outputs
    still gives the last pass's rms and the divergence watch."""
    return ca.vertcat(acc[0] + ca.sumsqr(eps_prior), acc[1] + ca.sumsqr(eps_post), ca.fmax(acc[2], ca.sumsqr(theta_new)))


def fold_record(monitor: RunMonitor, runners: ChunkRunners, x: np.ndarray, Z: np.ndarray, *, offsets: dict,
                reset: slice, outputs: int, progress=None) -> np.ndarray:
    """Run ``monitor.passes`` passes of ``step`` over the record Z in chunks: a chunk's per-sample outputs are read
    (converted to numpy) only when the histories are kept, it overlaps the settle window, or its end needs the samples
    (divergence, D_s); otherwise the step's own accumulators (Σε°², Σε², max ‖θ̂‖²) carry what the run reports.

    Parameters
    ----------
    monitor : RunMonitor
        The run's bookkeeping.
    runners : ChunkRunners
        The folded step (x, z) → (x_next, [ε°, ε, θ̂]) per chunk length.
    x : numpy.ndarray
        The initial state.
    Z : numpy.ndarray
        The record, rows × N.
    offsets : dict
        The state layout (``theta`` and ``acc`` are read).
    reset : slice
        The predictor's loop state, cleared at each pass.
    outputs : int
        ε° rows (outputs of the model).
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    numpy.ndarray
        The final state.
    """
    theta, acc = slice(*offsets["theta"]), slice(*offsets["acc"])
    N = Z.shape[1]
    total, done = monitor.passes * N, 0
    for p in range(monitor.passes):
        x[reset] = 0.0
        x[acc] = 0.0
        for begin in range(0, N, runners.chunk):
            end = min(begin + runners.chunk, N)
            m = end - begin
            # fold: the state is carried through the chunk and only the last one is returned; the per-sample outputs
            # (ε°, ε, θ̂) are stacked, and read only when needed
            x_next, O = runners.run(m, x, Z[:, begin:end])
            needed = monitor.history or monitor.in_window(p, begin, end)
            if needed or not monitor.light_ok(x_next[theta], x_next[acc][2]):
                O = np.array(O)  # a copy: the bound buffer is reused by the next chunk
                monitor.chunk(p, begin, O[:outputs], O[outputs : 2 * outputs], O[2 * outputs :], x[theta])
            x = x_next
            done += m
            if progress is not None:
                progress(done, total)
        monitor.end_of_pass(p, x[theta])
    monitor.sums, monitor.outputs = x[acc].copy(), outputs
    return x
