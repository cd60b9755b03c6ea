# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Trajectory shaping against an independent reference.

The reference here is written separately from the module: each segment's
polynomial is found by solving its boundary conditions (the fields given at
both ends, as the controller interpolates), and the shaped curve is the sum
sum_i A_i x(t - t_i) evaluated directly.  The output's interpolation between
samples is the quintic through each pair of samples, again solved here.
"""
from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from trajectory_reference import (brought_to_rest, build, Curve, curves_of, planner_like,
                                  poly_through, quintic_between, shaped)

from zshaper_ros.core.analysis import residual_vibration
from zshaper_ros.core.design import design, design_modes
from zshaper_ros.core.plant import mode_amplitude, SpringParams, TwoMassPlant
from zshaper_ros.core.trajectory import (make_trajectory, shape_trajectory, to_ns, TrajectoryError,
                                         TrajectoryShaper)


SHAPERS = {
    'zv': design('zv', 2 * math.pi * 4.0),
    'ei2_damped': design('ei', 2 * math.pi * 3.0, zeta=0.05, humps=2),
    'two_modes': design_modes('zvd', [2 * math.pi * 4.0, 2 * math.pi * 1.7]),
}


# --------------------------------------------------------------------------
# exactness


# the quick loop runs every shaper with all three fields; fewer fields in the full suite
@pytest.mark.parametrize('fields', [pytest.param('p', marks=pytest.mark.slow),
                                    pytest.param('pv', marks=pytest.mark.slow), 'pva'])
@pytest.mark.parametrize('name', sorted(SHAPERS))
def test_samples_are_the_shaped_curve_and_the_quintic_follows_it(fields, name):
    shaper = SHAPERS[name]
    t, P, V, A = planner_like(fields=fields, first=0.1 if fields == 'pv' else 0.0)
    out = shape_trajectory(build(t, P, V, A), shaper)
    curves = curves_of(t, P, V, A)
    T = out.times_ns * 1e-9
    for j, c in enumerate(curves):
        for d, got in enumerate((out.positions, out.velocities, out.accelerations)):
            ref = np.array([shaped(c, shaper, tk, d) for tk in T])
            scale = max(1.0, float(np.max(np.abs(ref))))
            np.testing.assert_allclose(got[:, j], ref, rtol=0, atol=1e-9 * scale)
    move = np.ptp(P, axis=0)
    worst = 0.0
    for i in range(out.n_points - 1):
        for f in (0.13, 0.37, 0.5, 0.71, 0.93):
            tk = T[i] + f * (T[i + 1] - T[i])
            ref = np.array([shaped(c, shaper, tk) for c in curves])
            worst = max(worst, float(np.max(np.abs(quintic_between(out, i, tk) - ref) / move)))
    assert worst <= 1e-4


def test_linear_input_gets_points_around_its_kinks_and_stays_within_tolerance():
    shaper = SHAPERS['zv']
    t = np.array([0.0, 0.5, 1.0, 1.6])
    P = np.array([[0.0], [1.0], [1.0], [-0.5]])
    out = shape_trajectory(build(t, P), shaper)
    uniform = int(np.ceil((t[-1] + shaper.duration) / 0.01)) + 1
    assert out.n_points > uniform                       # refined where it kinks
    c = curves_of(t, P)[0]
    T = out.times_ns * 1e-9
    worst = 0.0
    for i in range(out.n_points - 1):
        for f in np.linspace(0.02, 0.98, 25):
            tk = T[i] + f * (T[i + 1] - T[i])
            worst = max(worst, abs(quintic_between(out, i, tk)[0] - shaped(c, shaper, tk)))
    assert worst <= 1e-4 * np.ptp(P)


def test_a_smooth_input_gets_no_points_beyond_the_spacing():
    # quintic segments through samples of one quintic are that quintic: no
    # derivative jumps inside, so nothing to refine between the ends
    shaper = SHAPERS['zv']
    t = np.linspace(0.0, 2.0, 41)
    s = t / 2.0
    P = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    V = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / 2.0
    A = (60 * s - 180 * s ** 2 + 120 * s ** 3) / 4.0
    out = shape_trajectory(make_trajectory(['j'], to_ns(t), P[:, None], V[:, None],
                                           A[:, None]), shaper)
    uniform = int(np.ceil((t[-1] + shaper.duration) / 0.01)) + 1
    assert out.n_points == uniform


@pytest.mark.parametrize('name', sorted(SHAPERS))
def test_duration_grows_by_the_shaper_and_the_ends_are_the_inputs(name):
    shaper = SHAPERS[name]
    t, P, V, A = planner_like(first=0.25)
    out = shape_trajectory(build(t, P, V, A), shaper, dt=0.02)
    tn = to_ns(t)
    assert out.times_ns[0] == tn[0]
    assert abs(out.times_ns[-1] - (tn[-1] + shaper.duration * 1e9)) <= 1.0
    np.testing.assert_array_equal(out.positions[0], P[0])
    np.testing.assert_array_equal(out.positions[-1], P[-1])
    np.testing.assert_array_equal(out.velocities[-1], 0.0)
    steps = np.diff(out.times_ns)
    assert np.all(steps > 0) and np.all(steps <= 20_000_000)


def test_a_single_point_is_held():
    out = shape_trajectory(build(np.array([0.5]), np.array([[0.3, -0.2]])), SHAPERS['zv'])
    np.testing.assert_array_equal(out.positions, np.tile([0.3, -0.2], (out.n_points, 1)))
    assert out.times_ns[0] == to_ns(0.5)


@pytest.mark.slow        # 25 random trajectories against the reference
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), fields=st.sampled_from(['p', 'pv', 'pva']),
       n_points=st.integers(2, 7), dt=st.sampled_from([0.004, 0.01, 0.03]))
def test_random_trajectories_match_the_reference(seed, fields, n_points, dt):
    shaper = SHAPERS['ei2_damped']
    t, P, V, A = planner_like(n_joints=2, n_points=n_points, duration=0.6, fields=fields,
                              seed=seed)
    out = shape_trajectory(build(t, P, V, A), shaper, dt=dt)
    T = out.times_ns * 1e-9
    for j, c in enumerate(curves_of(t, P, V, A)):
        ref = np.array([shaped(c, shaper, tk) for tk in T])
        np.testing.assert_allclose(out.positions[:, j], ref, rtol=0, atol=1e-9)
        i = np.arange(out.n_points - 1)
        mid = 0.5 * (T[:-1] + T[1:])
        err = [abs(quintic_between(out, k, m)[j] - shaped(c, shaper, m)) for k, m in zip(i, mid)]
        assert max(err) <= 1e-4 * max(np.ptp(P[:, j]), 1e-12)


# --------------------------------------------------------------------------
# the plant sees the design's sensitivity


def _jtc_samples(curves_or_traj, times):
    return np.array([[c.at(tk) for c in curves_or_traj] for tk in times])


def _output_curves(out):
    T = out.times_ns * 1e-9
    return curves_of(T, out.positions, out.velocities, out.accelerations)


def _residual(command, dt, mode: SpringParams, settle_from):
    plant = TwoMassPlant(mode)
    pos, _ = plant.simulate(command, dt)
    dev = pos[settle_from:] - command[-1]
    return mode_amplitude(dev, dt, mode.omega_n, mode.zeta)


def test_each_joint_keeps_the_residual_the_sensitivity_curve_promises():
    # a two-mode robust shaper; the joints' modes sit near and between its
    # design frequencies, where the sensitivity curve is small but not nil
    shaper = design_modes('ei', [2 * math.pi * 4.0, 2 * math.pi * 2.5], humps=1)
    joint_hz = [4.0, 4.3, 2.5, 2.3]
    t, P, V, _ = planner_like(n_joints=4, n_points=9, duration=0.8, fields='pv', seed=4)
    out = shape_trajectory(build(t, P, V), shaper)
    dt = 1e-3
    end = t[-1] + shaper.duration
    times = np.arange(0.0, end + 2.0, dt)
    settle = int(np.ceil(end / dt)) + 1
    unshaped = _jtc_samples(curves_of(t, P, V), times)
    shaped_cmd = _jtc_samples(_output_curves(out), times)
    for j, hz in enumerate(joint_hz):
        mode = SpringParams(stiffness=(2 * math.pi * hz) ** 2)
        r0 = _residual(unshaped[:, j], dt, mode, settle)
        r1 = _residual(shaped_cmd[:, j], dt, mode, settle)
        promised = float(residual_vibration(shaper.amplitudes, shaper.times, mode.omega_n))
        assert r0 > 1e-3 * np.ptp(P[:, j])        # the move does excite the mode
        # a linear mode's residual is the unshaped one times V(omega): the
        # curve's promise, up to the plant's 1 kHz sampling
        assert r1 <= promised * r0 * 1.01 + 1e-5 * np.ptp(P[:, j]), (hz, r1, promised * r0)
        assert r1 >= promised * r0 * 0.99 - 1e-5 * np.ptp(P[:, j]), (hz, r1, promised * r0)


# --------------------------------------------------------------------------
# replacement


def _state(out, i):
    return out.positions[i], out.velocities[i], out.accelerations[i]


def _shaped_at(out, t_abs):
    """
    Return the exact state of a shaped output at absolute time (s).

    Exact state of a shaped output at absolute time (s): interpolate
    within the sample interval (the samples are exact, the interval tiny).
    """
    T = (out.start_ns + out.times_ns) * 1e-9
    i = int(np.searchsorted(T, t_abs, side='right')) - 1
    return i, T


@pytest.mark.parametrize('retune', [False, True])
def test_a_replacement_continues_the_shaped_output_and_is_exact(retune):
    H1 = SHAPERS['ei2_damped']
    H2 = design('zvd', 2 * math.pi * 3.2) if retune else H1
    t, P, V, A = planner_like(n_joints=2, n_points=10, duration=1.0, fields='pva', seed=7)
    shaper = TrajectoryShaper(dt=0.01)
    start1 = 5_000_000_000
    first = shaper.shape(build(t, P, V, A), H1, start1)
    old = curves_of(t, P, V, A, offset=start1 * 1e-9)
    # the new trajectory starts 0.43 s in, where the old input then is
    t_new = start1 + 430_000_000
    s_new = t_new * 1e-9
    states = [c.state(s_new) for c in old]
    t2 = np.array([0.0, 0.3, 0.7])
    P2 = np.array([[s[0] for s in states], [0.2, -0.4], [0.5, 0.1]])
    V2 = np.array([[s[1] for s in states], [0.3, 0.0], [0.0, 0.0]])
    A2 = np.array([[s[2] for s in states], [0.0, 0.0], [0.0, 0.0]])
    second = shaper.shape(build(t2, P2, V2, A2), H2, t_new)
    assert second.replaced and second.times_ns[0] == 0 and second.start_ns == t_new
    new = curves_of(t2, P2, V2, A2, offset=s_new)
    for j in range(2):
        u = old[j].then(s_new, new[j])
        u_a = brought_to_rest(old[j], s_new, max(H1.duration, H2.duration))
        # the continuation, point by point: H1 * u_a + H2 * (u - u_a)
        for k in range(second.n_points):
            tk = s_new + second.times_ns[k] * 1e-9
            for d, got in enumerate(_state(second, k)):
                ref = shaped(u_a, H1, tk, d) + shaped(u, H2, tk, d) - shaped(u_a, H2, tk, d)
                assert abs(got[j] - ref) <= 1e-8 * max(1.0, abs(ref)), (k, d)
        # continuous with the previous output at the switch
        for d, got in enumerate(_state(second, 0)):
            before = shaped(old[j], H1, s_new - 1e-9, d)
            assert abs(got[j] - before) <= 1e-5 * max(1.0, abs(before)), d
    assert second.end_ns == t_new + to_ns(0.7) + round(H2.duration * 1e9) or \
        abs(second.end_ns - (t_new + 0.7e9 + H2.duration * 1e9)) <= 1
    np.testing.assert_array_equal(second.positions[-1], P2[-1])
    assert first.end_ns > t_new


def test_a_replacement_whose_first_point_comes_later_is_bridged_as_the_controller_would():
    H = SHAPERS['zv']
    t, P, V, A = planner_like(n_joints=1, n_points=6, duration=1.0, fields='pva', seed=3)
    shaper = TrajectoryShaper()
    shaper.shape(build(t, P, V, A), H, 0)
    s_new = 0.55
    old = curves_of(t, P, V, A)[0]
    p, v, a = old.state(s_new)
    t2, P2, V2, A2 = (np.array([0.2, 0.6]), np.array([[0.9], [1.2]]), np.array([[0.1], [0.0]]),
                      np.array([[0.0], [0.0]]))
    second = shaper.shape(build(t2, P2, V2, A2), H, to_ns(s_new))
    bridge = Curve([(s_new, s_new + 0.2, poly_through(s_new, s_new + 0.2, [p, v, a],
                                                      [0.9, 0.1, 0.0]))], p, 0.9)
    u = old.then(s_new, bridge).then(s_new + 0.2, curves_of(t2, P2, V2, A2, offset=s_new)[0])
    T = s_new + second.times_ns * 1e-9
    ref = np.array([shaped(u, H, tk) for tk in T])
    np.testing.assert_allclose(second.positions[:, 0], ref, rtol=0, atol=1e-9)
    for d, got in enumerate(_state(second, 0)):
        assert abs(got[0] - shaped(old, H, s_new - 1e-9, d)) <= 1e-5


def test_after_the_previous_one_ended_a_trajectory_starts_afresh():
    H = SHAPERS['zv']
    t, P, V, A = planner_like(n_joints=1, n_points=4, fields='pv')
    shaper = TrajectoryShaper()
    first = shaper.shape(build(t, P, V, A), H, 0)
    again = shaper.shape(build(t, P, V, A), H, first.end_ns)
    assert not again.replaced
    np.testing.assert_array_equal(again.positions, first.positions)


def test_a_replacement_may_list_the_joints_in_another_order():
    H = SHAPERS['zv']
    t, P, V, A = planner_like(n_joints=2, n_points=5, fields='pva', seed=2)
    shaper = TrajectoryShaper()
    shaper.shape(build(t, P, V, A, names=['a', 'b']), H, 0)
    mid = to_ns(0.4)
    old = curves_of(t, P, V, A)
    st_ = [c.state(0.4) for c in old]
    P2 = np.array([[st_[1][0], st_[0][0]], [0.0, 0.0]])
    V2 = np.array([[st_[1][1], st_[0][1]], [0.0, 0.0]])
    A2 = np.array([[st_[1][2], st_[0][2]], [0.0, 0.0]])
    second = shaper.shape(build(np.array([0.0, 0.5]), P2, V2, A2, names=['b', 'a']), H, mid)
    assert second.joint_names == ('b', 'a')
    for d, got in enumerate(_state(second, 0)):
        np.testing.assert_allclose(got, [shaped(old[1], H, 0.4 - 1e-9, d),
                                         shaped(old[0], H, 0.4 - 1e-9, d)], atol=1e-5)


def test_long_chains_of_replacements_stay_small():
    # a retune at every replacement, every 0.1 s: each older design lives
    # while its input comes to rest (the longer duration) and then settles
    H1, H2 = SHAPERS['zv'], SHAPERS['ei2_damped']
    longest = max(H1.duration, H2.duration)
    shaper = TrajectoryShaper()
    t, P, V, A = planner_like(n_joints=1, n_points=30, duration=3.0, fields='pva')
    start, sizes = 0, []
    for k in range(60):
        out = shaper.shape(build(t, P, V, A), H1 if k % 2 else H2, start)
        start += 100_000_000
        sizes.append((len(shaper._last.epochs),
                      max(len(e.signal.knots) for e in shaper._last.epochs)))
    assert max(n for n, _ in sizes) <= math.ceil(2 * longest / 0.1) + 2
    assert max(k for _, k in sizes[30:]) <= max(k for _, k in sizes[:30])
    assert np.all(np.isfinite(out.positions))


# --------------------------------------------------------------------------
# rejections


GOOD = {'joint_names': ['a', 'b'], 'times_ns': [0, 500_000_000],
        'positions': [[0.0, 0.0], [1.0, 1.0]]}


@pytest.mark.parametrize('change,reason', [
    ({'joint_names': []}, 'no joint names'),
    ({'joint_names': ['a', 'a']}, 'repeated joint names: a'),
    ({'joint_names': ['a', '']}, 'empty joint name'),
    ({'joints': ['a', 'c']}, 'do not match the expected joints'),
    ({'times_ns': [], 'positions': []}, 'no points'),
    ({'times_ns': [0, 0]}, 'not strictly increasing between points 0 and 1'),
    ({'times_ns': [5, 3]}, 'not strictly increasing'),
    ({'times_ns': [-1, 3]}, 'negative'),
    ({'positions': [[0.0], [1.0, 1.0]]}, 'point 0: 1 positions for 2 joint names'),
    ({'positions': [[0.0, 0.0], []]}, 'point 1: 0 positions for 2 joint names'),
    ({'positions': None}, 'positions are required'),
    ({'velocities': [[0.0, 0.0, 0.0], []]}, 'point 0: 3 velocities for 2 joint names'),
    ({'accelerations': [[], [0.0]]}, 'point 1: 1 accelerations for 2 joint names'),
    ({'velocities': [[0.0, 0.0]]}, 'velocities given for 1 points'),
    ({'accelerations': [[0.0, 0.0], [0.0, 0.0]]}, 'point 0: accelerations without velocities'),
    ({'velocities': [[0.0, 0.0], [0.0, 0.5]]}, 'last point: velocity of joint b is not zero'),
    ({'effort': [[1.0, 1.0], []]}, 'effort is given'),
    ({'positions': [[0.0, math.nan], [1.0, 1.0]]}, 'point 0: positions must be finite'),
    ({'velocities': [[math.inf, 0.0], [0.0, 0.0]]}, 'point 0: velocities must be finite'),
    ({'accelerations': [[0.0, 0.0], [0.0, -math.inf]],
      'velocities': [[0.0, 0.0], [0.0, 0.0]]}, 'point 1: accelerations must be finite'),
])
def test_every_refusal_says_why(change, reason):
    with pytest.raises(TrajectoryError, match=reason.replace('(', r'\(')):
        make_trajectory(**{**GOOD, **change})


def test_valid_variants_pass():
    make_trajectory(**GOOD)
    make_trajectory(**GOOD, velocities=[[], [0.0, 0.0]], joints=['b', 'a'])
    make_trajectory(**GOOD, velocities=[[0.1, 0.2], [1e-9, 0.0]],
                    accelerations=[[0.0, 0.0], []])


def test_a_replacement_with_other_joints_is_refused():
    shaper = TrajectoryShaper()
    shaper.shape(make_trajectory(**GOOD), SHAPERS['zv'], 0)
    other = make_trajectory(['a', 'c'], [0, 100], [[0, 0], [1, 1]])
    with pytest.raises(TrajectoryError, match='differ from those of the trajectory still'):
        shaper.shape(other, SHAPERS['zv'], 100_000_000)
    # once it has ended, other joints are fine
    shaper.shape(other, SHAPERS['zv'], 10_000_000_000)


def test_a_replacement_that_starts_elsewhere_jumps_by_the_first_impulses_share():
    H = SHAPERS['ei2_damped']
    t, P, V, A = planner_like(n_joints=1, n_points=6, duration=1.0, fields='pva', seed=5)
    shaper = TrajectoryShaper()
    shaper.shape(build(t, P, V, A), H, 0)
    old = curves_of(t, P, V, A)[0]
    s_new = 0.5
    p, _, _ = old.state(s_new)
    t2, P2 = np.array([0.0, 0.4]), np.array([[p + 0.2], [p + 0.5]])
    second = shaper.shape(build(t2, P2, np.zeros((2, 1)), np.zeros((2, 1))), H, to_ns(s_new))
    before = shaped(old, H, s_new - 1e-9)
    assert second.positions[0, 0] == pytest.approx(before + H.amplitudes[0] * 0.2, abs=1e-6)
    u = old.then(s_new, curves_of(t2, P2, np.zeros((2, 1)), np.zeros((2, 1)), offset=s_new)[0])
    T = s_new + second.times_ns * 1e-9
    np.testing.assert_allclose(second.positions[:, 0], [shaped(u, H, tk) for tk in T],
                               rtol=0, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), switch=st.floats(0.05, 1.4), bridge=st.booleans(),
       retune=st.booleans())
def test_random_replacements_are_continuous(seed, switch, bridge, retune):
    H1 = SHAPERS['ei2_damped']
    H2 = SHAPERS['zv'] if retune else H1
    t, P, V, A = planner_like(n_joints=2, n_points=6, duration=1.0, fields='pva', seed=seed)
    shaper = TrajectoryShaper()
    shaper.shape(build(t, P, V, A), H1, 0)
    old = curves_of(t, P, V, A)
    s_new = to_ns(switch) * 1e-9
    rng = np.random.default_rng(seed)
    if bridge:      # any first point, reached by the controller-style bridge
        t2 = np.array([0.15, 0.5])
        P2 = rng.uniform(-1, 1, (2, 2))
        V2 = np.vstack((rng.uniform(-1, 1, 2), np.zeros(2)))
    else:           # continuing the old input
        t2 = np.array([0.0, 0.5])
        states = [c.state(s_new) for c in old]
        P2 = np.array([[s[0] for s in states], rng.uniform(-1, 1, 2)])
        V2 = np.array([[s[1] for s in states], [0.0, 0.0]])
    A2 = np.zeros((2, 2))
    if not bridge:
        A2[0] = [s[2] for s in states]
    second = shaper.shape(build(t2, P2, V2, A2), H2, to_ns(s_new))
    assert second.replaced
    for j in range(2):
        for d, got in enumerate((second.positions, second.velocities, second.accelerations)):
            before = shaped(old[j], H1, s_new - 1e-9, d)
            assert abs(got[0, j] - before) <= 1e-5 * max(1.0, abs(before)), (j, d)
    np.testing.assert_array_equal(second.positions[-1], P2[-1])


def test_a_stream_of_short_trajectories_like_servo_sends_is_shaped_as_one_motion():
    # every 20 ms a two-point trajectory on a smooth reference r(t), ending
    # 50 ms later while still moving; each replaces the one before
    H = SHAPERS['ei2_damped']

    def r(t, d=0):
        return [0.3 * np.sin(2 * t), 0.6 * np.cos(2 * t), -1.2 * np.sin(2 * t)][d]
    shaper = TrajectoryShaper()
    with pytest.raises(TrajectoryError, match='not zero'):
        make_trajectory(['a'], [0, 50_000_000], [[0.0], [0.1]], [[0.0], [1.0]])
    u, outs = None, []
    for k in range(25):
        t0 = 0.02 * k
        tt = np.array([0.0, 0.05])
        P = np.array([[r(t0)], [r(t0 + 0.05)]])
        V = np.array([[r(t0, 1)], [r(t0 + 0.05, 1)]])
        A = np.array([[r(t0, 2)], [r(t0 + 0.05, 2)]])
        traj = make_trajectory(['a'], to_ns(tt), P, V, A, allow_end_velocity=True)
        out = shaper.shape(traj, H, to_ns(t0))
        assert out.replaced == (k > 0)
        piece = curves_of(tt, P, V, A, offset=t0)[0]
        if k:
            prev = u
            for d, got in enumerate((out.positions, out.velocities, out.accelerations)):
                assert got[0, 0] == pytest.approx(shaped(prev, H, t0 - 1e-9, d), abs=1e-6), d
        u = piece if u is None else u.then(t0, piece)
        outs.append(out)
    last = outs[-1]
    T = last.start_ns * 1e-9 + last.times_ns * 1e-9
    np.testing.assert_allclose(last.positions[:, 0], [shaped(u, H, tk) for tk in T], atol=1e-9)


def test_a_trajectory_too_long_for_the_spacing_is_refused_and_forgets_nothing():
    shaper = TrajectoryShaper(dt=1e-4)
    first = shaper.shape(build(np.array([0.0, 1.0]), np.array([[0.0], [1.0]])),
                         SHAPERS['zv'], 0)
    hours = build(np.array([0.0, 7200.0]), np.array([[0.0], [1.0]]))
    with pytest.raises(TrajectoryError, match='raise trajectory_dt'):
        shaper.shape(hours, SHAPERS['zv'], 0)
    assert shaper.executing_until_ns == first.end_ns
