"""RS controllers and the loop algebra every layer shares.

A digital RS controller acts as S(q⁻¹) u(k) = R(q⁻¹) e(k) (polynomials in q⁻¹, q⁰ term first, fixed parts H_R, H_S
included). With the plant q⁻ᵈ B/A the closed-loop characteristic polynomial is

    P = A S + q⁻ᵈ B R,

computed here once for the whole project (:func:`closed_loop_polynomial`); the loop is stable when every root of P
lies inside the unit circle (:func:`greybox.polynomials.is_stable`, the one stability test). :func:`frequency_grid` is
the one frequency grid builder (ω in rad/sample), and :func:`load_controller` reads controller files: TOML
``[controller] R = [...], S = [...]`` or the JSON that ``greybox design`` writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .inputs import read_document
from .limits import MAX_COEFFICIENTS, check_cap
from .polynomials import as_poly, is_stable, poly_add, poly_mul, z_coefficients
from .validate import check_keys, is_real, real, real_list

if TYPE_CHECKING:  # pragma: no cover
    import control

__all__ = ["RSController", "CONTROLLER_KEYS", "RUNNING_KEYS", "delayed", "closed_loop_polynomial", "loop_is_stable",
           "frequency_grid", "load_controller", "read_controller"]


#: The keys of a TOML controller file's ``[controller]`` table (:func:`load_controller`; another key is refused).
CONTROLLER_KEYS = ("name", "R", "S", "Ts", "description")
#: The keys that say how a controller runs (S u = T r − R y with its own T, a saturation ±u_max, a one-sample
#: computation delay): :func:`load_controller` reads them only with ``running=True`` (the nonlinear output-error fit,
#: :mod:`greybox.fitting.nonlinear_fit`); every other tool runs S u = R (r − y) and refuses them.
RUNNING_KEYS = ("T", "u_max", "delay")


@dataclass(frozen=True)
class RSController:
    """S(q⁻¹) u = R(q⁻¹) e, polynomials in q⁻¹ with the q⁰ term first, sampled at Ts seconds; with T given,
    S u = T r − R y (a two-degree-of-freedom controller: the reference filtered by its own T).

    Parameters
    ----------
    name : str
        A label for reports (for example ``"K_act"``).
    R, S : array_like
        Controller polynomials, fixed parts included; s0 ≠ 0.
    Ts : float
        Sampling period in seconds.
    description : str
        How the controller was made.
    T : array_like, optional
        The reference's polynomial (None: T = R, S u = R (r − y)). Only the nonlinear output-error fit reads it.

    Raises
    ------
    InputError
        When R, S or T is empty or not finite, or s0 = 0.
    """

    name: str
    R: np.ndarray
    S: np.ndarray
    Ts: float
    description: str = ""
    T: np.ndarray | None = None

    def __post_init__(self) -> None:
        for key in ("R", "S") + (("T",) if self.T is not None else ()):
            v = np.asarray(getattr(self, key), dtype=float).ravel()
            if v.size == 0 or not np.all(np.isfinite(v)):
                raise InputError(f"controller {self.name}: {key} must be a non-empty list of finite numbers")
            object.__setattr__(self, key, v)
            check_cap(v.size, MAX_COEFFICIENTS, f"controller {self.name}: {key} coefficients")
        if not is_real(self.Ts) or self.Ts <= 0:
            raise InputError(f"controller {self.name}: Ts must be a positive number of seconds, got {self.Ts!r}")
        if self.S[0] == 0:
            raise InputError(f"controller {self.name}: S must start with a non-zero s0")

    @property
    def order(self) -> int:
        """max(nR, nS)."""
        return max(self.R.size, self.S.size) - 1

    def __repr__(self) -> str:
        poly = lambda p: "[" + ", ".join(f"{v:.4g}" for v in p[:6]) + (", …" if p.size > 6 else "") + "]"  # noqa: E731
        T = "" if self.T is None else f", T = {poly(self.T)}"
        return f"<RSController {self.name!r}: order {self.order}, R = {poly(self.R)}, S = {poly(self.S)}{T}, Ts {self.Ts:g} s>"

    def to_dict(self) -> dict:
        """JSON-ready fields: name, order, R, S, Ts, description (and T when it is given)."""
        out = {"name": self.name, "order": self.order, "R": self.R.tolist(), "S": self.S.tolist(), "Ts": self.Ts,
               "description": self.description}
        if self.T is not None:
            out["T"] = self.T.tolist()
        return out

    def to_toml(self) -> str:
        """The controller file :func:`load_controller` reads: ``[controller]`` with name, R, S, Ts (every coefficient
        with 17 significant digits, so the file reads back exactly) and the description as a comment."""
        import json

        fmt = lambda p: "[" + ", ".join(repr(float(v)) for v in p) + "]"  # noqa: E731
        comment = "".join(f"# {line}\n" for line in self.description.splitlines()) if self.description else ""
        return (f"{comment}[controller]\nname = {json.dumps(self.name)}\nR = {fmt(self.R)}\nS = {fmt(self.S)}\n"
                f"Ts = {float(self.Ts)!r}\n")

    def to_transfer_function(self) -> control.TransferFunction:
        """This controller R/S as a discrete python-control ``TransferFunction`` in powers of z, dt = Ts (also
        :func:`greybox.interop.controller_to_tf`).

        Raises
        ------
        ImportError
            When python-control is not installed.
        """
        try:
            import control
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("this conversion needs python-control: pip install control") from exc
        return control.TransferFunction(*z_coefficients(self.S, self.R), float(self.Ts))


def delayed(B: object, d: int) -> np.ndarray:
    """q⁻ᵈ B as one coefficient array (d leading zeros).

    Parameters
    ----------
    B : array_like
        A polynomial in q⁻¹, q⁰ term first.
    d : int
        Delay in samples, d ≥ 0.

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    InputError
        When B is not a valid polynomial or d is not a non-negative whole number.
    """
    if isinstance(d, bool) or int(d) != d or d < 0:
        raise InputError(f"delay d must be a non-negative whole number of samples, got {d!r}")
    return np.concatenate([np.zeros(int(d)), as_poly(B, name="B")])


def closed_loop_polynomial(A: object, B: object, d: int, R: object, S: object) -> np.ndarray:
    """P = A S + q⁻ᵈ B R, the closed-loop characteristic polynomial of the plant q⁻ᵈ B/A with the controller R/S.

    Parameters
    ----------
    A, B : array_like
        Plant polynomials in q⁻¹, q⁰ term first (B keeps its b0, zero for a strictly proper plant).
    d : int
        Plant delay in samples.
    R, S : array_like
        Controller polynomials, q⁰ term first.

    Returns
    -------
    numpy.ndarray
        P, q⁰ term first.

    Raises
    ------
    InputError
        When a polynomial is not valid or d is not a non-negative whole number.
    """
    return poly_add(poly_mul(A, S), poly_mul(delayed(B, d), R))


def loop_is_stable(A: object, B: object, d: int, R: object, S: object) -> bool:
    """True when every root of P = A S + q⁻ᵈ B R lies inside the unit circle.

    Parameters
    ----------
    A, B : array_like
        Plant polynomials, q⁰ term first.
    d : int
        Plant delay in samples.
    R, S : array_like
        Controller polynomials, q⁰ term first.

    Returns
    -------
    bool
    """
    P = closed_loop_polynomial(A, B, d, R, S)
    return bool(np.all(np.isfinite(P))) and is_stable(P)


def frequency_grid(n: int = 4096, *, lowest: float = 1e-4, spacing: str = "both", extra: object = ()) -> np.ndarray:
    """Frequencies ω in rad/sample on (0, π]: log-spaced from lowest·π to π, merged with a linear grid.

    Parameters
    ----------
    n : int
        Number of points before merging (half log-spaced, half linear for ``spacing="both"``).
    lowest : float
        The lowest frequency as a fraction of π (the Nyquist frequency).
    spacing : {"both", "log", "linear"}
        ``"log"`` leaves out the linear part, ``"linear"`` the logarithmic one.
    extra : array_like
        Further frequencies (rad/sample) to include, for example template band edges; values outside (0, π] are
        dropped.

    Returns
    -------
    numpy.ndarray
        Sorted, unique ω.

    Raises
    ------
    InputError
        When n < 2, lowest is not in (0, 1) or spacing is unknown.
    """
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise InputError(f"frequency grid: n must be a whole number of at least 2, got {n!r}")
    if not 0 < lowest < 1:
        raise InputError(f"frequency grid: lowest must be in (0, 1), got {lowest!r}")
    if spacing == "log":
        parts = [np.logspace(math.log10(lowest * math.pi), math.log10(math.pi), int(n))]
    elif spacing == "linear":
        parts = [np.linspace(lowest * math.pi, math.pi, int(n))]
    elif spacing == "both":
        half = int(n) // 2
        parts = [np.logspace(math.log10(lowest * math.pi), math.log10(math.pi), half),
                 np.linspace(lowest * math.pi, math.pi, int(n) - half)]
    else:
        raise InputError(f"frequency grid: spacing must be 'both', 'log' or 'linear', got {spacing!r}")
    more = np.asarray(extra, dtype=float).ravel()
    parts.append(more[(more > 0) & (more <= math.pi)])
    return np.unique(np.concatenate(parts))


def load_controller(path: str | Path, *, Ts: float | None = None, name: str | None = None,
                    running: bool = False) -> RSController:
    """Read an RS controller file: TOML ``[controller] R = [...], S = [...]`` (optional ``Ts``) or the JSON of
    ``greybox design`` (R, S and Ts).

    Parameters
    ----------
    path : str or Path
        The controller file; ``.json`` is read as JSON, anything else as TOML.
    Ts : float, optional
        The sampling period the caller runs at: a file that states another Ts is refused. Without it the file's Ts is
        used (1.0 s when it states none).
    name : str, optional
        The controller's name; the file's stem by default.
    running : bool
        Accept :data:`RUNNING_KEYS` (T is read into :attr:`RSController.T`; u_max and delay are the caller's to
        read): the nonlinear fit's controller as it runs. Without it a file that holds them is refused, naming the key.

    Returns
    -------
    RSController

    Raises
    ------
    InputError
        When the file cannot be read, R or S is missing or not a list of finite numbers, s0 = 0, the file's Ts
        differs from ``Ts``, or a TOML ``[controller]`` holds a key other than :data:`CONTROLLER_KEYS`.
    """
    path = Path(path)
    doc = read_document(path, what="controller file")
    if path.suffix.lower() != ".json":
        if not isinstance(doc, dict) or "controller" not in doc:
            raise InputError(f"{path}: missing [controller] table with R and S")
        doc = doc["controller"]
        if not isinstance(doc, dict):
            raise InputError(f"{path}: [controller] must be a table with R and S")
        extra = [key for key in RUNNING_KEYS if key in doc]
        if extra and not running:
            raise InputError(f"{path}: [controller] {extra[0]}: only the nonlinear output-error fit (greybox identify "
                             "NONLINEAR.toml DATA --algorithm oe) runs a controller with T, u_max or delay; this tool "
                             "runs S u = R (r − y)")
        check_keys(doc, CONTROLLER_KEYS + (RUNNING_KEYS if running else ()), f"{path}: [controller]")
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object with R and S")
    R, S = (np.array(_coefficients(doc, key, path)) for key in ("R", "S"))
    if S[0] == 0:
        raise InputError(f"{path}: S must start with a non-zero s0")
    file_Ts = real(doc["Ts"], f"{path}: Ts", positive=True) if "Ts" in doc else None
    if Ts is not None and file_Ts is not None and abs(file_Ts - Ts) > 1e-9 * Ts:
        raise InputError(f"{path}: Ts = {file_Ts:g} s, but the loop samples at {Ts:g} s (fs = {1 / Ts:g} Hz)")
    period = Ts if Ts is not None else (file_Ts if file_Ts is not None else 1.0)
    T = np.array(_coefficients(doc, "T", path)) if running and "T" in doc else None
    return RSController(path.stem if name is None else name, R, S, period, f"from {path}", T)


def read_controller(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """R and S (q⁰ term first, fixed parts included) of a controller file (see :func:`load_controller`).

    Parameters
    ----------
    path : str or Path
        The controller file.

    Returns
    -------
    R, S : numpy.ndarray

    Raises
    ------
    InputError
        As :func:`load_controller`.
    """
    controller = load_controller(path)
    return controller.R, controller.S


def _coefficients(doc: dict, key: str, path: Path) -> list[float]:
    if key not in doc:
        if "procedure" in doc or "controllers" in doc:  # a simulate / case-study / design-dvd result
            raise InputError(f"{path}: missing {key}: this is a results file, not a controller file (write those with "
                             "greybox design-dvd CONFIG --out-dir DIR, or greybox design --json)")
        raise InputError(f"{path}: missing {key}")
    values = doc[key]
    if isinstance(values, list):
        check_cap(len(values), MAX_COEFFICIENTS, f"{path}: {key} coefficients")
    try:
        return real_list(values, f"{path}: {key}")
    except InputError:
        raise InputError(f"{path}: {key} must be a non-empty list of finite numbers") from None

