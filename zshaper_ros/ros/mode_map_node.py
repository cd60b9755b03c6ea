# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``mode_map_node`` (node ``zshaper_modes``): the modes of the pose the arm is in.

It reads the map file ``map_file`` (read-only; a bad map stops the node at
start, exit status 1, one line), subscribes ``joint_states``
(sensor_msgs/msg/JointState: the pose joints found by name, any order,
others ignored) and publishes ``modes`` (std_msgs/msg/Float64MultiArray,
``[omega_1, zeta_1, omega_2, zeta_2, ...]`` rad/s, the shaper node's layout
and QoS) whenever the interpolated modes change by ``min_change`` or more,
at most ``max_rate_hz`` times a second.  A message lacking a pose joint (or
with a non-finite pose) is counted, warned about (throttled) and publishes
nothing.  ``/diagnostics``: the pose in use, inside or outside the map, the
modes published.  The parameters: :data:`zshaper_ros.core.mode_map.MODE_MAP`;
the interpolation: :mod:`zshaper_ros.core.mode_map`; the guide: doc/mode_map.md.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .ros_common import create_publisher, declare_table, reliable_qos, run, status, steady_clock
from ..core.mode_map import load_map, MapError, MODE_MAP, PoseScheduler
from ..core.params import table_by_name

__all__ = ['ModeMapNode', 'main']

_TABLE = table_by_name(MODE_MAP)
#: keep-last depth of the joint_states subscription
JOINT_STATES_DEPTH = 10


class ModeMapNode(Node):
    """The mode map as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'zshaper_modes', **kwargs):
        super().__init__(node_name, **kwargs)
        p = declare_table(self, MODE_MAP)
        if not p['map_file']:
            raise ValueError('mode_map_node needs the parameter map_file (a mode map YAML '
                             'file): --ros-args -p map_file:=FILE.yaml')
        try:
            self.map = load_map(p['map_file'])
            self.scheduler = PoseScheduler(self.map, p['pose_joints'], p['max_rate_hz'],
                                           p['min_change'])
        except MapError as e:
            raise ValueError(str(e)) from None
        self.map_file = p['map_file']
        self.received = 0           # joint_states messages
        self.lacking = 0            # messages without the pose (missing joint, NaN)
        self._lacking_reported = 0
        self.reason = ''
        self.published = 0          # modes messages
        self.pub = create_publisher(self, Float64MultiArray, 'modes', reliable_qos(1))
        self.sub = self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                            reliable_qos(JOINT_STATES_DEPTH))
        self._flush_timer = None
        self._restart_flush_timer()
        self.diag_pub = create_publisher(self, DiagnosticArray, '/diagnostics', reliable_qos(10))
        self.diag_timer = self.create_timer(p['diagnostics_period'], self.publish_diagnostics,
                                            clock=steady_clock())
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(
            f'mode map {self.map_file}: {len(self.map.points)} point(s), '
            f'{self.map.n_modes} mode(s), joints {list(self.scheduler.joints)}')

    # -- parameters -------------------------------------------------------
    def _validate(self, params) -> SetParametersResult:
        try:
            for q in params:
                if q.name in _TABLE:
                    _TABLE[q.name].check(q.value)
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        for q in params:
            if q.name == 'max_rate_hz':
                self.scheduler.max_rate_hz = float(q.value)
                self._restart_flush_timer()
            elif q.name == 'min_change':
                self.scheduler.min_change = float(q.value)

    def _restart_flush_timer(self) -> None:
        """Publish a pose held back by the rate limit when due, even if no message follows."""
        if self._flush_timer is not None:
            self.destroy_timer(self._flush_timer)
        self._flush_timer = self.create_timer(1.0 / self.scheduler.max_rate_hz, self._flush)
        if self.scheduler.pending is None:
            self._flush_timer.cancel()

    # -- input ------------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_joint_states(self, msg: JointState) -> None:
        self.received += 1
        pose, reason = self.scheduler.pose_of(msg.name, msg.position)
        if pose is None:
            self.lacking += 1
            self.reason = reason
            self.get_logger().warning(f'{reason}: nothing published ({self.lacking} such '
                                      f'message(s) so far)', throttle_duration_sec=1.0)
            return
        waiting = self.scheduler.pending is not None
        self._publish(self.scheduler.update(pose, self._now_s()))
        if (self.scheduler.pending is not None) != waiting:   # the flush timer runs only then
            if waiting:
                self._flush_timer.cancel()
            else:
                self._flush_timer.reset()

    def _flush(self) -> None:
        self._publish(self.scheduler.flush(self._now_s()))
        if self.scheduler.pending is None:
            self._flush_timer.cancel()

    def _publish(self, data) -> None:
        if data is None:
            return
        self.pub.publish(Float64MultiArray(data=data))
        self.published += 1

    # -- diagnostics --------------------------------------------------------
    def diagnostics(self) -> DiagnosticArray:
        """Return the /diagnostics message (a query: it changes nothing)."""
        s = self.scheduler
        fresh = self.lacking - self._lacking_reported
        values = {'map_file': self.map_file, 'points': len(self.map.points),
                  'joints': ' '.join(s.joints), 'received': self.received,
                  'lacking_pose': self.lacking, 'published': self.published}
        level, message = 'ok', 'ok'
        if s.lookup is None:
            level, message = 'warn', 'no pose yet'
        else:
            values['pose'] = ' '.join(f'{v:.6g}' for v in s.pose)
            values['inside_map'] = s.lookup.inside
            if not s.lookup.inside:
                level = 'warn'
                message = (f'pose outside the map: the modes of point {s.lookup.nearest + 1} '
                           f'(the nearest)')
        if s.published is not None:
            values['modes'] = ' '.join(f'{v:.6g}' for v in s.published)
        if fresh:
            level, message = 'warn', f'{fresh} joint_states message(s) without the pose: ' + \
                self.reason
        msg = DiagnosticArray(status=[status(f'{self.get_fully_qualified_name()}: mode map',
                                             'mode map', level, message, values)])
        msg.header.stamp = self.get_clock().now().to_msg()
        return msg

    def publish_diagnostics(self) -> None:
        """Publish :meth:`diagnostics`; the messages without a pose it reported count as told."""
        lacking = self.lacking
        self.diag_pub.publish(self.diagnostics())
        self._lacking_reported = lacking


def main(args=None) -> int:
    """Entry point of ``mode_map_node`` (``ros2 run zshaper_ros mode_map_node``)."""
    return run(ModeMapNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
