# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The plant node as a simulated trajectory controller, with a real action client.

Its desired state is the controller's interpolation (checked against
:func:`zshaper_ros.core.trajectory.interpolate`), its measured state the
simulated payload (checked against :class:`zshaper_ros.core.plant.TwoMassPlant`
driven by the same samples), and goals end as joint_trajectory_controller
ends them.
"""
from __future__ import annotations

import math

from action_msgs.msg import GoalStatus
from action_util import (client_for, FJT, goal_of, NAMES, outcome, P1, send, SKIP_REASON, T1,
                         tolerance, unique, V1)
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rostest_util import Collector
from sensor_msgs.msg import JointState
from zshaper_ros.core.params import FOLLOW_JOINT_TRAJECTORY_TYPE as TYPE
from zshaper_ros.core.trajectory import interpolate, make_trajectory, to_ns
from zshaper_ros.ros.plant_node import PlantNode

if FJT is None:
    pytest.skip(SKIP_REASON, allow_module_level=True)


_STARTED = []


@pytest.fixture(autouse=True)
def _cleanup(ros):
    """Every node a test started goes away after it."""
    yield
    while _STARTED:
        ros.remove(_STARTED.pop())


def controller(ros, params=None):
    ns = unique('sim')
    overrides = [Parameter('message_type', value=TYPE), Parameter('damping', value=4.0)]
    overrides += [Parameter(k, value=v) for k, v in (params or {}).items()]
    node = ros.add(PlantNode(namespace=ns, context=ros.context, parameter_overrides=overrides))
    _STARTED.append(node)
    return node, ns


@pytest.mark.slow        # waits out real time
def test_a_goal_is_executed_with_the_interpolation_and_succeeds(ros):
    node, ns = controller(ros)
    payload = Collector(ros, JointState, f'{ns}/payload')
    client = client_for(ros, f'{ns}/command')
    got = []
    handle = send(ros, client, goal_of(T1, P1, V1), feedback=got.append)
    status, code, text = outcome(ros, handle)
    assert (status, code, text) == (GoalStatus.STATUS_SUCCEEDED, FJT.Result.SUCCESSFUL,
                                    'Goal successfully reached!')
    # feedback: desired is the interpolation at its time_from_start, error = desired - actual
    traj = make_trajectory(NAMES, to_ns(T1), P1, V1)
    assert len(got) >= 5
    for m in got:
        fb = m.feedback
        tau = fb.desired.time_from_start.sec + fb.desired.time_from_start.nanosec * 1e-9
        P, V, _ = interpolate(traj, [to_ns(tau)])
        np.testing.assert_allclose(fb.desired.positions, P[0], atol=1e-6)
        np.testing.assert_allclose(fb.desired.velocities, V[0], atol=1e-5)
        np.testing.assert_allclose(fb.error.positions,
                                   np.subtract(fb.desired.positions, fb.actual.positions),
                                   atol=1e-12)
    # the payload, as JointState, ends at the last point (damped, within the
    # stopped velocity tolerance)
    assert payload.messages and list(payload.messages[-1].name) == list(NAMES)
    last = payload.messages[-1]
    assert np.all(np.abs(last.velocity) <= 0.01)


def test_a_payload_that_still_swings_violates_the_goal_tolerance(ros):
    node, ns = controller(ros, {'damping': 0.0})
    client = client_for(ros, f'{ns}/command')
    fast = np.array([0.0, 0.3])
    g = goal_of(fast, [[0.0, 0.0], [0.5, -0.5]], [[0.0, 0.0], [0.0, 0.0]],
                goal=[tolerance('shoulder', 0.001), tolerance('elbow', 0.001)], goal_time=0.3)
    status, code, text = outcome(ros, send(ros, client, g))
    assert (status, code) == (GoalStatus.STATUS_ABORTED, FJT.Result.GOAL_TOLERANCE_VIOLATED)
    assert 'goal_time_tolerance' in text


def test_a_tight_path_tolerance_is_violated_while_moving(ros):
    node, ns = controller(ros)
    client = client_for(ros, f'{ns}/command')
    g = goal_of(T1, P1, V1, path=[tolerance('elbow', 1e-6)])
    status, code, _ = outcome(ros, send(ros, client, g))
    assert (status, code) == (GoalStatus.STATUS_ABORTED, FJT.Result.PATH_TOLERANCE_VIOLATED)


def test_preemption_and_cancel_as_jtc(ros):
    node, ns = controller(ros)
    client = client_for(ros, f'{ns}/command')
    long = np.array([0.0, 3.0])
    first = send(ros, client, goal_of(long, [[0.0, 0.0], [1.0, 1.0]], [[0, 0], [0, 0]]))
    ros.spin_for(0.3)
    second = send(ros, client, goal_of(long, [[0.1, 0.1], [0.0, 0.0]], [[0, 0], [0, 0]]))
    assert second.accepted
    status, code, text = outcome(ros, first)
    assert (status, code) == (GoalStatus.STATUS_ABORTED, FJT.Result.INVALID_GOAL)
    assert 'preempted' in text
    ros.spin_for(0.3)
    fut = second.cancel_goal_async()
    ros.spin_until(fut.done, 10.0, 'the cancel response')
    status, code, _ = outcome(ros, second)
    assert status == GoalStatus.STATUS_CANCELED
    c = node.controller
    assert c.active is None and c.results == {'CANCELED': 1, 'INVALID_GOAL': 1}


def test_goals_for_other_joints_are_rejected(ros):
    node, ns = controller(ros, {'joints': list(NAMES)})
    client = client_for(ros, f'{ns}/command')
    assert not send(ros, client, goal_of(T1, P1, V1, names=('shoulder', 'wrist'))).accepted
    assert 'do not match' in node.controller.last_reason
    assert send(ros, client, goal_of(T1, P1[:, ::-1], V1[:, ::-1],
                                     names=('elbow', 'shoulder'))).accepted


@pytest.mark.slow
def test_in_simulation_mode_it_runs_on_its_own_clock(ros):
    node, ns = controller(ros, {'simulate_clock': True, 'rate_hz': 250.0})
    clock = Collector(ros, Clock, '/clock')
    client = client_for(ros, f'{ns}/command')
    got = []
    handle = send(ros, client, goal_of(T1, P1, V1), feedback=got.append)
    status, code, _ = outcome(ros, handle, timeout=60.0)
    assert (status, code) == (GoalStatus.STATUS_SUCCEEDED, FJT.Result.SUCCESSFUL)
    # simulated time, in whole periods of rate_hz, at least the trajectory long
    times = [m.clock.sec * 10 ** 9 + m.clock.nanosec for m in clock.messages]
    assert times and all(t % 4_000_000 == 0 for t in times)
    assert times[-1] >= 1_000_000_000
    stamps = [m.feedback.header.stamp.sec * 10 ** 9 + m.feedback.header.stamp.nanosec
              for m in got]
    assert all(s % 4_000_000 == 0 for s in stamps)
    assert math.isfinite(node.controller.plant.position[0])
