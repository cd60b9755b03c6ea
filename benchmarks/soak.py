# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Soak: the shaper node for minutes on end, 1 kHz, 32 channels.

    bash scripts/loopback.sh .venv/bin/python benchmarks/soak.py [--minutes 10] \
        [--rate-hz 1000] [--channels 32] [--input-hz 100] [--json FILE]

(``--minutes`` may be fractional: ``--minutes 0.5`` is a 30 s soak; run
without ``scripts/loopback.sh`` it re-executes itself through it, so DDS
stays on loopback.)

doc/design.md ("benchmarks/soak.py") describes what is measured and how.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

if __package__ in (None, ''):  # run as a script
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
    __package__ = 'benchmarks'  # noqa: A001

from benchmarks import _common  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
_MARK = 'ZSHAPER_SOAK_ON_LOOPBACK'
NAMESPACE = '/soak'
QUICK_MINUTES = 0.5
DEFAULT_MINUTES = 10.0


def rss_kib(pid: int) -> int:
    """Resident set size of process ``pid`` in kB (VmRSS of /proc)."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    raise RuntimeError(f'no VmRSS for process {pid}')


def _shaper_executable() -> str:
    here = os.path.dirname(os.path.abspath(sys.executable))
    found = shutil.which('shaper_node', path=here + os.pathsep + os.environ.get('PATH', ''))
    if not found:
        raise FileNotFoundError('shaper_node not found next to this interpreter or on PATH '
                                '(is the package installed?)')
    return found


def _inputs(channels: int, amplitude: float = 1.0):
    """
    Return joint positions at time t: two sines and a step every 3 s per joint.

    Joint positions at time t: two sines per joint, and a step of a tenth
    of the amplitude every 3 s (a new setpoint), different per joint.
    """
    import numpy as np
    j = np.arange(channels)
    f1, f2 = 0.2 + 0.05 * j, 1.1 + 0.13 * j
    phase = 0.37 * j

    def at(t: float) -> np.ndarray:
        steps = 0.1 * amplitude * ((math.floor(t / 3.0) + j) % 3)
        return (0.6 * amplitude * np.sin(2 * np.pi * f1 * t + phase)
                + 0.3 * amplitude * np.sin(2 * np.pi * f2 * t) + steps)
    return at


def soak(minutes: float = DEFAULT_MINUTES, rate_hz: float = 1000.0, channels: int = 32,
         input_hz: float = 100.0, verbose: bool = True) -> dict:
    """Run the soak for ``minutes`` (fractional allowed); the figures as a dict."""
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from zshaper_ros.ros.loopback import ensure_loopback_env
    ensure_loopback_env(force=True)   # DDS on this machine, a ROS_DOMAIN_ID of this run
    seconds = float(minutes) * 60.0
    if not seconds > 0:
        raise ValueError(f'minutes must be positive, got {minutes!r}')
    period_ns = 1e9 / rate_hz
    names = [f'joint_{i:02d}' for i in range(channels)]
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST)
    log = tempfile.TemporaryFile(mode='w+')    # the node's log (a pipe could fill up)
    proc = subprocess.Popen(
        [_shaper_executable(), '--ros-args', '-r', f'__ns:={NAMESPACE}',
         '-p', 'message_type:=sensor_msgs/msg/JointState', '-p', f'rate_hz:={float(rate_hz)}',
         '-p', 'qos_depth:=1000', '-r', 'input:=raw', '-r', 'output:=shaped'],
        stdout=log, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED='1'))
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node('soak_driver', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    hw = f'{NAMESPACE}/zshaper'
    st = {'outputs': 0, 'non_finite': 0, 'last_stamp': None, 'worst_gap_ticks': 0,
          'last_arrival': None, 'worst_gap_ms': 0.0, 'last_y': None, 'max_output_step': 0.0,
          'overruns': 0, 'ticks': 0, 'skipped': 0}

    def on_output(msg) -> None:
        y = np.asarray(msg.position, dtype=np.float64)
        arrival = time.monotonic()
        s = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        st['outputs'] += 1
        if not np.isfinite(y).all():
            st['non_finite'] += 1
        if st['last_stamp'] is not None:
            gap = round((s - st['last_stamp']) / period_ns)
            st['worst_gap_ticks'] = max(st['worst_gap_ticks'], gap)
            st['worst_gap_ms'] = max(st['worst_gap_ms'], (arrival - st['last_arrival']) * 1e3)
            st['max_output_step'] = max(st['max_output_step'],
                                        float(np.max(np.abs(y - st['last_y']))))
        st['last_stamp'], st['last_arrival'], st['last_y'] = s, arrival, y

    def on_diag(msg) -> None:
        for status in msg.status:
            if status.hardware_id == hw and status.name.endswith(': design'):
                v = {kv.key: kv.value for kv in status.values}
                st['overruns'] = int(v.get('tick_overruns', 0))
                st['skipped'] = int(v.get('ticks_skipped', 0))
                st['ticks'] = int(v.get('ticks', 0))

    pub = node.create_publisher(JointState, f'{NAMESPACE}/raw', qos)
    node.create_subscription(JointState, f'{NAMESPACE}/shaped', on_output, qos)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    at = _inputs(channels)
    msg = JointState(name=names)
    rss = {}
    try:
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() < 1 or node.count_publishers(
                f'{NAMESPACE}/shaped') < 1:
            if proc.poll() is not None or time.monotonic() > deadline:
                log.seek(0)
                raise RuntimeError(f'shaper_node did not come up: {log.read()[-2000:]}')
            ex.spin_once(timeout_sec=0.05)
        t0 = time.monotonic()
        sent, last_u, max_input_step = 0, None, 0.0
        rss_peak = 0
        next_rss = t0
        driver_stall, last_loop = 0.0, t0
        while True:
            now = time.monotonic()
            driver_stall, last_loop = max(driver_stall, now - last_loop), now
            t = now - t0
            if t >= seconds:
                break
            if sent <= t * input_hz:
                u = at(t)
                msg.position = u.tolist()
                pub.publish(msg)
                sent += 1
                if last_u is not None:
                    max_input_step = max(max_input_step, float(np.max(np.abs(u - last_u))))
                last_u = u
            if now >= next_rss:
                r = rss_kib(proc.pid)
                rss_peak = max(rss_peak, r)
                if 'start' not in rss and st['outputs'] > rate_hz:   # the stream runs
                    rss['start'] = r
                next_rss = now + 1.0
            ex.spin_once(timeout_sec=min(0.002, 1.0 / input_hz))
        rss['end'] = rss_kib(proc.pid)
        end = time.monotonic() + 1.5     # the last diagnostics report
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        _common.stop_child(proc, 15)
        log.close()
    rss.setdefault('start', rss['end'])
    result = {
        'minutes': float(minutes), 'rate_hz': float(rate_hz), 'channels': channels,
        'input_hz': float(input_hz), 'inputs': sent, 'outputs': st['outputs'],
        'rss_start_kib': rss['start'], 'rss_end_kib': rss['end'],
        'rss_peak_kib': max(rss_peak, rss['end']),
        'tick_overruns': st['overruns'], 'ticks': st['ticks'], 'ticks_skipped': st['skipped'],
        'driver_worst_stall_ms': driver_stall * 1e3,
        'worst_gap_ticks': st['worst_gap_ticks'], 'worst_arrival_gap_ms': st['worst_gap_ms'],
        'max_output_step': st['max_output_step'], 'max_input_step': max_input_step,
        'step_ratio': (st['max_output_step'] / max_input_step if max_input_step else
                       float('nan')),
        'non_finite_outputs': st['non_finite'],
    }
    if verbose:
        print(report(result))
    return result


def report(r: dict) -> str:
    """Format the printed summary of a :func:`soak` result."""
    return '\n'.join([
        f"soak: {r['minutes']:g} min, shaper_node at {r['rate_hz']:g} Hz, {r['channels']} "
        f"channels (JointState), inputs at {r['input_hz']:g} Hz",
        f"  RSS (kB)            start {r['rss_start_kib']}  end {r['rss_end_kib']}  "
        f"peak {r['rss_peak_kib']}  (end - start {r['rss_end_kib'] - r['rss_start_kib']:+d})",
        f"  tick overruns       {r['tick_overruns']} of {r['ticks']} ticks (late callbacks; "
        f"{r['ticks_skipped']} ticks never published: stalls beyond catch-up)",
        f"  worst gap           {r['worst_gap_ticks']} tick(s) between received stamps; "
        f"{r['worst_arrival_gap_ms']:.1f} ms between arrivals (this driver stalled up to "
        f"{r['driver_worst_stall_ms']:.0f} ms)",
        f"  largest step        output {r['max_output_step']:.4g}, input "
        f"{r['max_input_step']:.4g} (ratio {r['step_ratio']:.3f})",
        f"  outputs             {r['outputs']} ({r['non_finite_outputs']} non-finite), "
        f"{r['inputs']} inputs sent",
    ])


def run(quick: bool = False) -> dict:
    """``python -m benchmarks soak``: 30 s when ``quick``, else 10 minutes."""
    return soak(QUICK_MINUTES if quick else DEFAULT_MINUTES)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--minutes', type=float, default=DEFAULT_MINUTES,
                   help='soak length, minutes (fractional allowed; default 10)')
    p.add_argument('--rate-hz', type=float, default=1000.0)
    p.add_argument('--channels', type=int, default=32)
    p.add_argument('--input-hz', type=float, default=100.0)
    p.add_argument('--json', metavar='FILE', help='also write the figures as JSON')
    args = p.parse_args(argv)
    if os.environ.get(_MARK) != '1' and not os.environ.get('ZSHAPER_IN_NETNS'):
        os.environ[_MARK] = '1'      # once: keep DDS on loopback
        script = os.path.join(REPO, 'scripts', 'loopback.sh')
        os.execvp('bash', ['bash', script, sys.executable, os.path.abspath(__file__),
                           *(argv if argv is not None else sys.argv[1:])])
    r = soak(args.minutes, args.rate_hz, args.channels, args.input_hz)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(r, f, indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
