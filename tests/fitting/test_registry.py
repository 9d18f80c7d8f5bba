"""A new adaptation law is one class and one registry entry (greybox.fitting.laws.LAWS): it is then a choice of the
command line's --algorithm, takes its settings through PAASettings, and runs compiled and in the numpy reference.

The toy law is IGM-1 (2.27) with α2 = 1, written anew from the equation
θ̂(k+1) = θ̂(k) + α1 Γ'θᵀφ(k) ε°(k+1) / (1 + ‖φ(k)‖²) on the public interface (AdaptationLaw, not the gradient family's
helpers). References: IGM-1 itself (the same estimates to round-off, compiled and through the console script), the
numpy loop run_numpy (per sample, independent of the symbolic update), and the first non-zero step by hand.
"""

import json
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pytest
from conftest import DATA

from greybox.errors import InputError
from greybox.fitting.laws import LAWS, AdaptationLaw, PAASettings, register_law
from greybox.fitting.paa import ALGORITHMS, ClosedLoopIdentifier, run_numpy
from greybox.modelfile import load_model
from greybox.rs import load_controller


@dataclass(frozen=True)
class Toy(AdaptationLaw):
    """IGM-1 with α2 = 1."""

    alpha1: float = 0.05
    name = "toy"

    def update(self, c):
        g = ca.mtimes(c.J.T, c.phi)
        return c.theta + self.alpha1 * g * c.eps_prior / (1 + ca.sumsqr(c.phi)), c.lam, {}

    def reference_update(self, c):
        g = c.J.T @ c.phi
        return c.theta + self.alpha1 * g * c.eps_prior / (1 + c.phi @ c.phi), c.lam, {}


@pytest.fixture
def toy():
    register_law(Toy)  # the one registry entry
    yield Toy
    del LAWS["toy"]


def seed():
    model = load_model(DATA / "seed_plant.toml")
    K = load_controller(DATA / "seed_controller.toml")
    data = np.genfromtxt(DATA / "seed_record.csv", delimiter=",", names=True)
    return model, K, data["r"][:800], data["y"][:800]


def test_the_registry_is_the_list_of_laws(toy):
    assert ALGORITHMS is LAWS and list(LAWS) == ["rls2", "igm1", "igm2", "gm2", "gm2n", "toy"]
    assert Toy.settings() == {"alpha1": 0.05}
    assert PAASettings(algorithm="toy").law() == Toy() and PAASettings(algorithm="toy", alpha1=0.2).alpha1 == 0.2
    assert PAASettings(algorithm="toy", alpha1=0.2).law().to_dict() == {"algorithm": "toy", "alpha1": 0.2}
    with pytest.raises(InputError, match=r"alpha2 does not apply to toy \(it takes alpha1\)"):
        PAASettings(algorithm="toy", alpha2=1.0)
    with pytest.raises(ValueError, match="registered already"):
        register_law(type("Other", (Toy,), {}))  # a second class under the same name
    with pytest.raises(ValueError, match="lower-case identifier"):
        register_law(dataclass(frozen=True)(type("Bad", (Toy,), {"name": "Bad Law"})))
    with pytest.raises(TypeError):
        register_law(object)


def test_the_toy_law_runs_as_igm1_with_alpha2_1(toy):
    model, K, r, y = seed()
    start = np.array([0.3, 1.0, 0.0, -0.5])
    ident = ClosedLoopIdentifier(model, K.R, K.S, settings=PAASettings(algorithm="toy", alpha1=0.08))
    ours = ident.run(r, y, theta0=start, chunk=300)
    igm1 = ClosedLoopIdentifier(model, K.R, K.S, settings=PAASettings(algorithm="igm1", alpha1=0.08, alpha2=1.0)).run(
        r, y, theta0=start, chunk=300)
    np.testing.assert_allclose(ours.theta_history, igm1.theta_history, rtol=1e-12, atol=1e-14)
    thetas, eps = run_numpy(ident, r, y, theta0=start)
    np.testing.assert_allclose(ours.theta_history, thetas, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ours.eps_prior, eps, rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(ours.theta - start) > 0.1  # it moved
    # by hand: φ(0) = 0 (empty histories), so θ̂(1) = θ̂(0); φ(1) = [−ŷ(1), 0, û(0), 0] with ŷ(1) = Γᵀ(θ̂(1))φ(0) = 0
    # and û(0) = R(0) r(0) / S(0) (d = 0); then θ̂(2) = θ̂(1) + α1 Γ'θᵀφ(1) ε°(2) / (1 + ‖φ(1)‖²)
    np.testing.assert_array_equal(ours.theta_history[0], start)
    phi = np.array([0.0, 0.0, K.R[0] * r[0] / K.S[0], 0.0])
    e = y[1] - model.gamma(start) @ phi
    step = 0.08 * model.jacobian(start).T @ phi * e / (1 + phi @ phi)
    assert np.linalg.norm(step) > 1e-3
    np.testing.assert_allclose(ours.theta_history[1], start + step, rtol=1e-13)


def test_the_toy_law_is_a_choice_of_the_command_line(toy, tmp_path, capsys):
    from greybox.cli import build_parser, main

    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for command in ("identify", "codegen"):
        algorithm = next(a for a in commands[command]._actions if a.dest == "algorithm")
        assert "toy" in algorithm.choices and "toy" in list(algorithm.choices)
    text = commands["identify"].format_help()
    assert "gm2n, toy, mimo, oe" in " ".join(text.split()) and "toy (default 0.05)" in " ".join(text.split())
    common = [str(DATA / "seed_plant.toml"), str(DATA / "seed_record.csv"), "--controller",
              str(DATA / "seed_controller.toml"), "--theta0", "theta1=0.3", "theta2=1.0", "theta3=0", "theta4=-0.5"]
    main(["identify", *common, "--algorithm", "toy", "--alpha1", "0.08", "--json", str(tmp_path / "toy.json")])
    main(["identify", *common, "--algorithm", "igm1", "--alpha1", "0.08", "--alpha2", "1",
          "--json", str(tmp_path / "igm1.json")])
    toy_run, igm1_run = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("toy", "igm1"))
    assert toy_run["algorithm"] == "toy" and toy_run["law"] == {"algorithm": "toy", "alpha1": 0.08}
    assert list(toy_run["theta"]) == ["theta1", "theta2", "theta3", "theta4"]
    np.testing.assert_allclose(list(toy_run["theta"].values()), list(igm1_run["theta"].values()), rtol=1e-12)
    assert toy_run["theta"] != {"theta1": 0.3, "theta2": 1.0, "theta3": 0.0, "theta4": -0.5}
    capsys.readouterr()
    assert main(["identify", *common, "--algorithm", "toy", "--alpha2", "1"]) == 2
    assert "--alpha2 does not apply to toy" in capsys.readouterr().err


def test_every_law_setting_has_a_flag():
    """A law's settings are set on the command line by the identify flags of the same name (rcond excepted: the
    pseudoinverse's regularisation is not a user's choice there)."""
    from greybox.cli.identify import GAINS

    settings = {key for law in LAWS.values() for key in law.settings()} - {"rcond"}
    assert settings <= set(GAINS), settings - set(GAINS)
