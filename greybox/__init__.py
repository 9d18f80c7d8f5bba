"""greybox: symbolic grey-box state-space models in CasADi.

Γ(θ) and its Jacobian Γ'θ come from automatic differentiation; continuous models are sampled exactly (zero-order hold)
or to first order. This package imports no other package of the project.
"""

from .errors import ComputationError, GreyboxError, InputError
from .parameters import Parameter, ParameterSet
from .statespace import DiscreteMatrices, ParametricStateSpace

__version__ = "0.1.0"

__all__ = [
    "ComputationError",
    "DiscreteMatrices",
    "GreyboxError",
    "InputError",
    "Parameter",
    "ParameterSet",
    "ParametricStateSpace",
    "__version__",
]
