# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What joint_trajectory_controller (JTC, Jazzy) decides about a goal (pure, no ROS).

The rules a ``control_msgs/action/FollowJointTrajectory`` goal is judged by,
shared by the shaper node's action proxy and the plant node's simulated
controller: the goal's tolerances resolved against the controller's defaults
(:func:`resolve_tolerances`), the start of a stamped trajectory
(:func:`check_start`), the tolerance check per joint (:func:`violated`),
how an executing goal ends (:func:`decide`), and the added time MoveIt allows
(:func:`moveit_allowance`).  doc/design.md ("MoveIt's path") explains them.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

__all__ = ['GoalError', 'Tolerances', 'resolve_tolerance', 'resolve_tolerances',
           'default_tolerances', 'check_start', 'violated', 'decide', 'moveit_allowance',
           'RESULT_NAMES', 'SUCCESSFUL', 'INVALID_GOAL', 'INVALID_JOINTS',
           'OLD_HEADER_TIMESTAMP', 'PATH_TOLERANCE_VIOLATED', 'GOAL_TOLERANCE_VIOLATED',
           'PREEMPTED', 'MOVEIT_SCALING', 'MOVEIT_MARGIN']

#: FollowJointTrajectory result codes
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5
RESULT_NAMES = {SUCCESSFUL: 'SUCCESSFUL', INVALID_GOAL: 'INVALID_GOAL',
                INVALID_JOINTS: 'INVALID_JOINTS', OLD_HEADER_TIMESTAMP: 'OLD_HEADER_TIMESTAMP',
                PATH_TOLERANCE_VIOLATED: 'PATH_TOLERANCE_VIOLATED',
                GOAL_TOLERANCE_VIOLATED: 'GOAL_TOLERANCE_VIOLATED'}
#: the error string of a goal ended by a newer one
PREEMPTED = 'preempted: current goal cancelled due to new incoming action'
#: MoveIt's defaults: an execution may last duration x scaling + margin
MOVEIT_SCALING = 1.1
MOVEIT_MARGIN = 0.5


class GoalError(ValueError):
    """A goal that is refused; the message says why."""


@dataclass(frozen=True)
class Tolerances:
    """
    Tolerances of a goal, per joint (rows): position, velocity, acceleration (0: not checked).

    ``path`` while moving, ``goal`` at the end; ``goal_time`` (s) is how long
    after the end the goal tolerance may still be reached (0: any time).
    """

    path: np.ndarray
    goal: np.ndarray
    goal_time: float


def default_tolerances(n_joints: int, stopped_velocity: float = 0.01,
                       goal_time: float = 0.0, path: float = 0.0,
                       goal: float = 0.0) -> Tolerances:
    """Return JTC's defaults: its ``constraints``, the goal's velocity ``stopped_velocity``."""
    p = np.zeros((n_joints, 3))
    p[:, 0] = path
    g = np.zeros((n_joints, 3))
    g[:, 0] = goal
    g[:, 1] = stopped_velocity
    return Tolerances(p, g, float(goal_time))


def resolve_tolerance(default: float, given: float) -> float:
    """
    Return a tolerance the goal gives: > 0 itself, 0 the default, -1 none (0).

    Anything else (negative, NaN) raises GoalError.
    """
    given = float(given)
    if given > 0.0 and math.isfinite(given):
        return given
    if given == 0.0:
        return float(default)
    if given == -1.0:
        return 0.0
    raise GoalError(f'illegal tolerance {given!r} (> 0, 0 for the default or -1 for none)')


def resolve_tolerances(joint_names: Sequence[str], path: Sequence[tuple],
                       goal: Sequence[tuple], goal_time_s: float,
                       defaults: Tolerances) -> Tolerances:
    """
    Return the tolerances of a goal over ``defaults`` (rows in ``joint_names`` order).

    ``path``/``goal``: ``(name, position, velocity, acceleration)`` per entry,
    as ``control_msgs/msg/JointTolerance`` carries them.  A joint that is not
    in the trajectory, an illegal value or a negative ``goal_time_s`` raises
    :class:`GoalError` with the reason.
    """
    names = list(joint_names)
    out = []
    for kind, entries, base in (('path_tolerance', path, defaults.path),
                                ('goal_tolerance', goal, defaults.goal)):
        tol = np.array(base, dtype=float, copy=True)
        for name, *values in entries:
            if name not in names:
                raise GoalError(f"joint '{name}' in {kind} is not a joint of the trajectory")
            i = names.index(name)
            for k, (what, v) in enumerate(zip(('position', 'velocity', 'acceleration'),
                                              values)):
                try:
                    tol[i, k] = resolve_tolerance(base[i, k], v)
                except GoalError as exc:
                    raise GoalError(f"joint '{name}' in {kind}: {what}: {exc}") from None
        out.append(tol)
    goal_time_s = float(goal_time_s)
    if not (math.isfinite(goal_time_s) and goal_time_s >= 0.0):
        raise GoalError(f'goal_time_tolerance must be >= 0, got {goal_time_s:g} s')
    goal_time = goal_time_s if goal_time_s > 0.0 else defaults.goal_time
    return Tolerances(out[0], out[1], goal_time)


def check_start(stamp_ns: int, duration_ns: int, now_ns: int) -> None:
    """Raise GoalError for a stamped trajectory (stamp != 0) that ends before ``now_ns``."""
    if stamp_ns and stamp_ns + duration_ns < now_ns:
        raise GoalError(f'stamped {stamp_ns * 1e-9:.9f} s, it ends '
                        f'{(now_ns - stamp_ns - duration_ns) * 1e-9:.3f} s in the past')


def violated(error: np.ndarray, tolerance: np.ndarray) -> np.ndarray:
    """
    Return, per joint, whether ``error`` (joints x 3) exceeds a checked ``tolerance``.

    A tolerance of 0 is not checked; an error entry that is NaN (a state the
    controller does not measure) is not either.
    """
    e = np.abs(np.asarray(error, dtype=float))
    t = np.asarray(tolerance, dtype=float)
    with np.errstate(invalid='ignore'):
        return np.any((t > 0.0) & (e > t), axis=1)


def decide(now_s: float, end_s: float, path_ok: bool, goal_ok: bool,
           goal_time: float, first_sample: bool = False) -> Optional[tuple[int, str]]:
    """
    Return how an executing goal ends at ``now_s``: ``(code, message)``, or None (it goes on).

    Before the trajectory's end (``end_s``, on the same clock) a path
    violation (``path_ok`` false) aborts it; the path is also checked at the
    first sample, in case that is already past the end.  From the end on it
    succeeds as soon as every joint is within its goal tolerance
    (``goal_ok``); while not, it waits, and with a ``goal_time`` > 0 aborts
    once the end lies more than ``goal_time`` behind.
    """
    moving = now_s < end_s
    if (moving or first_sample) and not path_ok:
        return PATH_TOLERANCE_VIOLATED, 'Aborted due to path tolerance violation'
    if moving:
        return None
    if goal_ok:
        return SUCCESSFUL, 'Goal successfully reached!'
    late = now_s - end_s
    if goal_time > 0.0 and late > goal_time:
        return (GOAL_TOLERANCE_VIOLATED,
                f'Aborted due to goal_time_tolerance exceeding by {late - goal_time:.6f} seconds')
    return None


def moveit_allowance(duration_s: float, added_s: float) -> Optional[str]:
    """
    Return the warning for ``added_s`` more on ``duration_s``, if MoveIt would cancel it.

    None when MoveIt's defaults cover it (the added time is at most
    ``duration_s x (scaling - 1) + margin``).
    """
    allowed = duration_s * (MOVEIT_SCALING - 1.0) + MOVEIT_MARGIN
    if added_s <= allowed:
        return None
    margin = math.ceil((added_s + MOVEIT_MARGIN) * 100.0) / 100.0
    scaling = math.ceil((1.0 + (added_s - MOVEIT_MARGIN) / duration_s) * 100.0) / 100.0 \
        if duration_s > 0.0 else float('inf')
    return (f'shaping adds {added_s:.3f} s to a {duration_s:.3f} s trajectory, more than '
            f'MoveIt allows by default ({MOVEIT_SCALING:g} x duration + {MOVEIT_MARGIN:g} s): '
            f'MoveIt will cancel the execution (TIMED_OUT) unless '
            f'trajectory_execution.allowed_goal_duration_margin is at least {margin:.2f} s '
            f'(its default plus the added time: covers every duration) or trajectory_execution.'
            f'allowed_execution_duration_scaling at least {scaling:.2f} (this duration)')
