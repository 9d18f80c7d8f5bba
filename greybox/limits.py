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
MAX_CSV_BYTES               1 GB         bytes of a CSV record, S-curve or data table (read bounded: at most cap + 1 bytes)
MAX_ARCHIVE_BYTES           100 MB       bytes of a state-space .npz/.mat (its arrays are also checked before loading)
MAX_TOML_BYTES              10 MB        bytes of a TOML or JSON document: model, spec, controller, configuration
MAX_DELAY_SAMPLES           3·10⁸        delay × samples × passes of a recursive identification (the delay line per step)
MAX_DESIGN_SIZE             2·10⁶        youla_order × grid_points of a design (the dense cone program's matrix)
MAX_PSD_SAMPLES             4·10⁷        rotation frequencies × duration_s × fs_hz of `simulate psd`
MAX_CELL                    100          characters of one numeric CSV cell
MAX_YOULA_ORDER             500          order of the Youla parameter Q: a dense cone program of that width
MAX_GRID_POINTS             20 000       design-grid frequencies (one cone each)
MAX_PLANTS                  20 000       plants of a robustness grid or Monte Carlo set
MAX_ITERATIONS              100          iterations of the robust design and of the K_RS3 margin loop
MAX_MULTIPLICITY            100          multiplicity of a pole, harmonics of an internal model
MAX_SIMULATION_SAMPLES      20 000 000   duration × fs of one focus-loop simulation (five signals kept per sample)
MAX_STATE_SPACE             1 000        states of a system given to balanced truncation (O(n³) Lyapunov solves)
MAX_JOBS                    256          parallel processes
MAX_OE_SAMPLES              1 000 000    samples × outputs of an output-error fit (its Jacobian is that × parameters)
MAX_STARTS                  100          starts of an output-error fit
MAX_SOLVER_ITERATIONS       10 000       IPOPT iterations per start of an output-error fit
MAX_GAMMA_JACOBIAN          2·10⁶        entries of Γ'θ: (states + outputs × inputs × states, + outputs × inputs with D)
                                         × parameters (its symbolic graph, about 1.8 kB an entry)
MAX_STEP_WORK               2·10⁵        (states³ × (states + outputs × inputs) + parameters) × parameters of a recursive
                                         identification: the size of its step, Γ'θ expanded to scalar code and compiled
MAX_IDENTIFY_WORK           10¹¹         step work × samples × passes of a recursive identification (the seed plant's
                                         step is 112 of it; 10⁸ of its passes × samples take 32 s)
MAX_OE_WORK                 4·10⁸        samples × outputs × parameters × starts × max_iter of an output-error fit
                                         (about 0.8 µs each: an IPOPT iteration simulates the record and its Jacobian)
MAX_OE_START_SAMPLES        1 000 000    samples × outputs × starts of an output-error fit (about 0.25 ms each: a start
                                         costs that before its first iteration)
MAX_ROBUST_SIZE             8·10⁶        (1 + check plants) × templates × youla_order × grid_points of a robust design
                                         (one iteration's cone program, about 430 bytes each)
MAX_ROBUST_WORK             3·10⁷        (robust_iterations + 1) × the robust size (about 17 µs each)
MAX_ROBUSTNESS_WORK         8·10¹⁰       plants × closed-loop order³ of a robustness analysis (each plant's poles)
MAX_ORDER                   60           nS of a fixed-order design (`[design] order`, `--order`, `--orders`)
MAX_ORDER_WORK              1.5·10⁶      Σ order³ over the orders × plants × templates of a fixed-order design or curve
                                         (the NLP's dense derivatives; order 40 on three plants, four templates: 215 s)
MAX_BOUND_ORDER             256          basis order M of the Youla parameter in the LTI bound (`design --bound-order`)
MAX_BOUND_WORK              2·10⁵        plants × M² of the LTI bound (each plant's cone programs at M/2 and M)
MAX_REFERENCE_POINTS        100 000      [scan] points of a wave-optics reference curve (`scurve-reference`)
MAX_WAVE_WORK               5·10¹⁰       points × (pupil nodes² × detector nodes + pupil nodes × detector nodes²) of a
                                         wave-optics curve (its two matrix products per point)
MAX_SUBSTEPS                1 000        rk4 steps per sample of a nonlinear model (each unrolled into its step function)
MAX_SCURVE_EXACT            200 000      points × starts of the fits on all the points of an S-curve fit with the exact
                                         Hessian (about 1.7 ms each; the Gauss–Newton fit takes a 17th of that)
==========================  ===========  =====================================================================
"""

from __future__ import annotations

from .errors import InputError
from .validate import shorten

__all__ = ["MAX_DELAY", "MAX_DIMENSION", "MAX_PARAMETERS", "MAX_COEFFICIENTS", "MAX_RECORD", "MAX_PASS_SAMPLES",
           "MAX_SCURVE_POINTS", "MAX_CSV_BYTES", "MAX_CELL", "MAX_YOULA_ORDER", "MAX_GRID_POINTS", "MAX_PLANTS",
           "MAX_ITERATIONS", "MAX_MULTIPLICITY", "MAX_SIMULATION_SAMPLES", "MAX_STATE_SPACE", "MAX_JOBS",
           "MAX_OE_SAMPLES", "MAX_STARTS", "MAX_SOLVER_ITERATIONS", "MAX_TOML_BYTES", "MAX_ARCHIVE_BYTES", "MAX_DELAY_SAMPLES",
           "MAX_DESIGN_SIZE", "MAX_PSD_SAMPLES", "MAX_GAMMA_JACOBIAN", "MAX_STEP_WORK", "MAX_IDENTIFY_WORK",
           "MAX_OE_WORK", "MAX_OE_START_SAMPLES", "MAX_SCURVE_EXACT",
           "MAX_ROBUST_SIZE", "MAX_ROBUST_WORK", "MAX_ROBUSTNESS_WORK", "MAX_ORDER", "MAX_ORDER_WORK", "check_order_work",
           "MAX_BOUND_ORDER", "MAX_BOUND_WORK", "MAX_REFERENCE_POINTS", "MAX_WAVE_WORK", "MAX_SUBSTEPS",
           "check_cap", "check_product", "check_identify_work",
           "check_design_work", "check_psd_work", "check_model_work", "step_work", "check_step_work",
           "check_oe_work", "check_robust_work"]

MAX_DELAY = 1_000
MAX_DIMENSION = 64
MAX_PARAMETERS = 256
MAX_COEFFICIENTS = 1_000
MAX_RECORD = 20_000_000
MAX_PASS_SAMPLES = 100_000_000
MAX_SCURVE_POINTS = 2_000_000
MAX_CSV_BYTES = 1_000_000_000
MAX_TOML_BYTES = 10_000_000
MAX_ARCHIVE_BYTES = 100_000_000
MAX_CELL = 100
MAX_YOULA_ORDER = 500
MAX_GRID_POINTS = 20_000
MAX_PLANTS = 20_000
MAX_ITERATIONS = 100
MAX_MULTIPLICITY = 100
MAX_SIMULATION_SAMPLES = 20_000_000
MAX_STATE_SPACE = 1_000
MAX_JOBS = 256
MAX_OE_SAMPLES = 1_000_000
MAX_STARTS = 100
MAX_SOLVER_ITERATIONS = 10_000
MAX_DELAY_SAMPLES = 300_000_000
MAX_DESIGN_SIZE = 2_000_000
MAX_PSD_SAMPLES = 40_000_000
MAX_GAMMA_JACOBIAN = 2_000_000
MAX_STEP_WORK = 200_000
MAX_IDENTIFY_WORK = 100_000_000_000
MAX_OE_WORK = 400_000_000
MAX_OE_START_SAMPLES = 1_000_000
MAX_SCURVE_EXACT = 200_000
MAX_ORDER = 60
MAX_ORDER_WORK = 1_500_000
MAX_BOUND_ORDER = 256
MAX_BOUND_WORK = 200_000
MAX_REFERENCE_POINTS = 100_000
MAX_WAVE_WORK = 50_000_000_000
MAX_SUBSTEPS = 1000
MAX_ROBUST_SIZE = 8_000_000
MAX_ROBUST_WORK = 30_000_000
MAX_ROBUSTNESS_WORK = 80_000_000_000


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


def check_product(factors: dict, cap: float, where: str, *, cost: str = "") -> None:
    """Refuse a product of sizes above its cap (each size may be within its own cap while the work they multiply to is
    not), naming every factor.

    Parameters
    ----------
    factors : dict
        {name: size}, in the order they are named ("delay": 1000, "samples": 10⁵, …).
    cap : float
        The cap on their product.
    where : str
        The file or command, the start of the message.
    cost : str
        What the product would cost, for the message.

    Raises
    ------
    InputError
        When the product of the sizes exceeds ``cap``.
    """
    product = 1
    for value in factors.values():
        product *= value
    if product > cap:
        names = " × ".join(factors)
        values = " × ".join(shorten(v) for v in factors.values())
        cap_text = f"{cap:,}".replace(",", " ")
        total = f"{product:,.0f}".replace(",", " ") if product < 1e15 else f"{product:.3g}"
        raise InputError(f"{where}: {names} = {values} = {total} exceeds the cap of {cap_text}"
                         + (f" ({cost})" if cost else "") + "; see greybox.limits")


def check_identify_work(where: str, delay: int, samples: int, passes: int = 1) -> None:
    """Refuse a recursive identification whose delay line × record length × passes exceeds
    :data:`MAX_DELAY_SAMPLES` (each compiled step shifts the delay registers)."""
    check_product({"delay": int(delay), "samples": int(samples), "passes": int(passes)}, MAX_DELAY_SAMPLES, where,
                  cost="delay registers shifted at every step")


def check_design_work(where: str, youla_order: int, grid_points: int) -> None:
    """Refuse a design whose youla_order × grid_points exceeds :data:`MAX_DESIGN_SIZE` (the dense cone program holds
    a grid × order matrix per constraint)."""
    check_product({"youla_order": int(youla_order), "grid_points": int(grid_points)}, MAX_DESIGN_SIZE, where,
                  cost="the dense cone program's size")


def check_order_work(where: str, orders, plants: int, templates: int) -> None:
    """Refuse a fixed-order design (one order) or order curve (several) whose Σ order³ × plants × templates exceeds
    :data:`MAX_ORDER_WORK` (each order's program has 2·order variables, dense derivatives and a row per plant,
    template and frequency; order 40 on three plants and four templates took 215 s, order 20 took 20 s).

    Parameters
    ----------
    where : str
        The file or option, the start of the message.
    orders : iterable of int
        The orders to design.
    plants : int
        The nominal plant and the check plants.
    templates : int
        The spec's templates, margins included.

    Raises
    ------
    InputError
        When the work exceeds the cap.
    """
    cubes = sum(int(n) ** 3 for n in orders)
    check_product({"Σ order³": cubes, "plants": int(plants), "templates": max(1, int(templates))}, MAX_ORDER_WORK,
                  where, cost="the fixed-order programs' dense derivatives")


def check_psd_work(where: str, frequencies: int, duration_s: float, fs_hz: float) -> None:
    """Refuse a PSD run whose rotation frequencies × duration_s × fs_hz exceeds :data:`MAX_PSD_SAMPLES` (one focus-loop
    simulation per frequency)."""
    check_product({"f_rot_hz entries": int(frequencies), "duration_s": duration_s, "fs_hz": fs_hz}, MAX_PSD_SAMPLES,
                  where, cost="samples simulated in all")


def check_model_work(where: str, states: int, inputs: int, outputs: int, parameters: int, *,
                     feedthrough: bool = True) -> None:
    """Refuse a model whose Γ'θ has more than :data:`MAX_GAMMA_JACOBIAN` entries: the states + outputs × inputs ×
    states coefficients of Γ(θ) (+ outputs × inputs with a ``feedthrough`` D) × parameters (its symbolic graph is
    built in full)."""
    n, pairs = int(states), int(outputs) * int(inputs)
    gamma, form = (n + pairs * (n + 1), "states + outputs × inputs × (states + 1)") if feedthrough else \
        (n + pairs * n, "states + outputs × inputs × states")
    check_product({f"Γ(θ) coefficients ({form})": gamma, "parameters": int(parameters)}, MAX_GAMMA_JACOBIAN, where,
                  cost=f"{n} states, {int(outputs)} outputs × {int(inputs)} inputs: the symbolic Γ'θ")


def step_work(states: int, inputs: int, outputs: int, parameters: int) -> int:
    """The size of a recursive identification's step, as :data:`MAX_STEP_WORK` counts it: (states³ × (states +
    outputs × inputs) + parameters) × parameters (Γ'θ by Faddeev–LeVerrier, dense, and the d0 × d0 gain update)."""
    n = int(states)
    return (n ** 3 * (n + int(outputs) * int(inputs)) + int(parameters)) * int(parameters)


def check_step_work(where: str, states: int, inputs: int, outputs: int, parameters: int, samples: int,
                    passes: int = 1) -> None:
    """Refuse a recursive identification whose step (:func:`step_work`) exceeds :data:`MAX_STEP_WORK` (expanded to
    scalar code and compiled before the first sample), or whose step × samples × passes exceeds
    :data:`MAX_IDENTIFY_WORK`."""
    factors = {"states": int(states), "outputs × inputs": int(outputs) * int(inputs), "free parameters": int(parameters)}
    work = step_work(states, inputs, outputs, parameters)
    if work > MAX_STEP_WORK:
        cap_text = f"{MAX_STEP_WORK:,}".replace(",", " ")
        raise InputError(f"{where}: step work (states³ × (states + outputs × inputs) + free parameters) × free parameters"
                         f" for " + ", ".join(f"{k} = {v}" for k, v in factors.items()) + f" = {work:,}".replace(",", " ")
                         + f" exceeds the cap of {cap_text} (Γ'θ expanded to scalar code and compiled); see "
                         "greybox.limits")
    check_product({"step work": work, "samples": int(samples), "passes": int(passes)}, MAX_IDENTIFY_WORK,
                  f"{where} ({', '.join(f'{k} {v}' for k, v in factors.items())})", cost="scalar operations to run")


def check_oe_work(where: str, samples: int, outputs: int, parameters: int, starts: int, max_iter: int) -> None:
    """Refuse an output-error fit whose samples × outputs × parameters × starts × max_iter exceeds
    :data:`MAX_OE_WORK` (each IPOPT iteration simulates the record and its Jacobian), or whose samples × outputs ×
    starts exceeds :data:`MAX_OE_START_SAMPLES` (the cost of a start before its first iteration)."""
    check_product({"samples": int(samples), "outputs": int(outputs), "parameters": int(parameters),
                   "starts": int(starts), "max_iter": int(max_iter)}, MAX_OE_WORK, where,
                  cost="Jacobian entries × IPOPT iterations, about 0.8 µs each")
    check_product({"samples": int(samples), "outputs": int(outputs), "starts": int(starts)}, MAX_OE_START_SAMPLES, where,
                  cost="about 0.25 ms each to set a start up")


def check_robust_work(where: str, *, checks: int | None, templates: int, youla_order: int, grid_points: int,
                      iterations: int, plants: int | None, order: int) -> None:
    """Refuse a robust design (``checks``: its check plants, None when the design is not robust) whose one cone program,
    (1 + checks) × templates × youla_order × grid_points, exceeds :data:`MAX_ROBUST_SIZE`, or whose (iterations + 1)
    programs exceed :data:`MAX_ROBUST_WORK`; and a robustness analysis of ``plants`` (None: none) whose plants ×
    order³ (``order``: a bound on the closed-loop order, its poles found by an O(order³) eigenvalue problem) exceeds
    :data:`MAX_ROBUSTNESS_WORK`."""
    if checks is not None:
        factors = {"(1 + [[plant.check]] plants)": 1 + int(checks), "templates": int(templates),
                   "youla_order": int(youla_order), "grid_points": int(grid_points)}
        check_product(factors, MAX_ROBUST_SIZE, f"{where} robust", cost="the cones of one iteration's program")
        check_product({"(robust_iterations + 1)": int(iterations) + 1, **factors}, MAX_ROBUST_WORK, f"{where} robust",
                      cost="cone programs of that size to solve")
    if plants is not None:
        check_product({"[robustness] plants": int(plants), "closed-loop order³": int(order) ** 3}, MAX_ROBUSTNESS_WORK,
                      where, cost=f"the poles of every plant's loop, closed-loop order up to {int(order)}")
