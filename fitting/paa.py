"""Recursive closed-loop output-error (CLOE) identification of grey-box models: RLS-2, IGM-1, IGM-2 and GM-2.

The laws are those of the doctoral thesis summary this project implements (cited by its title in docs/theory.md;
§2.2, equations 2.17–2.29). Model set (2.7): x(k+1) = A0(θ)x(k) + B0(θ)u(k−d),
y(k) = C0(θ)x(k) + p(k), in closed loop with a known RS controller. The predictor runs Γ(θ̂) in the same loop, driven
by the same excitation (2.19–2.25):

    φ(k) = [−ŷ(k) … −ŷ(k−n+1), û(k−d) … û(k−n+1−d)]ᵀ,   S û = T r − R ŷ  (T = R at the reference, T = S at the input)
    ŷ°(k+1) = Γᵀ(θ̂(k)) φ(k),  ε°(k+1) = y(k+1) − ŷ°(k+1),  ŷ(k+1) = Γᵀ(θ̂(k+1)) φ(k),  ε(k+1) = y(k+1) − ŷ(k+1).

Adaptation laws (J = Γ'θ(θ̂(k)), 2n × d0), each a strategy object behind one interface (:class:`AdaptationLaw`),
registered by name in :data:`LAWS` (a new law is one class and one registry entry):

- :class:`RLS2` (2.29): F(k+1)⁻¹ = λ1(k) F(k)⁻¹ + λ2(k) φφᵀ and θ̂(k+1) = θ̂(k) + J⁺ F(k+1) φ(k) ε°(k+1), with J⁺ the
  pseudoinverse (a left inverse when d0 < 2n, the least-norm step when J is rank-deficient).
- :class:`IGM1` (2.27): θ̂(k+1) = θ̂(k) + α1 Jᵀφ(k) ε°(k+1) / (1 + α2 φᵀ(k)φ(k)): normalised by the regressor φ, not
  by the gradient Jᵀφ.
- :class:`IGM2` (2.28): θ̂(k+1) = θ̂(k) + α1 Jᵀφ(k) ε°(k+1) / (1 + α1 ‖Jᵀφ(k)‖²): normalised by its own gradient.
- :class:`GM2` (2.26): θ̂(k+1) = θ̂(k) + α (Jᵀφ(k) + (∂φ(k)ᵀ/∂θ̂) Γ) ε°(k+1), not normalised, with ∂φ/∂θ̂ the
  sensitivity of the predictor's regressor, propagated through the predictor's own closed-loop recursion by CasADi
  forward AD.
- :class:`GM2N` (not in the thesis summary): GM-2's direction with IGM-2's normalisation.

Each is the equation as the thesis summary writes it; GM2N is this project's addition.

Gain schedules for RLS-2 (F(0) = f0·I, λ2 = 1): ``decreasing`` (λ1 = 1), ``constant`` forgetting (λ1 < 1),
``variable`` forgetting λ1(k) = λ0 λ1(k−1) + 1 − λ0, and ``constant_trace`` (λ1 chosen so that tr F stays tr F(0)).
The guard F(k)⁻¹ > α_F F(0)⁻¹ of (2.30) (with F(0) = f0·I: λmax(F(k)) < f0/α_F) is kept by falling back to λ1 = 1
(no forgetting) at a sample where the new F would have λmax(F(k+1)) ≥ f0/α_F; :func:`exceeds_guard` tests it
exactly, by the pivots of an LDLᵀ factorisation of (f0/α_F)·I − F(k+1) (Sylvester's criterion).

Divergence: a non-finite or exploding θ̂ (the first bad sample is named), or an estimated closed loop outside D_s at
three consecutive chunk ends or at the end of a pass. :func:`gain_bound` gives a one-sample stable-gain estimate for
the laws that are not normalised by their gradient (GM-2, IGM-1); it is an estimate, not a divergence threshold
(docs/identification.md has the measured table), and a gain above 1/:data:`GAIN_SAFETY` of it is warned about.

Implementation: one step is a CasADi Function (state, [r, y]) → (state, [ε°, ε, θ̂]); a record runs in chunks through
``step.fold`` (the state carried, only the last one returned, the per-sample outputs stacked); for models whose graph
expands to SX the step is compiled to native code (greybox.compiled). :func:`run_numpy` is the plain per-sample
reference, written independently of the strategy objects, for tests and as the benchmark baseline.

This module is the front of the recursive identification; the code lives in
:mod:`~greybox.fitting.laws` (the laws, their registry :data:`LAWS` and :class:`PAASettings`),
:mod:`~greybox.fitting.monitor` (record checks, :class:`PAAResult`, :class:`RunMonitor`, :func:`fold_record`),
:mod:`~greybox.fitting.identifier` (:class:`ClosedLoopIdentifier`, :func:`gain_bound`),
:mod:`~greybox.fitting.reference` (:func:`run_numpy`), :mod:`~greybox.fitting.symbolic_steps` (:func:`pinv_step`,
:func:`exceeds_guard`, :func:`project`) and :mod:`greybox.compiled` (:class:`ChunkRunners`).
"""

from greybox.compiled import ChunkRunners

from .identifier import GAIN_SAFETY, MX_COMPILE_SAMPLES, ClosedLoopIdentifier, gain_bound
from .laws import (
    ALGORITHMS,
    DEFAULT_LAW,
    GM2,
    GM2N,
    IGM1,
    IGM2,
    LAWS,
    RLS2,
    SCHEDULES,
    AdaptationLaw,
    PAASettings,
    StepContext,
    register_law,
)
from .monitor import (
    OUTSIDE_DS_CHUNKS,
    PE_TOLERANCE,
    SETTLE_FRACTION,
    PAAResult,
    RunMonitor,
    accumulators,
    bound_hits,
    check_record,
    excitation_rank,
    fold_record,
    predictor_memory,
)
from .reference import run_numpy
from .symbolic_steps import exceeds_guard, pinv_step, project

__all__ = ["AdaptationLaw", "RLS2", "IGM1", "IGM2", "GM2", "GM2N", "PAASettings", "PAAResult", "ClosedLoopIdentifier",
           "ALGORITHMS", "LAWS", "register_law", "SCHEDULES", "run_numpy", "pinv_step", "check_record",
           "excitation_rank", "project", "bound_hits", "predictor_memory", "RunMonitor", "ChunkRunners", "fold_record",
           "accumulators", "gain_bound", "exceeds_guard", "SETTLE_FRACTION", "GAIN_SAFETY", "DEFAULT_LAW",
           "MX_COMPILE_SAMPLES", "OUTSIDE_DS_CHUNKS", "PE_TOLERANCE", "StepContext"]
