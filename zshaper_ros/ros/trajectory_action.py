# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
A FollowJointTrajectory proxy: MoveIt's path through the shaper node.

:class:`TrajectoryActionProxy` serves ``control_msgs/action/FollowJointTrajectory``
under a stream's input name, validates each goal in the goal callback as
joint_trajectory_controller does (:mod:`zshaper_ros.core.jtc`, plus the
topic stream's checks), shapes its trajectory with
:class:`zshaper_ros.core.trajectory.TrajectoryShaper` and sends the shaped goal
to the action under the output name; feedback, result and cancel are
relayed, a newer goal preempts the one executing.  Everything is
asynchronous: no callback waits.  doc/design.md ("MoveIt's path") and
doc/moveit.md describe it.
"""
from __future__ import annotations

import array
import threading
import time
from typing import Callable, Optional

import numpy as np
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.action.client import GoalStatus
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.task import Future

from .messages import BadMessage, stamp, time_ns, trajectory_from_msg
from .ros_common import count_rejection, steady_clock
from ..core import jtc
from ..core.params import FOLLOW_JOINT_TRAJECTORY_TYPE
from ..core.schedule import InputWatch
from ..core.trajectory import TrajectoryError, TrajectoryShaper

__all__ = ['TrajectoryActionProxy', 'load_action_type']

#: how often a goal waiting for the controller's action server looks again (s)
_POLL_S = 0.02


def load_action_type():
    """Return ``control_msgs.action.FollowJointTrajectory``; ValueError saying what to install."""
    try:
        from control_msgs.action import FollowJointTrajectory
    except ImportError:
        raise ValueError(f'{FOLLOW_JOINT_TRAJECTORY_TYPE} needs control_msgs, which is not '
                         'installed (ros-jazzy-control-msgs)') from None
    return FollowJointTrajectory


class _PointPool:
    """
    JointTrajectoryPoint objects for the shaped goals, reused once a goal is sent.

    Making a point costs more than filling one; a sent goal has been
    serialized, so its points can be filled again for the next one.
    """

    def __init__(self, size: int = 1024) -> None:
        from trajectory_msgs.msg import JointTrajectoryPoint
        self._make = JointTrajectoryPoint
        self._free = [JointTrajectoryPoint() for _ in range(size)]

    def message(self, shaped, stamp_ns: int, frame_id: str):
        """Return a JointTrajectory of ``shaped`` (positions, velocities, accelerations)."""
        from trajectory_msgs.msg import JointTrajectory
        msg = JointTrajectory()
        msg.header.stamp = stamp(stamp_ns)
        msg.header.frame_id = frame_id
        msg.joint_names = list(shaped.joint_names)
        n, J = shaped.positions.shape
        fields = [array.array('d', np.ascontiguousarray(x, dtype=np.float64).tobytes())
                  for x in (shaped.positions, shaped.velocities, shaped.accelerations)]
        P, V, A = fields
        take = min(n, len(self._free))
        points = self._free[len(self._free) - take:]
        del self._free[len(self._free) - take:]
        points += [self._make() for _ in range(n - take)]
        secs, nsecs = np.divmod(np.asarray(shaped.times_ns, dtype=np.int64), 1_000_000_000)
        for i, (pt, sec, nsec) in enumerate(zip(points, secs.tolist(), nsecs.tolist())):
            lo, hi = i * J, (i + 1) * J
            pt.positions, pt.velocities, pt.accelerations = P[lo:hi], V[lo:hi], A[lo:hi]
            d = pt.time_from_start
            d.sec, d.nanosec = sec, nsec
        msg.points = points
        return msg

    def give_back(self, msg) -> None:
        """Take back the points of a sent message."""
        self._free.extend(msg.points)
        msg.points = []


class _Endpoint:
    """The resolved name of an action, where a stream reports its topics."""

    def __init__(self, name: str) -> None:
        self.topic_name = name


class _Job:
    """One accepted goal: its shaped goal, the controller's goal handle, how it ends."""

    def __init__(self, goal, downstream, shaped, memory, received_s: float) -> None:
        self.goal = goal
        self.downstream_goal = downstream
        self.shaped = shaped
        self.memory = memory           # the shaper's memory before this goal
        self.received_s = received_s   # perf_counter at the goal callback
        self.handle = None             # our ServerGoalHandle
        self.downstream = None         # the controller's ClientGoalHandle
        self.cancel_requested = False
        self.sent = None               # the send_goal future, once sent
        self.done = Future()           # the result the execute callback returns
        self.outcome = None            # 'succeeded', 'aborted', 'canceled'


class TrajectoryActionProxy:
    """
    Serve FollowJointTrajectory under ``input_name``, forward shaped goals to ``output_name``.

    ``shaper``: a callable returning the impulses in force (a
    :class:`zshaper_ros.core.design.Shaper`) when a goal arrives.  The node's
    parameters ``trajectory_dt``, ``trajectory_joints``,
    ``allow_nonzero_velocity_at_trajectory_end`` and ``action_timeout`` are
    read at each goal.  The counters and :meth:`status_values` are what the
    node's ``/diagnostics`` reports for the stream.
    """

    stamped = False
    #: goals are shaped whole on arrival: the ticks pass it by
    ticks = False

    def __init__(self, node, name: str, input_name: str, output_name: str,
                 shaper: Callable[[], object]) -> None:
        action = load_action_type()
        self.node = node
        self.name = name
        self.type_name = FOLLOW_JOINT_TRAJECTORY_TYPE
        self.action = action
        self.shaper = shaper
        self.core = TrajectoryShaper(node.get_parameter('trajectory_dt').value)
        self.received = 0           # goals accepted
        self.rejected = 0           # goals rejected in the goal callback
        self.rejected_reported = 0
        self.published = 0          # goals sent to the controller
        self.last_reason = ''
        self.replaced = 0
        self.preempted = 0
        self.controller_failures = 0   # goals the controller rejected or never answered
        self.feedback_relayed = 0
        self.results = {}              # terminal status name -> count
        self.last_forward_ms = float('nan')
        self.last_added_s = float('nan')
        self.input = InputWatch(0.0)
        self._lock = threading.Lock()
        self._prepared = {}         # id(goal) -> (goal, job), from goal to accepted callback
        self._jobs = {}             # goal uuid -> job
        self._active: Optional[_Job] = None
        self._warned = set()
        self._group = ReentrantCallbackGroup()
        self._pool = _PointPool()
        self._steady = steady_clock()
        # rcl does not remap action names: resolve them as topics are (remapped)
        input_name = node.resolve_topic_name(input_name)
        output_name = node.resolve_topic_name(output_name)
        self.server = ActionServer(node, action, input_name, self._execute,
                                   goal_callback=self._on_goal,
                                   handle_accepted_callback=self._on_accepted,
                                   cancel_callback=self._on_cancel,
                                   callback_group=self._group)
        self.client = ActionClient(node, action, output_name, callback_group=self._group)
        self.sub = _Endpoint(input_name)
        self.pub = _Endpoint(output_name)

    # -- the goal callback: validate and shape ---------------------------------
    def reject(self, what: str, exc: Exception) -> None:
        """Count a refused goal, keep the reason and warn (throttled)."""
        count_rejection(self, what, exc)

    def _tolerances(self, goal, traj) -> None:
        """Raise GoalError for tolerances joint_trajectory_controller refuses."""
        def entries(tols):
            return [(t.name, t.position, t.velocity, t.acceleration) for t in tols]
        jtc.resolve_tolerances(traj.joint_names, entries(goal.path_tolerance),
                               entries(goal.goal_tolerance),
                               time_ns(goal.goal_time_tolerance) * 1e-9,
                               jtc.default_tolerances(traj.n_joints))

    def _on_goal(self, goal):
        """Accept a goal that is valid and could be shaped (shaped here), else reject it."""
        received_s = time.perf_counter()
        now = self.node.get_clock().now().nanoseconds
        get = self.node.get_parameter
        try:
            if len(goal.multi_dof_trajectory.points) or \
                    len(goal.multi_dof_trajectory.joint_names):
                raise BadMessage('multi_dof_trajectory is given: it is not shaped')
            traj, stamp_ns = trajectory_from_msg(
                goal.trajectory, get('trajectory_joints').value or None,
                get('allow_nonzero_velocity_at_trajectory_end').value)
            jtc.check_start(stamp_ns, int(traj.times_ns[-1]), now)
            self._tolerances(goal, traj)
            impulses = self.shaper()
            with self._lock:
                self.core.dt = get('trajectory_dt').value
                memory = self.core.saved()
                shaped = self.core.shape(traj, impulses, stamp_ns or now)
        except (BadMessage, TrajectoryError, jtc.GoalError) as exc:
            self.reject('goal', exc)
            return GoalResponse.REJECT
        down = self.action.Goal()
        down.trajectory = self._pool.message(shaped, stamp_ns, goal.trajectory.header.frame_id)
        down.path_tolerance = goal.path_tolerance
        down.goal_tolerance = goal.goal_tolerance
        down.component_path_tolerance = goal.component_path_tolerance
        down.component_goal_tolerance = goal.component_goal_tolerance
        down.goal_time_tolerance = goal.goal_time_tolerance
        job = _Job(goal, down, shaped, memory, received_s)
        with self._lock:
            self._prepared[id(goal)] = (goal, job)
        if self.client.server_is_ready():
            self._send(job)          # at once: the controller need not wait for our answer
        self.received += 1
        self.replaced += int(shaped.replaced)
        self.input.seen(now)
        self._warn_added_time(impulses, traj, shaped)
        return GoalResponse.ACCEPT

    def _warn_added_time(self, impulses, traj, shaped) -> None:
        """Warn once per design when MoveIt's defaults would cancel the execution."""
        duration = int(traj.times_ns[-1]) * 1e-9
        added = int(shaped.times_ns[-1]) * 1e-9 - duration
        self.last_added_s = added
        key = (tuple(map(float, impulses.amplitudes)), tuple(map(float, impulses.times)))
        text = jtc.moveit_allowance(duration, added)
        if text is not None and key not in self._warned:
            self._warned.add(key)
            self.node.get_logger().warning(f'stream {self.name}: {text}')

    # -- accepted: preempt, then execute -------------------------------------------
    def _on_accepted(self, goal_handle) -> None:
        with self._lock:
            _, job = self._prepared.pop(id(goal_handle.request))
            job.handle = goal_handle
            self._jobs[bytes(goal_handle.goal_id.uuid)] = job
            old, self._active = self._active, job
        if old is not None and self._finish(old, 'aborted', jtc.INVALID_GOAL, jtc.PREEMPTED):
            self.preempted += 1
        goal_handle.execute()

    async def _execute(self, goal_handle):
        job = self._jobs[bytes(goal_handle.goal_id.uuid)]
        self.node.executor.create_task(self._forward, job)
        result = await job.done
        with self._lock:
            self._jobs.pop(bytes(goal_handle.goal_id.uuid), None)
        return result

    def _result(self, code: int, message: str):
        res = self.action.Result()
        res.error_code = code
        res.error_string = message
        return res

    def _finish(self, job: _Job, outcome: str, code: int = 0, message: str = '',
                result=None) -> bool:
        """End ``job``'s goal (``outcome``: succeeded, aborted, canceled) unless it has ended."""
        with self._lock:
            if job.outcome is not None:
                return False
            job.outcome = outcome
            if self._active is job:
                self._active = None
        h = job.handle
        if outcome == 'canceled' and not h.is_cancel_requested:
            outcome = 'aborted'        # the controller cancelled on its own
        if outcome == 'succeeded':
            h.succeed()
        elif outcome == 'canceled':
            h.canceled()
        else:
            h.abort()
        name = outcome.upper()
        self.results[name] = self.results.get(name, 0) + 1
        job.done.set_result(result if result is not None else self._result(code, message))
        return True

    def _undo(self, job: _Job) -> None:
        """Forget ``job`` in the shaper (if it is the newest): the controller never ran it."""
        with self._lock:
            if self._active is None or self._active is job:
                self.core.restore(job.memory)

    def _fail(self, job: _Job, reason: str) -> None:
        self.controller_failures += 1
        self.last_reason = reason
        self.node.get_logger().warning(f'stream {self.name}: {reason}',
                                       throttle_duration_sec=1.0)
        self._undo(job)
        self._finish(job, 'aborted', jtc.INVALID_GOAL, reason)

    # -- forwarding --------------------------------------------------------------
    def _timeout(self) -> float:
        return float(self.node.get_parameter('action_timeout').value)

    def _until(self, ready: Callable[[], bool], timeout: float) -> Future:
        """Return a future that becomes True once ``ready()``, False after ``timeout`` s."""
        done = Future()
        end = time.monotonic() + timeout
        timer = None

        def check():
            if done.done():
                return
            if ready():
                done.set_result(True)
            elif time.monotonic() >= end:
                done.set_result(False)
            if done.done() and timer is not None:
                self.node.destroy_timer(timer)
        check()
        if not done.done():
            timer = self.node.create_timer(_POLL_S, check, callback_group=self._group,
                                           clock=self._steady)
        return done

    async def _forward(self, job: _Job) -> None:
        timeout = self._timeout()
        name = self.pub.topic_name
        if not await self._until(lambda: job.sent is not None or self.client.server_is_ready()
                                 or job.outcome is not None or job.cancel_requested, timeout):
            self._fail(job, f'no controller serving {name} within {timeout:g} s '
                       '(action_timeout)')
            return
        if job.outcome is not None:
            return                       # preempted meanwhile
        if job.cancel_requested and job.sent is None:
            self._undo(job)
            self._finish(job, 'canceled', jtc.SUCCESSFUL, 'cancelled before it was forwarded')
            return
        sent = job.sent or self._send(job)
        if not await self._until(sent.done, timeout):
            self._fail(job, f'the controller at {name} did not answer the goal within '
                       f'{timeout:g} s (action_timeout)')
            return
        handle = sent.result()
        if not handle.accepted:
            self._fail(job, f'the controller at {name} rejected the goal')
            return
        job.downstream = handle
        if job.cancel_requested and job.outcome is None:
            handle.cancel_goal_async()
        response = await handle.get_result_async()
        status, result = response.status, response.result
        if status == GoalStatus.STATUS_SUCCEEDED:
            self._finish(job, 'succeeded', result=result)
            return
        with self._lock:
            newest = self._active is job
        if newest:
            self.core.reset()            # the controller holds where it is
        self._finish(job, 'canceled' if status == GoalStatus.STATUS_CANCELED else 'aborted',
                     result=result)

    def _send(self, job: _Job) -> Future:
        job.sent = self.client.send_goal_async(
            job.downstream_goal, feedback_callback=lambda fb: self._feedback(job, fb))
        self.published += 1
        self.last_forward_ms = (time.perf_counter() - job.received_s) * 1e3
        self._pool.give_back(job.downstream_goal.trajectory)     # serialized: free again
        return job.sent

    def _feedback(self, job: _Job, feedback_msg) -> None:
        if job.outcome is None and job.handle is not None:
            job.handle.publish_feedback(feedback_msg.feedback)
            self.feedback_relayed += 1

    # -- cancel ------------------------------------------------------------------
    def _on_cancel(self, goal_handle):
        with self._lock:
            job = self._jobs.get(bytes(goal_handle.goal_id.uuid))
        if job is None or job.outcome is not None:
            return CancelResponse.REJECT
        job.cancel_requested = True
        if job.downstream is not None:
            job.downstream.cancel_goal_async()
        return CancelResponse.ACCEPT

    # -- what the node's stream interface asks -----------------------------------
    def tick(self, k: int, stamp) -> None:
        pass

    def retune(self, plan) -> None:
        pass    # the next goal is shaped with the design in force then

    def reset(self) -> None:
        with self._lock:
            self.core.reset()

    @property
    def initialized(self) -> bool:
        return self.received > 0

    def status_values(self) -> dict:
        names = self.core.joint_names or ()
        until = self.core.executing_until_ns
        return {'joints': len(names), 'replacements': self.replaced,
                'preempted': self.preempted, 'executing': self._active is not None,
                'executing_until_s': float('nan') if until is None else until * 1e-9,
                'trajectory_dt_s': self.core.dt, 'controller_ready':
                self.client.server_is_ready(), 'controller_failures': self.controller_failures,
                'feedback_relayed': self.feedback_relayed,
                'results': ', '.join(f'{k} {v}' for k, v in sorted(self.results.items())),
                'last_forward_ms': self.last_forward_ms, 'added_time_s': self.last_added_s,
                'action_timeout_s': self._timeout()}

    def destroy(self) -> None:
        self.server.destroy()
        self.client.destroy()
