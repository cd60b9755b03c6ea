# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The plant's lockstep clock: in simulation mode the plant is the clock.

:class:`LockstepClock` publishes ``/clock`` and advances it one period per
command; the :class:`~zshaper_ros.core.schedule.LockstepWatchdog` says when it
advances or re-publishes without one.  doc/design.md, "The plant".
"""
from __future__ import annotations

import time
from typing import Callable

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock as ClockMsg

from .ros_common import create_publisher, reliable_qos, stamp
from ..core.plant import SimClock
from ..core.schedule import LockstepWatchdog

__all__ = ['LockstepClock']


class LockstepClock:
    """Simulated time, its watchdog and (in simulation mode) its ``/clock`` publisher."""

    def __init__(self, node, rate_hz: float, idle_period: float, lockstep_timeout: float,
                 simulate: bool, step: Callable[[float, Time], None]) -> None:
        #: simulated time (advanced only in simulation mode)
        self.sim = SimClock(rate_hz)
        #: when the simulated clock moves without a command
        self.watchdog = LockstepWatchdog(idle_period, lockstep_timeout, time.monotonic())
        self._step = step      # integrate one period and publish: step(dt, stamp)
        self.pub = create_publisher(node, ClockMsg, '/clock', reliable_qos(10)) \
            if simulate else None

    def is_stale(self, t: Time) -> bool:
        """Tell whether a command stamped ``t`` answers a tick already simulated."""
        ns = t.sec * 1_000_000_000 + t.nanosec
        return 0 < ns < self.sim.now_ns

    def advance(self, have_command: bool) -> None:
        """Move one period on (integrating the held command), then publish ``/clock``."""
        now_ns, dt = self.sim.advance()
        if have_command:
            self._step(dt, stamp(now_ns))
        self.watchdog.advanced(time.monotonic())
        self.publish()

    def publish(self) -> None:
        """Publish the current simulated time on ``/clock``."""
        self.pub.publish(ClockMsg(clock=stamp(self.sim.now_ns)))
        self.watchdog.published(time.monotonic())

    def on_idle(self, have_command: bool) -> None:
        """Do what the watchdog says is due while no command comes."""
        due = self.watchdog.due(time.monotonic(), have_command)
        if due == LockstepWatchdog.ADVANCE:
            self.advance(have_command)
        elif due == LockstepWatchdog.PUBLISH:
            self.publish()
