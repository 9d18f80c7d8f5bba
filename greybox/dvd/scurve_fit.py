"""Fitting S-curves to measured data: CasADi nlpsol with IPOPT, exact derivatives, bounds, scaled parameters.

Problem: minimise ½ Σ_i (e_F(Δz_i; θ) − e_i)² over the free pick-up parameters θ within their bounds. The optimiser
works on x = θ / scale, each scale taken from the start value or from the data (the offset from the signal's span, Δz0
from the peak spacing), so every variable is O(1). The residual and its gradient are natively compiled and mapped over
the data (:mod:`greybox.compiled`). IPOPT gets the gradient Jᵀr from CasADi AD and, by default, the Gauss–Newton
Hessian JᵀJ with a light Marquardt damping; when that stalls it finishes with the exact Hessian of the Lagrangian
(``hessian="exact"`` uses it throughout).

Start values are found from the data: the peaks and the baseline of the tails fix gain, offset and Δz0 (the midpoint
of the peaks); the peak spacing fixes the astigmatic distance through the nominal model's own peak spacing; a multi-start over
the detector size (and beam quality) covers the shape of the lobes. The starts run on a subsample of at most 120
points and the best one is refined on all the data.

Report: parameters with standard errors from σ²(JᵀJ)⁻¹ at the optimum (σ² = SSR/(N − d0)), their correlation matrix,
rms residual, R², IPOPT's status and iteration count, the features of the fitted curve and their sensitivities.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from greybox.errors import ComputationError, InputError
from greybox.interrupt import deferred_interrupt, stop_callback
from greybox.parameters import ParameterSet

from .optics import SCurveModel, default_parameters
from .scurve_features import (
    SCurveFeatures,
    feature_sensitivities,
    relative_sensitivities,
    scurve_features,
)
from .scurve_io import SCurveData, noise_level

__all__ = ["SCurveFit", "fit_scurve", "start_values", "variable_scales"]

HESSIANS = ("exact", "gauss-newton")
SUBSAMPLE = 120
COARSE_MAX_ITER = 60
MARQUARDT = 1e-4


@dataclass
class SCurveFit:
    """Result of :func:`fit_scurve`; positions in metres internally, :meth:`to_dict` converts to the data's unit.

    Attributes
    ----------
    kind : str
        The S-curve model.
    parameters : ParameterSet
        The fitted values (fixed ones unchanged).
    std_errors : dict
        σ²(JᵀJ)⁻¹ standard errors of the free parameters.
    correlation : numpy.ndarray
        Their correlation matrix.
    rms_residual, r2 : float
        Residual rms and R².
    status : str
        IPOPT's return status.
    success : bool
        IPOPT converged.
    iterations : int
        IPOPT iterations.
    time_s : float
        Wall time of the fit.
    features : SCurveFeatures
        Of the fitted curve.
    sensitivities, relative_sensitivities : dict
        AD sensitivities of every feature to every parameter.
    data : SCurveData
        The data fitted.
    fitted : numpy.ndarray
        The model at the data's Δz.
    noise_estimate : float
        The data's noise level from second differences.
    hessian : str
        "gauss-newton" or "exact".
    starts : list of dict
        Every multi-start candidate and its outcome.
    warnings : list of str
        Everything worth a look.
    """

    kind: str
    parameters: ParameterSet
    std_errors: dict[str, float]
    correlation: np.ndarray
    rms_residual: float
    r2: float
    status: str
    success: bool
    iterations: int
    time_s: float
    features: SCurveFeatures
    sensitivities: dict
    relative_sensitivities: dict
    data: SCurveData
    fitted: np.ndarray
    noise_estimate: float
    hessian: str = "gauss-newton"
    starts: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def free_names(self) -> tuple[str, ...]:
        """The fitted parameters.

        """
        return self.parameters.free_names

    def to_dict(self) -> dict:
        """The JSON of ``greybox fit-scurve``, positions in the data's unit.

        """
        scale = self.data.scale
        feats = self.features.to_dict(scale)
        lin = feats["linear_range"]
        return {
            "model": self.kind,
            "source": self.data.source,
            "dz_unit": self.data.unit,
            "parameters": self.parameters.as_dict(),
            "free": list(self.free_names),
            "units": {p.name: p.unit for p in self.parameters},
            "std_errors": self.std_errors,
            "correlation": {"names": list(self.free_names), "matrix": np.round(self.correlation, 12).tolist()},
            "rms_residual": self.rms_residual,
            "noise_estimate": self.noise_estimate,
            "r2": self.r2,
            "points": int(self.data.dz.size),
            "features": {
                **feats,
                "linear_range_width": None if lin is None else lin[1] - lin[0],
                "lock_on_width": feats["lock_on_range"][1] - feats["lock_on_range"][0],
            },
            "sensitivities": {
                "units": "d(feature in SI: m, V, V/m)/d(parameter in its unit)",
                "absolute": self.sensitivities,
                "relative": self.relative_sensitivities,
            },
            "solver": {
                "name": "ipopt",
                "status": self.status,
                "success": self.success,
                "iterations": self.iterations,
                "hessian": self.hessian,
                "time_s": self.time_s,
                "starts": self.starts,
            },
            "warnings": list(self.warnings),
        }

    def text(self) -> str:
        """The report printed by ``greybox fit-scurve``.

        """
        unit = self.data.unit
        f = self.features.to_dict(self.data.scale)
        lines = [f"{self.data.source}: {self.kind} S-curve fit, {self.data.dz.size} points, IPOPT {self.status} "
                 f"({self.iterations} iterations, {self.time_s:.3f} s, {len(self.starts)} starts)"]
        lines.append(f"  rms residual {self.rms_residual:.4g} (noise estimate {self.noise_estimate:.4g}), R² = {self.r2:.6f}")
        lines.append("  parameter                 value         std error   unit")
        for p in self.parameters:
            se = self.std_errors.get(p.name)
            tag = f"{se:12.4g}" if se is not None else "       fixed"
            lines.append(f"  {p.name:<20} {p.value:14.6g} {tag}   {p.unit}")
        lines.append("  features:")
        fmt = lambda v: "n/a" if v is None else f"{v:.5g}"  # noqa: E731
        lines.append(f"    zero crossing {fmt(f['zero_crossing'])} {unit}, slope at zero {fmt(f['slope_at_zero'])} V/{unit}")
        lines.append(f"    maximum {f['e_max']:.5g} V at {f['dz_max']:.5g} {unit}; "
                     f"minimum {f['e_min']:.5g} V at {f['dz_min']:.5g} {unit}")
        lo, hi = f["lock_on_range"]
        lines.append(f"    lock-on range [{lo:.5g}, {hi:.5g}] {unit} (width {hi - lo:.5g})")
        if f["linear_range"] is not None:
            a, b = f["linear_range"]
            lines.append(f"    linear range (10%) [{a:.5g}, {b:.5g}] {unit} (width {b - a:.5g})")
        lines.append("  relative sensitivities (p/F_ref)·∂F/∂p of the features (positions: F_ref = lock-on width):")
        names = [n for n in self.parameters.names if any((r.get(n) or 0) != 0 for r in self.relative_sensitivities.values())]
        lines.append("    " + " " * 15 + "".join(f"{n[:13]:>14}" for n in names))
        for feature, row in self.relative_sensitivities.items():
            cells = "".join(f"{'—':>14}" if row[n] is None else f"{(row[n] if abs(row[n]) > 1e-9 else 0.0):14.4g}"
                            for n in names)
            lines.append(f"    {feature:<15}{cells}")
        return "\n".join(lines)

    def plot(self, axes=None):
        """Data and fit, the linear-gain line and the lock-on range (top); residuals (bottom). Returns the figure."""
        import matplotlib

        if axes is None:
            matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt

            fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6), gridspec_kw={"height_ratios": [3, 1]})
        else:
            fig = axes[0].figure
        unit, scale = self.data.unit, self.data.scale
        x = self.data.dz / scale
        dense = np.linspace(self.data.dz[0], self.data.dz[-1], 1500)
        model = SCurveModel(self.kind, self.parameters)
        top, bottom = axes
        top.plot(x, self.data.e, ".", ms=3, color="0.45", label="data")
        top.plot(dense / scale, model.evaluate(dense), color="C0", lw=1.6, label=f"{self.kind} fit")
        f = self.features
        lo, hi = (v / scale for v in f.lock_on_range)
        top.axvspan(lo, hi, color="C2", alpha=0.10, label="lock-on range")
        if f.zero_crossing is not None:
            z0, slope = f.zero_crossing, f.slope_at_zero
            span = np.array([f.dz_min, f.dz_max])
            top.plot(span / scale, slope * (span - z0), "--", color="C3", lw=1, label="linear gain")
            if f.linear_range is not None:
                for v in f.linear_range:
                    top.axvline(v / scale, color="C3", lw=0.6, ls=":")
        top.plot([f.dz_max / scale, f.dz_min / scale], [f.e_max, f.e_min], "v", color="C1", ms=6, label="peaks")
        top.set_ylabel("e_F (V)")
        top.set_title(f"{self.data.source}: rms residual {self.rms_residual:.3g}, R² {self.r2:.5f}")
        top.legend(fontsize="small")
        top.grid(alpha=0.3)
        bottom.plot(x, self.data.e - self.fitted, ".", ms=3, color="C0")
        bottom.axhline(0, color="black", lw=0.8)
        bottom.set_xlabel(f"Δz ({unit})")
        bottom.set_ylabel("residual (V)")
        bottom.grid(alpha=0.3)
        fig.tight_layout()
        return fig


@lru_cache(maxsize=64)
def _nominal_peaks(kind: str, values: tuple[tuple[str, float], ...]) -> tuple[float, float, float, float]:
    """(dz_max, e_max, dz_min, e_min) of the model with gain 1, offset 0, Δz0 0: a grid with parabolic refinement."""
    params = default_parameters(kind).with_values(dict(values) | {"gain": 1.0, "offset": 0.0, "dz0_um": 0.0})
    grid = np.linspace(-80e-6, 80e-6, 1601) * params["astigmatism_mm"].value
    e = SCurveModel(kind, params).evaluate(grid)
    out = []
    for k in (int(np.argmax(e)), int(np.argmin(e))):
        k = min(max(k, 1), grid.size - 2)
        y0, y1, y2 = e[k - 1], e[k], e[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
        out += [grid[k] + shift * (grid[1] - grid[0]), y1 - 0.25 * (y0 - y2) * shift]
    return tuple(out)


def _moving_average(e: np.ndarray, k: int) -> np.ndarray:
    """np.convolve(e, ones(2k + 1)/(2k + 1), "same") by a cumulative sum: linear in the number of rows."""
    c = np.concatenate([[0.0], np.cumsum(e)])
    i = np.arange(e.size)
    return (c[np.minimum(i + k + 1, e.size)] - c[np.maximum(i - k, 0)]) / (2 * k + 1)


def start_values(data: SCurveData, kind: str, parameters: ParameterSet, count: int = 7) -> list[dict[str, float]]:
    """Start values from the curve's features, one dict per multi-start candidate (best guess first)."""
    e, dz = data.e, data.dz
    k = max(1, dz.size // 100)
    smooth = _moving_average(e, k) if dz.size > 10 * k else e
    inner = slice(k, dz.size - k) if dz.size > 4 * k else slice(None)
    i_max = np.argmax(smooth[inner]) + (inner.start or 0)
    i_min = np.argmin(smooth[inner]) + (inner.start or 0)
    tail = max(2, dz.size // 10)
    baseline = float(np.median(np.concatenate([e[:tail], e[-tail:]])))
    spacing = abs(dz[i_max] - dz[i_min])
    height = float(smooth[i_max] - smooth[i_min])
    centre = 0.5 * (dz[i_max] + dz[i_min])
    sign = 1.0 if dz[i_max] > dz[i_min] else -1.0
    current = parameters.as_dict()
    h_values = [current["detector_half_um"] * f for f in (1.0, 0.6, 1.7, 0.35, 2.8, 0.8, 1.3)]
    m2_values = [current["beam_quality"] * f for f in (1.0, 1.6, 1.0, 2.2, 1.0, 1.3, 0.8)]
    starts = []
    for h, m2 in list(zip(h_values, m2_values))[:count]:
        h = float(np.clip(h, parameters["detector_half_um"].min, parameters["detector_half_um"].max))
        m2 = float(np.clip(m2, parameters["beam_quality"].min, parameters["beam_quality"].max))
        optics = {n: v for n, v in current.items() if n not in ("gain", "offset", "dz0_um")}
        optics.update(detector_half_um=h, beam_quality=m2)
        dz_max, e_max, dz_min, e_min = _nominal_peaks(kind, tuple(sorted(optics.items())))
        nominal_spacing = abs(dz_max - dz_min)
        nominal_height = e_max - e_min
        start = dict(current)
        start["detector_half_um"] = h
        start["beam_quality"] = m2
        start["astigmatism_mm"] = current["astigmatism_mm"] * spacing / nominal_spacing
        start["gain"] = sign * height / nominal_height
        start["offset"] = baseline
        start["dz0_um"] = (centre - 0.5 * (dz_max + dz_min) * spacing / nominal_spacing) / 1e-6
        starts.append(start)
    return starts


def variable_scales(free_names, start: dict, data: SCurveData) -> np.ndarray:
    """Scales that make every optimisation variable O(1): |start value|, except the offset (the signal's span) and Δz0
    (the data's peak spacing, in µm), which may start at 0."""
    out = []
    for name in free_names:
        if name == "offset":
            out.append(max(float(np.ptp(data.e)), 1e-12))
        elif name == "dz0_um":
            out.append(max(abs(data.dz[np.argmax(data.e)] - data.dz[np.argmin(data.e)]) / 1e-6, 1e-3))
        else:
            out.append(max(abs(start[name]), 1e-12))
    return np.array(out)


class _Residuals:
    """r = e_F(Δz; θ(x)) − e and J = ∂r/∂x at the last x asked for, shared by the gradient and the Hessian callbacks
    (IPOPT asks for both at the same point, and J is the expensive part)."""

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, scale: np.ndarray):
        self.free = [int(i) for i in model.parameters.free_index]
        self.scale, self.e, self.N = scale, e, dz.size
        self.weight = 1.0 / max(dz.size * float(np.var(e)), 1e-300)
        self._gradient = model.fast_gradient.map(dz.size, "serial")
        self._dz = dz[None, :]
        self._key: bytes | None = None
        self._value: tuple[np.ndarray, np.ndarray] | None = None

    def at(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes() + p.tobytes()
        if key != self._key:
            full = p.copy()
            full[self.free] = x * self.scale
            value, grad = self._gradient(self._dz, np.repeat(full[:, None], self.N, axis=1))
            r = np.array(value).ravel() - self.e
            J = np.array(grad)[self.free, :].T * self.scale[None, :]
            self._key, self._value = key, (r, J)
        return self._value


class _GradF(ca.Callback):
    def __init__(self, residuals: _Residuals, n_free: int, n_all: int):
        ca.Callback.__init__(self)
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        self.construct("nlp_grad_f", {"enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 2

    def get_name_in(self, i):
        return ("x", "p")[i]

    def get_name_out(self, i):
        return ("f", "grad")[i]

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(self.n_free, 1)

    def eval(self, args):
        r, J = self.residuals.at(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        w = self.residuals.weight
        return [0.5 * w * float(r @ r), w * (J.T @ r)]


class _HessGN(ca.Callback):
    """Gauss–Newton Hessian of the Lagrangian, lam_f · w (JᵀJ + μ diag(JᵀJ)), upper triangle."""

    def __init__(self, residuals: _Residuals, n_free: int, n_all: int):
        ca.Callback.__init__(self)
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        self.construct("nlp_hess_l", {"enable_fd": False})

    def get_n_in(self):
        return 4

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ("x", "p", "lam_f", "lam_g")[i]

    def get_name_out(self, i):
        return "triu_hess_gamma_x_x"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all, 1, 0)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.upper(self.n_free)

    def eval(self, args):
        _, J = self.residuals.at(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        H = J.T @ J
        H += MARQUARDT * np.diag(np.diag(H))
        H *= float(args[2]) * self.residuals.weight
        return [ca.triu(ca.DM(H))]


class _Problem:
    """The NLP for one data set and free set, built once and solved from several starts.

    e_F and its gradient ∂e_F/∂p at one point are natively compiled (:mod:`greybox.compiled`, with the VM as the
    fallback) and mapped over the data. IPOPT gets the objective ½w Σ r_i², its gradient w Jᵀr and the Hessian of the
    Lagrangian directly — Gauss–Newton w JᵀJ (with Marquardt's diagonal damping; J is computed once per iterate and
    shared), or the exact w (JᵀJ + Σ r_i ∇²r_i) — so no AD runs through the map at solve time.
    """

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, scale: np.ndarray, hessian: str,
                 max_iter: int = 100):
        params = model.parameters
        free = [int(i) for i in params.free_index]
        n_free, n_all, N = len(free), len(params), dz.size
        self.hessian = hessian
        X, P = ca.MX.sym("x", n_free), ca.MX.sym("p", n_all)
        entries = [P[i] for i in range(n_all)]
        for k, i in enumerate(free):
            entries[i] = X[k] * float(scale[k])
        full = ca.repmat(ca.vertcat(*entries), 1, N)
        DZ, Y = ca.DM(dz).T, ca.DM(e).T
        self.residuals = _Residuals(model, dz, e, scale)
        weight = self.residuals.weight
        R = (model.fast_function.map(N, "serial")(DZ, full)[0] - Y).T  # N×1
        f = 0.5 * weight * ca.sumsqr(R)
        self._callbacks = [_GradF(self.residuals, n_free, n_all)]
        if hessian == "gauss-newton":
            self._callbacks.append(_HessGN(self.residuals, n_free, n_all))
        else:
            value, gradient = model.fast_gradient.map(N, "serial")(DZ, full)
            J = ca.mtimes(gradient[free, :].T, ca.diag(ca.DM(scale)))
            xs, ps, d, y = ca.SX.sym("x", n_free), ca.SX.sym("p", n_all), ca.SX.sym("dz"), ca.SX.sym("y")
            sx_entries = [ps[i] for i in range(n_all)]
            for k, i in enumerate(free):
                sx_entries[i] = xs[k] * float(scale[k])
            r = model.function(d, ca.vertcat(*sx_entries))[0] - y
            point_h = ca.Function("h", [xs, ps, d, y], [r * ca.hessian(r, xs)[0]]).map(N, "serial")
            lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
            H = ca.mtimes(J.T, J) + _sum_blocks(point_h(ca.repmat(X, 1, N), ca.repmat(P, 1, N), DZ, Y), n_free, N)
            self._callbacks.append(ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.triu(lam_f * weight * H)],
                                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]))
        opts = {
            "ipopt.print_level": 0,
            "print_time": 0,
            "ipopt.sb": "yes",
            "calc_lam_p": False,  # not needed; saves the parameter-gradient evaluations
            # the bounds are physical and far from the optimum: start the barrier small and close to x0
            "ipopt.tol": 1e-8,
            # stop at an acceptable point when the cost has stopped moving: along a nearly flat valley of
            # collinear parameters (beam quality against detector size) the iterates otherwise wander for long
            "ipopt.acceptable_tol": 1e-5,
            "ipopt.acceptable_iter": 5,
            "ipopt.acceptable_obj_change_tol": 1e-9,
            "ipopt.mu_init": 1e-5,
            "ipopt.bound_push": 1e-8,
            "ipopt.bound_frac": 1e-8,
            "ipopt.max_iter": max_iter,
            "grad_f": self._callbacks[0],
            "hess_lag": self._callbacks[1],
        }
        self.interrupt = deferred_interrupt()
        self._stop = stop_callback(n_free, 0, n_all, self.interrupt)
        opts["iteration_callback"] = self._stop
        self.solver = ca.nlpsol("scurve_fit", "ipopt", {"x": X, "p": P, "f": f}, opts)

    def residual(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r (N) and J = ∂r/∂x (N × d0) at x."""
        r, J = self.residuals.at(np.asarray(x, dtype=float).ravel(), np.asarray(p, dtype=float).ravel())
        return r.copy(), J.copy()

    def solve(self, x0, lbx, ubx, full):
        t0 = time.perf_counter()
        self.interrupt.requested = False
        with self.interrupt:  # Ctrl-C stops IPOPT at its next iteration and raises KeyboardInterrupt here
            sol = self.solver(x0=x0, lbx=lbx, ubx=ubx, p=full)
        stats = self.solver.stats()
        return np.array(sol["x"]).ravel(), float(sol["f"]), stats, time.perf_counter() - t0


def _converged(stats: dict) -> bool:
    return bool(stats.get("success")) or stats.get("return_status") in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _sum_blocks(blocks: ca.MX, n: int, N: int) -> ca.MX:
    """Σ_i of N horizontally stacked n×n blocks."""
    return ca.mtimes(blocks, ca.repmat(ca.DM.eye(n), N, 1))


def fit_scurve(
    data: SCurveData,
    *,
    model: str = "gaussian",
    free: list[str] | None = None,
    fix: dict[str, float] | None = None,
    starts: int = 4,
    hessian: str = "gauss-newton",
    parameters: ParameterSet | None = None,
) -> SCurveFit:
    """Fit the pick-up model to a measured S-curve.

    Parameters
    ----------
    data : SCurveData
        From :func:`greybox.dvd.scurve_io.read_scurve_csv`.
    model : {"gaussian", "analytical"}
    free : list of str, optional
        The parameters to fit (replaces the default free set of the model).
    fix : dict, optional
        Parameters to fix, with their values (applied after ``free``).
    starts : int
        Number of multi-start candidates (1–7).
    hessian : {"exact", "gauss-newton"}
    parameters : ParameterSet, optional
        Nominal values, bounds and free set; :func:`greybox.dvd.optics.default_parameters` when None.

    Returns
    -------
    SCurveFit

    Raises
    ------
    InputError
        When the Hessian or starts option, a free or fixed name is not valid, every parameter is fixed, or the data
        has too few points.
    ComputationError
        When IPOPT fails from every start or returns non-finite parameters.
    """
    if hessian not in HESSIANS:
        raise InputError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    if not isinstance(starts, int) or not 1 <= starts <= 7:
        raise InputError(f"starts must be a whole number from 1 to 7, got {starts!r}")
    params = default_parameters(model) if parameters is None else parameters
    if free is not None:
        for name in free:
            params[name]  # raises InputError naming an unknown parameter
        params = params.with_fixed({n: n not in free for n in params.names})
    if fix:
        params = params.with_values(fix).with_fixed({n: True for n in fix})
    if params.d0 == 0:
        raise InputError("no free parameters to fit: every parameter is fixed")
    d0 = params.d0
    if data.dz.size <= d0:
        raise InputError(f"{data.source}: {data.dz.size} points for {d0} free parameters")
    warnings = list(data.warnings)
    t_start = time.perf_counter()

    candidates = start_values(data, model, params, starts)
    free_names = params.free_names
    scale = variable_scales(free_names, candidates[0], data)
    lb, ub = params.bounds()
    lbx, ubx = lb / scale, ub / scale
    sub = np.unique(np.linspace(0, data.dz.size - 1, min(SUBSAMPLE, data.dz.size)).round().astype(int))
    base_model = SCurveModel(model, params)
    coarse = (_Problem(base_model, data.dz[sub], data.e[sub], scale, hessian, max_iter=COARSE_MAX_ITER)
              if sub.size < data.dz.size else None)
    fine = _Problem(base_model, data.dz, data.e, scale, hessian)
    full = params.values()

    records = []
    best = None
    for start in candidates:
        x0 = np.clip(np.array([start[n] for n in free_names]) / scale, lbx, ubx)
        x, cost, stats, _ = (coarse or fine).solve(x0, lbx, ubx, full)
        records.append({"start": {n: float(start[n]) for n in free_names}, "cost": cost,
                        "status": stats["return_status"], "iterations": int(stats["iter_count"])})
        if np.isfinite(cost) and np.all(np.isfinite(x)) and (best is None or cost < best[1]):
            best = (x, cost, stats)
    if best is None:
        raise ComputationError(f"{data.source}: IPOPT failed from every start ({records[-1]['status']})")
    x, cost, stats = fine.solve(best[0], lbx, ubx, full)[:3] if coarse is not None else best
    iterations = int(stats["iter_count"])
    hessian_used = hessian
    if not _converged(stats) and hessian == "gauss-newton":
        # Gauss–Newton converges slowly along a valley of nearly collinear parameters: finish with the exact Hessian
        x2, cost2, stats2, _ = _Problem(base_model, data.dz, data.e, scale, "exact").solve(x, lbx, ubx, full)
        if np.all(np.isfinite(x2)) and cost2 <= cost:
            x, cost, stats = x2, cost2, stats2
            iterations += int(stats2["iter_count"])
            hessian_used = "gauss-newton, then exact"
    status = stats["return_status"]
    success = _converged(stats)
    if not np.all(np.isfinite(x)):
        raise ComputationError(f"{data.source}: IPOPT returned non-finite parameters ({status})")
    if not success:
        warnings.append(f"IPOPT did not converge: {status}")

    theta = x * scale
    fitted_params = params.with_theta(np.clip(theta, lb, ub))
    residual, jac_x = fine.residual(x, full)
    J = jac_x / scale[None, :]  # ∂r/∂θ in parameter units
    N = data.dz.size
    ssr = float(residual @ residual)
    sigma2 = ssr / max(N - d0, 1)
    JTJ = J.T @ J
    try:
        cov = sigma2 * np.linalg.inv(JTJ)
        if not np.all(np.isfinite(cov)) or np.linalg.cond(JTJ) > 1e14:
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        cov = sigma2 * np.linalg.pinv(JTJ)
        warnings.append("JᵀJ is singular at the optimum: the free parameters are not all identifiable from this curve "
                        "(standard errors use the pseudo-inverse)")
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    for i in range(d0):
        for j in range(i + 1, d0):
            if abs(corr[i, j]) > 0.99:
                warnings.append(f"{free_names[i]} and {free_names[j]} are nearly collinear on this curve "
                                f"(correlation {corr[i, j]:+.4f}); consider fixing one of them")
    fitted = data.e + residual  # residual = prediction − data
    sst = float(np.sum((data.e - data.e.mean()) ** 2))
    fit_model = SCurveModel(model, fitted_params)
    features = scurve_features(fit_model, None, (data.dz[0], data.dz[-1]))
    if features.zero_crossing is None:
        warnings.append("the fitted e_F does not cross zero between its peaks (offset larger than a peak)")
    sens = feature_sensitivities(fit_model, features)
    rel = relative_sensitivities(sens, features, fitted_params.as_dict())
    return SCurveFit(
        kind=model,
        parameters=fitted_params,
        std_errors={n: float(s) for n, s in zip(free_names, std)},
        correlation=corr,
        rms_residual=float(np.sqrt(ssr / N)),
        r2=1.0 - ssr / sst if sst > 0 else float("nan"),
        status=status,
        success=success,
        iterations=iterations,
        hessian=hessian_used,
        time_s=time.perf_counter() - t_start,
        features=features,
        sensitivities=sens,
        relative_sensitivities=rel,
        data=data,
        fitted=fitted,
        noise_estimate=noise_level(data.e),
        starts=records,
        warnings=warnings,
    )
