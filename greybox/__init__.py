"""greybox: grey-box models, closed-loop identification and digital RS control design, on one symbolic core.

Three areas, one package:

- **the core** (this module's names; :mod:`greybox` itself imports nothing else of ours): symbolic grey-box state-space
  models in CasADi, Γ(θ) and its Jacobian Γ'θ by automatic differentiation, exact zero-order-hold or first-order
  sampling, the q⁻¹ polynomial algebra, the RS controller type and the loop polynomial P = A S + q⁻ᵈ B R
  (:mod:`.rs`), measured records (:class:`Record`, iddata-like), closed-loop simulation, python-control/scipy interop,
  model reports, input checks (:mod:`.validate`), readers and atomic writers;
- **identification**, :mod:`greybox.fitting`: the closed-loop output-error laws (GM-2, IGM-1, IGM-2, RLS-2, MIMO),
  offline output-error fitting and validation (``import greybox.fitting``);
- **control design**, :mod:`greybox.control_design`: RS pole placement with fixed parts, Youla sensitivity shaping,
  fixed-order refinement, balanced reduction, robustness and C code generation (``import greybox.control_design``);

and the DVD pick-up application on top of them, :mod:`greybox.dvd` (S-curve fitting, focus and radial loops, the case
study), with the console script :mod:`greybox.cli`. ``from greybox import *`` brings the core's names and the three
subpackages; ``import greybox`` alone loads the core only.
"""

import os as _os

from . import _startup  # noqa: F401  (first: a Ctrl-C during the imports below ends the console script at once)
from .errors import ComputationError, GreyboxError, InputError
from .interop import (
                      controller_from_system,
                      controller_to_tf,
                      is_continuous,
                      model_document,
                      model_from_system,
                      model_to_dlti,
                      model_to_statespace,
                      plant_from_system,
                      plant_table,
                      polynomials_to_dlti,
                      polynomials_to_tf,
                      sample_zoh,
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
from .record import Record
from .report import ModelReport, describe_model, plot_bode
from .results import Estimate, Result, figure_axes
from .rs import RSController, closed_loop_polynomial, delayed, frequency_grid, load_controller, read_controller
from .sampling import euler, expm, zoh
from .simulation import ClosedLoopResponse, simulate_closed_loop
from .statespace import DiscreteMatrices, ParametricStateSpace

# In a source checkout the methods live in the folders fitting/ and control_design/ beside greybox/ (the design card's
# layout); installed, setuptools' package-dir puts them at greybox/fitting and greybox/control_design. Let a checkout
# import like the installed package: search the checkout's root for greybox.<subpackage> too.
_here = _os.path.dirname(_os.path.abspath(__file__))
_root = _os.path.dirname(_here)
if not _os.path.isdir(_os.path.join(_here, "fitting")) and _os.path.isfile(_os.path.join(_root, "fitting", "__init__.py")):
    __path__.append(_root)  # noqa: F821 (a package's own __path__)

__version__ = "0.1.0"

__all__ = [
    "fitting", "control_design", "dvd",  # the subpackages (loaded by a star import, not by `import greybox`)
    "ClosedLoopResponse", "ComputationError", "DiscreteMatrices", "Estimate", "Result", "figure_axes", "GreyboxError",
    "InputError", "ModelReport", "Parameter", "ParameterSet", "ParametricStateSpace", "RSController", "Record",
    "__version__", "closed_loop_polynomial",
    "controller_from_system", "controller_to_tf", "delayed", "describe_model", "euler", "expm",
    "faddeev_leverrier", "freq_response", "frequency_grid", "is_continuous", "is_stable", "load_controller", "load_model",
    "model_document", "model_from_dict", "model_from_system", "model_to_dlti", "model_to_statespace", "model_to_toml",
    "plant_from_system", "plant_table", "plot_bode", "poly_add", "poly_eval", "poly_mul", "poly_roots", "poly_sub",
    "polynomials_to_dlti", "polynomials_to_tf", "read_controller", "sample_zoh", "simulate_closed_loop", "zoh",
]
