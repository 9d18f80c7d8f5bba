"""The plain per-sample numpy loop of the CLOE predictor: the reference of the tests and the benchmark's baseline.

The predictor, its controller and the projection onto the model file's bounds are written here from (2.19)–(2.25);
each law's update is its :meth:`~greybox.fitting.laws.AdaptationLaw.reference_update`, the equations (2.26)–(2.29)
in numpy, written independently of the symbolic :meth:`~greybox.fitting.laws.AdaptationLaw.update` that the
compiled step runs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .identifier import ClosedLoopIdentifier
from .laws import StepContext

__all__ = ["run_numpy"]


def run_numpy(identifier: ClosedLoopIdentifier, r: ArrayLike, y: ArrayLike, *,
              theta0: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Plain per-sample numpy loop of the identifier's law (RLS-2, IGM-1, IGM-2, GM-2, GM-2N or any registered law
    with a numpy reference), written from the equations independently of the strategy objects' symbolic updates
    (Γ and Γ'θ from the model's CasADi Function, called per sample; the projection onto the model file's bounds
    included): the reference for tests.

    Parameters
    ----------
    identifier : ClosedLoopIdentifier
        The model, controller and law to reproduce.
    r, y : array_like
        The record.
    theta0 : array_like, optional
        θ̂(0).

    Returns
    -------
    thetas : numpy.ndarray
        θ̂(k), one row per sample.
    eps : numpy.ndarray
        ε°(k).
    """
    ident = identifier
    law = ident.law
    f = ident.model.gamma_function(jacobian=True)
    n, d, d0 = ident.n, ident.d, ident.d0
    lower, upper = ident.model.parameters.bounds()
    theta = ident.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float).copy()
    blocks = {key: np.zeros(size) for key, size in law.blocks(n, d0, ident.ny, ident.nu).items()}
    blocks.update({key: np.asarray(value, dtype=float) for key, value in
                   law.initial_blocks(n, d0, ident.ny, ident.nu).items()})
    lam = law.initial_lambda()
    yh, uh, rh = np.zeros(ident.ny), np.zeros(ident.nu), np.zeros(ident.nr)
    thetas, eps = np.empty((len(r), d0)), np.empty(len(r))
    for k in range(len(r)):
        g, J = (np.array(v) for v in f(theta))
        g = g.ravel()
        phi = np.concatenate([-yh[:n], uh[d : d + n]])
        e0 = y[k] - g @ phi
        context = StepContext(theta=theta, gamma=g, J=J, phi=phi, eps_prior=e0, lam=lam, blocks=blocks, n=n, d=d,
                              d0=d0, ny=ident.ny, nu=ident.nu, R=ident.R, S=ident.S)
        theta, lam, blocks = law.reference_update(context)
        theta = np.clip(theta, lower, upper)
        g_new = np.array(f(theta)[0]).ravel()
        y_post = g_new @ phi
        yh = np.concatenate([[y_post], yh[:-1]])
        T = ident.T
        u = (sum(T[i] * (r[k] if i == 0 else rh[i - 1]) for i in range(T.size))
             - sum(ident.R[i] * yh[i] for i in range(ident.R.size))
             - sum(ident.S[i] * uh[i - 1] for i in range(1, ident.S.size))) / ident.S[0]
        rh = np.concatenate([[r[k]], rh[:-1]]) if ident.nr > 1 else np.array([r[k]])
        uh = np.concatenate([[u], uh[:-1]])
        thetas[k], eps[k] = theta, e0
    return thetas, eps
