"""The shaper node: subscribes raw setpoints, publishes shaped setpoints at
the controller rate (DESIGN.md sections 4 and 6).

Run it as ``ros2 run zshaper_ros shaper_node --ros-args --params-file
config/shaper.yaml`` (node name ``zshaper``).

Parameters (all declared with a descriptor: description with units, ranges):

=================  =========================================================
``shaper``         ``none``, ``zv``, ``zvd``, ``ei``
``omega_n``        natural frequency of the primary mode, rad/s
``zeta``           damping ratio of the primary mode, [0, 0.99]
``vtol``           vibration tolerance V of EI shapers (fraction, 0.05 = 5 %)
``humps``          EI hump count
``derivatives``    ZVD order (1 = ZVD, 2 = ZVDD, ...)
``extra_omega_n``  further modes, rad/s (double array, may be empty)
``extra_zeta``     their damping ratios: empty (all undamped) or one per
                   ``extra_omega_n`` entry (parallel arrays)
``rate_hz``        controller (output) rate, Hz
``enabled``        false: pass the input through (taps ``[1]``)
``message_type``   read-only; the default stream's type
``streams``        read-only string array; empty: one stream ``input`` ->
                   ``output`` of ``message_type``.  Otherwise one stream per
                   name, configured by the read-only parameters
                   ``<name>.message_type`` (default ``message_type``),
                   ``<name>.input`` (default ``<name>/input``) and
                   ``<name>.output`` (default ``<name>/output``)
``qos_depth``      read-only; depth of the reliable keep-last QoS of every
                   input and output topic (default 10)
``catch_up``       read-only; how far back (s) a late timer callback still
                   publishes the ticks it missed (default 0.25; 0: only the
                   latest)
``diagnostics_period``  read-only; seconds between /diagnostics messages
                   (steady clock, also under sim time)
=================  =========================================================

Several modes: the shaper is the product (convolution) of one shaper of
type ``shaper`` per mode, ``(omega_n, zeta)`` followed by the pairs of
``extra_omega_n``/``extra_zeta``; its duration is the sum.  The array
parameters are declared by type only while empty (ROS cannot type ``[]``),
so GetParameters reports them as not set until a value is given; set them
to an empty double array to remove the extra modes again.

Setting any design parameter re-designs and switches every stream
bumplessly (:class:`zshaper_ros.stream.ShaperStream.retune`), also while the
input moves; ``set_parameters_atomically`` with several values is one
re-design.  A change of ``rate_hz`` restarts the timer at the new rate and
retunes to the taps at that rate the same way (the superposition holds tick
by tick).  An invalid value or combination (out of range, extra arrays of
different lengths, a rate too low for the design as
:func:`zshaper_ros.realize.realize` decides it, a shaper too long for the
rate) is refused with the reason in
the SetParameters result and changes nothing.

Timing: a timer at ``rate_hz`` on the node clock (``use_sim_time`` works).
The output is indexed by time, ``n = round((now - t0) * rate_hz)``: a late
callback advances the filter by every elapsed tick (counted as tick
overruns) and publishes the ticks it missed too, oldest first, each with its
own stamp, those of the last ``catch_up`` seconds (older ones of a longer
stall are skipped), so downstream sees every tick of the controller-rate
sequence.  A stream publishes nothing before its first
input; the first input initializes its history; inputs are held between
messages.  Topics are reliable, keep-last ``qos_depth``, volatile.

Services: ``~/describe`` (std_srvs/Trigger) answers the design as JSON in
``message`` (the keys of ``zshaper design --json``, ``taps`` at the node's
rate, plus ``enabled``); ``~/reset``
forgets every stream's state.  Diagnostics on ``/diagnostics``.  Bad input
(see :mod:`zshaper_ros.messages`) is rejected, counted and logged
(throttled); it never reaches the output.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from . import ros_common as rc
from .design import SHAPER_NAMES, Shaper, design_modes
from .messages import MESSAGE_TYPES, BadMessage, make_adapter
from .realize import Taps, realize
from .report import design_report
from .stream import ShaperStream, SparseTaps

__all__ = ["ShaperNode", "Plan", "plan_design", "design_json", "DESIGN_PARAMETERS",
           "DEFAULTS", "MAX_TAPS", "main"]

#: The paper's setup: 2-hump EI, V = 5 %, 4 Hz undamped, 500 Hz controller.
DEFAULTS = {
    "shaper": "ei", "omega_n": 2.0 * math.pi * 4.0, "zeta": 0.0, "vtol": 0.05, "humps": 2,
    "derivatives": 1, "extra_omega_n": [], "extra_zeta": [], "rate_hz": 500.0,
    "enabled": True,
}
#: Parameters whose change re-designs.
DESIGN_PARAMETERS = tuple(DEFAULTS)
#: Longest tap sequence accepted (ring buffer rows).
MAX_TAPS = 1 << 20

OMEGA_RANGE = (0.1, 1.0e5)
ZETA_RANGE = (0.0, 0.99)
VTOL_RANGE = (1.0e-4, 0.99)
RATE_RANGE = (1.0, 1.0e5)


# --------------------------------------------------------------------------
# the design a parameter set stands for (pure)

@dataclass(frozen=True)
class Plan:
    """A validated parameter set and the design it stands for."""

    config: dict
    shaper: Shaper
    taps: Taps
    #: what the streams apply: the realized taps, or [1] when disabled/none
    effective: SparseTaps
    #: :func:`zshaper_ros.report.design_report` of the design and its taps
    report: dict


def _float_list(name: str, values, lo: float, hi: float) -> list[float]:
    out = [float(v) for v in (values or [])]
    for v in out:
        if not (lo <= v <= hi):
            raise ValueError(f"{name} entries must be in [{lo:g}, {hi:g}], got {v!r}")
    return out


def plan_design(config: dict) -> Plan:
    """Validate a full parameter set (:data:`DEFAULTS` keys) and design it.

    ValueError naming the parameter and the reason otherwise."""
    c = dict(config)
    extra_w = _float_list("extra_omega_n", c.get("extra_omega_n"), *OMEGA_RANGE)
    extra_z = _float_list("extra_zeta", c.get("extra_zeta"), *ZETA_RANGE)
    if extra_z and len(extra_z) != len(extra_w):
        raise ValueError(f"extra_zeta must be empty or have one entry per extra_omega_n "
                         f"({len(extra_z)} != {len(extra_w)})")
    rate = float(c["rate_hz"])
    if not (math.isfinite(rate) and RATE_RANGE[0] <= rate <= RATE_RANGE[1]):
        raise ValueError(f"rate_hz must be in [{RATE_RANGE[0]:g}, {RATE_RANGE[1]:g}] Hz, "
                         f"got {c['rate_hz']!r}")
    shaper = design_modes(c["shaper"], [float(c["omega_n"])] + extra_w,
                          [float(c["zeta"])] + (extra_z or [0.0] * len(extra_w)),
                          vtol=float(c["vtol"]), humps=int(c["humps"]),
                          derivatives=int(c["derivatives"]))
    n_taps = int(math.floor(shaper.duration * rate)) + 2
    if n_taps > MAX_TAPS:
        raise ValueError(f"the shaper lasts {shaper.duration:.4g} s, {n_taps} taps at rate_hz "
                         f"{rate:g} Hz (at most {MAX_TAPS}): raise omega_n or lower rate_hz")
    taps = realize(shaper, rate)
    sparse = SparseTaps(taps)
    active = bool(c["enabled"]) and c["shaper"] != "none"
    effective = sparse if active else SparseTaps.identity()
    c.update(extra_omega_n=extra_w, extra_zeta=extra_z, rate_hz=rate)
    return Plan(c, shaper, taps, effective, design_report(shaper, taps))


def design_json(plan: Plan) -> str:
    """``~/describe``'s answer: the design report (the keys of ``zshaper
    design --json``, taps at the node's rate) plus ``enabled``."""
    return json.dumps(dict(plan.report, enabled=bool(plan.config["enabled"])))


# --------------------------------------------------------------------------
# the ROS shell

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
        self._declare()
        self._plan = plan_design({k: self._param(k) for k in DESIGN_PARAMETERS})
        self._pending: Optional[Plan] = None
        qos = rc.reliable_qos(self._param("qos_depth"))
        self.streams = [_Stream(self, *spec, qos, self._plan.effective)
                        for spec in self._stream_specs()]
        self._any_stamped = any(s.adapter.stamped for s in self.streams)
        self.overruns = 0
        self.ticks = 0
        self._catch_up_s = float(self._param("catch_up"))
        self._timer = None
        self._start_timer()
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_timer = self.create_timer(self._param("diagnostics_period"),
                                             self.publish_diagnostics,
                                             clock=rc.steady_clock())
        self.create_service(Trigger, "~/describe", self._on_describe)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(
            f"shaping {len(self.streams)} stream(s) with {self._summary(self._plan)}")

    # -- parameters ------------------------------------------------------------
    def _param(self, name: str):
        if name in ("extra_omega_n", "extra_zeta", "streams"):
            try:  # declared by type only when empty (ROS cannot type [])
                return list(self.get_parameter(name).value or [])
            except ParameterUninitializedException:
                return []
        return self.get_parameter(name).value

    def _declare(self) -> None:
        d = DEFAULTS
        specs = {
            "shaper": rc.string_param(d["shaper"], "shaper type", SHAPER_NAMES),
            "omega_n": rc.float_param(d["omega_n"], "natural frequency of the primary mode, "
                                      "rad/s", *OMEGA_RANGE),
            "zeta": rc.float_param(d["zeta"], "damping ratio of the primary mode (dimensionless)",
                                   *ZETA_RANGE),
            "vtol": rc.float_param(d["vtol"], "vibration tolerance V of EI shapers, fraction "
                                   "of the unshaped residual vibration (0.05 = 5 %)",
                                   *VTOL_RANGE),
            "humps": rc.int_param(d["humps"], "EI hump count", 1, 16),
            "derivatives": rc.int_param(d["derivatives"], "ZVD order: 1 ZVD, 2 ZVDD, ...",
                                        1, 16),
            "extra_omega_n": rc.array_param(
                "double", d["extra_omega_n"], "natural frequencies of further modes, rad/s",
                f"each in [{OMEGA_RANGE[0]:g}, {OMEGA_RANGE[1]:g}]"),
            "extra_zeta": rc.array_param(
                "double", d["extra_zeta"], "damping ratios of the further modes",
                "empty (undamped) or one entry per extra_omega_n, each in [0, 0.99]"),
            "rate_hz": rc.float_param(d["rate_hz"], "controller (output) rate, Hz; must be "
                                      "high enough to realize the design", *RATE_RANGE),
            "enabled": rc.bool_param(d["enabled"], "shape (true) or pass through (false)"),
            "message_type": rc.string_param("std_msgs/msg/Float64MultiArray",
                                            "message type of the default stream",
                                            MESSAGE_TYPES, read_only=True),
            "streams": rc.array_param("string", [], "names of the streams; empty: one "
                                      "stream input -> output", read_only=True),
            "qos_depth": rc.int_param(10, "depth of the reliable keep-last QoS of the "
                                      "topics (messages)", 1, 10000, read_only=True),
            "catch_up": rc.float_param(0.25, "how far back, s, a late timer callback still "
                                       "publishes the ticks it missed, oldest first "
                                       "(0: only the latest)", 0.0, 10.0, read_only=True),
            "diagnostics_period": rc.float_param(1.0, "period of /diagnostics, s (steady "
                                                 "clock)", 0.01, 3600.0, read_only=True),
        }
        for name, (default, desc) in specs.items():
            self.declare_parameter(name, default, desc)

    def _stream_specs(self) -> list[tuple[str, str, str, str]]:
        """(name, message type, input topic, output topic) of every stream."""
        default_type = self._param("message_type")
        names = self._param("streams")
        if not names:
            return [("default", default_type, "input", "output")]
        if len(set(names)) != len(names):
            raise ValueError(f"streams must be distinct names, got {names!r}")
        specs = []
        for name in names:
            t = self.declare_parameter(*self._ro(f"{name}.message_type", default_type,
                                                 f"message type of stream {name}")).value
            i = self.declare_parameter(*self._ro(f"{name}.input", f"{name}/input",
                                                 f"input topic of stream {name}")).value
            o = self.declare_parameter(*self._ro(f"{name}.output", f"{name}/output",
                                                 f"output topic of stream {name}")).value
            specs.append((name, t, i, o))
        return specs

    @staticmethod
    def _ro(name: str, default: str, description: str):
        return (name, *rc.string_param(default, description, read_only=True))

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
            self._start_timer()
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
    def _start_timer(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
        rate = self._plan.config["rate_hz"]
        self._rate = rate
        self._catch_up_ticks = int(self._catch_up_s * rate + 1e-9)
        self._t0: Optional[int] = None
        self._n_last = -1
        self._timer = self.create_timer(1.0 / rate, self._on_tick)

    def _on_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._t0 is None:
            self._t0 = now
        n = round((now - self._t0) * self._rate * 1e-9)
        k = n - self._n_last
        if k <= 0:
            if k < 0:  # the clock went back (sim time restarted): re-base
                self._t0, self._n_last = now, 0
            return
        if k > 1:
            self.overruns += k - 1
        self._n_last = n
        self.ticks += k
        # A late callback publishes the ticks it missed too, oldest first,
        # those of the last catch_up seconds (a longer stall advances past
        # the older ones silently): downstream sees every tick of the
        # controller-rate sequence, each stamped with its own tick time.
        published = min(k, self._catch_up_ticks + 1)
        first = n - published + 1
        for j in range(first, n + 1):
            stamp = (rc.stamp(self._t0 + round(j * 1e9 / self._rate)) if self._any_stamped
                     else None)
            advance = k - published + 1 if j == first else 1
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
        """The /diagnostics message: the design, then one status per stream."""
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
            s.rejected_reported = s.rejected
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
        self._diag_pub.publish(self.diagnostics())


def main(args=None) -> int:
    """Entry point ``shaper_node``."""
    return rc.run(ShaperNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
