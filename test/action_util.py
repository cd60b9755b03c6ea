# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Helpers for the FollowJointTrajectory tests: goals, a client's calls, a scripted controller.

Without control_msgs it imports all the same (``FJT`` is None); a test module
that needs it skips itself with :data:`SKIP_REASON`, one line.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.task import Future
from trajectory_msgs.msg import JointTrajectoryPoint

from zshaper_ros.ros.messages import stamp

try:
    from control_msgs.action import FollowJointTrajectory
    from control_msgs.msg import JointTolerance
except ImportError:           # the tests that need them are skipped
    FollowJointTrajectory = JointTolerance = None

__all__ = ['FJT', 'SKIP_REASON', 'needs_control_msgs', 'goal_of', 'tolerance', 'send',
           'outcome', 'unique', 'ScriptedController', 'client_for', 'arrays', 'NAMES', 'T1',
           'P1', 'V1']

FJT = FollowJointTrajectory
SKIP_REASON = 'control_msgs is not installed (ros-jazzy-control-msgs)'
#: mark a test module (``pytestmark = needs_control_msgs``) or test
needs_control_msgs = pytest.mark.skipif(FJT is None, reason=SKIP_REASON)
_names = itertools.count()

#: the goal the trajectory tests send: two joints, four points (times, positions, velocities)
NAMES = ('shoulder', 'elbow')
T1 = np.array([0.0, 0.25, 0.6, 1.0])
P1 = np.array([[0.0, 1.0], [0.2, 0.8], [0.7, 0.3], [1.0, 0.0]])
V1 = np.array([[0.0, 0.0], [1.2, -1.0], [1.0, -1.3], [0.0, 0.0]])


def unique(prefix: str) -> str:
    """Return a fresh absolute name, so that tests never share an action."""
    return f'/{prefix}_{next(_names)}'


def tolerance(name, position=0.0, velocity=0.0, acceleration=0.0):
    """Return a control_msgs/msg/JointTolerance (its fields as a tuple without control_msgs)."""
    if JointTolerance is None:
        return (name, position, velocity, acceleration)
    return JointTolerance(name=name, position=float(position), velocity=float(velocity),
                          acceleration=float(acceleration))


def goal_of(t, P, V=None, A=None, names=('shoulder', 'elbow'), stamp_ns=0, path=(),
            goal=(), goal_time=0.0):
    """Return a FollowJointTrajectory goal: times ``t`` (s), rows of ``P``/``V``/``A``."""
    g = FJT.Goal()
    g.trajectory.header.stamp = stamp(stamp_ns)
    g.trajectory.joint_names = list(names)
    for k, tk in enumerate(t):
        pt = JointTrajectoryPoint(positions=[float(x) for x in P[k]])
        if V is not None:
            pt.velocities = [float(x) for x in V[k]]
        if A is not None:
            pt.accelerations = [float(x) for x in A[k]]
        pt.time_from_start.sec, pt.time_from_start.nanosec = divmod(int(round(tk * 1e9)),
                                                                    10 ** 9)
        g.trajectory.points.append(pt)
    g.path_tolerance = list(path)
    g.goal_tolerance = list(goal)
    sec, nsec = divmod(int(round(goal_time * 1e9)), 10 ** 9)
    g.goal_time_tolerance.sec, g.goal_time_tolerance.nanosec = sec, nsec
    return g


def client_for(ros, name: str, timeout: float = 20.0) -> ActionClient:
    """Return a client of ``name`` on the harness node, once its server is there."""
    client = ActionClient(ros.node, FJT, name)
    ros.spin_until(client.server_is_ready, timeout, f'action server {name}')
    return client


def send(ros, client, goal, feedback=None, timeout=20.0):
    """Send ``goal`` and return the goal handle (accepted or not)."""
    fut = client.send_goal_async(goal, feedback_callback=feedback)
    ros.spin_until(fut.done, timeout, 'the goal response')
    return fut.result()


def outcome(ros, handle, timeout=30.0):
    """Return ``(status, error_code, error_string)`` of an accepted goal once it ends."""
    fut = handle.get_result_async()
    ros.spin_until(fut.done, timeout, 'the goal result')
    r = fut.result()
    return r.status, r.result.error_code, r.result.error_string


class ScriptedController:
    """
    Stand in for a controller: an action server that keeps every goal it is sent.

    ``accept``: accept goals; ``feedback``: feedback messages published at
    once; ``hold``: keep each goal executing until :meth:`release` or a cancel;
    ``result``: ``(status, error_code, error_string)``, status one of
    succeed/abort.
    """

    def __init__(self, ros, name: str, accept=True, feedback=(), hold=False,
                 result=('succeed', 0, 'done')) -> None:
        self.received = []
        self.accept = accept
        self.feedback = list(feedback)
        self.hold = hold
        self.result = result
        self.cancels = 0
        self._waiting = []
        self.server = ActionServer(ros.node, FJT, name, self._execute,
                                   goal_callback=self._on_goal,
                                   cancel_callback=self._on_cancel,
                                   callback_group=ReentrantCallbackGroup())

    def _on_goal(self, goal):
        self.received.append(goal)
        return GoalResponse.ACCEPT if self.accept else GoalResponse.REJECT

    def _on_cancel(self, handle):
        self.cancels += 1
        for h, f in self._waiting:
            if h is handle and not f.done():
                f.set_result('cancel')
        return CancelResponse.ACCEPT

    def release(self) -> None:
        for _, f in self._waiting:
            if not f.done():
                f.set_result('release')

    async def _execute(self, handle):
        for fb in self.feedback:
            handle.publish_feedback(fb)
        if self.hold:
            f = Future()
            self._waiting.append((handle, f))
            why = await f
            if why == 'cancel':
                handle.canceled()
                return FJT.Result(error_code=0, error_string='cancelled here')
        status, code, text = self.result
        getattr(handle, status)()
        return FJT.Result(error_code=code, error_string=text)


def arrays(traj_msg):
    """Return times (s), positions, velocities, accelerations of a JointTrajectory."""
    t = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                  for p in traj_msg.points])
    P = np.array([list(p.positions) for p in traj_msg.points])
    V = np.array([list(p.velocities) for p in traj_msg.points])
    A = np.array([list(p.accelerations) for p in traj_msg.points])
    return t, P, V, A
