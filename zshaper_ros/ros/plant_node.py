# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``plant_node``: the simulated two-mass spring plant as a ROS 2 node.

For every channel of ``command`` a base follows the commanded position and a
payload hangs on a spring (:mod:`zshaper_ros.core.plant` does the physics); the
payload is published on ``payload`` in the same message type (``message_type``).
Parameters: the table :data:`zshaper_ros.core.params.PLANT`, validated in the
on-set callback and applied after the set.  Time base (``simulate_clock``): a
timer at ``rate_hz`` on the node clock, or the plant is the clock, one period per
command, in lockstep with a shaper under ``use_sim_time``.  Bad commands are
rejected, counted (``/diagnostics``) and logged; ``~/reset`` puts every payload at
rest.  With ``message_type`` ``control_msgs/action/FollowJointTrajectory`` the
node is a simulated trajectory controller
(:mod:`zshaper_ros.ros.trajectory_controller`).  doc/design.md, "The plant".
"""
from __future__ import annotations

from typing import Optional

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_srvs.srv import Trigger

from .messages import apply_update, BadMessage, JointStateAdapter, make_adapter, PayloadView
from .plant_clock import LockstepClock
from .ros_common import (create_publisher, declare_table, reliable_qos, run, stamp, status,
                         steady_clock)
from ..core.params import FOLLOW_JOINT_TRAJECTORY_TYPE, PLANT, table_by_name
from ..core.plant import extra_modes, MeasurementNoise, SpringParams, TwoMassPlant

__all__ = ['PlantNode', 'main']

_TABLE = table_by_name(PLANT)
_SPRING = ('mass', 'stiffness', 'damping')
_EXTRA = ('extra_frequency_hz', 'extra_zeta', 'extra_gain')
_NOISE = ('noise_std', 'noise_seed')


class PlantNode(Node):
    """The simulated plant (see the module docstring)."""

    def __init__(self, node_name: str = 'plant', **kwargs):
        super().__init__(node_name, **kwargs)
        p = declare_table(self, PLANT)
        self.message_type = str(p['message_type'])
        if self.message_type == FOLLOW_JOINT_TRAJECTORY_TYPE:   # a simulated controller
            from .trajectory_controller import TrajectoryController
            self.controller = TrajectoryController(self, p)
            return
        self.adapter = make_adapter(self.message_type)          # ValueError if unknown
        self.view = PayloadView(self.adapter)
        self.plant = TwoMassPlant(SpringParams(*(p[n] for n in _SPRING)),
                                  extra_modes(*(p[n] for n in _EXTRA)))
        self._extra = {n: list(p[n]) for n in _EXTRA}
        self.plant.stiffness_slope = p['stiffness_slope']
        self.noise = MeasurementNoise(p['noise_std'], p['noise_seed'])
        self.rate_hz = float(p['rate_hz'])
        self.simulate = bool(p['simulate_clock'])
        self.clock = LockstepClock(self, self.rate_hz, p['idle_period'], p['lockstep_timeout'],
                                   self.simulate, self._step)
        self.sim, self.watchdog = self.clock.sim, self.clock.watchdog
        #: node-clock time of the last real-time tick (None before the first)
        self.last_tick_ns: Optional[int] = None

        self.held = np.zeros(0)          # latest accepted command, every channel
        self.have_command = False
        self.accepted = 0                # commands accepted
        self.rejected = 0                # commands rejected (NaN, malformed)
        self._rejected_reported = 0      # rejections already in a diagnostics message
        self.steps = 0                   # integration steps done
        self._pending: dict = {}         # validated changes, applied after the set

        self.pub = create_publisher(self, self.adapter.msg_class, 'payload', reliable_qos())
        #: what the plant applied at each tick, stamped (as a robot's
        #: controller state): for identification on a time base of its own
        self.applied_pub = create_publisher(self, JointStateAdapter.msg_class, 'applied',
                                            reliable_qos())
        self.sub = self.create_subscription(self.adapter.msg_class, 'command',
                                            self._on_command, reliable_qos())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._steady = steady_clock()
        self.timer = None
        self._restart_timer()
        if self.simulate:
            self.clock.publish()
        self.diag_pub = create_publisher(self, DiagnosticArray, '/diagnostics', reliable_qos(10))
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics,
                                            clock=steady_clock())
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        sp = self.plant.params
        self.get_logger().info(
            f'plant: {self.message_type}, m={sp.mass:g} kg, k={sp.stiffness:g} N/m, '
            f'c={sp.damping:g} N s/m ({sp.frequency_hz:.3f} Hz), {self.rate_hz:g} Hz, '
            f"{'simulated clock' if self.simulate else 'real time'}")

    # -- parameters -------------------------------------------------------
    def _validate(self, params) -> SetParametersResult:
        """
        Check a change: each value against the table, the spring as a whole.

        It is applied after the set, by :meth:`_apply`.
        """
        try:
            changes = {q.name: _TABLE[q.name].check(q.value) for q in params
                       if q.name in _TABLE}
            SpringParams(**{**self.plant.params.__dict__,
                            **{k: v for k, v in changes.items() if k in _SPRING}})
            extra_modes(*(changes.get(n, self._extra[n]) for n in _EXTRA))
        except (ValueError, TypeError) as e:
            self._pending = {}
            return SetParametersResult(successful=False, reason=str(e))
        self._pending = changes
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        changes, self._pending = self._pending, {}
        spring = {k: v for k, v in changes.items() if k in _SPRING}
        if spring:
            self.plant.set_params(**spring)   # the state carries over
        if 'stiffness_slope' in changes:
            self.plant.stiffness_slope = changes['stiffness_slope']
        if any(n in changes for n in _EXTRA):
            self._extra.update({n: list(changes[n]) for n in _EXTRA if n in changes})
            self.plant.set_extra_modes(extra_modes(*(self._extra[n] for n in _EXTRA)))
        if any(n in changes for n in _NOISE):
            self.noise = MeasurementNoise(changes.get('noise_std', self.noise.std),
                                          changes.get('noise_seed', self.noise.seed))
        retime = False
        if 'rate_hz' in changes and changes['rate_hz'] != self.rate_hz:
            self.rate_hz = changes['rate_hz']
            self.sim.set_rate(self.rate_hz)
            retime = not self.simulate
        for name in ('idle_period', 'lockstep_timeout'):
            if name in changes:
                setattr(self.watchdog, name, changes[name])
                retime = retime or self.simulate
        if retime:
            self._restart_timer()

    def _restart_timer(self) -> None:
        """
        Start the one timer of the mode again.

        The lockstep watchdog's check on the steady clock (simulation), or the
        integration at ``rate_hz`` on the node clock (real time).
        """
        if self.timer is not None:
            self.destroy_timer(self.timer)
        if self.simulate:
            self.timer = self.create_timer(self.watchdog.check_period(),
                                           lambda: self.clock.on_idle(self.have_command),
                                           clock=self._steady)
        else:
            self.timer = self.create_timer(1.0 / self.rate_hz, self._on_timer)

    # -- input --------------------------------------------------------------
    def _on_command(self, msg) -> None:
        """Hold the command; in simulation mode advance one period."""
        accepted = self._accept(msg)
        if not self.simulate:
            return
        if accepted and self.adapter.stamped and self.clock.is_stale(msg.header.stamp):
            return                        # answers a tick already simulated
        if self.have_command:
            self.clock.advance(self.have_command)

    def _accept(self, msg) -> bool:
        try:
            index, values = self.adapter.decode(msg)
        except BadMessage as e:
            self.rejected += 1
            self.get_logger().warning(f'rejected command ({self.rejected} so far): {e}',
                                      throttle_duration_sec=1.0)
            return False
        self.accepted += 1
        self.held = apply_update(self.held, index, values, self.adapter.n_channels)
        self.view.update(msg)
        self.have_command = len(self.view.positions) > 0
        return True

    # -- integration ----------------------------------------------------------
    def _step(self, dt: float, when: Time) -> None:
        """Integrate ``dt`` seconds towards the held command and publish."""
        pos, vel = self.plant.step(self.held[self.view.positions], dt)
        pos = self.noise(pos)
        self.steps += 1
        self.pub.publish(self.view.encode(pos, vel, when))
        self.applied_pub.publish(self.view.applied(self.held[self.view.positions], when))

    def _on_timer(self) -> None:
        """Real-time mode: integrate the elapsed node-clock time."""
        now = self.get_clock().now().nanoseconds
        last, self.last_tick_ns = self.last_tick_ns, now
        if last is None or now <= last:
            return
        if self.have_command:
            self._step((now - last) * 1e-9, stamp(now))
        elif (rest := self.view.at_rest()) is not None:   # a robot's state, from the start
            self.pub.publish(rest)

    def diagnostics(self) -> DiagnosticStatus:
        """
        Return the node's status: WARN while commands are being rejected.

        A query: it changes nothing.
        """
        fresh = self.rejected - self._rejected_reported
        p = self.plant.params
        values = {'rejected': self.rejected, 'steps': self.steps,
                  'channels': self.plant.n_channels, 'frequency_hz': p.frequency_hz,
                  'zeta': p.zeta, 'simulate_clock': self.simulate}
        return status(f'{self.get_fully_qualified_name()}: plant', 'simulated two-mass spring',
                      'warn' if fresh else 'ok',
                      f'{fresh} command(s) rejected' if fresh else 'ok', values)

    def _publish_diagnostics(self) -> None:
        rejected = self.rejected
        msg = DiagnosticArray(status=[self.diagnostics()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)
        self._rejected_reported = rejected

    # -- services ---------------------------------------------------------------
    def _on_reset(self, request, response):
        if self.plant.n_channels:
            self.plant.reset(self.plant.base)
        response.success = True
        response.message = f'{self.plant.n_channels} payload(s) at rest at their base'
        return response


def main(args=None) -> int:
    """Entry point of ``plant_node`` (``ros2 run zshaper_ros plant_node``)."""
    return run(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
