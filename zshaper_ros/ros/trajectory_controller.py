# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
A simulated joint_trajectory_controller: the plant node serving FollowJointTrajectory.

:class:`TrajectoryController` serves ``control_msgs/action/FollowJointTrajectory``
under ``command`` and executes each goal on the simulated two-mass plant
(:mod:`zshaper_ros.core.plant`) with JTC's interpolation
(:func:`zshaper_ros.core.trajectory.jtc_curve`): the base follows the sampled
trajectory, the payload is the joint's measured state, published as
``sensor_msgs/msg/JointState`` on ``payload`` and compared with the desired
state for the tolerances; goals end as JTC ends them
(:mod:`zshaper_ros.core.jtc`).  With ``simulate_clock`` the controller is the
clock (``/clock``, one period per step of a steady timer at ``rate_hz``).
doc/design.md ("MoveIt's path") describes it.
"""
from __future__ import annotations

import threading
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from .messages import BadMessage, stamp, time_ns, trajectory_from_msg
from .ros_common import create_publisher, reliable_qos, status, steady_clock
from .trajectory_action import load_action_type
from ..core import jtc
from ..core.params import PLANT, table_by_name
from ..core.plant import extra_modes, MeasurementNoise, SimClock, SpringParams, TwoMassPlant
from ..core.trajectory import jtc_curve, TrajectoryError

__all__ = ['TrajectoryController']

_SPRING = ('mass', 'stiffness', 'damping')
_TABLE = table_by_name(PLANT)


class _Goal:
    """An accepted goal: its trajectory, tolerances and, once sampled, its curve."""

    def __init__(self, traj, stamp_ns: int, tolerances: jtc.Tolerances) -> None:
        self.traj = traj
        self.stamp_ns = stamp_ns
        self.tolerances = tolerances
        self.handle = None
        self.curve = None          # set at the first sample
        self.start_s = 0.0
        self.first_sample = True
        self.cancel = False
        self.feedback = None
        self.done = Future()
        self.ended = False


class TrajectoryController:
    """
    The plant node's simulated trajectory controller (see the module docstring).

    ``params``: the plant node's parameter values (the table
    :data:`zshaper_ros.core.params.PLANT`).
    """

    def __init__(self, node, params: dict) -> None:
        from sensor_msgs.msg import JointState
        self.action = load_action_type()
        self.node = node
        self.JointState = JointState
        self.plant = TwoMassPlant(SpringParams(*(params[n] for n in _SPRING)),
                                  extra_modes(params['extra_frequency_hz'],
                                              params['extra_zeta'], params['extra_gain']))
        self.noise = MeasurementNoise(params['noise_std'], params['noise_seed'])
        self.rate_hz = float(params['rate_hz'])
        self.simulate = bool(params['simulate_clock'])
        self.sim = SimClock(self.rate_hz)
        self.joints = tuple(params['joints']) or None
        self.stopped_velocity = float(params['stopped_velocity_tolerance'])
        self.goal_time = float(params['goal_time'])
        self.names: Optional[tuple] = None      # the simulated joints, once known
        self.command = None                     # last commanded (p, v, a)
        self.active: Optional[_Goal] = None
        self.last_start_s = float('nan')        # when the latest goal started (its clock)
        self.incoming: Optional[_Goal] = None
        self.accepted = 0
        self.rejected = 0
        self._rejected_reported = 0
        self.last_reason = ''
        self.results = {}
        self.steps = 0
        self.last_ns: Optional[int] = None
        self._lock = threading.Lock()
        self._prepared = {}
        self._pending = {}
        group = ReentrantCallbackGroup()
        # rcl does not remap action names: resolved as a topic is (remapped)
        self.server = ActionServer(node, self.action, node.resolve_topic_name('command'),
                                   self._execute,
                                   goal_callback=self._on_goal,
                                   handle_accepted_callback=self._on_accepted,
                                   cancel_callback=self._on_cancel, callback_group=group)
        self.pub = create_publisher(node, JointState, 'payload', reliable_qos())
        steady = steady_clock()
        if self.simulate:
            self.clock_pub = create_publisher(node, ClockMsg, '/clock', reliable_qos(10))
            self.clock_pub.publish(ClockMsg(clock=stamp(self.sim.now_ns)))
            self.timer = node.create_timer(1.0 / self.rate_hz, self._advance, clock=steady)
        else:
            self.timer = node.create_timer(1.0 / self.rate_hz, self._on_timer)
        if self.joints is not None:
            self._start(self.joints, np.zeros(len(self.joints)))
        self.feedback_timer = node.create_timer(1.0 / float(params['action_monitor_rate']),
                                                self._send_feedback, clock=steady)
        self.diag_pub = create_publisher(node, DiagnosticArray, '/diagnostics', reliable_qos(10))
        self.diag_timer = node.create_timer(1.0, self._publish_diagnostics, clock=steady)
        node.create_service(Trigger, '~/reset', self._on_reset)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    # -- time ------------------------------------------------------------------
    def now_ns(self) -> int:
        """Return the controller's time (ns): simulated, or the node clock."""
        return self.sim.now_ns if self.simulate else self.node.get_clock().now().nanoseconds

    def _advance(self) -> None:
        now_ns, dt = self.sim.advance()
        self.update(now_ns, dt)
        self.clock_pub.publish(ClockMsg(clock=stamp(now_ns)))

    def _on_timer(self) -> None:
        now = self.node.get_clock().now().nanoseconds
        last, self.last_ns = self.last_ns, now
        if last is not None and now > last:
            self.update(now, (now - last) * 1e-9)

    # -- goals -----------------------------------------------------------------
    def _reject(self, exc: Exception):
        self.rejected += 1
        self.last_reason = str(exc)
        self.node.get_logger().warning(f'rejected goal ({exc}); {self.rejected} so far',
                                       throttle_duration_sec=1.0)
        return GoalResponse.REJECT

    def _on_goal(self, goal):
        def entries(tols):
            return [(t.name, t.position, t.velocity, t.acceleration) for t in tols]
        try:
            traj, stamp_ns = trajectory_from_msg(goal.trajectory, self.joints or self.names)
            jtc.check_start(stamp_ns, int(traj.times_ns[-1]), self.now_ns())
            tol = jtc.resolve_tolerances(
                traj.joint_names, entries(goal.path_tolerance), entries(goal.goal_tolerance),
                time_ns(goal.goal_time_tolerance) * 1e-9,
                jtc.default_tolerances(traj.n_joints, self.stopped_velocity, self.goal_time))
        except (BadMessage, TrajectoryError, jtc.GoalError) as exc:
            return self._reject(exc)
        with self._lock:
            self._prepared[id(goal)] = _Goal(traj, stamp_ns, tol)
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        with self._lock:
            g = self._prepared.pop(id(goal_handle.request))
            g.handle = goal_handle
            self._pending[bytes(goal_handle.goal_id.uuid)] = g
            old = [x for x in (self.active, self.incoming) if x is not None]
            self.incoming = g
            self.accepted += 1
        for o in old:
            self._end(o, jtc.INVALID_GOAL, jtc.PREEMPTED)
        goal_handle.execute()

    async def _execute(self, goal_handle):
        g = self._pending.pop(bytes(goal_handle.goal_id.uuid))
        return await g.done

    def _on_cancel(self, goal_handle):
        with self._lock:
            for g in (self.active, self.incoming):
                if g is not None and g.handle is goal_handle and not g.ended:
                    g.cancel = True
                    return CancelResponse.ACCEPT
        return CancelResponse.REJECT

    def _end(self, g: _Goal, code: int, message: str, canceled: bool = False) -> None:
        """End ``g`` (succeeded for SUCCESSFUL, else aborted; or canceled)."""
        with self._lock:
            if g.ended:
                return
            g.ended = True
            if self.active is g:
                self.active = None
            if self.incoming is g:
                self.incoming = None
        res = self.action.Result()
        res.error_code = code
        res.error_string = message
        if canceled:
            g.handle.canceled()
            name = 'CANCELED'
        elif code == jtc.SUCCESSFUL:
            g.handle.succeed()
            name = 'SUCCESSFUL'
        else:
            g.handle.abort()
            name = jtc.RESULT_NAMES.get(code, str(code))
        self.results[name] = self.results.get(name, 0) + 1
        g.done.set_result(res)

    # -- the control loop --------------------------------------------------------
    def _start(self, names, positions) -> None:
        self.names = tuple(names)
        self.plant.reset(positions)
        z = np.zeros(len(names))
        self.command = (np.array(positions, dtype=float), z, z.copy())

    def _hold(self) -> None:
        p = self.command[0]
        self.command = (p, np.zeros_like(p), np.zeros_like(p))

    def update(self, now_ns: int, dt: float) -> None:
        """One controller period ending at ``now_ns``: sample, step the plant, publish, judge."""
        now_s = now_ns * 1e-9
        with self._lock:
            g, self.incoming = self.incoming, None
        if g is not None and not g.ended:
            if self.names is None:
                self._start(g.traj.joint_names, g.traj.positions[0])
            traj = g.traj.reordered(self.names)
            g.start_s = g.stamp_ns * 1e-9 if g.stamp_ns else now_s
            self.last_start_s = g.start_s
            g.curve = jtc_curve(traj, g.start_s, (now_s, *self.command))
            with self._lock:
                self.active = g
        if self.names is None:
            return
        g = self.active
        if g is not None and g.cancel:
            self._end(g, jtc.SUCCESSFUL, '', canceled=True)
            self._hold()
            g = None
        if g is not None:
            P, V, A = (x[0] for x in g.curve.evaluate([now_s]))
            self.command = (P, V, A)
        desired = self.command
        pos, vel = self.plant.step(desired[0], dt)
        self.steps += 1
        measured = self.noise(pos)
        self.pub.publish(self.JointState(header=self._header(now_ns), name=list(self.names),
                                         position=measured.tolist(), velocity=vel.tolist()))
        if g is None:
            return
        error = np.full((len(self.names), 3), np.nan)
        error[:, 0] = desired[0] - measured
        error[:, 1] = desired[1] - vel
        tol = g.tolerances
        path_ok = not jtc.violated(error, tol.path).any()
        goal_ok = not jtc.violated(error, tol.goal).any()
        g.feedback = (now_ns, desired, measured, vel, error)
        end = jtc.decide(now_s, float(g.curve.knots[-1]), path_ok, goal_ok, tol.goal_time,
                         g.first_sample)
        g.first_sample = False
        if end is not None:
            self._end(g, *end)
            if end[0] != jtc.SUCCESSFUL:
                self._hold()

    def _header(self, now_ns: int):
        from std_msgs.msg import Header
        return Header(stamp=stamp(now_ns))

    def _send_feedback(self) -> None:
        g = self.active
        if g is None or g.feedback is None or g.ended:
            return
        from trajectory_msgs.msg import JointTrajectoryPoint
        now_ns, desired, measured, vel, error = g.feedback
        fb = self.action.Feedback()
        fb.header = self._header(now_ns)
        fb.joint_names = list(self.names)
        since = stamp(max(0, now_ns - int(round(g.start_s * 1e9))))
        fb.desired = JointTrajectoryPoint(positions=desired[0].tolist(),
                                          velocities=desired[1].tolist(),
                                          accelerations=desired[2].tolist())
        fb.actual = JointTrajectoryPoint(positions=measured.tolist(), velocities=vel.tolist())
        fb.error = JointTrajectoryPoint(positions=error[:, 0].tolist(),
                                        velocities=error[:, 1].tolist())
        for point in (fb.desired, fb.actual, fb.error):
            point.time_from_start.sec, point.time_from_start.nanosec = since.sec, since.nanosec
        g.handle.publish_feedback(fb)

    # -- parameters, diagnostics, reset --------------------------------------------
    def _validate(self, params) -> SetParametersResult:
        try:
            changes = {q.name: _TABLE[q.name].check(q.value) for q in params
                       if q.name in _TABLE}
            SpringParams(**{**self.plant.params.__dict__,
                            **{k: v for k, v in changes.items() if k in _SPRING}})
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        spring = {q.name: float(q.value) for q in params if q.name in _SPRING}
        if spring:
            self.plant.set_params(**spring)
        for q in params:
            if q.name == 'stopped_velocity_tolerance':
                self.stopped_velocity = float(q.value)
            elif q.name == 'goal_time':
                self.goal_time = float(q.value)

    def _publish_diagnostics(self) -> None:
        rejected = self.rejected
        fresh = rejected - self._rejected_reported
        p = self.plant.params
        values = {'accepted': self.accepted, 'rejected': self.rejected,
                  'last_reason': self.last_reason, 'executing': self.active is not None,
                  'results': ', '.join(f'{k} {v}' for k, v in sorted(self.results.items())),
                  'joints': len(self.names or ()), 'steps': self.steps,
                  'frequency_hz': p.frequency_hz, 'zeta': p.zeta,
                  'simulate_clock': self.simulate}
        msg = DiagnosticArray(status=[status(
            f'{self.node.get_fully_qualified_name()}: trajectory controller',
            'simulated two-mass spring', 'warn' if fresh else 'ok',
            f'{fresh} goal(s) rejected: {self.last_reason}' if fresh else 'ok', values)])
        msg.header.stamp = stamp(self.now_ns())
        self.diag_pub.publish(msg)
        self._rejected_reported = rejected

    def _on_reset(self, request, response):
        if self.names is not None:
            self.plant.reset(self.plant.base)
        response.success = True
        response.message = f'{len(self.names or ())} payload(s) at rest at their base'
        return response
