"""fitting: identification of greybox models (the methods layer; imports the core only).

Recursive closed-loop output-error parameter adaptation — RLS-2, IGM-1, IGM-2 and GM-2 (2.26–2.29) of the thesis summary and
GM-2N, strategy objects behind one interface registered by name (:mod:`.laws`; :mod:`.paa` names all the parts of the
recursive identification), and the multivariable law (2.30) (:mod:`.mimo`) — its
analysis (convexity, SPR, D_s, validation, bias; :mod:`.analysis`), one-call identification with a verdict that gates
on validation (:mod:`.identify`), offline output-error fitting with IPOPT, open or closed loop, SISO or MIMO
(:mod:`.oe`), record I/O (closed-loop CSV, open-loop CSV and DaISy ``.dat``; :mod:`.io`), and what MATLAB's System
Identification Toolbox does with an identified model (:mod:`.sitb`: ``compare``, k-step ``predict``, ``simulate``,
``step`` and ``bode`` with ±σ bands, ``resid``) against black-box baselines (:mod:`.baselines`: ARX, N4SID).

``identify(model, record, controller, *, algorithm=...)`` is the one entry point of the SISO laws, the
multivariable law (``algorithm="mimo"``) and the output-error fit (``algorithm="oe"``). It takes a
:class:`greybox.Record` (or a pair of arrays) and any controller form (an :class:`greybox.RSController`, ``(R, S)``,
``(R, S, Ts)``, a discrete ``control.TransferFunction``, a state-space ``(A_c, B_c, C_c, D_c)``, or None for open
loop with ``algorithm="oe"``); the excitation is at the reference unless told otherwise (:mod:`.forms`).
:func:`.identify.identify_records` runs it on several records.
"""

from . import baselines
from .analysis import (
    bias_integrand,
    closed_loop_comparison,
    convexity,
    estimated_closed_loop,
    in_Ds,
    spr_check,
    spr_check_mimo,
    uncorrelation_test,
    validate,
)
from .baselines import ARXModel, N4SIDModel, arx, n4sid
from .identify import IdentificationReport, identify, identify_mimo, verdict
from .io import ClosedLoopData, OpenLoopData, read_closed_loop_csv, read_open_loop_record, read_state_space_controller
from .mimo import MultivariableIdentifier, closed_loop_matrix, in_Ds_mimo, validate_mimo
from .oe import (
    LoopSimulator,
    OEReport,
    OEResult,
    OutputErrorFit,
    fit_output_error,
    fit_percent,
    split_record,
    validate_simulation,
)
from .paa import (
    ALGORITHMS,
    GM2,
    GM2N,
    IGM1,
    IGM2,
    LAWS,
    RLS2,
    SCHEDULES,
    AdaptationLaw,
    ClosedLoopIdentifier,
    PAAResult,
    PAASettings,
    gain_bound,
    register_law,
    run_numpy,
)
from .responses import FrequencyResponse, Response, bode, output_error_covariance, simulate, step
from .sitb import Comparison, Prediction, Residuals, compare, predict, resid

__all__ = [
    "baselines", "ARXModel", "N4SIDModel", "arx", "n4sid", "Comparison", "FrequencyResponse", "Prediction", "Residuals",
    "Response", "bode", "compare", "output_error_covariance", "predict", "resid", "simulate", "step",
    "ALGORITHMS", "AdaptationLaw", "ClosedLoopData", "ClosedLoopIdentifier", "GM2", "GM2N", "IGM1", "IGM2",
    "IdentificationReport", "LAWS", "LoopSimulator", "MultivariableIdentifier", "OEReport", "OEResult", "OpenLoopData",
    "OutputErrorFit", "PAAResult", "PAASettings", "RLS2", "SCHEDULES", "bias_integrand", "closed_loop_comparison",
    "closed_loop_matrix", "convexity", "estimated_closed_loop", "fit_output_error", "fit_percent", "gain_bound",
    "identify", "identify_mimo", "in_Ds", "in_Ds_mimo", "read_closed_loop_csv", "read_open_loop_record",
    "read_state_space_controller", "register_law", "run_numpy", "split_record", "spr_check",
    "spr_check_mimo", "uncorrelation_test", "validate", "validate_mimo", "validate_simulation", "verdict",
]
