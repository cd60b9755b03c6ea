# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""The controller's goal rules (pure): tolerances, start, how a goal ends, MoveIt's allowance."""
from __future__ import annotations

import math

import numpy as np
import pytest

from zshaper_ros.core import jtc


def test_a_tolerance_is_the_goals_own_the_default_or_none():
    assert jtc.resolve_tolerance(0.3, 0.1) == 0.1
    assert jtc.resolve_tolerance(0.3, 0.0) == 0.3
    assert jtc.resolve_tolerance(0.3, -1.0) == 0.0
    for bad in (-0.5, -2.0, math.nan, math.inf):
        with pytest.raises(jtc.GoalError, match='illegal tolerance'):
            jtc.resolve_tolerance(0.3, bad)


def test_the_goals_tolerances_override_the_defaults_joint_by_joint():
    d = jtc.default_tolerances(2, stopped_velocity=0.01, goal_time=0.5, path=0.2)
    t = jtc.resolve_tolerances(['a', 'b'], [('b', 0.05, 0.0, -1.0)],
                               [('a', 0.001, -1.0, 0.0)], 0.0, d)
    np.testing.assert_array_equal(t.path, [[0.2, 0.0, 0.0], [0.05, 0.0, 0.0]])
    np.testing.assert_array_equal(t.goal, [[0.001, 0.0, 0.0], [0.0, 0.01, 0.0]])
    assert t.goal_time == 0.5
    assert jtc.resolve_tolerances(['a'], [], [], 2.0, jtc.default_tolerances(1)).goal_time == 2.0


@pytest.mark.parametrize('path, goal, goal_time, reason', [
    ([('c', 0.1, 0.0, 0.0)], [], 0.0, "joint 'c' in path_tolerance is not a joint"),
    ([], [('a', 0.0, -3.0, 0.0)], 0.0, "joint 'a' in goal_tolerance: velocity: illegal"),
    ([('a', math.nan, 0.0, 0.0)], [], 0.0, 'position: illegal'),
    ([], [], -0.1, 'goal_time_tolerance must be >= 0'),
])
def test_illegal_tolerances_are_refused_with_the_reason(path, goal, goal_time, reason):
    with pytest.raises(jtc.GoalError, match=reason):
        jtc.resolve_tolerances(['a', 'b'], path, goal, goal_time, jtc.default_tolerances(2))


def test_a_stamped_trajectory_must_not_have_ended():
    jtc.check_start(0, 10, 10 ** 12)                 # unstamped: starts at receipt
    jtc.check_start(100, 50, 150)                    # ends just now
    with pytest.raises(jtc.GoalError, match='in the past'):
        jtc.check_start(100, 50, 151)


def test_only_checked_tolerances_and_measured_errors_count():
    tol = np.array([[0.1, 0.0, 0.0], [0.1, 0.5, 0.0]])
    err = np.array([[0.05, 9.0, 9.0], [-0.05, -0.6, np.nan]])
    np.testing.assert_array_equal(jtc.violated(err, tol), [False, True])
    err[1, 1] = np.nan
    np.testing.assert_array_equal(jtc.violated(err, tol), [False, False])
    err[0, 0] = -0.1000001
    np.testing.assert_array_equal(jtc.violated(err, tol), [True, False])


def test_how_a_goal_ends():
    end = 2.0
    # moving: a path violation aborts, otherwise it goes on
    assert jtc.decide(1.0, end, False, True, 0.0)[0] == jtc.PATH_TOLERANCE_VIOLATED
    assert jtc.decide(1.0, end, True, False, 0.0) is None
    # past the end the path no longer counts, except at the first sample
    assert jtc.decide(2.0, end, False, True, 0.0)[0] == jtc.SUCCESSFUL
    assert jtc.decide(2.5, end, False, True, 0.0, first_sample=True)[0] == \
        jtc.PATH_TOLERANCE_VIOLATED
    # outside the goal tolerance: wait, for ever without a goal time
    assert jtc.decide(1e6, end, True, False, 0.0) is None
    assert jtc.decide(2.5, end, True, False, 0.5) is None
    code, msg = jtc.decide(2.6, end, True, False, 0.5)
    assert code == jtc.GOAL_TOLERANCE_VIOLATED and 'exceeding by 0.1' in msg
    expected = (jtc.SUCCESSFUL, 'Goal successfully reached!')
    assert jtc.decide(2.6, end, True, True, 0.5) == expected


@pytest.mark.parametrize('duration', [0.2, 1.0, 5.0, 30.0])
@pytest.mark.parametrize('added', [0.1, 0.6, 1.5, 4.0])
def test_the_moveit_warning_comes_when_the_defaults_do_not_cover_and_its_values_do(duration,
                                                                                   added):
    text = jtc.moveit_allowance(duration, added)
    covered = duration * jtc.MOVEIT_SCALING + jtc.MOVEIT_MARGIN >= duration + added
    assert (text is None) == covered
    if text is None:
        return
    assert 'allowed_execution_duration_scaling' in text
    assert 'allowed_goal_duration_margin' in text
    margin = float(text.split('allowed_goal_duration_margin is at least ')[1].split()[0])
    scaling = float(text.split('allowed_execution_duration_scaling at least ')[1].split()[0])
    for T in (0.01, duration, 100.0):        # the margin covers every duration
        assert T * jtc.MOVEIT_SCALING + margin >= T + added
    assert duration * scaling + jtc.MOVEIT_MARGIN >= duration + added
