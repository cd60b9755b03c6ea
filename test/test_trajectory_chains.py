# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Trajectory shaping: fields mixed per point, and chains of replacements with retunes.

The controller interpolates each segment with the fields present at both of
its ends; a planner that replans replaces trajectories again and again,
sometimes with another design in force.  Both are checked point by point
against the independent reference of test/trajectory_reference.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from trajectory_reference import Chain, continued, Curve, planner_like, poly_through, shaped
from zshaper_ros.core.design import design
from zshaper_ros.core.trajectory import (interpolate, jtc_curve, make_trajectory,
                                         shape_trajectory, to_ns, TrajectoryShaper)

ZV = design('zv', 2 * math.pi * 4.0)                       # 0.125 s
EI2 = design('ei', 2 * math.pi * 2.0, humps=2)            # 0.75 s
ZVD = design('zvd', 2 * math.pi * 3.2)                     # 0.3125 s

# --------------------------------------------------------------------------
# fields mixed per point

#: per point: which fields it has (p always)
FIELDS = ['pva', 'pv', 'pva', 'pva', 'p', 'pva', 'pv', 'pva']


def _mixed(seed=4, n_joints=2):
    rng = np.random.default_rng(seed)
    n = len(FIELDS)
    t = to_ns(np.cumsum(np.concatenate(([0.0], rng.uniform(0.15, 0.3, n - 1))))) * 1e-9
    P = rng.uniform(-1.0, 1.0, (n, n_joints))
    V = rng.uniform(-2.0, 2.0, (n, n_joints))
    A = rng.uniform(-5.0, 5.0, (n, n_joints))
    V[-1] = 0.0
    vel = [list(V[i]) if 'v' in f else [] for i, f in enumerate(FIELDS)]
    acc = [list(A[i]) if 'a' in f else [] for i, f in enumerate(FIELDS)]
    traj = make_trajectory([f'j{j}' for j in range(n_joints)], to_ns(t), P, vel, acc)
    curves = [Curve.jtc(t, P[:, j], [V[i, j] if 'v' in f else None for i, f in enumerate(FIELDS)],
                        [A[i, j] if 'a' in f else None for i, f in enumerate(FIELDS)])
              for j in range(n_joints)]
    return traj, t, curves


def test_each_segment_is_interpolated_with_the_fields_both_its_ends_have():
    traj, t, curves = _mixed()
    # inside every segment, and just after each point
    ts = np.concatenate([np.linspace(t[k], t[k + 1], 9)[:-1] for k in range(len(t) - 1)])
    ts = np.concatenate((ts, t[:-1] + 1e-6, [t[-1] + 0.5]))
    P, V, A = interpolate(traj, to_ns(ts))
    for j, c in enumerate(curves):
        for d, got in enumerate((P, V, A)):
            ref = np.array([c.at(x, d) for x in to_ns(ts) * 1e-9])
            np.testing.assert_allclose(got[:, j], ref, rtol=1e-9, atol=1e-9, err_msg=f'd={d}')


def test_a_segment_whose_start_alone_has_accelerations_is_cubic():
    # segment 0 -> 1: accelerations at its start only.  A cubic through the
    # ends' positions and velocities has a constant third derivative and an
    # acceleration at the start that is not the one the point gives.
    traj, t, _ = _mixed()
    sig = jtc_curve(traj)
    assert np.all(sig.coeffs[0, 4:] == 0.0)
    _, _, A = interpolate(traj, [0])
    assert not np.allclose(A[0], traj.accelerations[0])
    # segment 2 -> 3 has them at both ends: quintic, matching them
    _, _, A2 = interpolate(traj, to_ns([t[2]]))
    np.testing.assert_allclose(A2[0], traj.accelerations[2], rtol=1e-9)


@pytest.mark.parametrize('H', [ZV, EI2], ids=['zv', 'ei2'])
def test_a_mixed_trajectory_is_shaped_exactly(H):
    traj, t, curves = _mixed(seed=9)
    out = shape_trajectory(traj, H, dt=0.01)
    T = out.times_ns * 1e-9
    for j, c in enumerate(curves):
        for d, got in enumerate((out.positions, out.velocities, out.accelerations)):
            ref = np.array([shaped(c, H, x, d) for x in T])
            # the last sample is the last point at rest (exact up to rounding)
            np.testing.assert_allclose(got[:-1, j], ref[:-1], rtol=1e-8, atol=1e-8)


def test_before_its_first_point_the_controller_interpolates_from_its_state():
    # first point 0.4 s in: from the state at the first sample, with the
    # fields the first point has
    t = np.array([0.4, 1.0])
    # which fields each of the two points has: the first point's decide
    cases = {'p': ([[], [0.0]], None), 'pv': ([[0.5], []], None),
             'pva': ([[0.5], []], [[-1.0], []])}
    for fields, (V, A) in cases.items():
        P = np.array([[1.0], [2.0]])
        traj = make_trajectory(['j'], to_ns(t), P, V, A)
        before = (10.0, [0.2], [0.3], [0.7])
        sig = jtc_curve(traj, 10.0, before)
        ref0 = Curve([(0.0, 1e-9, np.array([0.2]))], 0.2, 0.2)
        ref0.state = lambda at: [0.2, 0.3, 0.7]
        ref = continued(ref0, 10.0, t, P[:, 0], [v[0] if v else None for v in V],
                        None if A is None else [a[0] if a else None for a in A])
        for x in np.linspace(10.0, 11.2, 25):
            got = sig.evaluate([x])
            for d in range(3):
                assert got[d][0, 0] == pytest.approx(ref.at(x, d), abs=1e-9), (fields, x, d)


# --------------------------------------------------------------------------
# chains of replacements

def _piece(seed, n_joints, first):
    t, P, V, A = planner_like(n_joints=n_joints, n_points=7, duration=0.9, fields='pva',
                              seed=seed, first=first)
    return t, P, V, A


#: designs of the successive trajectories of a chain (the first, then each replacement)
CHAINS = {
    'zv_ei2_third': [ZV, EI2, EI2, ZV],        # the third replacement after ZV -> EI
    'ei2_zv_shorter': [EI2, ZV, ZV, ZV],       # a retune to a shorter design
    'both_ways': [ZV, EI2, ZV, ZVD, EI2, ZV],
    'same_design': [ZVD, ZVD, ZVD, ZVD],
}


# the quick loop runs the chain that goes both ways; the others run in the full suite
@pytest.mark.parametrize('name', [
    pytest.param(n, marks=() if n == 'both_ways' else pytest.mark.slow) for n in sorted(CHAINS)])
@pytest.mark.parametrize('bridge', [False, True], ids=['at_once', 'bridged'])
def test_a_chain_of_replacements_is_the_superposition_point_by_point(name, bridge):
    designs = CHAINS[name]
    n_joints = 2
    shaper = TrajectoryShaper(dt=0.01)
    start_ns = 2_000_000_000
    t, P, V, A = _piece(1, n_joints, 0.0)
    out = shaper.shape(make_trajectory(['a', 'b'], to_ns(t), P, V, A), designs[0], start_ns)
    chains = [Chain(designs[0], Curve.jtc(t, P[:, j], V[:, j], A[:, j], start_ns * 1e-9))
              for j in range(n_joints)]
    switches = [0.23, 0.5, 0.6, 0.31, 0.12]   # the third: after the first input settled
    for k, H in enumerate(designs[1:]):
        at_ns = start_ns + to_ns(switches[k])
        at = at_ns * 1e-9
        t2, P2, V2, A2 = _piece(10 + k, n_joints, 0.1 if bridge else 0.0)
        if not bridge:        # the planner starts from where the input is
            for j in range(n_joints):
                P2[0, j], V2[0, j], A2[0, j] = chains[j].epochs[-1][1].state(at)
        for j in range(n_joints):
            chains[j].replace(H, at, t2, P2[:, j], V2[:, j], A2[:, j])
        out = shaper.shape(make_trajectory(['a', 'b'], to_ns(t2), P2, V2, A2), H, at_ns)
        assert out.replaced and out.start_ns == at_ns
        T = at + out.times_ns * 1e-9
        for j, chain in enumerate(chains):
            for d, got in enumerate((out.positions, out.velocities, out.accelerations)):
                ref = np.array([chain.at(x, d) for x in T])
                scale = 1.0 + np.max(np.abs(ref))
                err = np.abs(got[:, j] - ref)
                assert np.max(err) <= 1e-8 * scale, (k, j, d, int(np.argmax(err)),
                                                     float(np.max(err)))
        # it ends when the last term stops moving, not earlier
        assert abs(out.end_ns * 1e-9 - max(c.end() for c in chains)) <= 2e-9
        start_ns = at_ns


def test_a_chain_is_continuous_at_every_switch():
    # replacements that start from where the input is: the shaped output
    # goes on without a jump in position, velocity or acceleration
    shaper = TrajectoryShaper(dt=0.005)
    t, P, V, A = _piece(3, 1, 0.0)
    prev = shaper.shape(make_trajectory(['a'], to_ns(t), P, V, A), ZV, 0)
    chain = Chain(ZV, Curve.jtc(t, P[:, 0], V[:, 0], A[:, 0]))
    at_ns = 0
    for k, H in enumerate([EI2, ZV, ZVD, EI2]):
        at_ns += to_ns(0.2)
        at = at_ns * 1e-9
        t2, P2, V2, A2 = _piece(20 + k, 1, 0.0)
        P2[0, 0], V2[0, 0], A2[0, 0] = chain.epochs[-1][1].state(at)
        chain.replace(H, at, t2, P2[:, 0], V2[:, 0], A2[:, 0])
        out = shaper.shape(make_trajectory(['a'], to_ns(t2), P2, V2, A2), H, at_ns)
        i = int(np.searchsorted(prev.start_ns + prev.times_ns, at_ns, side='right')) - 1
        # the previous output's quintic at the switch vs the new first point
        T0, T1 = (prev.start_ns + prev.times_ns[i:i + 2]) * 1e-9
        h = T1 - T0
        s = at - T0
        ends = [(prev.positions[m, 0], prev.velocities[m, 0], prev.accelerations[m, 0])
                for m in (i, i + 1)]
        c = poly_through(0.0, h, list(ends[0]), list(ends[1]))
        for d in range(3):
            before = np.polyval(np.polyder(c, d) if d else c, s)
            now = (out.positions, out.velocities, out.accelerations)[d][0, 0]
            assert abs(now - before) <= 1e-4 * (1 + abs(before)), (k, d, now, before)
        prev = out
