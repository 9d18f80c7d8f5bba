"""fitting: closed-loop identification of greybox models (the methods layer; imports the core only).

Recursive closed-loop output-error parameter adaptation — RLS-2, IGM-1, IGM-2, GM-2 as strategy objects behind one
interface (:mod:`.paa`), the multivariable law (2.30) (:mod:`.mimo`) — its analysis (convexity, SPR, D_s,
validation, bias; :mod:`.analysis`), one-call identification with a report (:mod:`.identify`) and closed-loop record
I/O (:mod:`.io`).
"""

from .analysis import (
                       bias_integrand,
                       closed_loop_comparison,
                       convexity,
                       estimated_closed_loop,
                       in_Ds,
                       spr_check,
                       spr_check_mimo,
                       validate,
)
from .identify import IdentificationReport, identify, identify_mimo
from .io import ClosedLoopData, read_closed_loop_csv, read_state_space_controller
from .mimo import MultivariableIdentifier, closed_loop_matrix, in_Ds_mimo
from .paa import (
                       ALGORITHMS,
                       GM2,
                       IGM1,
                       IGM2,
                       RLS2,
                       SCHEDULES,
                       AdaptationLaw,
                       ClosedLoopIdentifier,
                       PAAResult,
                       PAASettings,
                       run_numpy,
)

__all__ = [
    "ALGORITHMS", "AdaptationLaw", "ClosedLoopData", "ClosedLoopIdentifier", "GM2", "IGM1", "IGM2",
    "IdentificationReport", "MultivariableIdentifier", "PAAResult", "PAASettings", "RLS2", "SCHEDULES",
    "bias_integrand", "closed_loop_comparison", "closed_loop_matrix", "convexity", "estimated_closed_loop",
    "identify", "identify_mimo", "in_Ds", "in_Ds_mimo", "read_closed_loop_csv", "read_state_space_controller",
    "run_numpy", "spr_check", "spr_check_mimo", "validate",
]
