# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What a tick costs after the thread slept.

The shaper node's tick called in this process, back to back and after sleeps as long as
the controller periods of 1000, 500 and 250 Hz, against a fixed piece of plain Python run
the same ways (the machine's own share).

    .venv/bin/python -m benchmarks tick [--quick] [--json FILE]

doc/design.md ("benchmarks/bench_tick.py") describes what is measured and how.
"""
from __future__ import annotations

import os
import statistics
import sys
import time

if __package__ in (None, ''):  # run as a script
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
    __package__ = 'benchmarks'  # noqa: A001

from . import _common  # noqa: E402

CHANNELS = 64
GAPS_S = (0.0, 1e-3, 2e-3, 4e-3)


def _plain(n: int = 400) -> int:
    s = 0
    for i in range(n):
        s += i
    return s


def _cpu_us(call, gap_s: float, count: int) -> float:
    """Median CPU µs of ``call`` with ``gap_s`` of sleep before each."""
    out = []
    for _ in range(count):
        if gap_s:
            time.sleep(gap_s)
        c = time.thread_time()
        call()
        out.append(time.thread_time() - c)
    return 1e6 * statistics.median(out)


def run(quick: bool = False) -> dict:
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    import zshaper_ros  # noqa: F401  (first: its BLAS thread setting)
    from zshaper_ros.ros.shaper_node import ShaperNode

    count = 100 if quick else 1000
    rclpy.init()
    # a timer that nobody spins: this thread calls the ticks
    node = ShaperNode(parameter_overrides=[Parameter('rate_hz', value=1000.0),
                                           Parameter('tick_thread', value=False),
                                           Parameter('message_type',
                                                     value='sensor_msgs/msg/JointState')])
    try:
        node.streams[0].on_input(JointState(name=[f'j{i}' for i in range(CHANNELS)],
                                            position=[0.1 * i for i in range(CHANNELS)]))

        from zshaper_ros.ros import ros_common as rc
        clock = node.get_clock()

        def tick():
            # one tick's work, whenever called: each stream advanced by one
            # tick from its held input and its output published (the node's
            # tick schedule, which would skip calls closer than a period,
            # left out)
            with node.lock:
                stamp = rc.stamp(clock.now().nanoseconds)
                for s in node.streams:
                    s.tick(1, stamp)

        for _ in range(200):
            tick()
            _plain()
        rows = []
        print(f'CPU per call (median of {count}), after a sleep of each length; '
              f'shaper node tick: {CHANNELS} channels of JointState, published to no subscriber')
        print(f"{'sleep before':>12} {'node tick us':>12} {'x back to back':>14} "
              f"{'plain Python us':>15} {'x back to back':>14}")
        for gap in GAPS_S:
            rows.append({'gap_ms': 1e3 * gap, 'tick_us': _cpu_us(tick, gap, count),
                         'plain_us': _cpu_us(_plain, gap, count)})
        base = rows[0]
        for r in rows:
            r['tick_ratio'] = r['tick_us'] / base['tick_us']
            r['plain_ratio'] = r['plain_us'] / base['plain_us']
            print(f"{r['gap_ms']:>9.1f} ms {r['tick_us']:>12.1f} {r['tick_ratio']:>14.1f} "
                  f"{r['plain_us']:>15.1f} {r['plain_ratio']:>14.1f}", flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return {'channels': CHANNELS, 'calls': count, 'rows': rows}


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true')
    p.add_argument('--json', metavar='FILE')
    a = p.parse_args(argv)
    _common.reexec_on_loopback('benchmarks.bench_tick', argv)
    res = run(a.quick)
    _common.write_json(a.json, res)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
