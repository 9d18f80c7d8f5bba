"""Closed-loop identification as one call: run the adaptation, validate the estimate, report.

:func:`identify` (SISO, RS controller) and :func:`identify_mimo` (several outputs, state-space controller) return an
:class:`IdentificationReport`, a value with ``to_dict()`` (the JSON of ``greybox identify``), ``text()`` and
``plot()``. The status is "converged" only when the estimated closed loop lies in D_s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from greybox.statespace import ParametricStateSpace

from .analysis import convexity, estimated_closed_loop, spr_check, validate
from .mimo import MultivariableIdentifier, in_Ds_mimo
from .paa import AdaptationLaw, ClosedLoopIdentifier, PAAResult, PAASettings, check_record, predictor_memory

__all__ = ["IdentificationReport", "identify", "identify_mimo", "identify_records", "record_row", "RECORD_FIELDS"]

RECORD_FIELDS = ("data", "status", "message", "algorithm", "samples", "final_eps_rms", "uncorrelation_max", "in_Ds",
                 "json")


@dataclass
class IdentificationReport:
    """The estimate, its validation and the verdict of one identification run.

    Attributes
    ----------
    model, data : str
        Where the model and the record came from.
    result : PAAResult
        θ̂, Γ(θ̂), ε° and the histories.
    law : dict
        The adaptation law's name and gains.
    parameter_names : tuple of str
        The free parameters, in the order of θ̂.
    gamma : dict
        ``{"a": [...], "b": [...]}``.
    validation : dict
        Uncorrelation test, closed-loop poles, D_s, closeness, SPR and convexity (SISO) or D_s (MIMO).
    status : str
        "converged" when the estimated loop is in D_s, "outside D_s" otherwise.
    outputs : int
        Number of model outputs.
    warnings : list of str
        Notes of the run.
    """

    model: str
    data: str
    result: PAAResult
    law: dict
    parameter_names: tuple[str, ...]
    gamma: dict
    validation: dict
    status: str
    outputs: int = 1
    warnings: list[str] = field(default_factory=list)

    @property
    def theta(self) -> dict[str, float]:
        """θ̂ by parameter name."""
        return dict(zip(self.parameter_names, map(float, self.result.theta)))

    def to_dict(self) -> dict:
        """The JSON of ``greybox identify``: model, data, algorithm, schedule, samples, passes, theta, gamma,
        final_eps_rms, validation and status."""
        return {"model": self.model, "data": self.data, "algorithm": self.result.algorithm,
                "schedule": self.law.get("schedule"), "samples": self.result.samples, "passes": self.result.passes,
                "theta": self.theta, "gamma": self.gamma, "final_eps_rms": self.result.final_eps_rms,
                "validation": self.validation, "status": self.status}

    def text(self) -> str:
        """A short summary: θ̂, Γ(θ̂), the validation verdict."""
        r = self.result
        outputs = f", {self.outputs} outputs" if self.outputs > 1 else ""
        lines = [f"{self.data}: {r.algorithm} on {r.samples} samples × {r.passes} pass(es){outputs}; final ε° rms "
                 f"{r.final_eps_rms:.4g}; status {self.status}"]
        lines += [f"  {name:<16} = {value: .8g}" for name, value in self.theta.items()]
        if self.outputs == 1:
            fmt = lambda v: ", ".join(f"{x:.6g}" for x in v)  # noqa: E731
            lines.append(f"  Γ(θ̂): a = [{fmt(self.gamma['a'])}], b = [{fmt(self.gamma['b'])}]")
            unc = self.validation["uncorrelation"]
            lines.append(f"  validation: max |RN(i)| = {max(abs(v) for v in unc['rn']):.4f} (threshold "
                         f"{unc['threshold']:.4f}: {'passed' if unc['passed'] else 'FAILED'})")
        return "\n".join(lines)

    def plot(self, axes=None):
        """θ̂(k) and ε°(k) over all passes (needs the histories, ``history=True``)."""
        import matplotlib

        if axes is None:
            matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt

            fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
        else:
            fig = axes[0].figure
        top, bottom = axes
        for j, name in enumerate(self.parameter_names):
            top.plot(self.result.theta_history[:, j], label=name)
        top.set_ylabel("θ̂(k)")
        top.legend(fontsize="small")
        top.grid(alpha=0.3)
        bottom.plot(np.ravel(self.result.eps_prior), lw=0.6)
        bottom.set_ylabel("ε°(k)")
        bottom.set_xlabel("sample k (all passes)")
        bottom.grid(alpha=0.3)
        top.set_title(f"{self.result.algorithm}: parameter and error evolution")
        fig.tight_layout()
        return fig


def identify(model: ParametricStateSpace, R: ArrayLike, S: ArrayLike, r: ArrayLike, y: ArrayLike, *,
             settings: PAASettings | AdaptationLaw | None = None, excitation: str = "reference",
             theta0: ArrayLike | None = None, passes: int = 1, history: bool = True, progress: Callable | None = None,
             model_source: str = "<model>", data_source: str = "<data>") -> IdentificationReport:
    """Closed-loop output-error identification of a SISO model with a known RS controller, then validation.

    Parameters
    ----------
    model : ParametricStateSpace
        Strictly proper SISO model; θ̂(0) is its parameter values unless ``theta0`` is given.
    R, S : array_like
        The controller, q⁰ term first.
    r, y : array_like
        The closed-loop record.
    settings : PAASettings or AdaptationLaw, optional
        The adaptation law (RLS-2 with variable forgetting by default).
    excitation : {"reference", "input"}
        Where r enters.
    theta0 : array_like, optional
        θ̂(0).
    passes : int
        Passes over the record.
    history : bool
        Keep θ̂(k) and ε°(k) (needed by :meth:`IdentificationReport.plot`).
    progress : callable, optional
        ``progress(done, total)`` while the record runs.
    model_source, data_source : str
        Names for the report.

    Returns
    -------
    IdentificationReport

    Raises
    ------
    InputError
        When the model, controller, settings or record are not valid.
    ComputationError
        When the adaptation diverges.
    """
    memory = predictor_memory(model.n_states, model.delay, R, S)
    check_record(np.asarray(r, dtype=float), model.d0, memory, passes)  # the run's own check, before anything compiles
    ident = ClosedLoopIdentifier(model, R, S, excitation=excitation, settings=settings)
    result = ident.run(r, y, theta0=theta0, passes=passes, history=history, progress=progress)
    check = validate(model, result.theta, R, S, r, y, excitation=excitation)
    n = model.n_states
    validation = {**check,
                  "spr": spr_check(S, estimated_closed_loop(model, result.theta, R, S), ident.law.lambda2_max),
                  "convexity": convexity(model, result.theta, R, S, r, y, excitation=excitation)}
    return IdentificationReport(model=model_source, data=data_source, result=result, law=ident.law.to_dict(),
                                parameter_names=model.parameters.free_names,
                                gamma={"a": result.gamma[:n].tolist(), "b": result.gamma[n:].tolist()},
                                validation=validation, status="converged" if check["in_Ds"] else "outside D_s")


def identify_mimo(model: ParametricStateSpace, controller: tuple, r: ArrayLike, y: ArrayLike, *,
                  settings: PAASettings | None = None, excitation: str = "reference", theta0: ArrayLike | None = None,
                  passes: int = 1, model_source: str = "<model>", data_source: str = "<data>") -> IdentificationReport:
    """The multivariable adaptation (2.30) with a state-space controller, then the D_s check.

    Parameters
    ----------
    model : ParametricStateSpace
        A strictly proper model with p outputs and m inputs.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c) of the controller e ↦ u.
    r, y : array_like
        Records, (m or p) × N and p × N.
    settings : PAASettings, optional
        RLS-2 gains and schedule.
    excitation : {"reference", "input"}
        Where r enters.
    theta0 : array_like, optional
        θ̂(0).
    passes : int
        Passes over the record.
    model_source, data_source : str
        Names for the report.

    Returns
    -------
    IdentificationReport

    Raises
    ------
    InputError
        When the model, controller or record are not valid.
    ComputationError
        When θ̂ diverges.
    """
    settings = PAASettings() if settings is None else settings
    check_record(np.atleast_2d(np.asarray(r, dtype=float)), model.d0, model.delay + model.n_states, passes)
    result = MultivariableIdentifier(model, controller, excitation=excitation, settings=settings).run(
        np.atleast_2d(r), np.atleast_2d(y), theta0=theta0, passes=passes)
    A, B = model.polynomials(result.theta)
    stable = in_Ds_mimo(model, result.theta, controller)
    return IdentificationReport(model=model_source, data=data_source, result=result, law=settings.law().to_dict(),
                                parameter_names=model.parameters.free_names,
                                gamma={"a": A[1:].tolist(), "b": B[:, :, 1:].tolist()}, validation={"in_Ds": stable},
                                status="converged" if stable else "outside D_s", outputs=model.n_outputs)


def _identify_record(model_text: str, model_source: str, R, S, record: str, content: bytes, settings,
                     excitation: str, theta0, passes: int) -> dict:
    """Worker: parse the model and the record from what the client sent, identify, return the report's JSON."""
    import tomllib

    from greybox.inputs import decode_text
    from greybox.modelfile import model_from_dict

    from .io import read_closed_loop_csv

    model = model_from_dict(tomllib.loads(model_text), source=model_source)
    data = read_closed_loop_csv(record, min_samples=10 * model.d0, text=decode_text(record, content, encoding="utf-8-sig"))
    report = identify(model, R, S, data.r, data.y, settings=settings, excitation=excitation, theta0=theta0,
                      passes=passes, history=False, model_source=model_source, data_source=record)
    return report.to_dict()


def identify_records(model_path, R, S, records: list, *, settings: PAASettings | None = None,
                     excitation: str = "reference", theta0=None, passes: int = 1, executor=None,
                     on_result=None, progress=None) -> list:
    """Identify one model from several closed-loop records, one task per record (see :mod:`greybox.parallel`).

    Parameters
    ----------
    model_path : str or Path
        The model file; its text is sent to the workers, which parse it and compile the step once each.
    R, S : array_like
        The controller, the same for every record.
    records : list of str or Path
        The CSV records; their bytes are sent to the workers (which need not see this machine's disk).
    settings : PAASettings, optional
        The adaptation law.
    excitation : {"reference", "input"}
        Where r enters.
    theta0 : array_like, optional
        θ̂(0).
    passes : int
        Passes over each record.
    executor : concurrent.futures.Executor, optional
        Where the tasks run (this process by default).
    on_result : callable, optional
        ``on_result(index, result)`` as each record finishes (write its JSON here).
    progress : callable, optional
        ``progress(done, total, index)``.

    Returns
    -------
    list
        Per record, the report's JSON (:meth:`IdentificationReport.to_dict`) or the exception it raised.

    Raises
    ------
    InputError
        When the model file or a record cannot be read.
    """

    from greybox.inputs import read_bytes, read_text
    from greybox.parallel import SerialExecutor, run_tasks

    text = read_text(model_path, what="TOML model file", encoding="utf-8-sig")
    settings = PAASettings() if settings is None else settings
    arguments = []
    for record in records:
        content = read_bytes(record, what="CSV file")
        arguments.append((text, str(model_path), np.asarray(R, float), np.asarray(S, float), str(record), content,
                          settings, excitation, theta0, passes))
    return run_tasks(executor or SerialExecutor(), _identify_record, arguments, on_result=on_result,
                     progress=progress)


def record_row(record: str, result) -> dict:
    """The summary row of one record's result (a report's JSON or an exception).

    Parameters
    ----------
    record : str
        The record's file.
    result : dict or BaseException
        From :func:`identify_records`.

    Returns
    -------
    dict
        The :data:`RECORD_FIELDS`, with the θ̂ entries after them.
    """
    from greybox.errors import InputError

    if isinstance(result, BaseException):
        status = "input error" if isinstance(result, InputError) else "failed"
        return {"data": record, "status": status, "message": str(result)}
    unc = result["validation"]["uncorrelation"]
    return {"data": record, "status": result["status"], "message": "", "algorithm": result["algorithm"],
            "samples": result["samples"], "final_eps_rms": result["final_eps_rms"],
            "uncorrelation_max": max(abs(v) for v in unc["rn"]), "in_Ds": result["validation"]["in_Ds"],
            **result["theta"]}
