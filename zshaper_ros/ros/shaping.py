# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node's shared state, and the one lock that guards it.

:class:`Shaping` holds the design in force, the streams, the tick schedule
and the scheduled modes (:class:`~zshaper_ros.core.modes.ModeScheduler`);
the subscription callbacks, the ticks (a thread or a timer), the parameter
callbacks and the services all go through it.  doc/design.md, "The ROS shell".
"""
from __future__ import annotations

import threading
from typing import Optional

import numpy as np

from .ros_common import stamp
from ..core.limits import OMEGA_N, ZETA
from ..core.modes import ModeScheduler
from ..core.plan import family, parameter_modes, Plan, plan_design, with_design
from ..core.retune import DesignCache
from ..core.schedule import TickSchedule

__all__ = ['Shaping', 'family', 'parameter_modes', 'MODE_PARAMETERS']

#: Parameters whose change makes the parameters the design again.
MODE_PARAMETERS = ('omega_n', 'zeta', 'extra_omega_n', 'extra_zeta')


class Shaping:
    """The design in force, the streams, the schedule and the modes, under :attr:`lock`."""

    def __init__(self, node, config: dict, catch_up_s: float) -> None:
        self.lock = threading.Lock()
        self.node = node
        # one design cache for the parameters' designs and the modes' retunes
        cache = DesignCache()
        self.plan = self.param_plan = plan = plan_design(config, cache)
        self.streams = []
        self.schedule = TickSchedule(plan.config['rate_hz'], catch_up_s)
        self.modes = ModeScheduler(family(plan.config), parameter_modes(plan.config), cache)
        #: whether the node's thread calls the ticks (a retune may then be made there)
        self.thread_ticks = False
        self._stamped = None     # whether any stream's output is stamped (at the first tick)
        self._warned = 0         # modes rejections logged
        #: an input came since the last tick (set by the streams, under the lock)
        self.fresh = False

    def _period(self) -> Optional[float]:
        """Return the tick period when the node's thread ticks (None: a timer)."""
        return 1.0 / self.schedule.rate_hz if self.thread_ticks else None

    # -- inputs -----------------------------------------------------------------
    def on_modes(self, msg) -> None:
        """Take a ``modes`` message (a subscription callback)."""
        with self.lock:
            if self.modes.offer(msg.data, self.plan.config['rate_hz'], OMEGA_N, ZETA) \
                    and not self.thread_ticks:
                self.modes.retune()           # the retuner's thread: the executor never waits
            self._warn_rejections()

    def _warn_rejections(self) -> None:
        m = self.modes
        if m.rejected != self._warned:
            self._warned = m.rejected
            self.node.get_logger().warning(f'rejected modes ({m.reason}); {m.rejected} so far',
                                           throttle_duration_sec=1.0)

    def for_input(self) -> Plan:
        """
        Return the design to shape an input off the ticks with (a trajectory).

        The modes waiting for it are retuned and switched in first.
        """
        with self.lock:
            self.modes.retune(self._period())
            self._take_ready()
            return self.plan

    # -- the ticks ----------------------------------------------------------------
    def tick(self, late_ns: int = 0, deadline_ns: Optional[int] = None) -> None:
        """One call of the tick source: retunes where due, then the outputs."""
        # the deadline this call stands for on the node clock, read before the lock: a call
        # kept waiting for it (or by a retune) is still its deadline's tick
        now_ns = self.node.get_clock().now().nanoseconds - late_ns
        with self.lock:
            period = self._period()
            fresh, self.fresh = self.fresh, False
            # the modes waiting shape this tick's new input, if their retune fits
            self.modes.retune(period, deadline_ns, before_outputs=True, needed=fresh)
            self._take_ready()
            resets = self.schedule.clock_resets
            ticks = self.schedule.on_time(now_ns)
            if self.schedule.clock_resets != resets:
                for s in self.streams:
                    s.input.clock_went_back(now_ns)
                self.node.get_logger().warning(
                    'the clock went back (a simulator reset?): ticks go on on the new '
                    'timeline', throttle_duration_sec=1.0)
            if self._stamped is None:
                self._stamped = any(s.stamped for s in self.streams)
            for advance, t_ns in ticks:
                t = stamp(t_ns) if self._stamped else None
                for s in self.streams:
                    s.tick(advance, t)
            # one that did not fit before the outputs
            self.modes.retune(period, deadline_ns, needed=self.modes.deferred)
            self._warn_rejections()

    def _take_ready(self) -> None:
        done = self.modes.take_ready()
        if done is not None:
            self.switch(with_design(self.param_plan, done.shaper, done.taps))

    def switch(self, plan: Plan) -> None:
        """Make ``plan`` the design in force; the streams retune from the next tick."""
        old, self.plan = self.plan, plan
        a, b = old.effective, plan.effective
        if not (a.length == b.length and np.array_equal(a.indices, b.indices)
                and np.array_equal(a.values, b.values)):
            for s in self.streams:
                s.retune(plan)

    # -- parameter re-designs ------------------------------------------------------
    def plan_change(self, changed: dict, mode_change: bool):
        """
        Plan the design a change of design parameters stands for.

        Returns ``(param_plan, plan in force, source, modes, snapshot,
        mode_change)`` for :meth:`apply`, or None when nothing changes;
        ValueError or TypeError with the reason.  The planning runs outside
        the lock, from a snapshot of the modes taken under it.
        """
        with self.lock:
            start, param_plan = self.modes.snapshot(), self.param_plan
        back = start.source == 'scheduled' and mode_change
        config = dict(param_plan.config, **changed)
        if config == param_plan.config:
            return (param_plan, param_plan, 'parameters', None, start, True) if back else None
        new = plan_design(config, self.modes.cache)
        if start.source == 'scheduled' and not back:
            # the scheduled modes stay in force, designed in the new family
            shaper, taps = self.modes.design(family(new.config), start.newest)
            return (new, with_design(new, shaper, taps), 'scheduled', start.newest, start,
                    mode_change)
        return new, new, 'parameters', None, start, mode_change

    def apply(self, pending) -> bool:
        """Put a planned change in force; True when the rate changed."""
        param_plan, plan, source, modes, start, mode_change = pending
        with self.lock:
            old = self.plan
            self.param_plan = param_plan
            self.switch(plan)
            self.modes.redesigned(family(plan.config), source, modes,
                                  parameter_modes(plan.config), start, mode_change)
            if not self.thread_ticks:
                self.modes.retune()       # modes that came during the re-design
            return old.config['rate_hz'] != plan.config['rate_hz']

    def reset(self) -> None:
        """Forget every stream's state."""
        with self.lock:
            for s in self.streams:
                s.reset()
