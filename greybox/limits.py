"""Caps on every size-like input, checked before anything is allocated or compiled.

Each cap bounds memory and time with a margin for the 2-core, few-GB machines the toolkit targets; an input above a cap
is an :class:`~greybox.errors.InputError` (exit 2) naming the key, the value, the cap and what it would cost. The
README's "Limits" table lists them.

==========================  ===========  =====================================================================
cap                         value        why
==========================  ===========  =====================================================================
MAX_DELAY                   1 000        samples of delay d: registers in every compiled step (about 2 s to compile at 1 000)
MAX_DIMENSION               64           states, inputs or outputs of a model: Γ(θ) is O(n⁴) symbolic work
MAX_PARAMETERS              256          parameters of a model
MAX_COEFFICIENTS            1 000        coefficients of a polynomial (A, B, R, S, H_R, H_S, P): compiled steps unroll them
MAX_RECORD                  20 000 000   rows of a closed-loop record (about 1.5 GB while the CSV is parsed)
MAX_PASS_SAMPLES            100 000 000  passes × record length of a recursive identification
MAX_SCURVE_POINTS           2 000 000    rows of an S-curve CSV
MAX_CSV_BYTES               2 GB         size of any CSV file
MAX_CELL                    100          characters of one numeric CSV cell
MAX_YOULA_ORDER             500          order of the Youla parameter Q: a dense cone program of that width
MAX_GRID_POINTS             20 000       design-grid frequencies (one cone each)
MAX_PLANTS                  20 000       plants of a robustness grid or Monte Carlo set
MAX_ITERATIONS              100          iterations of the robust design and of the K_RS3 margin loop
MAX_MULTIPLICITY            100          multiplicity of a pole, harmonics of an internal model
MAX_SIMULATION_SAMPLES      20 000 000   duration × fs of one focus-loop simulation (five signals kept per sample)
MAX_STATE_SPACE             2 000        states of a system given to balanced truncation (O(n³) Lyapunov solves)
MAX_JOBS                    256          parallel processes
MAX_OE_SAMPLES              1 000 000    samples × outputs of an output-error fit (its Jacobian is that × parameters)
MAX_STARTS                  100          starts of an output-error fit
MAX_SOLVER_ITERATIONS       10 000       IPOPT iterations per start of an output-error fit
==========================  ===========  =====================================================================
"""

from __future__ import annotations

from .errors import InputError
from .validate import shorten

__all__ = ["MAX_DELAY", "MAX_DIMENSION", "MAX_PARAMETERS", "MAX_COEFFICIENTS", "MAX_RECORD", "MAX_PASS_SAMPLES",
           "MAX_SCURVE_POINTS", "MAX_CSV_BYTES", "MAX_CELL", "MAX_YOULA_ORDER", "MAX_GRID_POINTS", "MAX_PLANTS",
           "MAX_ITERATIONS", "MAX_MULTIPLICITY", "MAX_SIMULATION_SAMPLES", "MAX_STATE_SPACE", "MAX_JOBS",
           "MAX_OE_SAMPLES", "MAX_STARTS", "MAX_SOLVER_ITERATIONS", "check_cap"]

MAX_DELAY = 1_000
MAX_DIMENSION = 64
MAX_PARAMETERS = 256
MAX_COEFFICIENTS = 1_000
MAX_RECORD = 20_000_000
MAX_PASS_SAMPLES = 100_000_000
MAX_SCURVE_POINTS = 2_000_000
MAX_CSV_BYTES = 2_000_000_000
MAX_CELL = 100
MAX_YOULA_ORDER = 500
MAX_GRID_POINTS = 20_000
MAX_PLANTS = 20_000
MAX_ITERATIONS = 100
MAX_MULTIPLICITY = 100
MAX_SIMULATION_SAMPLES = 20_000_000
MAX_STATE_SPACE = 2_000
MAX_JOBS = 256
MAX_OE_SAMPLES = 1_000_000
MAX_STARTS = 100
MAX_SOLVER_ITERATIONS = 10_000


def check_cap(value: float, cap: float, where: str, *, cost: str = "") -> None:
    """Refuse a size above its cap.

    Parameters
    ----------
    value : float
        The size asked for.
    cap : float
        Its cap (one of the module's constants).
    where : str
        The file and key (or option), the start of the message.
    cost : str
        What the size would cost, for the message ("about 9.5 GB", "a compiled step of 10⁹ registers").

    Raises
    ------
    InputError
        When ``value`` > ``cap``.
    """
    if value > cap:
        cap_text = f"{cap:,}".replace(",", " ")
        raise InputError(f"{where} = {shorten(value)} exceeds the cap of {cap_text}" + (f" ({cost})" if cost else "")
                         + "; see greybox.limits")
