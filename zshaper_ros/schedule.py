"""When the nodes act (pure, no ROS): the shaper's tick schedule with
catch-up, and the plant's lockstep watchdog.

:class:`TickSchedule` turns the times at which a controller-rate timer
actually fires into ticks of the output sequence.  The output is a function
of time, not of callback count: the tick index is
``n = round((now - t0) * rate_hz)`` on the node clock (which may be
simulation time), so a callback a little early or late still lands on its
own tick, and a late callback advances by every tick elapsed (the ticks
skipped count as overruns).  The ticks it missed are published too, oldest
first, each with its own stamp, those of the last ``catch_up`` seconds (the
older ones of a longer stall are advanced past silently).  A clock that goes
back (a simulator restarted) re-bases the timeline.

:class:`LockstepWatchdog` decides, on the wall clock, when the plant's
simulated clock moves without a command: before the first command every
``idle_period``; once commands flow, after ``lockstep_timeout`` without one
(with the held command), re-publishing the current time every
``idle_period`` meanwhile so a lost ``/clock`` message cannot stall the loop.
"""
from __future__ import annotations

from typing import Optional

__all__ = ["TickSchedule", "LockstepWatchdog"]


class TickSchedule:
    """Controller ticks from timer callback times (integer nanoseconds).

    ``catch_up_s``: how far back a late callback still publishes the ticks it
    missed (0: only the latest).  :attr:`overruns` and :attr:`ticks` count
    over the schedule's whole life, across :meth:`start`."""

    def __init__(self, rate_hz: float, catch_up_s: float = 0.0) -> None:
        self.catch_up_s = float(catch_up_s)
        #: ticks skipped by late callbacks (advanced over by a callback that
        #: came more than one tick after the previous one)
        self.overruns = 0
        #: ticks advanced in all
        self.ticks = 0
        self.start(rate_hz)

    def start(self, rate_hz: float) -> None:
        """A new timeline at ``rate_hz``: the next callback is its tick 0."""
        self.rate_hz = float(rate_hz)
        #: how many missed ticks a late callback still publishes
        self.catch_up_ticks = int(self.catch_up_s * self.rate_hz + 1e-9)
        self.t0: Optional[int] = None
        self.n_last = -1

    def stamp_ns(self, n: int) -> int:
        """Node-clock time of tick ``n`` of the current timeline."""
        return self.t0 + round(n * 1e9 / self.rate_hz)

    def on_time(self, now_ns: int) -> list[tuple[int, int]]:
        """A timer callback at ``now_ns``: the ticks to publish, oldest first,
        each as ``(advance, stamp_ns)``, where ``advance`` is how many ticks
        the filter moves before that output (more than one only for the
        first, when older missed ticks are skipped).  Empty when no tick is
        due (an early callback, or the clock went back)."""
        if self.t0 is None:
            self.t0 = now_ns
        n = round((now_ns - self.t0) * self.rate_hz * 1e-9)
        k = n - self.n_last
        if k <= 0:
            if k < 0:  # the clock went back (sim time restarted): re-base
                self.t0, self.n_last = now_ns, 0
            return []
        if k > 1:
            self.overruns += k - 1
        self.n_last = n
        self.ticks += k
        published = min(k, self.catch_up_ticks + 1)
        first = n - published + 1
        return [(k - published + 1 if j == first else 1, self.stamp_ns(j))
                for j in range(first, n + 1)]


class LockstepWatchdog:
    """The plant's simulation-mode watchdog on the wall clock (seconds).

    Call :meth:`due` from a timer every :meth:`check_period`; tell it with
    :meth:`advanced` and :meth:`published` when the clock moved or was
    re-published for any reason."""

    ADVANCE = "advance"
    PUBLISH = "publish"

    def __init__(self, idle_period: float, lockstep_timeout: float, now: float) -> None:
        self.idle_period = float(idle_period)
        self.lockstep_timeout = float(lockstep_timeout)
        self.last_advance = now
        self.last_publish = now

    def check_period(self) -> float:
        """How often :meth:`due` should be asked (s)."""
        return max(1e-4, min(self.idle_period, self.lockstep_timeout) / 2.0)

    def due(self, now: float, have_command: bool) -> Optional[str]:
        """:attr:`ADVANCE` (advance the clock with the held command),
        :attr:`PUBLISH` (re-publish the current time) or None."""
        if not have_command:
            return self.ADVANCE if now - self.last_advance >= self.idle_period else None
        if now - self.last_advance >= self.lockstep_timeout:
            return self.ADVANCE
        if now - self.last_publish >= self.idle_period:
            return self.PUBLISH
        return None

    def advanced(self, now: float) -> None:
        self.last_advance = now

    def published(self, now: float) -> None:
        self.last_publish = now
