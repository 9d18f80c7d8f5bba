"""One exception hierarchy for the whole toolkit.

The CLI maps :class:`InputError` to exit code 2 (bad input) and :class:`ComputationError` to exit code 1 (the computation
failed). Messages name the file, key, column or value that is wrong and what was expected.
"""

__all__ = ["GreyboxError", "InputError", "ComputationError"]


class GreyboxError(Exception):
    """Base class of every error that greybox, fitting and control_design raise on purpose."""


class InputError(GreyboxError, ValueError):
    """The input is malformed: a file, a key, a shape, a value or an expression."""


class ComputationError(GreyboxError, RuntimeError):
    """The input was valid but the computation failed: non-finite results, divergence, solver failure, infeasibility."""
