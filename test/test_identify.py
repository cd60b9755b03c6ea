# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Identification core and the plant's extra modes, on simulated data.

The data come from the plant model (exact discretization) driven by the
excitation, with seeded measurement noise; the expectations are the modes the
plant was built with.  The extra modes are checked against scipy's own
linear simulation of their transfer functions (linear interpolation of the
input between samples is the first-order hold), which shares no code with
the plant's matrix exponentials.
"""
import math

import numpy as np
import pytest
from scipy import signal

from zshaper_ros.core import identify as ident
from zshaper_ros.core.analysis import residual_vibration
from zshaper_ros.core.design import design_modes
from zshaper_ros.core.plant import (extra_modes, ExtraMode, MeasurementNoise, SpringParams,
                                    TwoMassPlant)

RATE = 500.0


def plant_for(modes):
    """
    Return a plant with the given primary and extra modes.

    A plant whose primary mode is modes[0] = (f, zeta) and whose extra
    modes are modes[1:] = (f, zeta, gain).
    """
    (f0, z0), *extra = modes
    w = 2 * math.pi * f0
    params = SpringParams(1.0, w * w, 2 * z0 * w)
    return TwoMassPlant(params, extra_modes([m[0] for m in extra], [m[1] for m in extra],
                                            [m[2] for m in extra]))


def record(modes, offsets, noise=1e-3, seed=0, lead_s=0.5, tail_s=2.0):
    """
    Record command and noisy payload samples in lockstep.

    Command and noisy payload samples as the CLI records them in
    lockstep: command k at t_k, the payload it leads to at t_{k+1}.
    """
    u = np.concatenate((np.zeros(int(lead_s * RATE)), offsets, np.zeros(int(tail_s * RATE))))
    plant = plant_for(modes)
    plant.reset([0.0])
    pos, _ = plant.simulate(u, 1 / RATE)
    y = MeasurementNoise(noise, seed)(pos)
    t = np.arange(len(u)) / RATE
    return t, u, t + 1 / RATE, y


def assert_modes_match(found, truth):
    assert len(found) == len(truth), (found, truth)
    for m, (f, z, *_) in zip(found, sorted(truth)):
        assert abs(m.frequency_hz / f - 1) <= 0.005, (m, f)
        assert abs(m.zeta - z) <= 0.005 + 0.1 * z, (m, z)
        assert m.frequency_std_hz > 0 and m.zeta_std >= 0


# --------------------------------------------------------------------------
# the plant's extra modes

def test_extra_modes_match_an_independent_linear_simulation():
    dt = 1 / RATE
    t = dt * np.arange(4001)
    u = 0.2 + 0.1 * np.sin(2 * np.pi * 3 * t) * (t > 0.2) + 0.05 * (t > 2)
    p = SpringParams(1.0, 632.0, 2.0)
    extra = extra_modes([9.0, 13.5], [0.03, 0.0], [0.3, -0.2])
    plant = TwoMassPlant(p, extra)
    plant.reset([u[0]])
    pos, vel = plant.simulate(u[1:], dt)
    w, z = p.omega_n, p.zeta
    u0 = u - u[0]   # lsim starts from a zero state: work around the resting start
    _, y, _ = signal.lsim(([2 * z * w, w * w], [1, 2 * z * w, w * w]), u0, t)
    for m in extra:
        W = m.omega_n
        _, ym, _ = signal.lsim(([-m.gain, 0, 0], [1, 2 * m.zeta * W, W * W]), u0, t)
        y = y + ym
    np.testing.assert_allclose(pos, u[0] + y[1:], rtol=0, atol=1e-12)


def test_no_extra_modes_is_the_plant_as_before_bit_for_bit():
    u = np.sin(np.linspace(0, 20, 3000))[:, None] * [1.0, -0.5]
    a = TwoMassPlant(SpringParams(1.0, 632.0, 1.0))
    b = TwoMassPlant(SpringParams(1.0, 632.0, 1.0), ())
    pa, _ = a.simulate(u, 0.002)
    b.set_extra_modes([ExtraMode(7.0, 0.01, 0.5)])
    b.set_extra_modes([])
    pb, _ = b.simulate(u, 0.002)
    assert np.array_equal(pa, pb)


@pytest.mark.parametrize('bad', [{'frequency_hz': 0.0}, {'frequency_hz': math.nan},
                                 {'frequency_hz': 5.0, 'zeta': 1.5},
                                 {'frequency_hz': 5.0, 'gain': math.inf}])
def test_extra_mode_rejects_bad_values(bad):
    with pytest.raises(ValueError, match='extra_'):
        ExtraMode(**bad)


def test_extra_mode_arrays_must_be_parallel():
    with pytest.raises(ValueError, match='extra_zeta'):
        extra_modes([5.0, 6.0], [0.1])
    assert extra_modes([5.0], [], []) == (ExtraMode(5.0, 0.0, 1.0),)


def test_noise_is_reproducible_from_its_seed():
    x = np.zeros(1000)
    a, b = MeasurementNoise(0.01, 3)(x), MeasurementNoise(0.01, 3)(x)
    c = MeasurementNoise(0.01, 4)(x)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.008 < np.std(a) < 0.012
    assert np.array_equal(MeasurementNoise(0.0, 1)(x + 1), x + 1)
    with pytest.raises(ValueError, match='noise_std'):
        MeasurementNoise(-1.0)


# --------------------------------------------------------------------------
# excitation and resampling

@pytest.mark.parametrize('method', ['linear', 'logarithmic'])
def test_chirp_is_bounded_starts_and_ends_at_rest_and_sweeps_the_band(method):
    u = ident.chirp(10.0, RATE, 2.0, 20.0, 0.05, method)
    assert u[0] == 0 and u[-1] == 0 and np.max(np.abs(u)) <= 0.05
    assert np.max(np.abs(np.diff(u))) < 0.05 * 2 * math.pi * 20 / RATE * 1.1
    # instantaneous frequency from the zero crossings: from 2 to 20 Hz
    z = np.flatnonzero(np.diff(np.signbit(u[1:-1])))
    f = RATE / (2 * np.diff(z))
    assert 1.8 < f[0] < 3.0 and 18 < f[-1] < 21


def test_step_rises_smoothly_and_ramp_ends_where_asked():
    s = ident.step(2.0, RATE, 0.1, rise_s=0.05)
    assert s[0] == 0 and np.all(np.diff(s) >= 0) and s[-1] == pytest.approx(0.1)
    assert np.max(np.diff(s)) <= 0.1 * math.pi / 2 / (0.05 * RATE) * 1.01
    r = ident.ramp(0.3, -0.2, 1.0, RATE)
    assert r[0] == pytest.approx(0.3) and r[-1] == pytest.approx(-0.2)
    assert np.all(np.diff(r) <= 0)


def test_resample_drops_and_counts_non_finite_samples():
    t = np.arange(100) / 100.0
    x = np.sin(t)
    x[[3, 50]] = np.nan
    t2 = t.copy()
    t2[7] = np.inf
    grid, v, dropped = ident.resample(t2, x, 100.0)
    assert dropped == 3
    np.testing.assert_allclose(np.diff(grid), 0.01)
    np.testing.assert_allclose(v, np.sin(grid), atol=1e-4)


def test_matrix_pencil_finds_damped_sinusoids():
    dt = 0.01
    t = dt * np.arange(600)
    s_true = [complex(-0.5, 2 * np.pi * 3), complex(-1.0, 2 * np.pi * 7)]
    x = sum(np.exp(s.real * t) * np.cos(s.imag * t + 0.3 * i) for i, s in enumerate(s_true))
    s = ident.matrix_pencil(x, dt, 4)
    s = sorted(s[s.imag > 0], key=lambda v: v.imag)
    np.testing.assert_allclose(s, s_true, rtol=1e-6)


# --------------------------------------------------------------------------
# identification

def random_modes(rng, count):
    while True:
        f = np.sort(rng.uniform(2.0, 20.0, count))
        if count == 1 or np.min(f[1:] / f[:-1]) > 1.15:
            break
    z = rng.uniform(0.0, 0.2, count)
    modes = [(float(f[0]), float(z[0]))]
    for fi, zi in zip(f[1:], z[1:]):
        modes.append((float(fi), float(zi), float(rng.choice([-1, 1]) * rng.uniform(0.2, 0.6))))
    return modes


@pytest.mark.slow
@pytest.mark.parametrize('seed,count', [(11, 1), (12, 1), (13, 1), (21, 2), (22, 2), (23, 2)])
def test_chirp_identifies_random_modes(seed, count):
    rng = np.random.default_rng(seed)
    modes = random_modes(rng, count)
    chirp = ident.chirp(20.0, RATE, 1.0, 30.0, 0.01)
    t, u, tr, y = record(modes, chirp, noise=1e-3, seed=seed)
    found = ident.identify(t, u, tr, y, rate_hz=RATE, f_min=1.0, f_max=30.0)
    assert found.identified, found.reason
    assert_modes_match(found.modes, modes)


@pytest.mark.slow
def test_undamped_mode_is_identified():
    modes = [(6.3, 0.0)]
    t, u, tr, y = record(modes, ident.chirp(20.0, RATE, 1.0, 30.0, 0.01), noise=1e-3)
    found = ident.identify(t, u, tr, y, rate_hz=RATE)
    assert_modes_match(found.modes, modes)


def test_step_free_decay_identifies_a_mode():
    modes = [(5.5, 0.05)]
    t, u, tr, y = record(modes, ident.step(8.0, RATE, 0.05, rise_s=1 / 60), noise=1e-3,
                         tail_s=0.0)
    found = ident.identify(t, u, tr, y, rate_hz=RATE, method='step')
    assert_modes_match(found.modes, modes)


def test_uncorrelated_response_identifies_nothing_and_recommends_nothing():
    t, u, tr, _ = record([(8.0, 0.05)], ident.chirp(15.0, RATE, 1.0, 30.0, 0.01))
    rng = np.random.default_rng(5)
    y = 0.01 * rng.standard_normal(len(tr)) + 0.003 * np.sin(2 * np.pi * 8.0 * tr)
    found = ident.identify(t, u, tr, y, rate_hz=RATE)
    assert not found.identified and 'coherence' in found.reason
    rec = ident.recommend(found.modes)
    assert rec.recommended is None and rec.alternatives == []
    out = ident.report(found, rec)
    assert out['modes'] == [] and out['recommended'] is None


def test_nan_samples_are_dropped_and_counted():
    modes = [(9.0, 0.03)]
    t, u, tr, y = record(modes, ident.chirp(15.0, RATE, 1.0, 30.0, 0.01))
    y[::37] = np.nan
    found = ident.identify(t, u, tr, y, rate_hz=RATE)
    assert found.dropped == {'command': 0, 'response': len(y[::37])}
    assert_modes_match(found.modes, modes)


# --------------------------------------------------------------------------
# recommendation

def test_recommendation_is_the_shortest_candidate_within_the_target():
    m = [ident.ModeEstimate(2 * math.pi * 5.0, 0.05, 2 * math.pi * 0.01, 0.002),
         ident.ModeEstimate(2 * math.pi * 12.0, 0.1, 2 * math.pi * 0.05, 0.004)]
    rec = ident.recommend(m, vtol=0.05, band=0.1)
    p = rec.recommended
    assert set(p) == {'shaper', 'omega_n', 'zeta', 'vtol', 'humps', 'derivatives',
                      'extra_omega_n', 'extra_zeta'}
    assert isinstance(p['humps'], int) and isinstance(p['derivatives'], int)
    assert p['omega_n'] == pytest.approx(2 * math.pi * 5.0)
    assert p['extra_omega_n'] == [pytest.approx(2 * math.pi * 12.0)]
    # evaluated independently: the recommended design, worst over +-10 % and
    # zeta +- 3 sigma at both modes, within 5 %
    s = design_modes(p['shaper'], [p['omega_n']] + p['extra_omega_n'],
                     [p['zeta']] + p['extra_zeta'], vtol=p['vtol'], humps=p['humps'],
                     derivatives=p['derivatives'])
    for mode in m:
        w = np.linspace(0.9, 1.1, 401) * mode.omega_n
        for z in (mode.zeta - 3 * mode.zeta_std, mode.zeta, mode.zeta + 3 * mode.zeta_std):
            assert np.max(residual_vibration(s.amplitudes, s.times, w, z)) <= 0.05
    # and nothing shorter in the table meets it
    shorter = [c for c in rec.alternatives if c.duration_s < s.duration - 1e-9]
    assert shorter and not any(c.meets_target for c in shorter)


def test_band_widens_to_three_sigma():
    m = [ident.ModeEstimate(2 * math.pi * 5.0, 0.05, 2 * math.pi * 0.5, 0.0)]  # 10 % sigma
    rec = ident.recommend(m, band=0.1)
    assert rec.bands[0]['relative'] == pytest.approx(0.3)


@pytest.mark.slow
def test_recommended_shaper_leaves_at_most_the_target_on_the_true_plant():
    """
    Check that the recommended shaper leaves at most the target on the true plant.

    Identify from a noisy chirp, design what is recommended and evaluate
    its residual vibration (eq. 1) at the plant's true modes.
    """
    rng = np.random.default_rng(31)
    modes = random_modes(rng, 2)
    t, u, tr, y = record(modes, ident.chirp(20.0, RATE, 1.0, 30.0, 0.01), noise=1e-3, seed=3)
    found = ident.identify(t, u, tr, y, rate_hz=RATE)
    p = ident.recommend(found.modes, vtol=0.05).recommended
    s = design_modes(p['shaper'], [p['omega_n']] + p['extra_omega_n'],
                     [p['zeta']] + p['extra_zeta'], vtol=p['vtol'], humps=p['humps'],
                     derivatives=p['derivatives'])
    for f, z, *_ in modes:
        # residual vibration formula at the true mode
        assert residual_vibration(s.amplitudes, s.times, 2 * math.pi * f, z) <= 0.05


def test_samples_file_round_trip_and_response_readers(tmp_path):
    from sensor_msgs.msg import Imu, JointState
    from zshaper_ros.cli.identify import make_reader, read_samples, write_samples
    t = np.arange(5) / RATE
    x = np.array([0.0, 1.5, np.nan, -2.0, 1e-300])
    path = tmp_path / 's.csv'
    write_samples(str(path), {'command': (t, x), 'response': (t + 0.002, -x)},
                  {'method': 'step', 'f_min': 2.0})
    samples, meta = read_samples(str(path))
    assert meta == {'method': 'step', 'f_min': '2.0'}
    np.testing.assert_array_equal(samples['command'][1], x)
    np.testing.assert_array_equal(samples['response'][0], t + 0.002)
    with pytest.raises(ValueError, match='not a samples file'):
        (tmp_path / 'bad.csv').write_text('a,b\n1,2\n')
        read_samples(str(tmp_path / 'bad.csv'))
    _, read, _ = make_reader('sensor_msgs/msg/JointState', joint='b', field='velocity')
    msg = JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[3.0, 4.0])
    msg.header.stamp.sec = 2
    assert read(msg) == (2_000_000_000, 4.0)
    assert math.isnan(read(JointState(name=['a'], velocity=[1.0]))[1])   # joint missing
    _, read, _ = make_reader('sensor_msgs/msg/Imu', axis='z')
    imu = Imu()
    imu.linear_acceleration.z = 9.81
    assert read(imu) == (None, 9.81)                                      # no stamp
    with pytest.raises(ValueError, match='--response-type'):
        make_reader('geometry_msgs/msg/Twist')


# --------------------------------------------------------------------------
# the mode count under coloured residuals, known delays, the time base

TWO_MODES = [(4.2, 0.03), (11.7, 0.06, 0.5)]


def lowpass_noise(n, std, seed, pole=0.995):
    """Gaussian noise through a one-pole low-pass (most of its power far below the modes)."""
    e = signal.lfilter([1.0], [1.0, -pole], np.random.default_rng(seed).standard_normal(n))
    return std * e / e.std()


def resonant_noise(n, std, seed, f_hz, pole=0.995):
    """Gaussian noise through a two-pole resonator at ``f_hz``: a spectral peak that is no mode."""
    w = 2 * math.pi * f_hz / RATE
    e = signal.lfilter([1.0], [1.0, -2 * pole * math.cos(w), pole * pole],
                       np.random.default_rng(seed).standard_normal(n))
    return std * e / e.std()


@pytest.mark.slow
@pytest.mark.parametrize('kind,seed', [('low-pass', 1), ('low-pass', 2), ('resonant', 1),
                                       ('resonant', 2), ('resonant', 3)])
def test_coloured_noise_adds_no_mode(kind, seed):
    """
    Check that coloured noise adds no mode.

    Noise with most of its power below the band (drift), or in a peak of
    its own between the modes, is no mode: an evidence that took the
    residual as white would buy modes to explain it.
    """
    t, u, tr, y = record(TWO_MODES, ident.chirp(20.0, RATE, 1.0, 30.0, 0.01), noise=1e-4,
                         seed=seed)
    if kind == 'low-pass':
        y = y + lowpass_noise(len(y), 2e-3, seed)
    else:
        y = y + resonant_noise(len(y), 1e-3, seed, 7.0)
    found = ident.identify(t, u, tr, y, rate_hz=RATE, f_min=1.0, f_max=30.0)
    assert_modes_match(found.modes, TWO_MODES)
    assert not any(m.weak for m in found.modes)


@pytest.mark.slow
@pytest.mark.parametrize('cutoff_hz', [40.0, 80.0])
def test_unmodelled_sensor_dynamics_add_no_mode(cutoff_hz):
    """
    Check that an unmodelled sensor filter adds no mode.

    A first-order sensor filter the model does not have: a structured
    misfit at every frequency, which no extra mode may absorb.
    """
    t, u, tr, y = record(TWO_MODES, ident.chirp(20.0, RATE, 1.0, 30.0, 0.01), noise=1e-4)
    a = math.exp(-2 * math.pi * cutoff_hz / RATE)
    y = signal.lfilter([1 - a], [1.0, -a], y - y[0]) + y[0]
    found = ident.identify(t, u, tr, y, rate_hz=RATE, f_min=1.0, f_max=30.0)
    assert len(found.modes) == 2, found.modes
    for m, (f, z, *_) in zip(found.modes, TWO_MODES):
        assert abs(m.frequency_hz / f - 1) <= 0.005 and abs(m.zeta - z) <= 0.005 + 0.1 * z


@pytest.mark.slow
@pytest.mark.parametrize('delay', [0.02, 0.055, 0.1])
def test_known_delay_is_estimated_and_the_modes_hold(delay):
    """
    Check that a known delay is estimated and the modes hold.

    A response delayed by a known time: the fitted delay is it (plus the
    plant's one period of hold), and the modes are where they were.
    """
    t, u, tr, y = record(TWO_MODES, ident.chirp(20.0, RATE, 1.0, 30.0, 0.01), noise=1e-4)
    found = ident.identify(t, u, tr + delay, y, rate_hz=RATE, f_min=1.0, f_max=30.0)
    assert found.delay_s == pytest.approx(delay + 1 / RATE, abs=2e-4)
    assert_modes_match(found.modes, TWO_MODES)


def test_lockstep_answers_go_on_the_plant_period():
    """
    Check that early and lost answers are put back on their ticks.

    Answers read a tick early (the clock message not yet taken), several
    at one clock time, are put back one period apart, each at its own tick;
    lost ticks move the rest by whole periods.
    """
    period = 0.002
    rng = np.random.default_rng(4)
    true = 3.0 + period * np.arange(3000)
    true = np.concatenate((true[:1200], true[1207:]))      # 7 ticks lost
    arrival = true - period * rng.choice([0, 0, 1, 1, 1], true.size)
    times, lost = ident.lockstep_times(arrival, period)
    assert lost == 7
    wrong = np.abs(times - true) > 1e-9
    assert wrong.sum() <= 12                               # only next to the loss
    assert np.all(np.diff(times) > 0)
    # stalls (150 answers read 9 ticks late, at the start and later on) move nothing
    for at in (0, 2000):
        stalled = arrival.copy()
        stalled[at:at + 150] = true[at:at + 150] + 9 * period
        times, lost = ident.lockstep_times(stalled, period)
        assert lost == 7
        assert (np.abs(times - true) > 1e-9).sum() <= 12


def test_loop_timing_recovers_a_known_delay_and_jitter():
    """
    Check that the command delay and its spread are measured.

    Commands sent on one clock, applied at the plant's ticks after a
    random delay: the median delay and its spread come back.
    """
    rng = np.random.default_rng(5)
    n = 5000
    sent = 0.002 * np.arange(n)
    value = np.sin(np.linspace(0.0, 60.0, n)) + 1e-9 * np.arange(n)     # all distinct
    delay = 0.010 + rng.uniform(0.0, 0.002, n)
    arrive = np.maximum.accumulate(sent + delay)
    ticks = np.arange(0.0, sent[-1] + 0.05, 0.0005)
    latest = np.searchsorted(arrive, ticks, side='right') - 1
    ok = latest >= 0
    got = ident.loop_timing(sent, value, ticks[ok], value[latest[ok]])
    # each command is applied at the first tick at or after its arrival
    first = ticks[np.searchsorted(ticks, arrive, side='right')]
    first = np.where(np.isin(first, ticks[ok]), first, np.nan)
    assert got['delay_s'] == pytest.approx(np.nanmedian(first - sent), abs=1e-6)
    assert 0.0003 < got['jitter_s'] < 0.0012
    assert got['matched'] > 0.9 * n and got['stalls'] == 0


def test_unstamped_answers_take_the_stamp_of_what_was_applied_with_them():
    """
    Check that unstamped answers take the stamp of what was applied with them.

    Answers and applied messages come in pairs, the first few answers
    missed: each answer gets the stamp of its own tick.
    """
    rng = np.random.default_rng(7)
    stamps = 10.0 + 0.002 * np.arange(400)
    applied_arrival = 50.0 + 0.002 * np.arange(400) + rng.uniform(0.0, 5e-4, 400)
    arrival = applied_arrival[3:] + rng.uniform(0.0, 2e-4, 397)
    got = ident.pair_stamps(arrival, applied_arrival, stamps, 0.001)
    np.testing.assert_array_equal(got, stamps[3:])
    lost = np.delete(arrival, 200)                       # one answer lost: no stamp guessed
    got = ident.pair_stamps(lost, applied_arrival, stamps, 0.001)
    right = stamps[3:][np.arange(396) + (np.arange(396) >= 200)]
    assert np.all((got == right) | np.isnan(got))
    assert np.isfinite(got[:190]).all()


def test_interval_jitter_ignores_stalls():
    rng = np.random.default_rng(6)
    t = 0.002 * np.arange(4000) + rng.normal(0.0, 1e-4, 4000)
    t[2000:] += 0.04                                        # one stall
    assert ident.interval_jitter(t) == pytest.approx(1e-4, rel=0.15)


def test_every_mode_carries_its_evidence_and_flag():
    t, u, tr, y = record(TWO_MODES, ident.chirp(20.0, RATE, 1.0, 30.0, 0.01), noise=1e-4)
    found = ident.identify(t, u, tr, y, rate_hz=RATE, f_min=1.0, f_max=30.0)
    d = ident.report(found, ident.recommend(found.modes))
    assert all(m['evidence'] >= ident.EVIDENCE_STRONG and m['weak'] is False
               for m in d['modes'])
