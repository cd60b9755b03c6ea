# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The pure plant model against the analytic two-mass spring solution.

With the base held at b, the payload's deviation e = x2 - b obeys
e'' + 2 zeta w e' + w^2 e = 0, whose solution from (e0, v0) is
e(t) = exp(-s t) (e0 cos(wd t) + (v0 + s e0) / wd sin(wd t)), s = zeta w,
wd = w sqrt(1 - zeta^2).  Under a base ramp b = r t, x2 = r t is a particular
solution (the spring and the damper are both unloaded), so from rest
x2 = r t + e with e0 = 0, v0 = -r.  A step of the base over one tick of the
first-order hold is that ramp for dt, then the free response around the new
position.  None of this uses the matrix exponential under test.
"""
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from zshaper_ros.core.analysis import taps_vibration
from zshaper_ros.core.plant import (discretize, mode_amplitude, PARAMETER_RANGES,
                                    residual_amplitude, SimClock, SpringParams, TwoMassPlant)


def free_response(t, e0, v0, w, zeta):
    """Deviation and velocity of the damped oscillator from (e0, v0)."""
    s, wd = zeta * w, w * math.sqrt(1.0 - zeta ** 2)
    C, S = e0, (v0 + s * e0) / wd
    decay = np.exp(-s * t)
    e = decay * (C * np.cos(wd * t) + S * np.sin(wd * t))
    v = decay * ((-s * C + wd * S) * np.cos(wd * t) + (-s * S - wd * C) * np.sin(wd * t))
    return e, v


def phasor_amplitude(e, v, w, zeta):
    """Envelope of a damped oscillation from its deviation and velocity."""
    s, wd = zeta * w, w * math.sqrt(1.0 - zeta ** 2)
    return np.hypot(e, (v + s * e) / wd)


PARAMS = [SpringParams(1.0, 632.0, 0.0), SpringParams(1.0, 1068.0, 0.0),
          SpringParams(2.5, 632.0, 3.0), SpringParams(1.0, 632.0, 10.0)]


@pytest.mark.parametrize('p', PARAMS, ids=lambda p: f'm{p.mass}-k{p.stiffness}-c{p.damping}')
def test_free_response_from_initial_conditions(p):
    dt, n = 1 / 500, 1500
    plant = TwoMassPlant(p)
    plant.reset([0.3, -1.0])
    plant.position = np.array([0.3 + 0.02, -1.0])     # displaced payload
    plant.velocity = np.array([0.0, 0.5])              # moving payload
    pos, vel = plant.simulate(np.tile([0.3, -1.0], (n, 1)), dt)
    t = dt * np.arange(1, n + 1)
    e0, v0 = free_response(t, 0.02, 0.0, p.omega_n, p.zeta)
    e1, v1 = free_response(t, 0.0, 0.5, p.omega_n, p.zeta)
    np.testing.assert_allclose(pos[:, 0], 0.3 + e0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel[:, 0], v0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(pos[:, 1], -1.0 + e1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel[:, 1], v1, rtol=0, atol=1e-10)


@pytest.mark.parametrize('p', PARAMS, ids=lambda p: f'm{p.mass}-k{p.stiffness}-c{p.damping}')
def test_base_ramp_is_exact_under_first_order_hold(p):
    """A ramp command sampled at the ticks is a continuous ramp of the base."""
    dt, n, r = 1 / 200, 400, 0.7
    t = dt * np.arange(1, n + 1)
    plant = TwoMassPlant(p)
    plant.reset([0.0])
    pos, vel = plant.simulate(r * t, dt)
    e, v = free_response(t, 0.0, -r, p.omega_n, p.zeta)
    np.testing.assert_allclose(pos, r * t + e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel, r + v, rtol=0, atol=1e-10)


@pytest.mark.parametrize('p', PARAMS, ids=lambda p: f'm{p.mass}-k{p.stiffness}-c{p.damping}')
def test_step_of_the_base(p):
    """Base step of D: a ramp over one tick, then free motion around D."""
    dt, n, D = 1 / 500, 1000, 0.1
    plant = TwoMassPlant(p)
    plant.reset([0.0])
    pos, vel = plant.simulate(np.full(n, D), dt)
    r = D / dt
    e1, v1 = free_response(dt, 0.0, -r, p.omega_n, p.zeta)       # end of the ramp
    t = dt * np.arange(n)
    e, v = free_response(t, float(e1), float(r + v1), p.omega_n, p.zeta)
    np.testing.assert_allclose(pos, D + e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel, v, rtol=0, atol=1e-10)
    if p.damping == 0.0:
        # as dt -> 0 this is the ideal step: amplitude D times sin(w dt/2)/(w dt/2)
        x = p.omega_n * dt / 2
        amp = phasor_amplitude(pos - D, vel, p.omega_n, 0.0)
        np.testing.assert_allclose(amp, D * math.sin(x) / x, rtol=1e-10)


@settings(max_examples=25, deadline=None)
@given(taps=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=60).filter(lambda h: sum(h) > 0.1),
       k=st.floats(300.0, 1500.0), zeta=st.sampled_from([0.0, 0.02, 0.1]))
def test_residual_of_shaped_commands_is_the_taps_vibration(taps, k, zeta):
    """
    Check that the residual of tap-shaped commands is the taps' vibration.

    Ratio of the residual envelope after a tap-shaped step to that of the
    unshaped step, each measured the taps' duration apart, is
    taps_vibration(taps) - whatever the hold (a common factor).
    """
    rate = 250.0
    h = np.asarray(taps) / sum(taps)
    p = SpringParams(1.0, k, 2 * zeta * math.sqrt(k))
    n = len(h) + 30
    shaped = np.convolve(np.ones(n), h)[:n]              # the shaped unit step
    runs = []
    for cmd in (shaped, np.ones(n)):
        plant = TwoMassPlant(p)
        plant.reset([0.0])
        pos, vel = plant.simulate(cmd, 1 / rate)
        runs.append(phasor_amplitude(pos - 1.0, vel, p.omega_n, p.zeta))
    shaped_env, unshaped_env = runs
    last = len(h) - 1                    # ticks after which the shaped step is final
    ratio = shaped_env[n - 1] / unshaped_env[n - 1 - last]
    expected = taps_vibration(h, rate, p.omega_n, p.zeta)
    assert ratio == pytest.approx(float(expected), rel=1e-7, abs=1e-11)


def test_vectorized_channels_match_single_channels():
    rng = np.random.default_rng(1)
    cmd = np.cumsum(rng.normal(size=(200, 3)), axis=0) * 0.01
    plant = TwoMassPlant(SpringParams(1.3, 800.0, 2.0))
    pos, vel = plant.simulate(cmd, 1 / 300)
    for j in range(3):
        single = TwoMassPlant(SpringParams(1.3, 800.0, 2.0))
        p1, v1 = single.simulate(cmd[:, j], 1 / 300)
        np.testing.assert_array_equal(p1, pos[:, j])
        np.testing.assert_array_equal(v1, vel[:, j])


def test_first_command_starts_at_rest_and_new_channels_join_at_rest():
    plant = TwoMassPlant()
    pos, vel = plant.step([2.0], 0.01)
    assert pos.tolist() == [2.0] and vel.tolist() == [0.0]
    plant.step([2.5], 0.01)
    moving = plant.position[0]
    pos, vel = plant.step([2.5, -4.0], 0.01)
    assert pos[1] == -4.0 and vel[1] == 0.0
    assert pos[0] != moving                        # channel 0 went on moving
    pos, vel = plant.step([2.5], 0.01)
    assert plant.n_channels == 1


def test_parameter_change_keeps_the_state():
    plant = TwoMassPlant()
    plant.reset([0.0])
    plant.simulate(np.ones(37), 0.002)
    before = (plant.position.copy(), plant.velocity.copy())
    plant.set_params(stiffness=1068.0)
    assert plant.params.stiffness == 1068.0 and plant.params.mass == 1.0
    np.testing.assert_array_equal(plant.position, before[0])
    np.testing.assert_array_equal(plant.velocity, before[1])


def test_parameter_and_input_validation():
    for name in ('mass', 'stiffness', 'damping'):
        for bad in (math.nan, math.inf, -1.0, 'x', PARAMETER_RANGES[name][1] * 10):
            with pytest.raises(ValueError, match=name):
                SpringParams(**{name: bad})
    assert SpringParams(damping=0.0).zeta == 0.0
    with pytest.raises(ValueError, match='command'):
        TwoMassPlant().step([1.0, math.nan], 0.01)
    with pytest.raises(ValueError, match='dt'):
        discretize(SpringParams(), 0.0)
    with pytest.raises(ValueError, match='rate_hz'):
        SimClock(0.0)


def test_paper_plant_frequency():
    p = SpringParams()       # the defaults are the paper's m = 1 kg, k = 632 N/m
    assert p.omega_n == pytest.approx(math.sqrt(632.0))
    assert p.frequency_hz == pytest.approx(math.sqrt(632.0) / (2 * math.pi))


def test_sim_clock_counts_whole_periods_without_drift():
    c = SimClock(300.0, start_ns=5)
    steps = [c.advance()[1] for _ in range(300)]
    assert c.now_ns == 5 + 1_000_000_000
    assert sum(steps) == pytest.approx(1.0, abs=1e-12)
    c.set_rate(1000.0)
    t, dt = c.advance()
    assert t == 5 + 1_001_000_000 and dt == pytest.approx(1e-3)


def test_residual_amplitude():
    t = np.linspace(0, 1, 1001)
    x = 2.0 + 0.03 * np.sin(2 * np.pi * 4 * t)
    assert residual_amplitude(x, 2.0) == pytest.approx(0.03, rel=1e-3)
    with pytest.raises(ValueError):
        residual_amplitude([], 0.0)


def test_rest_is_exact():
    """A payload at rest on a resting base stays exactly there, for ever."""
    plant = TwoMassPlant(SpringParams(1.0, 632.0, 0.7))
    pos, vel = plant.simulate(np.tile([0.1, -3.3, 1e6], (5000, 1)), 1 / 1000)
    assert np.all(pos == [0.1, -3.3, 1e6]) and np.all(vel == 0.0)


@pytest.mark.parametrize('zeta', [0.0, 0.05, 0.3])
def test_mode_amplitude_of_a_free_response(zeta):
    w, dt = 2 * math.pi * 4.6, 1 / 500
    t = dt * np.arange(200)
    e, _ = free_response(t, 0.003, -0.2, w, zeta)
    wd = w * math.sqrt(1 - zeta ** 2)
    amp = math.hypot(0.003, (-0.2 + zeta * w * 0.003) / wd)
    assert mode_amplitude(e, dt, w, zeta) == pytest.approx(amp, rel=1e-9)
    assert mode_amplitude(e[50:], dt, w, zeta) == pytest.approx(
        amp * math.exp(-zeta * w * 50 * dt), rel=1e-9)
    with pytest.raises(ValueError):
        mode_amplitude([1.0], dt, w, zeta)
