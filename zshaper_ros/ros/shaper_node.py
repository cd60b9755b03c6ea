# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node: subscribes raw setpoints, publishes shaped setpoints at the controller rate.

Run it as ``ros2 run zshaper_ros shaper_node --ros-args --params-file
config/shaper.yaml`` (node name ``zshaper``).  Parameters: the tables
:data:`zshaper_ros.core.params.SHAPER` and ``STREAM``.  Topics: the streams'
inputs and outputs, ``modes`` (std_msgs/Float64MultiArray, ``[omega_n_1,
zeta_1, ...]``) and ``/diagnostics``; services ``~/describe`` (the design as
JSON) and ``~/reset``.  The node only adapts: the state and its lock are in
:class:`~zshaper_ros.ros.shaping.Shaping`, the streams in
:mod:`zshaper_ros.ros.streams`, the ticks in :mod:`zshaper_ros.ros.ticks`.
How it works, and why: doc/design.md, "The ROS shell".
"""
from __future__ import annotations

from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from . import ros_common as rc
from .shaper_status import diagnostics, summary
from .shaping import MODE_PARAMETERS, Shaping
from .streams import make_stream
from .ticks import tick_source, TickSource
from ..core.params import DESIGN_PARAMETERS, SHAPER, STREAM, table_by_name
from ..core.plan import design_json

__all__ = ['ShaperNode', 'MODE_PARAMETERS', 'main']

_TABLE = table_by_name(SHAPER)


class ShaperNode(Node):
    """The shaper node (default name ``zshaper``); see the module docstring."""

    def __init__(self, node_name: str = 'zshaper', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._params = rc.declare_table(self, SHAPER)
        self.shaping = Shaping(self, self._params, self._params['catch_up'])
        self._pending = None
        qos = rc.reliable_qos(self._params['qos_depth'])
        self.shaping.streams = [make_stream(self, self.shaping, *spec, qos)
                                for spec in self._stream_specs()]
        # keep-last 1: the newest modes are what counts
        self.modes_sub = self.create_subscription(Float64MultiArray, 'modes',
                                                  self.shaping.on_modes, rc.reliable_qos(1))
        self._ticks: Optional[TickSource] = None
        self._restart_ticks()
        # a clock going back (a simulator reset): its tick 0 is published at once
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False),
            post_callback=lambda jump: self.shaping.tick())
        self._diag_pub = rc.create_publisher(self, DiagnosticArray, '/diagnostics', 10)
        self.create_timer(self._params['diagnostics_period'], self.publish_diagnostics,
                          clock=rc.steady_clock())
        self.create_service(Trigger, '~/describe', self._on_describe)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.add_post_set_parameters_callback(self._on_sim_time)
        self.get_logger().info(f'shaping {len(self.streams)} stream(s) with {summary(self.plan)}')

    # -- what tests, benchmarks and demos read ----------------------------------
    lock = property(lambda self: self.shaping.lock, doc='The lock of the shared state.')
    plan = property(lambda self: self.shaping.plan, doc='The design in force.')
    streams = property(lambda self: self.shaping.streams, doc='The streams.')
    schedule = property(lambda self: self.shaping.schedule, doc='The tick schedule.')
    ticks = property(lambda self: self.schedule.ticks, doc='Ticks advanced in all.')
    overruns = property(lambda self: self.schedule.overruns, doc='Ticks late callbacks skipped.')
    tick_source = property(lambda self: self._ticks.kind, doc='"thread" or "timer".')

    def tick_lateness_us(self, clear: bool = False) -> dict:
        """Return p50 / p99 / max µs the tick thread's calls came late (NaN: a timer)."""
        return self._ticks.lateness_us(clear)

    # -- parameters ---------------------------------------------------------------
    def _stream_specs(self) -> list[tuple[str, str, str, str]]:
        """Return (name, message type, input topic, output topic) of every stream."""
        default_type, names = self._params['message_type'], self._params['streams']
        if not names:
            return [('default', default_type, 'input', 'output')]
        if len(set(names)) != len(names):
            raise ValueError(f'streams must be distinct names, got {names!r}')
        return [(name, *[rc.declare(self, p, f'{name}.{p.name}', default_type
                                    if p.default is None else p.default.format(stream=name))
                         for p in STREAM]) for name in names]

    def _validate(self, params) -> SetParametersResult:
        """Plan the design a change stands for; :meth:`_apply` puts it in force."""
        self._pending = None
        changed = {p.name: p.value for p in params if p.name in DESIGN_PARAMETERS}
        if not changed:
            return SetParametersResult(successful=True)
        try:
            checked = {n: _TABLE[n].check(v) for n, v in changed.items()}
            self._pending = self.shaping.plan_change(
                checked, bool(set(changed) & set(MODE_PARAMETERS)))
        except (ValueError, TypeError) as exc:
            self.get_logger().warning(f'refused parameters {sorted(changed)}: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        if self.shaping.apply(pending):
            self._restart_ticks()
        self.get_logger().info(f're-designed: {summary(self.plan)}')

    def _on_sim_time(self, params) -> None:
        """``use_sim_time`` set: the ticks follow the clock it selects."""
        if any(p.name == 'use_sim_time' for p in params):
            self._restart_ticks()

    def _restart_ticks(self) -> None:
        """
        Start the ticks at the planned rate, on a new timeline.

        The node's thread on the system clock, else a timer on the node clock
        (``tick_thread`` false or ``use_sim_time``).
        """
        thread = bool(self._params['tick_thread']
                      and not self.get_parameter('use_sim_time').value)
        with self.lock:
            self.schedule.start(self.plan.config['rate_hz'])
            self.shaping.thread_ticks = thread
        if self._ticks is not None:
            self._ticks.stop()
        self._ticks = tick_source(self, self.shaping.tick, self.schedule.rate_hz, thread)

    # -- services and diagnostics -----------------------------------------------------
    def _on_describe(self, request, response):
        with self.lock:
            plan, extra = self.plan, self.shaping.modes.report()
        response.success, response.message = True, design_json(plan, **extra)
        return response

    def _on_reset(self, request, response):
        self.shaping.reset()
        response.success, response.message = True, f'reset {len(self.streams)} stream(s)'
        self.get_logger().info('reset: every stream waits for its first input')
        return response

    def diagnostics(self) -> DiagnosticArray:
        """Return the /diagnostics message (a query: it changes nothing)."""
        late = self.tick_lateness_us()          # outside the lock: it sorts 10^4 samples
        late = {'tick_late_p50_us': late['p50'], 'tick_late_p99_us': late['p99'],
                'tick_late_max_us': late['max']}
        with self.lock:
            return diagnostics(self, self.shaping, late)

    def publish_diagnostics(self) -> None:
        """Publish :meth:`diagnostics`; the rejections it reported count as reported."""
        modes = self.shaping.modes
        counts, modes_rejected = [s.rejected for s in self.streams], modes.rejected
        self._diag_pub.publish(self.diagnostics())
        for s, n in zip(self.streams, counts):
            s.rejected_reported = n
        modes.rejected_reported = modes_rejected

    def destroy_node(self):
        if self._ticks is not None:
            self._ticks.stop()
        self.shaping.modes.close()
        return super().destroy_node()


def _counter(name: str) -> property:
    return property(lambda self: getattr(self.shaping.modes, name),
                    doc=f"The ``modes`` topic's count {name!r}.")


_COUNTERS = {'modes_received': 'received', 'modes_rejected': 'rejected',
             'modes_applied': 'applied', 'modes_superseded': 'superseded',
             'modes_repeated': 'repeated', 'modes_retuned_on_tick': 'retuned_here'}
for _name, _attr in _COUNTERS.items():
    setattr(ShaperNode, _name, _counter(_attr))


def main(args=None) -> int:
    """Entry point ``shaper_node``."""
    return rc.run(ShaperNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
