"""``plant_node``: the simulated two-mass spring plant as a ROS 2 node.

For every channel of the ``command`` topic a base follows the commanded
position and a payload hangs on a spring (:mod:`zshaper_ros.plant` does the
physics); the payload is published on ``payload`` with the same message type
(``message_type``, read-only; for ``sensor_msgs/msg/JointState`` the payload
position and velocity of every joint that has a commanded position).

Parameters: ``mass`` (kg), ``stiffness`` (N/m), ``damping`` (N s/m) change
live; ``rate_hz`` is the integration rate; ``simulate_clock`` (read-only)
selects the time base:

* real time (default): a timer at ``rate_hz`` on the node clock integrates
  the elapsed time with the latest command;
* simulation (``simulate_clock: true``): the plant *is* the clock.  It
  publishes ``/clock`` and advances one period per command received, so that
  a shaper node with ``use_sim_time`` runs in lockstep with it,
  deterministically and as fast as the two can exchange messages.  Until the
  first command (a shaper publishes nothing before its first input) the clock
  advances every ``idle_period`` seconds of wall time; once commands flow it
  waits for them, re-publishing the current time after ``idle_period`` (a
  lost /clock message cannot stall the loop) and advancing with the held
  command only after ``lockstep_timeout`` seconds without one.  A stamped
  command older than the current time answers a tick already simulated: it is
  held, not advanced on, so the loop never carries two ticks at once.  (An
  unstamped type cannot tell: there the hand-over from idle to lockstep is
  clean as long as the shaper answers its first tick within
  ``idle_period``; a stamped type, such as JointState, is always clean.)

Commands with NaN/Inf (or otherwise malformed) are rejected, counted
(:attr:`PlantNode.rejected`, also in the node's ``/diagnostics`` status) and
logged (throttled); the held command stays.  In simulation mode a rejected
command still advances the clock with the held command, so the loop goes on.
``~/reset`` (std_srvs/srv/Trigger) puts every payload at rest at its base.
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np
from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from .messages import MESSAGE_TYPES, BadMessage, JointStateAdapter, make_adapter
from .plant import PARAMETER_RANGES, SimClock, SpringParams, TwoMassPlant, check_parameter
from .ros_common import (bool_param, float_param, reliable_qos, run, stamp, status,
                         steady_clock, string_param)
from .stream import apply_update

__all__ = ["PlantNode", "main"]

DEFAULT_MESSAGE_TYPE = "std_msgs/msg/Float64MultiArray"
_POSITION = ".position"


def _ranged(name: str, default: float, description: str):
    """A double parameter with the range of :data:`PARAMETER_RANGES`."""
    lo, hi = PARAMETER_RANGES[name]
    return float_param(default, description, lo, hi)


class PayloadView:
    """Which command channels are positions to follow, and how the payload
    goes back into a message of the command's type.

    Every channel is a position, and the payload message has the command's
    layout - except for JointState, where the ``<joint>.position`` channels
    are followed and the payload carries position and velocity per joint.
    """

    def __init__(self, command_adapter, type_name: str):
        self.cmd = command_adapter
        self.out = make_adapter(type_name)
        self.joint_state = isinstance(command_adapter, JointStateAdapter)
        self._key = None
        self.positions = np.zeros(0, dtype=np.intp)

    def update(self, msg) -> None:
        """Learn the layout from an accepted command ``msg``."""
        if not self.joint_state:
            if self._key != self.cmd.n_channels:
                self.out.reset()
                self.out.decode(msg)          # same layout, frame and length
                self._key = self.cmd.n_channels
                self.positions = np.arange(self.cmd.n_channels, dtype=np.intp)
            self.out.frame_id = self.cmd.frame_id
            return
        names = self.cmd.channel_names
        if self._key != len(names):
            followed = [(i, n[:-len(_POSITION)]) for i, n in enumerate(names)
                        if n.endswith(_POSITION)]
            self.positions = np.array([i for i, _ in followed], dtype=np.intp)
            joints = [j for _, j in followed]
            proto = self.out.msg_class(name=joints, position=[0.0] * len(joints),
                                       velocity=[0.0] * len(joints))
            self.out.reset()
            self._out_index, _ = self.out.decode(proto)
            self._key = len(names)
        self.out.frame_id = self.cmd.frame_id

    def encode(self, position: np.ndarray, velocity: np.ndarray, stamp: Time):
        if not self.joint_state:
            return self.out.encode(position, stamp)
        values = np.empty(self.out.n_channels)
        values[self._out_index] = np.concatenate((position, velocity))
        return self.out.encode(values, stamp)


class PlantNode(Node):
    """The simulated plant (see the module docstring)."""

    def __init__(self, node_name: str = "plant", **kwargs):
        super().__init__(node_name, **kwargs)
        declare = self.declare_parameter
        declare("mass", *_ranged("mass", 1.0, "payload mass, kg"))
        declare("stiffness", *_ranged("stiffness", 632.0, "spring stiffness, N/m"))
        declare("damping", *_ranged("damping", 0.0, "damper between base and payload, N s/m"))
        declare("rate_hz", *_ranged("rate_hz", 500.0, "integration rate, Hz; in simulation "
                                    "mode the clock advances 1/rate_hz per command"))
        declare("simulate_clock", *bool_param(
            False, "publish /clock and advance one period per command (lockstep)",
            read_only=True))
        declare("idle_period", *float_param(
            0.05, "simulation mode: wall seconds between clock advances before the first "
            "command, and before re-publishing the time while waiting for one", 1e-4, 10.0))
        declare("lockstep_timeout", *float_param(
            1.0, "simulation mode: wall seconds without a command before the clock advances "
            "with the held command", 1e-3, 3600.0))
        declare("message_type", *string_param(
            DEFAULT_MESSAGE_TYPE, "ROS type of command and payload", MESSAGE_TYPES,
            read_only=True))

        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.message_type = str(gp("message_type"))
        self.adapter = make_adapter(self.message_type)          # ValueError if unknown
        self.view = PayloadView(self.adapter, self.message_type)
        self.plant = TwoMassPlant(SpringParams(gp("mass"), gp("stiffness"), gp("damping")))
        self.rate_hz = check_parameter("rate_hz", gp("rate_hz"))
        self.simulate = bool(gp("simulate_clock"))
        self.idle_period = float(gp("idle_period"))
        self.lockstep_timeout = float(gp("lockstep_timeout"))

        self.held = np.zeros(0)          # latest accepted command, every channel
        self.have_command = False
        self.accepted = 0                # commands accepted
        self.rejected = 0                # commands rejected (NaN, malformed)
        self.steps = 0                   # integration steps done
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.pub = self.create_publisher(self.adapter.msg_class, "payload", reliable_qos())
        self.sub = self.create_subscription(self.adapter.msg_class, "command",
                                            self._on_command, reliable_qos())
        self.create_service(Trigger, "~/reset", self._on_reset)

        if self.simulate:
            self.sim = SimClock(self.rate_hz)
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", reliable_qos(10))
            self._last_advance = time.monotonic()
            self._last_publish = self._last_advance
            self._steady = steady_clock()
            self.timer = self.create_timer(self._idle_check_period(), self._on_idle,
                                           clock=self._steady)
            self._publish_clock()
        else:
            self.sim = None
            #: node-clock time of the last real-time tick (None before the first)
            self.last_tick_ns: Optional[int] = None
            self.timer = self.create_timer(1.0 / self.rate_hz, self._on_timer)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", reliable_qos(10))
        self._diag_rejected = 0
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics,
                                            clock=steady_clock())
        self.get_logger().info(
            f"plant: {self.message_type}, m={self.plant.params.mass:g} kg, "
            f"k={self.plant.params.stiffness:g} N/m, c={self.plant.params.damping:g} N s/m "
            f"({self.plant.params.frequency_hz:.3f} Hz), {self.rate_hz:g} Hz, "
            f"{'simulated clock' if self.simulate else 'real time'}")

    # -- parameters -------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        spring = {k: v for k, v in changes.items() if k in ("mass", "stiffness", "damping")}
        try:
            new_params = SpringParams(**{**self.plant.params.__dict__, **spring})
            rate = check_parameter("rate_hz", changes.get("rate_hz", self.rate_hz))
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.plant.params = new_params
        self.idle_period = float(changes.get("idle_period", self.idle_period))
        self.lockstep_timeout = float(changes.get("lockstep_timeout", self.lockstep_timeout))
        if rate != self.rate_hz:
            self.rate_hz = rate
            if self.simulate:
                self.sim.set_rate(rate)
            else:
                self.timer.cancel()
                self.destroy_timer(self.timer)
                self.timer = self.create_timer(1.0 / rate, self._on_timer)
        if self.simulate and ("idle_period" in changes or "lockstep_timeout" in changes):
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(self._idle_check_period(), self._on_idle,
                                           clock=self._steady)
        return SetParametersResult(successful=True)

    def _idle_check_period(self) -> float:
        return max(1e-4, min(self.idle_period, self.lockstep_timeout) / 2.0)

    # -- input --------------------------------------------------------------
    def _on_command(self, msg) -> None:
        """Hold the command; in simulation mode advance one period."""
        accepted = self._accept(msg)
        if not self.simulate:
            return
        if accepted and self.adapter.stamped and self._is_stale(msg.header.stamp):
            return                        # answers a tick already simulated
        if self.have_command:
            self._advance()

    def _accept(self, msg) -> bool:
        try:
            index, values = self.adapter.decode(msg)
        except BadMessage as e:
            self.rejected += 1
            self.get_logger().warning(f"rejected command ({self.rejected} so far): {e}",
                                      throttle_duration_sec=1.0)
            return False
        self.accepted += 1
        self.held = apply_update(self.held, index, values, self.adapter.n_channels)
        self.view.update(msg)
        self.have_command = len(self.view.positions) > 0
        return True

    def _is_stale(self, t: Time) -> bool:
        ns = t.sec * 1_000_000_000 + t.nanosec
        return 0 < ns < self.sim.now_ns

    # -- integration ----------------------------------------------------------
    def _step(self, dt: float, when: Time) -> None:
        """Integrate ``dt`` seconds towards the held command and publish."""
        pos, vel = self.plant.step(self.held[self.view.positions], dt)
        self.steps += 1
        self.pub.publish(self.view.encode(pos, vel, when))

    def _on_timer(self) -> None:
        """Real-time mode: integrate the elapsed node-clock time."""
        now = self.get_clock().now().nanoseconds
        last, self.last_tick_ns = self.last_tick_ns, now
        if last is None or not self.have_command or now <= last:
            return
        self._step((now - last) * 1e-9, stamp(now))

    def _advance(self) -> None:
        """Simulation mode: one period on, then publish payload and /clock."""
        now_ns, dt = self.sim.advance()
        if self.have_command:
            self._step(dt, stamp(now_ns))
        self._last_advance = time.monotonic()
        self._publish_clock()

    def _publish_clock(self) -> None:
        self.clock_pub.publish(ClockMsg(clock=stamp(self.sim.now_ns)))
        self._last_publish = time.monotonic()

    def _on_idle(self) -> None:
        """Simulation mode, wall-clock watchdog of the lockstep."""
        now = time.monotonic()
        if not self.have_command:
            if now - self._last_advance >= self.idle_period:
                self._advance()
        elif now - self._last_advance >= self.lockstep_timeout:
            self._advance()
        elif now - self._last_publish >= self.idle_period:
            self._publish_clock()

    def diagnostics(self) -> DiagnosticStatus:
        """The node's status: WARN while commands are being rejected."""
        fresh = self.rejected - self._diag_rejected
        self._diag_rejected = self.rejected
        p = self.plant.params
        values = {"rejected": self.rejected, "steps": self.steps,
                  "channels": self.plant.n_channels, "frequency_hz": p.frequency_hz,
                  "zeta": p.zeta, "simulate_clock": self.simulate}
        return status(f"{self.get_fully_qualified_name()}: plant", "simulated two-mass spring",
                      "warn" if fresh else "ok",
                      f"{fresh} command(s) rejected" if fresh else "ok", values)

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostics()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    # -- services ---------------------------------------------------------------
    def _on_reset(self, request, response):
        if self.plant.n_channels:
            self.plant.reset(self.plant.base)
        response.success = True
        response.message = f"{self.plant.n_channels} payload(s) at rest at their base"
        return response


def main(args=None) -> int:
    """Entry point of ``plant_node`` (``ros2 run zshaper_ros plant_node``)."""
    return run(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
