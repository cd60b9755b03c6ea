# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
When the nodes act (pure, no ROS): the shaper's tick schedule and the plant's lockstep watchdog.

* :class:`TickSchedule` turns the times at which a controller-rate timer fires into ticks of the
  output sequence (a function of time, not of callback count), catching up missed ticks;
* :class:`TickThread` calls a tick from a thread of its own at absolute monotonic deadlines;
* :class:`InputWatch` is the age of a stream's latest input on the node clock, and whether it is
  stale;
* :class:`LockstepWatchdog` decides, on the wall clock, when the plant's simulated clock moves
  without a command.

The rules (tick index, catch-up, a clock that goes back, the watchdog's periods) are in
doc/design.md, "Streaming and bumpless retuning" (the tick schedule).
"""
from __future__ import annotations

from collections import deque
import math
import threading
import time
from typing import Callable, Optional

__all__ = ['TickSchedule', 'TickThread', 'next_deadline', 'lateness_us', 'LATENESS_KEPT',
           'InputWatch', 'LockstepWatchdog']


class TickSchedule:
    """
    Controller ticks from timer callback times (integer nanoseconds).

    ``catch_up_s``: how far back a late callback still publishes the ticks it
    missed (0: only the latest).  :attr:`overruns` and :attr:`ticks` count
    over the schedule's whole life, across :meth:`start`.
    """

    def __init__(self, rate_hz: float, catch_up_s: float = 0.0) -> None:
        self.catch_up_s = float(catch_up_s)
        #: ticks skipped by late callbacks (advanced over by a callback that
        #: came more than one tick after the previous one)
        self.overruns = 0
        #: ticks advanced in all
        self.ticks = 0
        #: times the clock went back (re-based timelines)
        self.clock_resets = 0
        #: ticks advanced over without being published (stalls longer than
        #: the catch-up span)
        self.skipped = 0
        self.start(rate_hz)

    def start(self, rate_hz: float) -> None:
        """Start a new timeline at ``rate_hz``: the next callback is its tick 0."""
        self.rate_hz = float(rate_hz)
        #: how many missed ticks a late callback still publishes
        self.catch_up_ticks = int(self.catch_up_s * self.rate_hz + 1e-9)
        self.t0: Optional[int] = None
        self.n_last = -1

    def stamp_ns(self, n: int) -> int:
        """Node-clock time of tick ``n`` of the current timeline."""
        return self.t0 + round(n * 1e9 / self.rate_hz)

    def on_time(self, now_ns: int) -> list[tuple[int, int]]:
        """
        Take a timer callback at ``now_ns`` and return the ticks to publish.

        The ticks come oldest first, each as ``(advance, stamp_ns)``, where
        ``advance`` is how many ticks the filter moves before that output
        (more than one only for the first, when older missed ticks are
        skipped).  Empty when no tick is
        due (an early callback).  A time before the last tick's (the clock
        went back: a simulator restarted) starts a new timeline whose tick 0
        this callback is: one tick, stamped ``now_ns``.
        """
        if self.t0 is None:
            self.t0 = now_ns
        n = round((now_ns - self.t0) * self.rate_hz * 1e-9)
        k = n - self.n_last
        if k < 0:  # the clock went back: re-base, this callback is tick 0
            self.clock_resets += 1
            self.t0, self.n_last = now_ns, 0
            self.ticks += 1
            return [(1, now_ns)]
        if k == 0:
            return []
        if k > 1:
            self.overruns += k - 1
        self.n_last = n
        self.ticks += k
        published = min(k, self.catch_up_ticks + 1)
        self.skipped += k - published
        first = n - published + 1
        return [(k - published + 1 if j == first else 1, self.stamp_ns(j))
                for j in range(first, n + 1)]


def next_deadline(deadline: int, period: int, now: int) -> tuple[int, int]:
    """
    Return the next call's deadline and how many deadlines were passed over.

    That is the deadline of the call after the one due at ``deadline``, at
    ``now`` (all in ns): the next deadline, even when ``now`` is past it (a
    call that ended after it is followed at once, late by less than a
    period, as an rcl timer's would be); after a stall of more than a period, the latest
    deadline passed (the ones before it are passed over: the caller's
    :class:`TickSchedule` catches their ticks up).
    """
    deadline += period
    if now < deadline + period:
        return deadline, 0
    skipped = (now - deadline) // period
    return deadline + skipped * period, skipped


#: How many of the latest calls' lateness a :class:`TickThread` keeps.
LATENESS_KEPT = 10000


def lateness_us(samples) -> dict:
    """p50 / p99 / max (µs) of lateness samples in ns (NaN when there are none)."""
    import numpy as np
    v = np.array(tuple(samples), dtype=np.float64) * 1e-3   # tuple(): one step of a deque
    if len(v) == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'max': float('nan'), 'calls': 0}
    p50, p99 = np.percentile(v, [50, 99])
    return {'p50': float(p50), 'p99': float(p99), 'max': float(v.max()), 'calls': int(len(v))}


class TickThread:
    """
    A thread of its own that calls ``tick(late_ns)`` at ``rate_hz``.

    The calls come at absolute deadlines ``start + n / rate_hz`` on the
    monotonic clock (no drift: a late wake-up does not move the deadlines
    after it);
    ``late_ns`` is how long after its deadline the call came, so the caller
    can index the tick by the deadline's time (``now - late_ns``) rather than
    by when the thread got to run.  A call that ends after the next
    deadline is followed at once (late by less than a period: nothing is
    missed); after a stall of more than a period the next call comes at once
    for the latest deadline passed (the caller's :class:`TickSchedule` counts
    and publishes what was missed).
    :attr:`lateness` keeps the latest calls' ``late_ns`` (the wake-up's
    jitter: the sleep's overshoot and the wait for the interpreter).

    ``tick`` runs on that thread: it must take whatever lock the state it
    touches needs.  An exception it raises is handed to ``on_error`` (if
    given) and the ticks go on.  :meth:`stop` ends the thread (also safe
    when it never started); the thread is a daemon, so it never keeps the
    interpreter alive.
    """

    def __init__(self, tick: Callable[[int], None], rate_hz: float, name: str = 'zshaper-tick',
                 on_error: Optional[Callable[[BaseException], None]] = None) -> None:
        self._tick = tick
        self._on_error = on_error
        self._wake = threading.Event()
        self._stopping = False
        self._generation = 0
        self._period_ns = 0
        self.set_rate(rate_hz)
        #: calls that ended more than a period past the next deadline
        #: (deadlines passed over)
        self.late = 0
        #: how late each of the latest calls came after its deadline (ns),
        #: the newest last (at most :data:`LATENESS_KEPT`)
        self.lateness: deque[int] = deque(maxlen=LATENESS_KEPT)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    @property
    def rate_hz(self) -> float:
        return 1e9 / self._period_ns

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def start(self) -> None:
        self._thread.start()

    def set_rate(self, rate_hz: float) -> None:
        """From now on, one call per ``1 / rate_hz``; the first a period from now."""
        rate = float(rate_hz)
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f'rate_hz must be a finite positive number, got {rate_hz!r}')
        self._period_ns = max(1, round(1e9 / rate))
        self._generation += 1
        self._wake.set()

    def stop(self, timeout: float = 5.0) -> None:
        self._stopping = True
        self._wake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        generation = None
        deadline = period = 0
        while not self._stopping:
            if generation != self._generation:
                generation, period = self._generation, self._period_ns
                self._wake.clear()
                deadline = time.monotonic_ns() + period
            delay = deadline - time.monotonic_ns()
            if delay > 0 and self._wake.wait(delay * 1e-9):
                continue            # stopped, or a new rate: deadlines start again
            late = max(0, time.monotonic_ns() - deadline)
            self.lateness.append(late)
            try:
                self._tick(late)
            except BaseException as exc:  # noqa: BLE001 - the ticks must go on
                if self._on_error is not None:
                    self._on_error(exc)
            deadline, skipped = next_deadline(deadline, period, time.monotonic_ns())
            self.late += int(skipped > 0)


class InputWatch:
    """
    When a stream's latest input came, and whether it is stale.

    Times are on the node clock (integer ns); stale is older than
    ``timeout_s`` (0: never stale).
    """

    def __init__(self, timeout_s: float = 0.0) -> None:
        self.timeout_s = float(timeout_s)
        #: node-clock time of the latest input (None before the first)
        self.last_ns: Optional[int] = None

    def seen(self, now_ns: int) -> None:
        """Record that an input arrived at ``now_ns``."""
        self.last_ns = int(now_ns)

    def clock_went_back(self, now_ns: int) -> None:
        """
        Restart the latest input's age after the clock went back to ``now_ns``.

        On the new timeline the latest input counts as received at
        ``now_ns``.
        """
        if self.last_ns is not None:
            self.last_ns = int(now_ns)

    def age_s(self, now_ns: int) -> float:
        """Return the seconds since the latest input (NaN before the first; never negative)."""
        if self.last_ns is None:
            return float('nan')
        return max(0, now_ns - self.last_ns) * 1e-9

    def stale(self, now_ns: int) -> bool:
        """Tell whether an input came once and is older than the timeout (if any)."""
        return self.timeout_s > 0 and self.last_ns is not None and \
            self.age_s(now_ns) > self.timeout_s


class LockstepWatchdog:
    """
    The plant's simulation-mode watchdog on the wall clock (seconds).

    Call :meth:`due` from a timer every :meth:`check_period`; tell it with
    :meth:`advanced` and :meth:`published` when the clock moved or was
    re-published for any reason.
    """

    ADVANCE = 'advance'
    PUBLISH = 'publish'

    def __init__(self, idle_period: float, lockstep_timeout: float, now: float) -> None:
        self.idle_period = float(idle_period)
        self.lockstep_timeout = float(lockstep_timeout)
        self.last_advance = now
        self.last_publish = now

    def check_period(self) -> float:
        """How often :meth:`due` should be asked (s)."""
        return max(1e-4, min(self.idle_period, self.lockstep_timeout) / 2.0)

    def due(self, now: float, have_command: bool) -> Optional[str]:
        """
        Return what is due now: :attr:`ADVANCE`, :attr:`PUBLISH` or None.

        :attr:`ADVANCE` advances the clock with the held command,
        :attr:`PUBLISH` re-publishes the current time.
        """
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
