"""The DVD radial (tracking) loop: push-pull detector, eccentricity, the compiled step and its sequencer.

References: scipy (lfilter of the closed-loop S_yp for the linearised loop; the sampled actuator's step response),
closed forms (TE = A sin(2π δ/p), the eccentricity's Fourier lines), the per-sample Python loop for the compiled run,
and the track index read off the true spot position.
"""

import math

import numpy as np
import pytest
import scipy.signal as ss
from conftest import DATA

from greybox.dvd.actuator import load_actuator
from greybox.dvd.controllers import standard_controller
from greybox.dvd.disc import Disc
from greybox.dvd.loop_engine import smooth_start
from greybox.dvd.procedures import eccentricity_table, run_track_capture, run_track_jump
from greybox.dvd.radial_loop import BRAKE, CAPTURE, COAST, KICK, LOCKED, OPEN, PushPull, RadialLoop, RadialSequence
from greybox.errors import InputError

ACTUATOR = DATA / "dvd_radial_actuator.toml"


@pytest.fixture(scope="module")
def loop():
    return RadialLoop(load_actuator(ACTUATOR))


@pytest.fixture(scope="module")
def standard(loop):
    A, B, d = loop.design_plant()
    return standard_controller(A, B, d, loop.Ts)


def test_push_pull_is_a_sine_of_the_offset_with_the_on_track_signal():
    det = PushPull(pitch_um=0.74, amplitude_V=0.5, on_track_modulation=0.3)
    assert det.slope_V_per_um == pytest.approx(2 * math.pi * 0.5 / 0.74)
    delta = np.array([0.0, 0.74 / 4, 0.74 / 2, 0.74, -0.74 / 4, 0.01])
    te, ot = det.evaluate(delta)
    np.testing.assert_allclose(te, [0, 0.5, 0, 0, -0.5, 0.5 * math.sin(2 * math.pi * 0.01 / 0.74)], atol=1e-15)
    np.testing.assert_allclose(ot, [1.3, 1.0, 0.7, 1.3, 1.0, 1 + 0.3 * math.cos(2 * math.pi * 0.01 / 0.74)],
                               atol=1e-15)
    for bad in ({"on_track_modulation": 1.0}, {"pitch_um": 0.0}, {"hysteresis": 0.0}, {"noise_rms_V": -1.0}):
        with pytest.raises(InputError):
            PushPull(**bad)


def test_eccentricity_has_its_peak_and_harmonic_lines():
    disc = Disc(f_rot_hz=15.0, eccentricity_um=50.0, eccentricity_harmonics=(1.0, 0.05, 0.02, 0.01))
    t = np.arange(5880 * 4) / 88200.0  # four revolutions exactly
    x = disc.radial_deviation(t)
    assert np.max(np.abs(x)) == pytest.approx(50.0, rel=1e-4)
    spectrum = 2 * np.abs(np.fft.rfft(x)) / x.size
    lines = spectrum[[4, 8, 12, 16]]  # h·f_rot on bins 4h
    np.testing.assert_allclose(lines, disc.eccentricity_amplitudes_um(), rtol=1e-9)
    np.testing.assert_allclose(lines / lines[0], [1.0, 0.05, 0.02, 0.01], rtol=1e-9)
    assert np.all(Disc(eccentricity_um=0.0).radial_deviation(t) == 0)
    with pytest.raises(InputError):
        Disc(eccentricity_harmonics=())


def test_linearised_loop_equals_the_closed_loop_sensitivity_by_lfilter(loop, standard):
    """With TE replaced by its slope (no noise, no saturation), TE = S_yp·k_TE·x_t exactly."""
    lin = loop.linearised()
    n = 6000
    t = np.arange(n) * loop.Ts
    xt = 0.03 * np.sin(2 * np.pi * 150 * t) + 0.02 * (t > 0.01) + 0.005 * np.sin(2 * np.pi * 3000 * t)
    c = standard.controller
    run = lin.simulate(xt, main=c)
    assert np.all(run.mode == LOCKED) and np.max(np.abs(run.u)) < lin.u_limit_V
    A, B, d = loop.design_plant()
    AS = np.convolve(A, c.S)
    qBR = np.convolve(np.concatenate([np.zeros(d), B]), c.R)
    size = max(AS.size, qBR.size)
    P = np.pad(AS, (0, size - AS.size)) + np.pad(qBR, (0, size - qBR.size))
    expected = ss.lfilter(AS, P, loop.slope_V_per_um * xt)
    np.testing.assert_allclose(run.e, expected, atol=1e-10 * np.max(np.abs(expected)))
    # the push-pull loop on a tenth of that stays within |2π δ/p| < 0.03, where sin is linear to 1.5e-4: TE is
    # A sin(2π δ/p) of the true offset, and the linear prediction to that order
    small = loop.simulate(xt / 10, main=c)
    phase = 2 * np.pi * small.offset_um / loop.detector.pitch_um
    assert np.max(np.abs(phase)) < 0.03
    np.testing.assert_allclose(small.e, loop.detector.amplitude_V * np.sin(phase), atol=1e-12)
    assert np.max(np.abs(small.e - expected / 10)) < 1e-3 * np.max(np.abs(expected / 10))


def test_compiled_chunks_equal_the_python_loop_through_a_capture_and_a_jump(loop, standard):
    disc = Disc(f_rot_hz=15.0, eccentricity_um=5.0)
    n = 9000  # more than two chunks and a ragged last one
    t = np.arange(n) * loop.Ts
    seq = RadialSequence(max_crossing_speed_um_per_s=2000.0, kick_V=0.5, tracks=3)
    commands = np.zeros(n)
    commands[6000] = 1.0
    kwargs = dict(main=standard.controller, capture=standard.capture, sequence=seq, start="open",
                  noise=loop.detector.noise(n), commands=commands, feedforward=0.01 * np.sin(2 * np.pi * 15 * t))
    fast = loop.simulate(disc.radial_deviation(t), **kwargs)
    slow = loop.simulate(disc.radial_deviation(t), python_loop=True, **kwargs)
    assert {OPEN, CAPTURE, LOCKED, KICK, BRAKE} <= set(fast.mode.tolist())
    for key in ("e", "on_track", "y", "u"):
        np.testing.assert_allclose(getattr(fast, key), getattr(slow, key), rtol=1e-11, atol=1e-12)
    np.testing.assert_array_equal(fast.mode, slow.mode)


def test_track_capture_closes_at_a_slow_on_track_crossing_and_holds_the_track(loop, standard):
    disc = Disc(f_rot_hz=15.0, eccentricity_um=50.0)
    seq = RadialSequence(max_crossing_speed_um_per_s=1000.0)
    r = run_track_capture(loop, main=standard.controller, capture=standard.capture, disc=disc, sequence=seq,
                          duration_s=0.06)
    assert r.locked and r.slipped_tracks == 0, r.text()
    s = r.signals
    k = s.first(CAPTURE)
    assert np.all(s.mode[:k] == OPEN) and s.on_track[k] > 1
    # closed where the true crossing speed is below the threshold, and the tracks passed faster earlier
    assert r.crossing_speed_um_per_s < 1000.0
    assert np.max(np.abs(np.diff(s.offset_um[:k]))) / loop.Ts > 3000.0
    assert r.max_abs_error_um < 0.022  # the DVD tracking requirement, with K_act
    data = r.to_dict()
    assert data["locked"] is True and data["settings"]["max_crossing_speed_um_per_s"] == 1000.0


def test_a_capture_threshold_the_disc_never_meets_is_reported(loop, standard):
    disc = Disc(f_rot_hz=33.0, eccentricity_um=50.0)
    r = run_track_capture(loop, main=standard.controller, capture=standard.capture, disc=disc,
                          sequence=RadialSequence(max_crossing_speed_um_per_s=1.0), duration_s=0.02)
    assert not r.locked and r.close_time_s is None
    assert "never closed" in r.failure and "mm/s" in r.failure
    assert "FAILED" in r.text()


def test_closing_regardless_of_speed_slips_tracks(loop, standard):
    """Without the speed condition the loop closes at the first on-track crossing, mid-stroke at several mm/s; the
    capture controller cannot stop the spot within half a track and it slips (what the threshold prevents)."""
    disc = Disc(f_rot_hz=33.0, eccentricity_um=50.0, harmonics=(1.0,), eccentricity_harmonics=(1.0,),
                phases_deg=(0.0,))
    r = run_track_capture(loop, main=standard.controller, capture=standard.capture, disc=disc,
                          sequence=RadialSequence(max_crossing_speed_um_per_s=1e6), duration_s=0.03)
    assert r.crossing_speed_um_per_s > 5000.0
    assert r.slipped_tracks > 0


@pytest.mark.parametrize("f_rot", [15.0, 33.0])
@pytest.mark.parametrize("tracks", [1, 3, 10, -10, 50])
def test_track_jumps_land_on_the_target_track(loop, standard, f_rot, tracks):
    disc = Disc(f_rot_hz=f_rot, eccentricity_um=50.0)
    landed = []
    for at in (0.08, 0.0925):
        r = run_track_jump(loop, main=standard.controller, capture=standard.capture, disc=disc,
                           sequence=RadialSequence(), tracks=tracks, kick_V=0.5, jump_at_s=at, duration_s=at + 0.03)
        landed.append(r.landed)
        assert r.relocked, r.text()
        assert r.signals.track[-1] - r.signals.track[int(at / loop.Ts)] == tracks
        assert r.max_abs_error_um < 0.022
    assert landed == [tracks, tracks]
    if abs(tracks) >= 10:  # long jumps coast at the speed limit
        assert COAST in set(r.signals.mode.tolist()) and r.coast_samples > 0


def test_two_jumps_in_a_row_add_up(loop, standard):
    """A second 25-track jump 15 ms after the first starts from what the loop then holds (the first jump's spring
    hold included, read from its output less the eccentricity table): the spot ends 50 tracks out, locked."""
    disc = Disc(f_rot_hz=33.0, eccentricity_um=50.0)
    n = int(0.14 / loop.Ts)
    t = np.arange(n) * loop.Ts
    xt = disc.radial_deviation(t) * smooth_start(t, 0.01)  # eased in: a locked start holds its track
    noise = loop.detector.noise(n)
    seq = RadialSequence(kick_V=0.5, tracks=25)
    k1, k2 = int(0.08 / loop.Ts), int(0.095 / loop.Ts)
    ff = eccentricity_table(loop, xt, k1, 33.0, main=standard.controller, capture=standard.capture, sequence=seq,
                            noise=noise)
    commands = np.zeros(n)
    commands[[k1, k2]] = 1.0
    run = loop.simulate(xt, main=standard.controller, capture=standard.capture, sequence=seq, start="locked",
                        noise=noise, commands=commands, feedforward=ff)
    assert np.all(run.track[:k1] == 0)
    assert run.mode[k2 - 1] == LOCKED and run.track[k2 - 1] == 25  # the first jump has landed and locked
    assert run.mode[-1] == LOCKED and np.all(run.track[-2000:] == 50)
    assert np.max(np.abs(run.error_um[-2000:])) < 0.022
    with pytest.raises(InputError, match="one revolution"):
        eccentricity_table(loop, xt, 100, 33.0, main=standard.controller, capture=standard.capture, sequence=seq)


def test_a_long_coast_holds_the_speed_the_counting_can_follow(loop, standard):
    disc = Disc(f_rot_hz=15.0, eccentricity_um=0.0)
    r = run_track_jump(loop, main=standard.controller, capture=standard.capture, disc=disc,
                       sequence=RadialSequence(max_jump_speed_um_per_s=6000.0), tracks=100, jump_at_s=0.01,
                       duration_s=0.04, fade_s=0.0)
    assert r.relocked, r.text()
    s = r.signals
    coast = s.mode == COAST
    speed = np.abs(np.diff(s.offset_um))[coast[1:]] / loop.Ts
    assert np.median(speed) == pytest.approx(6000.0, rel=0.05)
    with pytest.raises(InputError, match="too fast to count"):
        run_track_jump(loop, main=standard.controller, capture=standard.capture, disc=disc,
                       sequence=RadialSequence(max_jump_speed_um_per_s=50000.0), tracks=10, jump_at_s=0.01,
                       duration_s=0.02, fade_s=0.0)


def test_kick_calibration_is_the_sampled_step_response(loop):
    n_accel, n_brake, d_brake = loop.kick_brake_calibration(8000.0, 0.5)
    A0, B0, C0 = loop.matrices()
    sysd = ss.dlti(A0, B0[:, None], C0[None, :], np.zeros((1, 1)), dt=loop.Ts)
    _, y, _ = ss.dlsim(sysd, 0.5 * np.ones(n_accel + 2))
    v = np.diff(np.concatenate([[0.0], y.ravel()])) / loop.Ts
    assert v[n_accel - 1] < 8000.0 <= v[n_accel]  # dlsim's sample n is the state after n inputs
    assert 0.8 * n_accel < n_brake <= n_accel and d_brake > 0  # the damping helps the brake
    # a constant-acceleration estimate: the braking distance v²/2a with a from the kick
    a = 8000.0 / (n_accel * loop.Ts)
    assert d_brake == pytest.approx(8000.0**2 / (2 * a), rel=0.1)


def test_jump_and_capture_input_errors(loop, standard):
    disc = Disc(f_rot_hz=15.0)
    kw = dict(main=standard.controller, capture=standard.capture, disc=disc, sequence=RadialSequence())
    with pytest.raises(InputError, match="tracks"):
        run_track_jump(loop, tracks=0, **kw)
    with pytest.raises(InputError, match="tracks"):
        run_track_jump(loop, tracks=501, **kw)
    with pytest.raises(InputError, match="kick_V"):
        run_track_jump(loop, tracks=3, kick_V=0.0, **kw)
    with pytest.raises(InputError, match="one revolution"):
        run_track_jump(loop, tracks=3, jump_at_s=0.03, duration_s=0.05, **kw)
    with pytest.raises(InputError, match="inside the run"):
        run_track_jump(loop, tracks=3, jump_at_s=0.2, duration_s=0.1, **kw)
    with pytest.raises(InputError, match="shorter than 10 samples"):
        run_track_capture(loop, duration_s=1e-5, **kw)
    with pytest.raises(InputError, match="finite"):
        loop.simulate(np.array([0.0, np.nan]), main=standard.controller)
    with pytest.raises(InputError, match="start"):
        loop.simulate(np.zeros(10), main=standard.controller, start="search")
    with pytest.raises(InputError):
        RadialSequence(tracks=-1)
