"""The shaper node: subscribes raw setpoints, publishes shaped setpoints at
the controller rate.

Run it as ``ros2 run zshaper_ros shaper_node --ros-args --params-file
config/shaper.yaml`` (node name ``zshaper``).

Parameters: the table :data:`zshaper_ros.params.SHAPER` (name, type,
default, unit, range, read-only, description), declared from it with ROS
descriptors, each with a value from its declaration on (an empty array is an
empty array of its type), so GetParameters and ``ros2 param dump`` list them
all and the dumped file given back (``--params-file`` or ``ros2 param load``)
reproduces the design.  An integer for a double parameter (``ros2 param set
/zshaper omega_n 30``, ``rate_hz: 1000`` in a parameters file) is taken as
the double it means; a string or a bool for a number is refused with the
reason.  ``streams`` (read-only) replaces the default stream ``input`` ->
``output`` of ``message_type`` by one stream per name, configured by the
read-only parameters of :data:`zshaper_ros.params.STREAM`:
``<name>.message_type`` (default ``message_type``), ``<name>.input``
(default ``<name>/input``) and ``<name>.output`` (default
``<name>/output``).

Several modes: the shaper is the product (convolution) of one shaper of
type ``shaper`` per mode, ``(omega_n, zeta)`` followed by the pairs of
``extra_omega_n``/``extra_zeta``; its duration is the sum.

Setting any design parameter plans the new design
(:func:`zshaper_ros.plan.plan_design`) in the on-set callback and, once the
set succeeded, switches every stream to it bumplessly
(:meth:`zshaper_ros.stream.ShaperStream.retune`), also while the input
moves; ``set_parameters_atomically`` with several values is one re-design.
A change of ``rate_hz`` restarts the timer at the new rate and retunes to
the taps at that rate the same way (the superposition holds tick by tick).
An invalid value or combination (out of range, extra arrays of different
lengths, a rate too low for the design as :func:`zshaper_ros.realize.realize`
decides it, a shaper too long for the rate) is refused with the reason in
the SetParameters result and changes nothing.

Timing: a timer at ``rate_hz`` on the node clock (``use_sim_time`` works);
:class:`zshaper_ros.schedule.TickSchedule` turns its callbacks into ticks of
the output sequence: indexed by time, a late callback advances the filter by
every elapsed tick (counted as tick overruns) and publishes the ticks it
missed too, oldest first, each with its own stamp, those of the last
``catch_up`` seconds.  A stream publishes nothing before its first input; the
first input initializes its history; inputs are held between messages.
Topics are reliable, keep-last ``qos_depth``, volatile.

Services: ``~/describe`` (std_srvs/Trigger) answers the design as JSON in
``message`` (:func:`zshaper_ros.plan.design_json`: the keys of ``zshaper
design --json``, ``taps`` at the node's rate, plus ``enabled``); ``~/reset``
forgets every stream's state.  Diagnostics on ``/diagnostics`` every
``diagnostics_period`` (steady clock).  Bad input (see
:mod:`zshaper_ros.messages`) is rejected, counted and logged (throttled); it
never reaches the output.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from . import ros_common as rc
from .messages import BadMessage, make_adapter
from .params import DESIGN_PARAMETERS, SHAPER, STREAM
from .plan import Plan, design_json, plan_design
from .schedule import TickSchedule
from .stream import ShaperStream, SparseTaps

__all__ = ["ShaperNode", "main"]


class _Stream:
    """One input topic -> one output topic, with its adapter and core."""

    def __init__(self, node: "ShaperNode", name: str, type_name: str, input_topic: str,
                 output_topic: str, qos, taps: SparseTaps) -> None:
        self.node = node
        self.name = name
        self.adapter = make_adapter(type_name)
        self.type_name = self.adapter.type_name
        self.core = ShaperStream(taps)
        self.received = 0
        self.rejected = 0
        self.rejected_reported = 0  # rejections already counted in a diagnostics report
        self.published = 0
        self.last_reason = ""
        self.last_input_ns: Optional[int] = None
        cls = self.adapter.msg_class
        self.pub = node.create_publisher(cls, output_topic, qos)
        self.sub = node.create_subscription(cls, input_topic, self.on_input, qos)

    def on_input(self, msg) -> None:
        try:
            index, values = self.adapter.decode(msg)
        except BadMessage as exc:
            self.rejected += 1
            self.last_reason = str(exc)
            self.node.get_logger().warning(
                f"stream {self.name}: rejected input ({exc}); {self.rejected} so far",
                throttle_duration_sec=1.0)
            return
        self.core.set_input(values, index)
        self.received += 1
        self.last_input_ns = self.node.get_clock().now().nanoseconds

    def tick(self, k: int, stamp) -> None:
        """Advance ``k`` ticks; publish the output of the last one."""
        if self.core.initialized:
            self.pub.publish(self.adapter.encode(self.core.tick(k), stamp))
            self.published += 1

    def reset(self) -> None:
        self.core.reset()
        self.adapter.reset()


class ShaperNode(Node):
    """The shaper node (default name ``zshaper``); see the module docstring."""

    def __init__(self, node_name: str = "zshaper", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._params = rc.declare_table(self, SHAPER)
        self._plan = plan_design(self._params)
        self._pending: Optional[Plan] = None
        qos = rc.reliable_qos(self._params["qos_depth"])
        self.streams = [_Stream(self, *spec, qos, self._plan.effective)
                        for spec in self._stream_specs()]
        self._any_stamped = any(s.adapter.stamped for s in self.streams)
        self.schedule = TickSchedule(self._plan.config["rate_hz"], self._params["catch_up"])
        self._timer = self.create_timer(1.0 / self.schedule.rate_hz, self._on_tick)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_timer = self.create_timer(self._params["diagnostics_period"],
                                             self.publish_diagnostics,
                                             clock=rc.steady_clock())
        self.create_service(Trigger, "~/describe", self._on_describe)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(
            f"shaping {len(self.streams)} stream(s) with {self._summary(self._plan)}")

    @property
    def overruns(self) -> int:
        """Ticks skipped by late timer callbacks (see :class:`TickSchedule`)."""
        return self.schedule.overruns

    @property
    def ticks(self) -> int:
        return self.schedule.ticks

    # -- parameters ------------------------------------------------------------
    def _stream_specs(self) -> list[tuple[str, str, str, str]]:
        """(name, message type, input topic, output topic) of every stream."""
        default_type = self._params["message_type"]
        names = self._params["streams"]
        if not names:
            return [("default", default_type, "input", "output")]
        if len(set(names)) != len(names):
            raise ValueError(f"streams must be distinct names, got {names!r}")
        specs = []
        for name in names:
            values = [rc.declare(self, p, f"{name}.{p.name}",
                                 default_type if p.default is None
                                 else p.default.format(stream=name))
                      for p in STREAM]
            specs.append((name, *values))
        return specs

    def _validate(self, params) -> SetParametersResult:
        changed = {p.name: p.value for p in params if p.name in DESIGN_PARAMETERS}
        if not changed:
            return SetParametersResult(successful=True)
        config = dict(self._plan.config)
        config.update(changed)
        try:
            self._pending = plan_design(config)
        except (ValueError, TypeError) as exc:
            self._pending = None
            self.get_logger().warning(f"refused parameters {sorted(changed)}: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        plan, self._pending = self._pending, None
        if plan is None:
            return
        old, self._plan = self._plan, plan
        if not np.array_equal(old.effective.dense(), plan.effective.dense()):
            for s in self.streams:
                s.core.retune(plan.effective)
        if old.config["rate_hz"] != plan.config["rate_hz"]:
            self.destroy_timer(self._timer)
            self.schedule.start(plan.config["rate_hz"])
            self._timer = self.create_timer(1.0 / self.schedule.rate_hz, self._on_tick)
        self.get_logger().info(f"re-designed: {self._summary(plan)}")

    @staticmethod
    def _summary(plan: Plan) -> str:
        c = plan.config
        state = "" if c["enabled"] else " (disabled: pass-through)"
        return (f"{c['shaper']} shaper, {len(plan.shaper.modes) or 1} mode(s), duration "
                f"{plan.taps.duration:.4g} s, {len(plan.effective.indices)} nonzero taps at "
                f"{c['rate_hz']:g} Hz{state}")

    @property
    def plan(self) -> Plan:
        """The design in force."""
        return self._plan

    # -- time ------------------------------------------------------------------
    def _on_tick(self) -> None:
        for advance, t_ns in self.schedule.on_time(self.get_clock().now().nanoseconds):
            stamp = rc.stamp(t_ns) if self._any_stamped else None
            for s in self.streams:
                s.tick(advance, stamp)

    # -- services ----------------------------------------------------------------
    def _on_describe(self, request, response):
        response.success = True
        response.message = design_json(self._plan)
        return response

    def _on_reset(self, request, response):
        for s in self.streams:
            s.reset()
        response.success = True
        response.message = f"reset {len(self.streams)} stream(s)"
        self.get_logger().info("reset: every stream waits for its first input")
        return response

    # -- diagnostics -------------------------------------------------------------
    def diagnostics(self) -> DiagnosticArray:
        """The /diagnostics message: the design, then one status per stream
        (a query: it changes nothing)."""
        now = self.get_clock().now()
        plan, c = self._plan, self._plan.config
        hw = self.get_fully_qualified_name()
        frozen = max((s.core.frozen_segments for s in self.streams), default=0)
        statuses = [rc.status(
            f"{self.get_name()}: design", hw, "ok", self._summary(plan),
            {"type": c["shaper"], "enabled": c["enabled"],
             "duration_s": float(plan.taps.duration),
             "delay_s": float(plan.report.get("taps_delay_s", 0.0)),
             "insensitivity": plan.report.get("insensitivity"), "vtol": float(c["vtol"]),
             "rate_hz": float(c["rate_hz"]), "nonzero_taps": len(plan.effective.indices),
             "tick_overruns": self.overruns, "ticks": self.ticks,
             "retuning_segments": frozen})]
        for s in self.streams:
            age = ((now.nanoseconds - s.last_input_ns) * 1e-9
                   if s.last_input_ns is not None else float("nan"))
            level, message = "ok", "shaping"
            if not s.core.initialized:
                level, message = "warn", "no input yet"
            recent = s.rejected - s.rejected_reported
            if recent:  # warn while rejections go on, not forever after one
                level, message = "warn", (f"{recent} rejected input(s) since the last report "
                                          f"({s.rejected} in all): {s.last_reason}")
            statuses.append(rc.status(
                f"{self.get_name()}: stream {s.name}", hw, level, message,
                {"message_type": s.type_name, "input": s.sub.topic_name,
                 "output": s.pub.topic_name, "messages": s.received, "rejected": s.rejected,
                 "published": s.published, "input_age_s": age,
                 "channels": s.core.n_channels}))
        return DiagnosticArray(header=Header(stamp=now.to_msg()), status=statuses)

    def publish_diagnostics(self) -> None:
        """Publish :meth:`diagnostics`; the rejections it reported count as
        reported from now on (a stream warns while rejections go on)."""
        counts = [s.rejected for s in self.streams]
        self._diag_pub.publish(self.diagnostics())
        for s, n in zip(self.streams, counts):
            s.rejected_reported = n


def main(args=None) -> int:
    """Entry point ``shaper_node``."""
    return rc.run(ShaperNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
