# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What calls the shaper node's ticks: a thread of its own or an rclpy timer.

Both call ``tick(late_ns, deadline_ns)``: how long after its deadline the
call came, and that deadline on the monotonic clock (None under a timer).
Which one ticks, and why: doc/design.md, "The ROS shell".
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from ..core.schedule import lateness_us, TickThread

__all__ = ['TickSource', 'ThreadTicks', 'TimerTicks', 'tick_source']

Tick = Callable[[int, Optional[int]], None]


class TickSource:
    """The interface: :attr:`kind`, :meth:`stop` and :meth:`lateness_us`."""

    kind = ''

    def stop(self) -> None:
        """Call no more ticks."""

    def lateness_us(self, clear: bool = False) -> dict:
        """
        Return p50 / p99 / max µs the latest calls came after their deadlines.

        ``clear``: forget those calls (a measurement starts afresh).
        """
        return lateness_us(())


class ThreadTicks(TickSource):
    """A :class:`~zshaper_ros.core.schedule.TickThread` sleeping to absolute deadlines."""

    kind = 'thread'

    def __init__(self, node, tick: Tick, rate_hz: float) -> None:
        self._node, self._tick = node, tick
        self._thread = TickThread(self._call, rate_hz, name=f'{node.get_name()}-tick',
                                  on_error=self._failed)
        self._thread.start()

    def _call(self, late_ns: int) -> None:
        if not self._node.context.ok():
            self._thread.stop()
            return
        self._tick(late_ns, time.monotonic_ns() - late_ns)

    def _failed(self, exc: BaseException) -> None:
        if self._node.context.ok():
            self._node.get_logger().error(f'tick failed: {exc!r}', throttle_duration_sec=1.0)

    def stop(self) -> None:
        self._thread.stop()

    def lateness_us(self, clear: bool = False) -> dict:
        late = lateness_us(self._thread.lateness)
        if clear:
            self._thread.lateness.clear()
        return late


class TimerTicks(TickSource):
    """An rclpy timer on the node clock (sim time included), on the executor."""

    kind = 'timer'

    def __init__(self, node, tick: Tick, rate_hz: float) -> None:
        self._node = node
        self._timer = node.create_timer(1.0 / rate_hz, lambda: tick(0, None))

    def stop(self) -> None:
        self._node.destroy_timer(self._timer)


def tick_source(node, tick: Tick, rate_hz: float, thread: bool) -> TickSource:
    """Return a running tick source calling ``tick`` at ``rate_hz``."""
    return (ThreadTicks if thread else TimerTicks)(node, tick, rate_hz)
