# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
An independent reference for trajectory shaping, shared by the trajectory tests.

Each segment's polynomial is found by solving its boundary conditions (the
fields given at both ends, as the controller interpolates), and a shaped
curve is the sum sum_i A_i x(t - t_i) evaluated directly; the output's
interpolation between samples is the quintic through each pair of samples,
again solved here.  :func:`continued` and :class:`Chain` build the input and
the superposition of a chain of replacements the same way.
"""
from __future__ import annotations

import math

import numpy as np

from zshaper_ros.core.trajectory import make_trajectory, to_ns

__all__ = ['Curve', 'poly_through', 'shaped', 'brought_to_rest', 'quintic_between',
           'planner_like', 'build', 'curves_of', 'continued', 'Chain']


# --------------------------------------------------------------------------
# the reference

def poly_through(t0, t1, start, end):
    """
    Return the polynomial matching derivatives ``start`` at t0 and ``end`` at t1.

    numpy.polyval order, in t - t0; the same number of derivatives at each end.
    """
    n = len(start)
    deg = 2 * n - 1
    rows, rhs = [], []
    for at, vals in ((0.0, start), (t1 - t0, end)):
        for d, val in enumerate(vals):
            row = np.zeros(deg + 1)
            for m in range(d, deg + 1):
                row[deg - m] = math.factorial(m) / math.factorial(m - d) * at ** (m - d)
            rows.append(row)
            rhs.append(val)
    return np.linalg.solve(np.array(rows), np.array(rhs))


class Curve:
    """
    Scalar piecewise-polynomial reference: pieces (t0, t1, poly).

    Held at ``before`` before the first piece and ``after`` after the last.
    """

    def __init__(self, pieces, before, after):
        self.pieces, self.before, self.after = pieces, before, after

    @classmethod
    def jtc(cls, times, pos, vel=None, acc=None, offset=0.0):
        """Return one joint of a trajectory, each segment from the fields both its ends have."""
        pieces = []
        for k in range(len(times) - 1):
            fields = [pos]
            if vel is not None and vel[k] is not None and vel[k + 1] is not None:
                fields.append(vel)
                if acc is not None and acc[k] is not None and acc[k + 1] is not None:
                    fields.append(acc)
            start = [f[k] for f in fields]
            end = [f[k + 1] for f in fields]
            t0, t1 = offset + times[k], offset + times[k + 1]
            pieces.append((t0, t1, poly_through(t0, t1, start, end)))
        return cls(pieces, pos[0], pos[-1])

    def at(self, t, d=0):
        if not self.pieces or t < self.pieces[0][0]:
            return self.before if d == 0 else 0.0
        for t0, t1, c in self.pieces:
            if t0 <= t < t1:
                return float(np.polyval(np.polyder(c, d) if d else c, t - t0))
        return self.after if d == 0 else 0.0

    def state(self, t):
        """Left limits (position, velocity, acceleration) at t."""
        for t0, t1, c in self.pieces:
            if t0 < t <= t1:
                return [float(np.polyval(np.polyder(c, d) if d else c, t - t0))
                        for d in range(3)]
        return [self.at(t), 0.0, 0.0] if t <= self.pieces[0][0] else [self.after, 0.0, 0.0]

    def then(self, t, other):
        """Return this curve until t, then ``other``."""
        pieces = [(t0, min(t1, t), c) for t0, t1, c in self.pieces if t0 < t]
        if pieces and pieces[-1][1] < t:
            pieces.append((pieces[-1][1], t, np.array([self.after])))
        return Curve(pieces + [p for p in other.pieces if p[0] >= t],
                     self.before, other.after)


def shaped(curve, shaper, t, d=0):
    return sum(A * curve.at(t - ti, d) for A, ti in zip(shaper.amplitudes, shaper.times))


def brought_to_rest(curve, at, over):
    """
    Return the curve until ``at``, then a quintic from its state there to rest.

    At p + v T/2 + a T^2/12 over T = ``over``.
    """
    p, v, a = curve.state(at)
    end = p + v * over / 2 + a * over ** 2 / 12
    stop = Curve([(at, at + over, poly_through(at, at + over, [p, v, a], [end, 0.0, 0.0]))],
                 p, end)
    return curve.then(at, stop)


def quintic_between(shaped_traj, i, t):
    """Return the output's quintic through samples i and i+1, at time t (s)."""
    T = shaped_traj.times_ns * 1e-9
    P, V, A = shaped_traj.positions, shaped_traj.velocities, shaped_traj.accelerations
    out = []
    for j in range(P.shape[1]):
        c = poly_through(T[i], T[i + 1], [P[i, j], V[i, j], A[i, j]],
                          [P[i + 1, j], V[i + 1, j], A[i + 1, j]])
        out.append(np.polyval(c, t - T[i]))
    return np.array(out)


# --------------------------------------------------------------------------
# trajectories like planners send

def planner_like(n_joints=3, n_points=12, duration=1.2, fields='pv', seed=1, first=0.0):
    """
    Return a smooth rest-to-rest move per joint, sampled at uneven times.

    Fields 'p' (positions), 'pv' (+ velocities, as MoveIt sends), 'pva'.
    """
    rng = np.random.default_rng(seed)
    u = np.sort(np.concatenate(([0.0, 1.0], rng.uniform(0.05, 0.95, n_points - 2))))
    t = to_ns(first + duration * u) * 1e-9       # times as a message carries them
    u = (t - first) / duration
    dist = rng.uniform(-1.5, 1.5, n_joints)
    start = rng.uniform(-1.0, 1.0, n_joints)
    s = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
    ds = (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / duration
    dds = (60 * u - 180 * u ** 2 + 120 * u ** 3) / duration ** 2
    P = start + s[:, None] * dist
    V = ds[:, None] * dist if 'v' in fields else None
    A = dds[:, None] * dist if 'a' in fields else None
    return t, P, V, A


def build(t, P, V=None, A=None, names=None):
    names = names or [f'joint_{j + 1}' for j in range(P.shape[1])]
    return make_trajectory(names, to_ns(t), P, V, A)


def curves_of(t, P, V=None, A=None, offset=0.0):
    return [Curve.jtc(t, P[:, j], None if V is None else V[:, j],
                      None if A is None else A[:, j], offset) for j in range(P.shape[1])]


def continued(u, at, t2, P2, V2=None, A2=None):
    """
    Return one joint's input ``u`` until ``at`` (s), then a new trajectory.

    Times ``t2`` from ``at``, per point values or None; bridged from the state
    of ``u`` there to its first point with the fields that point has, as the
    controller interpolates before a trajectory's first point.
    """
    new = Curve.jtc(t2, P2, V2, A2, offset=at)
    if t2[0] <= 0.0:
        return u.then(at, new)
    p, v, a = u.state(at)
    start, end = [p], [P2[0]]
    if V2 is not None and V2[0] is not None:
        start.append(v)
        end.append(V2[0])
        if A2 is not None and A2[0] is not None:
            start.append(a)
            end.append(A2[0])
    t1 = at + t2[0]
    bridge = Curve([(at, t1, poly_through(at, t1, start, end))], p, P2[0])
    return u.then(at, bridge).then(t1, new)


class Chain:
    """
    Superposition reference of a chain of replacements, for one joint.

    Epochs ``(H_k, u_k)``, output sum_k H_k * (u_k - u_(k-1)).  A replacement
    with the same design continues the newest input; with another design the
    newest input is brought to rest over the longer of the two durations and
    a new epoch starts (never merged: the reference keeps every epoch).
    """

    def __init__(self, H, u):
        self.epochs = [(H, u)]

    def replace(self, H, at, t2, P2, V2=None, A2=None):
        H_last, u_last = self.epochs[-1]
        u = continued(u_last, at, t2, P2, V2, A2)
        same = (np.array_equal(H.amplitudes, H_last.amplitudes)
                and np.array_equal(H.times, H_last.times))
        if same:
            self.epochs[-1] = (H, u)
        else:
            over = max(H_last.duration, H.duration, 1e-3)
            self.epochs[-1] = (H_last, brought_to_rest(u_last, at, over))
            self.epochs.append((H, u))

    def at(self, t, d=0):
        total, below = 0.0, None
        for H, u in self.epochs:
            total += shaped(u, H, t, d)
            if below is not None:
                total -= shaped(below, H, t, d)
            below = u
        return total

    def end(self):
        """When the output stops moving: every term's input end plus its design's duration."""
        ends, below = [], None
        for H, u in self.epochs:
            for c in (u, below):
                if c is not None and c.pieces:
                    ends.append(c.pieces[-1][1] + H.duration)
            below = u
        return max(ends)
