"""The DVD focus loop: actuator, disc, the compiled loop step and its sequencer.

References: scipy (cont2discrete of the closed-form actuator transfer function; lfilter of the closed-loop S_yp for
the linearised loop; dlsim for the kick/brake pulses), closed forms (disc amplitudes, Welch PSD of a tone), and the
per-sample Python loop for the compiled run.
"""

import math

import numpy as np
import pytest
import scipy.signal as ss
from conftest import DATA

from greybox.dvd.actuator import load_actuator, uncertainty_set
from greybox.dvd.controllers import standard_controller
from greybox.dvd.disc import Disc
from greybox.dvd.focus_loop import CAPTURE, LOCKED, SEARCH, FocusLoop, Sequence
from greybox.dvd.loop_engine import psd_at, segment_length, smooth_start, welch_psd
from greybox.dvd.optics import SCurveModel, default_parameters
from greybox.dvd.procedures import kick_brake_samples, run_jump, run_startup
from greybox.errors import InputError
from greybox.rs import RSController

ACTUATOR = DATA / "dvd_focus_actuator.toml"


@pytest.fixture(scope="module")
def loop():
    return FocusLoop(load_actuator(ACTUATOR), SCurveModel("gaussian"))


@pytest.fixture(scope="module")
def standard(loop):
    A, B, d = loop.design_plant()
    return standard_controller(A, B, d, loop.Ts)


def test_actuator_matches_the_closed_form_transfer_function_sampled_by_scipy():
    model = load_actuator(ACTUATOR)
    p = model.parameters.as_dict()
    w0, zeta, sens, tau = 2 * math.pi * p["f0_hz"], p["zeta"], p["sens_mm_per_V"], p["L_uH"] * 1e-6 / p["R_ohm"]
    num = [1000 * sens * w0**2]
    den = np.polymul([1, 2 * zeta * w0, w0**2], [tau, 1])
    bd, ad, _ = ss.cont2discrete((num, den), model.Ts, method="zoh")
    f = np.array([1.0, 20.0, 45.0, 300.0, 2000.0, 20000.0])
    z = np.exp(2j * np.pi * f * model.Ts)
    ref = np.polyval(np.ravel(bd), z) / np.polyval(ad, z) * z ** (-model.delay)
    ours = model.frequency_response(f)[:, 0, 0]
    np.testing.assert_allclose(ours, ref, rtol=1e-9)
    assert model.dc_gain()[0, 0] == pytest.approx(1000 * sens, rel=1e-9)


def test_actuator_overrides_and_errors(tmp_path):
    model = load_actuator(ACTUATOR, Ts=1e-4, delay=2, theta={"f0_hz": 50.0})
    assert model.Ts == 1e-4 and model.delay == 2 and model.parameters["f0_hz"].value == 50.0
    with pytest.raises(InputError, match="no parameter 'mass'"):
        load_actuator(ACTUATOR, theta={"mass": 1.0})
    bad = tmp_path / "a.toml"
    bad.write_text(ACTUATOR.read_text().replace("f0_hz", "f_res"))
    with pytest.raises(InputError, match="f0_hz"):
        load_actuator(bad)


def test_uncertainty_set_is_the_grid_with_the_nominal_first():
    model = load_actuator(ACTUATOR)
    pts = uncertainty_set(model, {"f0_hz": 0.2, "zeta": 0.5, "sens_mm_per_V": 0.3}, points=3)
    assert len(pts) == 27 and pts[0] == {"f0_hz": 45.0, "zeta": 0.1, "sens_mm_per_V": 1.0}
    f0 = sorted({round(p["f0_hz"], 9) for p in pts})
    assert f0 == [36.0, 45.0, 54.0]
    with pytest.raises(InputError):
        uncertainty_set(model, {"zeta": 1.5})


def test_disc_deviation_amplitudes_and_noise():
    disc = Disc(f_rot_hz=33.0, deviation_um=500.0)
    t = np.linspace(0, 1 / 33.0, 200001)
    assert np.max(np.abs(disc.vertical_deviation(t))) == pytest.approx(500.0, rel=1e-6)
    amps = disc.harmonic_amplitudes_um()
    np.testing.assert_allclose(amps / amps[0], [1, 0.1, 0.05, 0.025])
    # the harmonic content by an FFT over whole revolutions (closed form: amplitude of each sine)
    n = 8192
    tt = np.arange(n) / (33.0 * n) * 4  # four revolutions
    spectrum = np.abs(np.fft.rfft(disc.vertical_deviation(tt))) * 2 / n
    np.testing.assert_allclose(spectrum[[4, 8, 12, 16]], amps, rtol=1e-9)
    assert np.max(np.abs(disc.radial_deviation(t))) == pytest.approx(50.0, rel=1e-6)
    np.testing.assert_array_equal(disc.noise(10, seed=3), disc.noise(10, seed=3))
    assert disc.with_(present=False).layer_reflectivities() == (0.0, 0.0)
    assert Disc(layers=2).layer_reflectivities() == (1.0, 1.0) and Disc().layer_reflectivities()[1] == 0.0
    with pytest.raises(InputError):
        Disc(layers=3)


def test_linearised_loop_equals_the_closed_loop_sensitivity_by_lfilter(loop, standard):
    """With the S-curve replaced by its slope and small signals (no saturation), e_F = S_yp·k_s·z_d exactly."""
    lin = loop.linearised()
    n = 6000
    t = np.arange(n) * loop.Ts
    zd = 0.3 * np.sin(2 * np.pi * 150 * t) + 0.2 * (t > 0.01) + 0.05 * np.sin(2 * np.pi * 3000 * t)
    c = standard.controller
    run = lin.simulate(zd, main=c)
    assert np.all(run.mode == LOCKED) and np.max(np.abs(run.u)) < lin.u_limit_V
    A, B, d = loop.design_plant()
    AS = np.convolve(A, c.S)
    qBR = np.convolve(np.concatenate([np.zeros(d), B]), c.R)
    size = max(AS.size, qBR.size)
    P = np.pad(AS, (0, size - AS.size)) + np.pad(qBR, (0, size - qBR.size))
    expected = ss.lfilter(AS, P, loop.slope_V_per_um * zd)
    np.testing.assert_allclose(run.e, expected, atol=1e-10 * np.max(np.abs(expected)))


def test_compiled_chunks_equal_the_python_loop_through_a_start_up(loop, standard):
    disc = Disc(f_rot_hz=5.0, deviation_um=20.0)
    seq = Sequence(ramp_rate_V_per_s=40.0, integrator_delay_s=5e-4)
    n = 5000  # more than one chunk, and a ragged last one
    t = np.arange(n) * loop.Ts
    kwargs = dict(main=standard.controller, capture=standard.capture, sequence=seq, disc=disc, start="search",
                  noise=disc.noise(n), focus_offset_um=60.0)
    fast = loop.simulate(disc.vertical_deviation(t), **kwargs)
    slow = loop.simulate(disc.vertical_deviation(t), python_loop=True, **kwargs)
    assert {SEARCH, CAPTURE, LOCKED} <= set(fast.mode.tolist())
    for key in ("e", "sigma", "z", "u"):
        np.testing.assert_allclose(getattr(fast, key), getattr(slow, key), rtol=1e-11, atol=1e-12)
    np.testing.assert_array_equal(fast.mode, slow.mode)


def test_step_sequencer_transitions_follow_sigma_peak_and_zero(loop, standard):
    """Search → armed at Σ ≥ threshold, → peak at e_F ≥ peak level, → capture at the first e_F ≤ 0."""
    seq = Sequence(ramp_rate_V_per_s=10.0)
    n = 3000
    run = loop.simulate(np.zeros(n), main=standard.controller, capture=standard.capture, sequence=seq,
                        start="search", focus_offset_um=20.0)
    k_armed, k_peak, k_cap = run.first(1), run.first(2), run.first(CAPTURE)
    thr = seq.sigma_fraction * loop.sigma_in_focus
    assert run.sigma[k_armed] >= thr > run.sigma[k_armed - 1]
    assert run.e[k_peak] >= loop.peak_level(seq.peak_fraction) > run.e[k_peak - 1]
    assert run.e[k_cap] <= 0 < run.e[k_cap - 1]
    n_int = round(seq.integrator_delay_s / loop.Ts)
    assert run.first(LOCKED) == k_cap + n_int


def test_startup_locks_and_reports(loop, standard):
    seq = Sequence(ramp_rate_V_per_s=10.0)
    res = run_startup(loop, main=standard.controller, capture=standard.capture, disc=Disc(f_rot_hz=5, deviation_um=20),
                      sequence=seq, duration_s=0.03, focus_offset_um=100.0, residual_window_s=0.01)
    d = res.to_dict()
    assert d["locked"] is True and d["failure"] is None
    assert 0.008 < d["lock_time_s"] < 0.02 and d["residual_rms_um"] < 0.1 and d["max_abs_error_um"] < 0.3
    assert len(d["attempts"]) == 1 and d["attempts"][0]["outcome"] == "held"
    # the ramp moves the lens at 10 mm/s on average; its start rings the 45 Hz resonance, so the speed at the
    # zero crossing lies within a factor two of it (the defocus z_d − z falls: negative)
    assert -20.0 < d["attempts"][0]["speed_mm_per_s"] < -5.0
    assert "LOCKED" in res.text()


def test_no_disc_no_lock(loop, standard):
    res = run_startup(loop, main=standard.controller, capture=standard.capture, disc=Disc(present=False),
                      sequence=Sequence(), duration_s=0.03, focus_offset_um=100.0)
    assert not res.locked and res.lock_time_s is None and res.attempts == []
    assert res.failure.startswith("no S-curve") and res.sigma_max == 0.0


def test_linear_gain_scurve_cannot_reproduce_the_start_up(loop, standard):
    """A fast ramp overshoots the nonlinear S-curve's capture range; the linear-gain stand-in locks regardless."""
    kw = dict(main=standard.controller, capture=standard.capture, disc=Disc(f_rot_hz=5, deviation_um=20),
              sequence=Sequence(ramp_rate_V_per_s=60.0), duration_s=0.02, focus_offset_um=300.0, residual_window_s=0.005)
    nonlinear = run_startup(loop, **kw)
    linear = run_startup(loop.linearised(), **kw)
    assert not nonlinear.locked and nonlinear.failure.startswith("overshoot")
    assert nonlinear.attempts and nonlinear.attempts[0]["outcome"].startswith("lost")
    assert nonlinear.attempts[0]["max_excursion_um"] > 10  # beyond the ±6 µm peaks: the S-curve falls back to 0
    assert linear.locked and linear.attempts[0]["outcome"] == "held"
    # and its FE trace is not an S-curve: the linear model's e_F grows with the defocus, the real one is bounded
    assert np.max(np.abs(linear.signals.e)) > 5 * np.max(np.abs(nonlinear.signals.e))


def test_kick_brake_pulses_move_the_lens_by_the_layer_spacing(loop):
    nk, nb, miss = kick_brake_samples(loop, 55.0, 1.0)
    assert abs(miss) < 0.5
    m = loop.actuator.discrete_matrices()
    u = np.concatenate([np.ones(nk), -np.ones(nb), np.zeros(5)])
    _, y, _ = ss.dlsim((m.A, m.B, m.C, m.D, loop.Ts), u)  # independent: scipy's state-space simulation
    y = y.ravel()
    assert y[nk + nb] == pytest.approx(55.0 + miss, abs=1e-9)
    assert abs(y[nk + nb] - y[nk + nb - 1]) / loop.Ts < 1e3  # µm/s: below 1 mm/s at the end of the brake
    with pytest.raises(InputError):
        kick_brake_samples(loop, 55.0, -1.0)


def test_focus_jump_relocks_on_layer_one(loop, standard):
    disc = Disc(f_rot_hz=15.0, deviation_um=100.0, layers=2)
    res = run_jump(loop, main=standard.controller, capture=standard.capture, disc=disc, sequence=Sequence(),
                   jump_at_s=0.01, duration_s=0.025, fade_s=0.005)
    assert res.relocked and 0.001 < res.jump_time_s < 0.01
    final = res.signals.defocus_um[-200:]
    assert np.all(np.abs(final + 55.0) < 1.0)  # locked on the layer 55 µm further away
    single = Disc(f_rot_hz=15.0, deviation_um=100.0)
    with pytest.raises(InputError, match="dual-layer"):
        run_jump(loop, main=standard.controller, capture=standard.capture, disc=single, sequence=Sequence())


def test_welch_reads_a_tone_at_its_closed_form_level():
    fs, f_rot = 88200.0, 33.0
    seg = segment_length(fs, f_rot)
    assert abs(seg * f_rot / fs - round(seg * f_rot / fs)) < 1e-3  # whole revolutions per segment
    t = np.arange(4 * seg) / fs
    a = 0.01
    f, psd = welch_psd(a * np.sin(2 * np.pi * 2 * f_rot * t), 1 / fs, seg)
    enbw = 1.5 * (f[1] - f[0])  # Hann
    assert 10 * np.log10(psd_at(f, psd, 2 * f_rot)) == pytest.approx(10 * np.log10(a**2 / 2 / enbw), abs=0.05)


def test_smooth_start_and_input_errors(loop, standard):
    t = np.linspace(0, 0.1, 11)
    s = smooth_start(t, 0.05)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    with pytest.raises(InputError):
        loop.simulate(np.array([0.0, np.nan]), main=standard.controller)
    with pytest.raises(InputError, match="Ts"):
        loop.simulate(np.zeros(10), main=RSController("x", [1.0], [1.0], 1e-3))
    with pytest.raises(InputError):
        Sequence(sigma_fraction=1.5)
    with pytest.raises(InputError, match="no zero crossing"):
        FocusLoop(load_actuator(ACTUATOR), SCurveModel("gaussian", default_parameters().with_values({"offset": 5.0})))


def test_loop_polarity_follows_the_scurve_sign(loop, standard):
    flipped = FocusLoop(load_actuator(ACTUATOR), SCurveModel("gaussian", default_parameters().with_values({"gain": -1.0})))
    assert flipped.polarity == -1.0 and flipped.slope_V_per_um == pytest.approx(loop.slope_V_per_um)
    res = run_startup(flipped, main=standard.controller, capture=standard.capture, disc=Disc(deviation_um=0.0),
                      sequence=Sequence(), duration_s=0.03, focus_offset_um=100.0, residual_window_s=0.01)
    assert res.locked


def test_a_focus_beyond_the_ramp_is_reported_as_such(loop, standard):
    res = run_startup(loop, main=standard.controller, capture=standard.capture, disc=Disc(deviation_um=0.0),
                      sequence=Sequence(ramp_high_V=0.2), duration_s=0.03, focus_offset_um=400.0)
    assert not res.locked and "outside the ramp's reach" in res.failure


def test_focus_jump_back_from_layer_one_to_layer_zero(loop, standard):
    disc = Disc(f_rot_hz=15.0, deviation_um=100.0, layers=2)
    res = run_jump(loop, main=standard.controller, capture=standard.capture, disc=disc, sequence=Sequence(),
                   distance_um=-55.0, kick_V=1.0, jump_at_s=0.01, duration_s=0.025, fade_s=0.005)
    assert res.from_layer == 1 and res.to_layer == 0 and res.kick_V < 0
    assert np.all(np.abs(res.signals.defocus_um[: int(0.009 / loop.Ts)] + 55.0) < 1.0)  # started on layer 1
    assert res.relocked and np.all(np.abs(res.signals.defocus_um[-200:]) < 1.0)      # ends on layer 0
    with pytest.raises(InputError, match="lock_layer"):
        loop.simulate(np.zeros(10), main=standard.controller, lock_layer=1)  # single-layer disc


def test_a_lock_after_overshoots_says_so(loop, standard):
    """At 100 V/s the first sweeps overshoot and a later one holds: locked, with the overshoots reported."""
    res = run_startup(loop, main=standard.controller, capture=standard.capture, disc=Disc(f_rot_hz=5, deviation_um=100),
                      sequence=Sequence(ramp_rate_V_per_s=100.0), duration_s=0.08, focus_offset_um=300.0)
    outcomes = [a["outcome"] for a in res.attempts]
    assert res.locked and res.failure is None and outcomes[-1] == "held"
    assert any(o.startswith("lost") for o in outcomes) and res.note.startswith("locked after")


def test_jump_time_and_trace_use_one_definition(loop, standard):
    """Issue #24: the text said "re-locked in 1.69 ms" while the mode trace reached "locked" 3.5 ms after the kick.
    Both are now reported and marked: the re-lock time (loop closed, within ±tolerance of the target to the end,
    recomputed here from the signals) and the main controller's take-over (the mode's last switch to LOCKED)."""
    disc = Disc(f_rot_hz=15.0, deviation_um=100.0, layers=2)
    res = run_jump(loop, main=standard.controller, capture=standard.capture, disc=disc, sequence=Sequence(),
                   jump_at_s=0.01, duration_s=0.025, fade_s=0.005)
    r, t = res.signals, res.signals.t
    k_cmd = int(round(0.01 / loop.Ts))
    closed = (r.mode == LOCKED) | (r.mode == CAPTURE)
    ok = closed & (np.abs(r.defocus_um + 55.0) <= 1.0)
    ok[:k_cmd] = False
    k_settled = int(np.nonzero(~ok)[0][-1]) + 1
    on = r.mode == LOCKED
    on[:k_cmd] = False
    k_main = int(np.nonzero(~on)[0][-1]) + 1
    assert res.jump_time_s == pytest.approx(t[k_settled] - t[k_cmd], abs=1e-12)
    assert res.main_on_s == pytest.approx(t[k_main] - t[k_cmd], abs=1e-12)
    assert res.main_on_s > res.jump_time_s and r.mode[k_settled] == CAPTURE  # closed by the capture controller
    text = res.text()
    assert f"{res.jump_time_s * 1e3:.3f} ms" in text and f"main controller on at {res.main_on_s * 1e3:.3f} ms" in text
    d = res.to_dict()
    assert d["main_on_s"] == res.main_on_s and d["tolerance_um"] == 1.0
    marks = {line.get_label().split(":")[0]: line.get_xdata()[0] for line in res.plot().axes[1].get_lines()
             if line.get_label().startswith(("re-lock time", "mode 'locked'"))}
    assert marks["re-lock time"] == pytest.approx(t[k_settled] * 1e3, abs=1e-9)
    assert marks["mode 'locked'"] == pytest.approx(t[k_main] * 1e3, abs=1e-9)


def test_psd_axis_covers_the_syp_peak(loop, standard):
    """Issue #24: the PSD axis stopped at 2 kHz, below the ~3 kHz |S_yp| peak where the loop amplifies the noise;
    it now runs to Nyquist (Welch's last bin)."""
    from greybox.dvd.study import compare_psd, plot_psd, syp_db

    comparison = compare_psd(loop, [standard.controller], [Disc(f_rot_hz=15.0, deviation_um=20.0)], duration_s=0.2,
                             settle_s=0.05, fade_s=0.02, segment_target=4096)
    fig = plot_psd(comparison, 15.0)
    line = fig.axes[0].get_lines()[0]
    fig.canvas.draw()  # the legend beside the axes, off the data (it sat over the low-frequency tail)
    assert fig.axes[0].get_legend().get_window_extent().x0 >= fig.axes[0].get_window_extent().x1
    f = np.logspace(1, math.log10(0.5 / loop.Ts), 4000)
    peak = f[int(np.argmax(syp_db(loop, standard.controller, f)))]
    assert 1000 < peak < 0.5 / loop.Ts / 1.5
    assert line.get_xdata()[-1] >= 1.5 * peak and line.get_xdata()[-1] == pytest.approx(0.5 / loop.Ts)
    case = comparison.cases[standard.controller.name][0]
    np.testing.assert_allclose(line.get_ydata(), 10 * np.log10(case.psd[case.f > 0]))
