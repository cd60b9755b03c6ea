# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Shaping whole joint trajectories (pure numpy, no ROS).

A ``trajectory_msgs/msg/JointTrajectory`` is read the way ros2_controllers'
joint_trajectory_controller (JTC) interpolates it (linear, cubic or quintic
segments, by the fields present at both ends of each), and that curve ``x(t)``
is shaped exactly, ``y(t) = sum_i A_i x(t - t_i)``, then sampled every ``dt``
with positions, velocities and accelerations, refined where JTC's quintics
could miss ``y``.  :func:`make_trajectory` validates like JTC (and more);
:class:`TrajectoryShaper` continues a trajectory still executing
("Replacement").  doc/design.md ("Whole joint trajectories") explains the
sampling, the refinement, replacement and validation.

Times are integer nanoseconds where they are message times (``time_from_start``,
stamps) and float seconds inside.
"""
from __future__ import annotations

import array
from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

from .design import Shaper

__all__ = [
    'TrajectoryError', 'Trajectory', 'ShapedTrajectory', 'TrajectoryShaper',
    'make_trajectory', 'shape_trajectory', 'interpolate', 'jtc_curve', 'to_ns',
    'DEFAULT_DT', 'DEFAULT_TOLERANCE',
]

NS = 1_000_000_000
DEFAULT_DT = 0.01           # s, output spacing (the `trajectory_dt` parameter's default)
DEFAULT_TOLERANCE = 1e-4    # of each joint's move
#: JTC refuses a last point whose velocity exceeds float's epsilon
#: (``allow_nonzero_velocity_at_trajectory_end`` false, its default)
END_VELOCITY_EPS = float(np.finfo(np.float32).eps)
#: intervals are never bisected below this (ns)
MIN_INTERVAL_NS = 2_000
#: the most points a shaped trajectory may have (at trajectory_dt)
MAX_POINTS = 1_000_000


class TrajectoryError(ValueError):
    """A trajectory that is refused; the message says why."""


def to_ns(seconds) -> np.ndarray:
    """Seconds to integer nanoseconds (rounded), as int64."""
    return np.round(np.asarray(seconds, dtype=float) * NS).astype(np.int64)


# --------------------------------------------------------------------------
# the input


@dataclass(frozen=True)
class Trajectory:
    """
    A validated trajectory: times, positions, velocities and accelerations.

    ``times_ns``: time_from_start, int64, strictly increasing, >= 0;
    ``positions``/``velocities``/``accelerations``: points x joints, zeros
    where a point has no such field; and which points have velocities and
    accelerations.
    """

    joint_names: tuple
    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    has_velocities: np.ndarray
    has_accelerations: np.ndarray

    @property
    def n_points(self) -> int:
        return len(self.times_ns)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def reordered(self, names: Sequence[str]) -> 'Trajectory':
        """Return the same trajectory with its joints in the order ``names``."""
        idx = [self.joint_names.index(n) for n in names]
        return Trajectory(tuple(names), self.times_ns, self.positions[:, idx],
                          self.velocities[:, idx], self.accelerations[:, idx],
                          self.has_velocities, self.has_accelerations)


def _rows(values, n_joints: int) -> np.ndarray:
    """
    Stack equally long rows into an array of float64.

    Rows that are all ``array.array('d')`` (what a message's float64[]
    fields are) are joined as bytes, about thirty times faster than numpy
    reading them one by one.
    """
    if all(type(v) is array.array and v.typecode == 'd' for v in values):
        return np.frombuffer(b''.join(values), dtype=np.float64).reshape(-1, n_joints)
    return np.array(values, dtype=float)


def _field(name: str, values, n_points: int, n_joints: int, required: bool):
    """(array points x joints with zeros where absent, mask of points that have it)."""
    out = np.zeros((n_points, n_joints))
    has = np.zeros(n_points, dtype=bool)
    if values is None:
        if required:
            raise TrajectoryError(f'{name} are required at every point')
        return out, has
    if isinstance(values, np.ndarray) and values.ndim == 2:
        values = list(values)
    if len(values) != n_points:
        raise TrajectoryError(f'{name} given for {len(values)} points, the trajectory has '
                              f'{n_points}')
    sizes = np.array([0 if v is None else len(v) for v in values], dtype=np.int64)
    wrong = (sizes != n_joints) & ((sizes != 0) | required)
    if wrong.any():
        i = int(np.argmax(wrong))
        raise TrajectoryError(f'point {i}: {sizes[i]} {name} for {n_joints} joint names')
    has = sizes == n_joints
    if not has.any():
        return out, has
    present = values if has.all() else [v for v, h in zip(values, has) if h]
    try:
        rows = _rows(present, n_joints)
    except (TypeError, ValueError):
        raise TrajectoryError(f'{name} are not numbers') from None
    finite = np.isfinite(rows).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(has)[np.argmin(finite)])
        raise TrajectoryError(f'point {i}: {name} must be finite (NaN or Inf given)')
    out[has] = rows
    return out, has


def make_trajectory(joint_names: Sequence[str], times_ns, positions, velocities=None,
                    accelerations=None, effort=None,
                    joints: Optional[Sequence[str]] = None,
                    allow_end_velocity: bool = False) -> Trajectory:
    """
    Validate a trajectory given as a message carries it and return it.

    ``times_ns``: time_from_start of each point (integer nanoseconds);
    ``positions``: one sequence per point; ``velocities``, ``accelerations``,
    ``effort``: None or one sequence per point, each empty or one value per
    joint.  ``joints``: the joints expected (any order), or None for any.
    ``allow_end_velocity``: accept a last point that still moves (JTC's
    ``allow_nonzero_velocity_at_trajectory_end``, which streaming senders
    such as MoveIt Servo need; the position is held after it all the same).
    Raises :class:`TrajectoryError` with the reason (doc/design.md, "Whole joint trajectories").
    """
    names = tuple(str(n) for n in joint_names)
    if not names:
        raise TrajectoryError('no joint names')
    if any(not n for n in names):
        raise TrajectoryError('empty joint name')
    if len(set(names)) != len(names):
        repeated = sorted({n for n in names if names.count(n) > 1})
        raise TrajectoryError(f"repeated joint names: {', '.join(repeated)}")
    if joints is not None and set(names) != set(joints):
        raise TrajectoryError(f'joints {list(names)} do not match the expected joints '
                              f'{list(joints)}')
    times = np.asarray(times_ns, dtype=np.int64).reshape(-1)
    n = len(times)
    if n == 0:
        raise TrajectoryError('no points')
    if times[0] < 0:
        raise TrajectoryError(f'time_from_start of point 0 is negative ({times[0] / NS:g} s)')
    steps = np.diff(times)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise TrajectoryError(f'time_from_start is not strictly increasing between points '
                              f'{i} and {i + 1} '
                              f'({times[i] / NS:.9g} s, {times[i + 1] / NS:.9g} s)')
    J = len(names)
    P, _ = _field('positions', positions, n, J, required=True)
    V, hv = _field('velocities', velocities, n, J, required=False)
    A, ha = _field('accelerations', accelerations, n, J, required=False)
    if effort is not None and any(e is not None and len(e) for e in effort):
        raise TrajectoryError('effort is given: it is not shaped (JTC accepts it only for an '
                              'effort command interface)')
    if np.any(ha & ~hv):
        i = int(np.argmax(ha & ~hv))
        raise TrajectoryError(f'point {i}: accelerations without velocities')
    if not allow_end_velocity and hv[-1] and np.any(np.abs(V[-1]) > END_VELOCITY_EPS):
        j = int(np.argmax(np.abs(V[-1]) > END_VELOCITY_EPS))
        raise TrajectoryError(f'last point: velocity of joint {names[j]} is not zero '
                              f'({V[-1, j]:g})')
    for arr in (times, P, V, A, hv, ha):
        arr.setflags(write=False)
    return Trajectory(names, times, P, V, A, hv, ha)


# --------------------------------------------------------------------------
# piecewise polynomials (what JTC interpolates)


def _segment_coeffs(P0, V0, A0, P1, V1, A1, T, has_vel, has_acc) -> np.ndarray:
    """
    Return power-basis coefficients of each segment, matching the ends' fields.

    Power-basis coefficients (segments x 6 x joints) in the local time of
    each segment of length ``T`` (s): quintic where ``has_acc`` (both ends
    have velocities and accelerations), cubic where only ``has_vel``, linear
    elsewhere -- each matching the ends' given fields.
    """
    m, J = P0.shape
    C = np.zeros((m, 6, J))
    T1 = T[:, None]
    T2, T3, T4, T5 = T1 ** 2, T1 ** 3, T1 ** 4, T1 ** 5
    d = P1 - P0
    C[:, 0] = P0
    lin = ~has_vel
    cub = has_vel & ~has_acc
    qui = has_acc
    if lin.any():
        C[lin, 1] = (d / T1)[lin]
    if cub.any():
        C[cub, 1] = V0[cub]
        C[cub, 2] = ((3.0 * d - (2.0 * V0 + V1) * T1) / T2)[cub]
        C[cub, 3] = ((-2.0 * d + (V0 + V1) * T1) / T3)[cub]
    if qui.any():
        C[qui, 1] = V0[qui]
        C[qui, 2] = 0.5 * A0[qui]
        C[qui, 3] = ((20.0 * d - (12.0 * V0 + 8.0 * V1) * T1 - (3.0 * A0 - A1) * T2)
                     / (2.0 * T3))[qui]
        C[qui, 4] = ((-30.0 * d + (16.0 * V0 + 14.0 * V1) * T1 + (3.0 * A0 - 2.0 * A1) * T2)
                     / (2.0 * T4))[qui]
        C[qui, 5] = ((12.0 * d - 6.0 * (V0 + V1) * T1 - (A0 - A1) * T2) / (2.0 * T5))[qui]
    return C


def _derivative_coeffs() -> np.ndarray:
    """D[r, m]: coefficient of s^(m - r) in the r-th derivative of s^m."""
    D = np.zeros((6, 6))
    for r in range(6):
        for m in range(r, 6):
            D[r, m] = math.factorial(m) / math.factorial(m - r)
    return D


_DERIV = _derivative_coeffs()
_ORDER = np.arange(6, dtype=float)
_CHUNK = 2048
#: q - r, clipped at 0 (where q < r, _DERIV is 0): the power of s in d^r/ds^r s^q
_LAG = np.maximum(np.arange(6)[None, :] - np.arange(6)[:, None], 0)


class _Signal:
    """
    A vector piecewise polynomial of time (one entry per joint).

    A vector (one entry per joint) piecewise polynomial of time (s):
    ``coeffs[k]`` on ``[knots[k], knots[k+1])`` in the local time
    ``t - knots[k]``; ``before`` is held before the first knot, ``after``
    from the last knot on (derivatives zero there).
    """

    def __init__(self, knots, coeffs, before, after):
        self.knots = np.asarray(knots, dtype=float)
        self.coeffs = np.asarray(coeffs, dtype=float).reshape(-1, 6, len(before))
        self.before = np.asarray(before, dtype=float)
        self.after = np.asarray(after, dtype=float)
        self._by_joint = np.ascontiguousarray(self.coeffs.transpose(0, 2, 1))

    @property
    def n_joints(self) -> int:
        return len(self.before)

    @classmethod
    def from_trajectory(cls, traj: Trajectory, offset: float = 0.0) -> '_Signal':
        t = offset + traj.times_ns * 1e-9
        P, V, A = traj.positions, traj.velocities, traj.accelerations
        hv = traj.has_velocities[:-1] & traj.has_velocities[1:]
        ha = traj.has_accelerations[:-1] & traj.has_accelerations[1:]
        C = _segment_coeffs(P[:-1], V[:-1], A[:-1], P[1:], V[1:], A[1:], np.diff(t), hv, ha)
        return cls(t, C, P[0], P[-1])

    def permuted(self, idx) -> '_Signal':
        return _Signal(self.knots, self.coeffs[:, :, idx], self.before[idx], self.after[idx])

    def state(self, x, left: bool = False, out: Optional[np.ndarray] = None) -> np.ndarray:
        """
        Return position, velocity and acceleration (len(x) x joints x 3) at times ``x``.

        Position, velocity, acceleration (len(x) x joints x 3) at times
        ``x``; right-continuous, or left limits with ``left``.  Worked in
        chunks: small temporaries are reused by the allocator, large ones
        cost a page fault per page every call.
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        J = self.n_joints
        n = len(x)
        if out is None:
            out = np.empty((n, J, 3))
        k = self.knots
        if len(k) < 2:
            first = k[0] if len(k) else np.inf
            below = (x <= first) if left else (x < first)
            out[:] = 0.0
            out[:, :, 0] = np.where(below[:, None], self.before, self.after)
            return out
        side = 'left' if left else 'right'
        for lo in range(0, n, _CHUNK):
            xx = x[lo:lo + _CHUNK]
            o = out[lo:lo + _CHUNK]
            seg = np.searchsorted(k, xx, side=side) - 1
            below = seg < 0
            above = (xx > k[-1]) if left else (xx >= k[-1])
            np.clip(seg, 0, len(k) - 2, out=seg)
            s = xx - k[seg]
            # basis (m, 6, 3): s^q and its first two derivatives, then one
            # product per point with the segment's (joints x 6) coefficients
            pw = np.empty((len(xx), 6))
            pw[:, 0] = 1.0
            pw[:, 1:] = s[:, None]
            np.cumprod(pw, axis=1, out=pw)
            S = np.zeros((len(xx), 6, 3))
            S[:, :, 0] = pw
            S[:, 1:, 1] = pw[:, :5] * _ORDER[1:]
            S[:, 2:, 2] = pw[:, :4] * (_ORDER[2:] * (_ORDER[2:] - 1.0))
            np.matmul(self._by_joint[seg], S, out=o)
            if below.any():
                o[below] = 0.0
                o[below, :, 0] = self.before
            if above.any():
                o[above] = 0.0
                o[above, :, 0] = self.after
        return out

    def evaluate(self, x, left: bool = False):
        """
        Return position, velocity and acceleration (each len(x) x joints) at times ``x``.

        Position, velocity, acceleration (each len(x) x joints) at times
        ``x``; right-continuous, or left limits with ``left``.
        """
        st = self.state(x, left)
        return st[:, :, 0], st[:, :, 1], st[:, :, 2]

    def derivatives(self, x, left: bool = False) -> np.ndarray:
        """
        Return every derivative order 0..5 (len(x) x 6 x joints) at times ``x``.

        Right-continuous, or left limits with ``left``.
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        J = self.n_joints
        out = np.zeros((len(x), 6, J))
        k = self.knots
        first = k[0] if len(k) else np.inf
        last = k[-1] if len(k) else np.inf
        below = (x <= first) if left else (x < first)
        above = ~below & ((x > last) if left else (x >= last))
        out[below, 0] = self.before
        out[above, 0] = self.after
        ii = np.flatnonzero(~below & ~above)
        if len(ii) and len(k) >= 2:
            seg = np.searchsorted(k, x[ii], side='left' if left else 'right') - 1
            seg = np.clip(seg, 0, len(k) - 2)
            c = self.coeffs[seg]                                   # (m, 6, J)
            s = x[ii] - k[seg]
            powers = s[:, None] ** _ORDER[None, :]                 # (m, 6)
            # W[m, r, q] = d^r/ds^r of s^q at s[m]: one product for every order
            W = _DERIV[None] * powers[:, _LAG]
            out[ii] = np.matmul(W, c)
        return out

    def jumps(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the knots and the jump of every derivative order 0..5 across each.

        (knots, jumps knots x 6 x joints): the jump of every derivative
        order 0..5 across each knot (holds before and after included).
        """
        k = self.knots
        return k.copy(), self.derivatives(k) - self.derivatives(k, left=True)

    def truncated(self, t: float) -> '_Signal':
        """
        Return the signal up to ``t``, held at its end value if it ended earlier.

        The signal up to ``t`` (the part from ``t`` on is dropped; the
        knots end at ``t``; a hold of the end value is appended if it ended
        before ``t``).
        """
        k, C = self.knots, self.coeffs
        if len(k) == 0 or t <= k[0]:
            return _Signal(np.zeros(0), np.zeros((0, 6, self.n_joints)), self.before,
                           self.before)
        if len(k) >= 2 and t <= k[-1]:
            m = int(np.searchsorted(k, t, side='left'))     # knots[m-1] < t <= knots[m]
            knots = np.concatenate((k[:m], [t]))
            return _Signal(knots, C[: m], self.before, self.after)
        # ends at or before t: hold the end value up to t
        hold = np.zeros((1, 6, self.n_joints))
        hold[0, 0] = self.after
        if t > k[-1]:
            return _Signal(np.concatenate((k, [t])), np.concatenate((C, hold)), self.before,
                           self.after)
        return _Signal(k, C, self.before, self.after)

    def appended(self, other: '_Signal') -> '_Signal':
        """Return this signal (ending where ``other`` starts) followed by ``other``."""
        if len(self.knots) == 0:
            return _Signal(other.knots, other.coeffs, self.before, other.after)
        if len(other.knots) == 0:
            return self
        assert other.knots[0] == self.knots[-1]
        return _Signal(np.concatenate((self.knots, other.knots[1:])),
                       np.concatenate((self.coeffs, other.coeffs)), self.before, other.after)

    def pruned(self, t: float) -> '_Signal':
        """Return the signal without the segments that end at or before ``t``."""
        k = self.knots
        if len(k) < 2 or k[1] > t:
            return self
        m = int(np.searchsorted(k, t, side='right')) - 1    # knots[m] <= t
        m = min(m, len(k) - 1)
        if m >= len(k) - 1:
            return _Signal(k[-1:], np.zeros((0, 6, self.n_joints)), self.after, self.after)
        return _Signal(k[m:], self.coeffs[m:], self.coeffs[m, 0], self.after)


def interpolate(traj: Trajectory, t_ns) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Interpolate ``traj`` at ``t_ns`` the way the joint trajectory controller does.

    JTC's interpolation of ``traj`` at ``t_ns`` (time_from_start, ns):
    positions, velocities, accelerations (len(t) x joints); the first point
    held before it, the last after it.
    """
    sig = _Signal.from_trajectory(traj)
    return sig.evaluate(np.asarray(t_ns, dtype=float) * 1e-9)


def jtc_curve(traj: Trajectory, start_s: float = 0.0, before=None) -> _Signal:
    """
    Return JTC's curve of ``traj`` started at ``start_s`` (s, any clock).

    ``before``: ``(t_s, positions, velocities, accelerations)``, the state
    when the controller first sampled the trajectory; until the first point
    the curve goes from it to the first point with the fields both have (the
    state has all three), as JTC interpolates there.  The result's
    ``evaluate(t)`` gives positions, velocities, accelerations at times ``t``
    (s); its last knot is the end.
    """
    sig = _Signal.from_trajectory(traj, float(start_s))
    if before is None:
        return sig
    t_b, p, v, a = before
    t0 = float(sig.knots[0])
    if not t_b < t0:
        return sig
    p, v, a = (np.asarray(x, dtype=float).reshape(1, -1) for x in (p, v, a))
    C = _segment_coeffs(p, v, a, traj.positions[:1], traj.velocities[:1],
                        traj.accelerations[:1], np.array([t0 - float(t_b)]),
                        traj.has_velocities[:1], traj.has_accelerations[:1])
    return _Signal([float(t_b), t0], C, p[0], traj.positions[0]).appended(sig)


# --------------------------------------------------------------------------
# quintic interpolation across a jump


def _hermite_error_bounds(n: int = 400) -> np.ndarray:
    """
    Return G[r], r = 0..5: error bounds of quintic Hermite interpolation.

    G[r], r = 0..5: the largest error of the quintic that matches value,
    slope and curvature at both ends of [0, 1] when interpolating
    ``(s - b)_+^r / r!`` (a unit jump of the r-th derivative at b), over b
    and s in [0, 1].
    """
    s = np.linspace(0.0, 1.0, n + 1)
    b = np.linspace(0.0, 1.0, n + 1)[1:-1]
    # quintic Hermite basis on [0, 1] for (f0, f0', f0'', f1, f1', f1'')
    M = np.array([[1, 0, 0, 0, 0, 0],
                  [0, 1, 0, 0, 0, 0],
                  [0, 0, 2, 0, 0, 0],
                  [1, 1, 1, 1, 1, 1],
                  [0, 1, 2, 3, 4, 5],
                  [0, 0, 2, 6, 12, 20]], dtype=float)
    Minv = np.linalg.inv(M)
    S = s[:, None] ** np.arange(6)[None, :]
    G = np.zeros(6)
    for r in range(6):
        fr = math.factorial(r)
        one = 1.0 - b                                         # (nb,)
        # values at 0 are 0 (b > 0); at 1: (1-b)^r/r!, ((1-b)^(r-1)/(r-1)!), ...
        ends = np.zeros((len(b), 6))
        for d in range(3):
            if r - d >= 0:
                ends[:, 3 + d] = one ** (r - d) / math.factorial(r - d)
        coef = ends @ Minv.T                                  # (nb, 6)
        interp = coef @ S.T                                   # (nb, ns)
        f = np.where(s[None, :] > b[:, None], (s[None, :] - b[:, None]), 0.0) ** r / fr
        if r == 0:
            f = (s[None, :] > b[:, None]).astype(float)
        G[r] = float(np.max(np.abs(interp - f)))
    return G


#: largest quintic interpolation error per unit jump of derivative 0..5 (times h^r)
HERMITE_JUMP_ERROR = _hermite_error_bounds()


# --------------------------------------------------------------------------
# shaping


@dataclass
class _Epoch:
    """
    One design in force and the input it shapes.

    The whole input for the newest design; for an older one, the input as it
    was when the design changed, brought to rest from there
    (:func:`_brought_to_rest`).
    """

    amplitudes: np.ndarray
    times: np.ndarray
    signal: Optional[_Signal] = None

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def same_design(self, other: '_Epoch') -> bool:
        return (np.array_equal(self.amplitudes, other.amplitudes)
                and np.array_equal(self.times, other.times))

    def moved(self, shift: float, idx) -> '_Epoch':
        s = self.signal.permuted(idx)
        return _Epoch(self.amplitudes, self.times,
                      _Signal(s.knots - shift, s.coeffs, s.before, s.after))


def _brought_to_rest(u: _Signal, at: float, state, over: float) -> _Signal:
    """
    Return ``u`` until ``at``, then brought to rest by a quintic over ``over`` s.

    ``u`` until ``at``, then the quintic from its state there (position,
    velocity, acceleration) to rest over ``over`` seconds, then held.

    The superposition ``H_old * u_a + H_new * (u - u_a)`` is exact for any
    ``u_a`` that equals ``u`` until the switch and comes to rest; stopping it
    smoothly instead of dead keeps the output's velocity and acceleration
    continuous at the switch (``u - u_a`` starts with zero value, slope and
    curvature), and each part stays vibration-free for its own design.
    """
    p, v, a = state
    end = p + v * over / 2.0 + a * over ** 2 / 12.0
    zero = np.zeros((1, len(p)))
    C = _segment_coeffs(p[None], v[None], a[None], end[None], zero, zero, np.array([over]),
                        np.array([True]), np.array([True]))
    head = u.truncated(at)
    if len(head.knots) == 0:
        head = _Signal([at], np.zeros((0, 6, len(p))), u.before, u.before)
    return head.appended(_Signal([at, at + over], C, p, end))


def _evaluate(epochs: list, t: np.ndarray):
    """
    Evaluate the shaped curve at times ``t`` (s): positions, velocities, accelerations.

    The shaped curve sum_k H_k * (u_k - u_(k-1)) at times ``t`` (s):
    positions, velocities, accelerations (``u_k`` the input of epoch k).
    """
    t = np.asarray(t, dtype=float)
    J = epochs[-1].signal.n_joints
    n = len(t)
    total = np.zeros((n, J, 3))
    part = np.empty((n, J, 3))
    lower = np.empty((n, J, 3))
    below = None
    for ep in epochs:
        for A, ti in zip(ep.amplitudes.tolist(), ep.times.tolist()):
            args = t - ti
            ep.signal.state(args, out=part)
            if below is not None:
                part -= below.state(args, out=lower)
            part *= A
            total += part
        below = ep.signal
    return total[:, :, 0].copy(), total[:, :, 1].copy(), total[:, :, 2].copy()


def _refine(nodes_ns: np.ndarray, epochs: list, tol: np.ndarray, rounds: int = 40) -> np.ndarray:
    """
    Refine ``nodes_ns`` until quintics through the samples are within ``tol``.

    Bisect the intervals between ``nodes_ns`` where the jumps of the
    shaped curve's derivatives could move a quintic through exact samples by
    more than ``tol`` (per joint); returns the refined nodes.
    """
    J = epochs[-1].signal.n_joints
    G = HERMITE_JUMP_ERROR
    nodes = nodes_ns
    h_max = float(np.max(np.diff(nodes))) * 1e-9
    g_max = G * h_max ** np.arange(6)
    # every breakpoint: a knot of an epoch's input (or of the one below it)
    # delayed by one of the epoch's impulses, weighted by its amplitude
    mags, bps, amps, which = [], [], [], []
    base = 0
    seen = {}
    below = None
    for ep in epochs:
        for sig in (ep.signal, below):
            if sig is None:
                continue
            if id(sig) not in seen:
                knots, jmp = sig.jumps()
                mag = np.abs(jmp)
                mag[:, 0] = 0.0   # a step of the input stays a step (refining cannot help)
                seen[id(sig)] = (knots, base)
                mags.append(mag)
                base += len(knots)
            knots, first = seen[id(sig)]
            bps.append((knots[None, :] + ep.times[:, None]).ravel())
            amps.append(np.repeat(np.abs(ep.amplitudes), len(knots)))
            which.append(np.tile(first + np.arange(len(knots)), len(ep.times)))
        below = ep.signal
    mag = np.concatenate(mags)                                 # (K, 6, J)
    per_knot = np.einsum('krj,r->kj', mag, g_max)              # bound per unit amplitude
    # at once, if possible: no interval of the longest length holds more
    # knots of one input than `crowd`, and all impulses of all epochs weigh
    # at most `weight` in all
    crowd = 0
    for knots, _ in seen.values():
        if len(knots):
            ends = np.searchsorted(knots, knots + h_max + 2e-9, side='right')
            crowd = max(crowd, int(np.max(ends - np.arange(len(knots)))))
    weight = 2.0 * sum(float(np.sum(np.abs(ep.amplitudes))) for ep in epochs)
    if np.all(crowd * weight * np.max(per_knot, axis=0, initial=0.0) <= tol):
        return nodes
    bp = np.concatenate(bps) * NS                              # ns, float
    amp = np.concatenate(amps)
    which = np.concatenate(which)
    # first, per breakpoint, the bound for the longest interval: most
    # intervals pass it (any cubic or quintic input at the usual spacing)
    wide = amp[:, None] * per_knot[which]                      # (B, J)
    order = np.argsort(bp, kind='stable')
    bp, amp, which, wide = bp[order], amp[order], which[order], wide[order]
    cs = np.vstack((np.zeros((1, J)), np.cumsum(wide, axis=0)))
    lo = np.searchsorted(bp, nodes[:-1] - 1.0, side='right')
    hi = np.searchsorted(bp, nodes[1:] + 1.0, side='right')
    doubtful = np.any(cs[hi] - cs[lo] > tol[None, :], axis=1)
    if not doubtful.any():
        return nodes
    near = np.zeros(len(bp) + 1, dtype=int)
    np.add.at(near, lo[doubtful], 1)
    np.add.at(near, hi[doubtful], -1)
    sel = np.cumsum(near)[:-1] > 0
    bp = bp[sel]
    wt = (amp[sel, None, None] * mag[which[sel]]).reshape(len(bp), 6 * J)
    cs = np.vstack((np.zeros((1, wt.shape[1])), np.cumsum(wt, axis=0)))
    for _ in range(rounds):
        # a jump at a node belongs to the interval that ends there (the
        # node's samples are right limits); one within a nanosecond of a
        # node, to both
        lo = np.searchsorted(bp, nodes[:-1] - 1.0, side='right')
        hi = np.searchsorted(bp, nodes[1:] + 1.0, side='right')
        S = (cs[hi] - cs[lo]).reshape(-1, 6, J)
        h = np.diff(nodes) * 1e-9
        hp = h[:, None] ** np.arange(6)[None, :]               # (m, 6)
        bound = np.einsum('mr,r,mrj->mj', hp, G, S)
        bad = np.flatnonzero(np.any(bound > tol[None, :], axis=1)
                             & (np.diff(nodes) >= 2 * MIN_INTERVAL_NS))
        if len(bad) == 0:
            break
        mid = (nodes[bad] + nodes[bad + 1]) // 2
        nodes = np.insert(nodes, bad + 1, mid)
    return nodes


@dataclass(frozen=True)
class ShapedTrajectory:
    """
    A shaped trajectory, ready to be a message.

    ``times_ns`` are time_from_start relative to ``start_ns`` (the stamp; 0 =
    start at receipt), every point has positions, velocities and accelerations.
    ``replaced`` tells whether it continues a trajectory that was still
    executing; ``end_ns`` is when it ends (on the same clock as ``start_ns``).
    """

    joint_names: tuple
    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    start_ns: int
    replaced: bool = False

    @property
    def end_ns(self) -> int:
        return int(self.start_ns + self.times_ns[-1])

    @property
    def n_points(self) -> int:
        return len(self.times_ns)


@dataclass
class _History:
    origin_ns: int
    joint_names: tuple
    epochs: list
    end_ns: int


class TrajectoryShaper:
    """
    Shaper of trajectories one after the other, continuing one still executing.

    Shapes trajectories one after the other, remembering the last one's
    input so that a trajectory arriving while the previous shaped one still
    executes continues it (doc/design.md, "Whole joint trajectories").

    ``dt``: output spacing (s); ``tolerance``: how closely (relative to each
    joint's move) JTC's quintic interpolation of the output follows the
    exact shaped curve.
    """

    def __init__(self, dt: float = DEFAULT_DT, tolerance: float = DEFAULT_TOLERANCE):
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be a finite number > 0, got {dt!r}')
        if not (math.isfinite(tolerance) and tolerance > 0.0):
            raise ValueError(f'tolerance must be a finite number > 0, got {tolerance!r}')
        self.dt = dt
        self.tolerance = float(tolerance)
        self._last: Optional[_History] = None

    @property
    def dt(self) -> float:
        """Output spacing (s); a change applies from the next trajectory."""
        return self.dt_ns * 1e-9

    @dt.setter
    def dt(self, value: float) -> None:
        value = float(value)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f'dt must be a finite number > 0, got {value!r}')
        self.dt_ns = max(int(round(value * NS)), MIN_INTERVAL_NS)

    def reset(self) -> None:
        """Forget the previous trajectory (the next one starts afresh)."""
        self._last = None

    def saved(self) -> Optional[_History]:
        """Return what the shaper remembers (for :meth:`restore`)."""
        return self._last

    def restore(self, memory: Optional[_History]) -> None:
        """Remember ``memory`` again, from :meth:`saved` (a shaped trajectory that never ran)."""
        self._last = memory

    @property
    def executing_until_ns(self) -> Optional[int]:
        """When the last shaped trajectory ends (None before the first)."""
        return None if self._last is None else self._last.end_ns

    @property
    def joint_names(self) -> Optional[tuple]:
        return None if self._last is None else self._last.joint_names

    @property
    def designs_in_force(self) -> int:
        """
        Count the designs the last shaped trajectory superposes.

        Designs the last shaped trajectory superposes (1 unless the
        shaper changed while it was replacing one still executing).
        """
        return 0 if self._last is None else len(self._last.epochs)

    def check(self, traj: Trajectory, start_ns: int) -> None:
        """
        Check that ``traj`` can follow the trajectory still executing at ``start_ns``.

        Raise TrajectoryError if ``traj`` cannot follow the trajectory
        still executing at ``start_ns`` (other joints).
        """
        last = self._last
        if last is not None and start_ns < last.end_ns \
                and set(traj.joint_names) != set(last.joint_names):
            raise TrajectoryError(f'joints {list(traj.joint_names)} differ from those of the '
                                  f'trajectory still executing {list(last.joint_names)}')

    def shape(self, traj: Trajectory, shaper: Shaper, start_ns: int = 0) -> ShapedTrajectory:
        """
        Shape ``traj`` starting at ``start_ns``, replacing a trajectory still executing.

        ``start_ns`` is its stamp, or the time of receipt for a zero stamp (any
        clock, ns).  A trajectory that starts before the previous shaped one
        ended replaces it (doc/design.md, "Whole joint trajectories").
        """
        start_ns = int(start_ns)
        self.check(traj, start_ns)
        last = self._last
        new = _Epoch(np.asarray(shaper.amplitudes, dtype=float),
                     np.asarray(shaper.times, dtype=float))
        replaced = last is not None and start_ns < last.end_ns
        if not replaced:
            new.signal = _Signal.from_trajectory(traj)
            epochs = [new]
            first_ns = int(traj.times_ns[0])
        else:
            epochs = self._continue(last, traj, new, start_ns)
            first_ns = 0
        u = epochs[-1].signal
        end = max(sig.knots[-1] + ep.duration
                  for k, ep in enumerate(epochs)
                  for sig in (ep.signal, epochs[k - 1].signal if k else ep.signal))
        end_ns = max(int(math.ceil(end * NS - 1e-3)), int(traj.times_ns[-1]))
        count = (end_ns - first_ns) // self.dt_ns + 2
        if count > MAX_POINTS:
            raise TrajectoryError(f'the shaped trajectory would have {count} points at '
                                  f'{self.dt:g} s (at most {MAX_POINTS}): raise trajectory_dt')
        nodes = np.arange(first_ns, end_ns, self.dt_ns, dtype=np.int64)
        if nodes[-1] < end_ns:
            nodes = np.append(nodes, np.int64(end_ns))
        move = np.ptp(np.vstack((traj.positions, u.evaluate(u.knots)[0])), axis=0)
        scale = 1.0 + float(np.max(np.abs(traj.positions)))
        tol = 0.25 * self.tolerance * move + 1e-12 * scale
        nodes = _refine(nodes, epochs, tol)
        P, V, A = _evaluate(epochs, nodes * 1e-9)
        if not replaced:
            P[0] = traj.positions[0]
        P[-1] = traj.positions[-1]
        V[-1] = 0.0
        A[-1] = 0.0
        self._last = _History(start_ns, traj.joint_names, epochs, start_ns + end_ns)
        for arr in (nodes, P, V, A):
            arr.setflags(write=False)
        return ShapedTrajectory(traj.joint_names, nodes, P, V, A, start_ns, replaced)

    def _continue(self, last: _History, traj: Trajectory, new: _Epoch, start_ns: int) -> list:
        """
        Return the designs and inputs of a replacement.

        Their time axis has its origin at ``start_ns``.
        """
        idx = [last.joint_names.index(n) for n in traj.joint_names]
        shift = (start_ns - last.origin_ns) * 1e-9
        epochs = [e.moved(shift, idx) for e in last.epochs]
        old = epochs[-1].signal
        state = tuple(x[0] for x in old.evaluate([0.0], left=True))
        u = old.truncated(0.0)
        J = traj.n_joints
        if len(u.knots) == 0:
            u = _Signal([0.0], np.zeros((0, 6, J)), u.before, u.before)
        if not epochs[-1].same_design(new):
            over = max(epochs[-1].duration, new.duration, 1e-3)
            epochs[-1].signal = _brought_to_rest(old, 0.0, state, over)
            epochs.append(new)
        tau0 = traj.times_ns[0] * 1e-9
        if tau0 > 0.0:
            # JTC's interpolation from the state at the start to the first point
            p0, v0, a0 = state
            C = _segment_coeffs(p0[None], v0[None], a0[None], traj.positions[:1],
                                traj.velocities[:1], traj.accelerations[:1],
                                np.array([tau0]), traj.has_velocities[:1],
                                traj.has_accelerations[:1])
            u = u.appended(_Signal([0.0, tau0], C, p0, traj.positions[0]))
        epochs[-1].signal = u.appended(_Signal.from_trajectory(traj))
        # merge designs whose difference has settled by now
        while len(epochs) >= 2 and epochs[0].signal.knots[-1] + \
                max(epochs[0].duration, epochs[1].duration) <= 0.0:
            epochs.pop(0)
        horizon = -max(e.duration for e in epochs) - 1e-6
        for e in epochs:
            e.signal = e.signal.pruned(horizon)
        return epochs


def shape_trajectory(traj: Trajectory, shaper: Shaper, dt: float = DEFAULT_DT,
                     tolerance: float = DEFAULT_TOLERANCE) -> ShapedTrajectory:
    """
    Shape one trajectory on its own (no replacement); see the module doc.

    Examples
    --------
    A 1 s rest-to-rest cubic move through a ZV shaper for 4 Hz (half a
    period, 0.125 s, long):

    >>> from zshaper_ros.core.design import design
    >>> traj = make_trajectory(["j1"], [0, 1_000_000_000], [[0.0], [1.0]], [[0.0], [0.0]])
    >>> out = shape_trajectory(traj, design("zv", 2 * math.pi * 4.0))
    >>> int(out.times_ns[-1]) / 1e9
    1.125
    >>> float(out.positions[0, 0]), float(out.positions[-1, 0]), out.n_points
    (0.0, 1.0, 114)

    """
    return TrajectoryShaper(dt, tolerance).shape(traj, shaper, 0)
