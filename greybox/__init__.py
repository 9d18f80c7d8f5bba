"""greybox: symbolic grey-box state-space models in CasADi (the core layer; imports nothing else of ours).

Γ(θ) and its Jacobian Γ'θ come from automatic differentiation; continuous models are sampled exactly (zero-order hold)
or to first order. The core also holds the q⁻¹ polynomial algebra, the RS controller type and the loop polynomial
P = A S + q⁻ᵈ B R (:mod:`.rs`), closed-loop simulation, python-control/scipy interop, model reports, input checks
(:mod:`.validate`), readers and atomic writers. The subpackages :mod:`greybox.dvd` (the DVD pick-up application) and
:mod:`greybox.cli` (the console script) sit on top and are not imported here.
"""

from .errors import ComputationError, GreyboxError, InputError
from .interop import (
                      controller_from_system,
                      controller_to_tf,
                      model_document,
                      model_to_dlti,
                      model_to_statespace,
                      plant_from_system,
                      plant_table,
                      polynomials_to_dlti,
                      polynomials_to_tf,
)
from .modelfile import load_model, model_from_dict, model_to_toml
from .parameters import Parameter, ParameterSet
from .polynomials import (
                      faddeev_leverrier,
                      freq_response,
                      is_stable,
                      poly_add,
                      poly_eval,
                      poly_mul,
                      poly_roots,
                      poly_sub,
)
from .report import ModelReport, describe_model, plot_bode
from .rs import RSController, closed_loop_polynomial, delayed, frequency_grid, load_controller, read_controller
from .sampling import euler, expm, zoh
from .simulation import ClosedLoopResponse, simulate_closed_loop
from .statespace import DiscreteMatrices, ParametricStateSpace

__version__ = "0.1.0"

__all__ = [
    "ClosedLoopResponse", "ComputationError", "DiscreteMatrices", "GreyboxError", "InputError", "ModelReport",
    "Parameter", "ParameterSet", "ParametricStateSpace", "RSController", "__version__", "closed_loop_polynomial",
    "controller_from_system", "controller_to_tf", "delayed", "describe_model", "euler", "expm",
    "faddeev_leverrier", "freq_response", "frequency_grid", "is_stable", "load_controller", "load_model",
    "model_document", "model_from_dict", "model_to_dlti", "model_to_statespace", "model_to_toml",
    "plant_from_system", "plant_table", "plot_bode", "poly_add", "poly_eval", "poly_mul", "poly_roots", "poly_sub",
    "polynomials_to_dlti", "polynomials_to_tf", "read_controller", "simulate_closed_loop", "zoh",
]
