"""Template kinds are declared once (control_design.templates.TEMPLATE_KINDS): the spec parser builds the example's
templates from the declarations with the bounds and labels of their closed forms, and a new kind is one declaration
that the parser and Template both pick up (a toy peak-gain template, checked against numpy's |S_up| on the grid)."""

import copy
import math
import tomllib

import numpy as np
import pytest
from conftest import DATA

from greybox import InputError
from greybox.control_design.sensitivity import Loop
from greybox.control_design.spec import spec_from_dict
from greybox.control_design.templates import (
    TEMPLATE_KINDS,
    Template,
    TemplateKind,
    check_templates,
    register_template_kind,
)
from greybox.validate import real

EXAMPLE = tomllib.loads((DATA / "design_example.toml").read_text())


def test_the_example_spec_is_built_from_the_declarations():
    spec = spec_from_dict(copy.deepcopy(EXAMPLE), source="x.toml", base=DATA)
    assert [t.kind for t in spec.templates] == ["modulus", "delay", "band", "band"]
    assert list(TEMPLATE_KINDS) == ["modulus", "delay", "band"]
    modulus, delay, band, _ = spec.templates
    omega = np.linspace(0.01, math.pi, 50)
    Ts = spec.plant.Ts
    # closed forms: 1/ΔM everywhere; 1/|1 − e^{−jωτ}| capped at 40 dB; 10^(dB/20) inside [0, 0.2 Hz]
    np.testing.assert_allclose(modulus.bound(omega, Ts), 1 / 0.5)
    b = 1 / np.abs(1 - np.exp(-1j * omega * 0.04 / Ts))
    np.testing.assert_allclose(delay.bound(omega, Ts), np.where(20 * np.log10(b) > 40, np.nan, b))
    f = omega / (2 * math.pi * Ts)
    np.testing.assert_allclose(band.bound(omega, Ts), np.where(f <= 0.2 + 1e-12, 1.0, np.nan))
    assert modulus.label == "modulus margin (|Syp| ≤ +6.02 dB)"
    assert delay.label == "delay margin 0.04 s (|Syr| template)" and delay.to_dict(Ts)["delay_s"] == 0.04
    assert band.label == "|Syp| ≤ 0 dB on [0 Hz, 0.2 Hz]" and "delay_s" not in band.to_dict(Ts)
    with pytest.raises(InputError, match="template kind must be one of modulus, delay, band, got 'nope'"):
        Template("Syp", 0.0, kind="nope")


def test_a_new_kind_is_one_declaration():
    peak = TemplateKind(
        "peak", "margins", ("peak_sup_db",),
        read=lambda table, where: {"peak_sup_db": real(table["peak_sup_db"], f"{where}.peak_sup_db")},
        make=lambda values, Ts: Template("Sup", values["peak_sup_db"], kind="peak"),
        bound=lambda t, omega, Ts: np.full(omega.shape, 10 ** (t.upper_db / 20)),
        label=lambda t: f"control effort |Sup| ≤ {t.upper_db:g} dB")
    register_template_kind(peak)
    try:
        with pytest.raises(InputError, match="'peak' is already registered"):
            register_template_kind(peak)
        doc = copy.deepcopy(EXAMPLE)
        doc["margins"]["peak_sup_db"] = 20.0
        spec = spec_from_dict(doc, source="x.toml", base=DATA)
        toy = [t for t in spec.templates if t.kind == "peak"]
        assert len(toy) == 1 and toy[0].label == "control effort |Sup| ≤ 20 dB"
        doc["margins"]["peak_sup_db"] = "loud"
        with pytest.raises(InputError, match=r"x.toml: \[margins\].peak_sup_db"):
            spec_from_dict(doc, source="x.toml", base=DATA)
        # evaluated like any template: the worst |Sup| on the grid, computed here with numpy
        R, S = np.array([0.4, -0.3]), np.array([1.0, -1.0])
        loop = Loop(spec.plant.A, spec.plant.B, spec.plant.delay, R, S, spec.plant.Ts)
        omega = np.linspace(1e-3, math.pi, 400)
        z1 = np.exp(-1j * omega)
        A, B = (np.polyval(p[::-1], z1) for p in (spec.plant.A, spec.plant.B))
        Rz, Sz = np.polyval(R[::-1], z1), np.polyval(S[::-1], z1)
        sup = np.abs(-A * Rz / (A * Sz + z1 ** spec.plant.delay * B * Rz))
        (check,) = check_templates(loop, toy, omega)
        assert check.worst_value_db == pytest.approx(20 * np.log10(sup.max()), abs=1e-9)
        assert check.satisfied == (20 * np.log10(sup.max()) <= 20.0 + 1e-6)
    finally:
        TEMPLATE_KINDS.pop("peak", None)
    with pytest.raises(InputError, match=r"\[margins\] has unknown key 'peak_sup_db'; allowed: delay_s, modulus"):
        spec_from_dict(doc, source="x.toml", base=DATA)
