"""Random grey-box model documents, for tests and benchmarks (and for users who test code built on greybox).

:func:`random_model_document` builds the parsed form of a TOML model file whose entries are nonlinear expressions of
the parameters; :func:`to_toml` writes such a document back as TOML text.
"""

from __future__ import annotations

import math

import numpy as np

from .modelfile import model_to_toml

__all__ = ["random_model_document", "to_toml"]

to_toml = model_to_toml  # the model-file writer, under the name the tests have always used


def random_model_document(
    n: int,
    *,
    n_params: int | None = None,
    n_inputs: int = 1,
    n_outputs: int = 1,
    time: str = "continuous",
    Ts: float | None = None,
    feedthrough: bool = False,
    seed: int = 0,
) -> dict:
    """A random dense parametrized model, stable at its nominal parameters.

    Every entry of F (or A) and of G, C is ``c0 + c1*θk + c2*θl*θm`` or ``c0 + c1*sin(θk)``-type with random
    coefficients and parameter indices, so Γ(θ) is nonlinear in θ. The diagonal of F (or A) is shifted so that the nominal
    model is stable (Re λ < −0.1 for continuous, spectral radius 0.9 for discrete time). For continuous models Ts is
    chosen so that ‖F·Ts‖₂ ≈ 2 unless given.
    """
    rng = np.random.default_rng(seed)
    n_params = n if n_params is None else n_params
    names = [f"th{k + 1}" for k in range(n_params)]
    values = rng.uniform(0.5, 1.5, n_params)
    env = dict(zip(names, values))

    def entry(scale: float) -> tuple[str, float]:
        c = rng.standard_normal(3) * scale
        k, l, m = rng.integers(0, n_params, 3)
        kind = rng.integers(0, 3)
        if kind == 0:
            text = f"{c[0]:.6f} + {c[1]:.6f}*{names[k]} + {c[2]:.6f}*{names[l]}*{names[m]}"
            val = round(c[0], 6) + round(c[1], 6) * env[names[k]] + round(c[2], 6) * env[names[l]] * env[names[m]]
        elif kind == 1:
            text = f"{c[0]:.6f} + {c[1]:.6f}*sin({names[k]}) + {c[2]:.6f}/{names[l]}"
            val = round(c[0], 6) + round(c[1], 6) * math.sin(env[names[k]]) + round(c[2], 6) / env[names[l]]
        else:
            text = f"{c[0]:.6f}*exp(-{names[k]}) + {c[1]:.6f}*{names[l]}**2"
            val = round(c[0], 6) * math.exp(-env[names[k]]) + round(c[1], 6) * env[names[l]] ** 2
        return text, val

    square = [[entry(1.0 / math.sqrt(n)) for _ in range(n)] for _ in range(n)]
    numeric = np.array([[v for _, v in row] for row in square])
    eig = np.linalg.eigvals(numeric)
    if time == "continuous":
        shift = eig.real.max() + 0.1 + rng.uniform(0, 0.5)
        for i in range(n):
            square[i][i] = (f"{square[i][i][0]} - {shift:.6f}", square[i][i][1] - round(shift, 6))
        numeric = np.array([[v for _, v in row] for row in square])
        Ts = Ts if Ts is not None else 2.0 / np.linalg.norm(numeric, 2)
        keys = ("F", "G")
    else:
        # scale the constant parts: A = (entries)/ρ · 0.9 via a multiplying factor in the text
        rho = np.abs(eig).max()
        factor = 0.9 / rho
        square = [[(f"{factor:.9f}*({t})", v * round(factor, 9)) for t, v in row] for row in square]
        Ts = 1.0 if Ts is None else Ts
        keys = ("A", "B")
    doc = {
        "model": {"name": f"random-{time}-n{n}-seed{seed}", "time": time, "Ts": float(Ts), "delay": 0},
        "parameters": {name: float(v) for name, v in zip(names, values)},
        "matrices": {
            keys[0]: [[t for t, _ in row] for row in square],
            keys[1]: [[entry(1.0)[0] for _ in range(n_inputs)] for _ in range(n)],
            "C": [[entry(1.0)[0] for _ in range(n)] for _ in range(n_outputs)],
        },
    }
    if feedthrough:
        doc["matrices"]["D"] = [[entry(0.5)[0] for _ in range(n_inputs)] for _ in range(n_outputs)]
    if time == "continuous":
        doc["model"]["discretization"] = "zoh"
    return doc
