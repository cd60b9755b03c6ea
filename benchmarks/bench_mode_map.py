# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What ``mode_map_node`` costs, and how soon the shaper has the modes of a new pose.

    .venv/bin/python -m benchmarks mode_map [--quick] [--json FILE]

CPU: the node runs as its executable on a 50-point 2-D map; this process
publishes ``joint_states`` (six joints, the two pose joints among them, the
pose moving every message through the map) at 500 Hz for some seconds, and
the child's CPU time (``/proc/PID/stat``) over that window is the cost in %
of a core, with each executor.  The baseline, measured the same way in the
same run: a bare rclpy node subscribing ``joint_states`` and doing nothing.
The goal: at most 5 %.  Also the node's own work per message: its callback
called in this process, without transport or executor.

Latency: the map node and a shaper node in this process, one executor; for
each trial a ``joint_states`` message at a new pose is published, the wall
time until its ``modes`` message arrives is measured (against the period of
a 500 Hz input, 2 ms), then the next input change is published and the
shaper's ``~/describe`` must show exactly those modes in force.
"""
from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

if __package__ in (None, ''):  # run as a script
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
    __package__ = 'benchmarks'  # noqa: A001

from benchmarks import _common  # noqa: E402

RATE_HZ = 500.0
POINTS = 50
JOINTS = ['base', 'shoulder', 'elbow', 'wrist_1', 'wrist_2', 'wrist_3']
BARE = """
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
rclpy.init()
n = Node('bare_joint_states')
n.create_subscription(JointState, 'joint_states', lambda m: None, 10)
try:
    rclpy.spin(n)
except BaseException:
    pass
"""


def write_map(path: str, points: int = POINTS, seed: int = 1) -> None:
    """Write a 2-D map of ``points`` random poses in [-1, 1]^2 with two modes each."""
    import numpy as np
    import yaml
    rng = np.random.default_rng(seed)
    pts = []
    for x in rng.uniform(-1.0, 1.0, (points, 2)):
        f = 4.0 + x[0] + 0.5 * x[1]
        pts.append({'pose': x.tolist(), 'modes': [
            {'frequency_hz': float(f), 'zeta': 0.02},
            {'frequency_hz': float(3 * f), 'zeta': 0.01}]})
    with open(path, 'w') as fh:
        yaml.safe_dump({'joints': ['shoulder', 'elbow'], 'points': pts}, fh)


def _cpu_s(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _pose(k: int) -> list[float]:
    t = k / RATE_HZ
    return [0.7 * math.cos(0.9 * t), 0.7 * math.sin(1.3 * t)]


def cpu_percent(cmd: list[str], seconds: float, env: dict, warmup: float = 2.0) -> dict:
    """Run ``cmd``, publish joint_states at 500 Hz; the child's CPU % over ``seconds``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from zshaper_ros.ros.ros_common import reliable_qos
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    node = Node('bench_joint_states', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pub = node.create_publisher(JointState, 'joint_states', reliable_qos(10))
    try:
        end = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1:
            if time.monotonic() > end or proc.poll() is not None:
                raise RuntimeError(f'the node did not subscribe: {proc.stderr.read()}')
            ex.spin_once(timeout_sec=0.05)
        msg = JointState(name=list(JOINTS), position=[0.0] * len(JOINTS))
        period = 1.0 / RATE_HZ
        k = 0
        start = time.monotonic()
        t_cpu = c0 = None
        sent = 0
        while True:
            now = time.monotonic()
            if t_cpu is None and now - start >= warmup:
                t_cpu, c0, sent = now, _cpu_s(proc.pid), 0
            if t_cpu is not None and now - t_cpu >= seconds:
                break
            x = _pose(k)
            msg.position = [0.1, x[0], x[1], 0.2, 0.3, 0.4]
            pub.publish(msg)
            k += 1
            sent += 1
            ex.spin_once(timeout_sec=0.0)
            delay = start + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        wall = time.monotonic() - t_cpu
        cpu = _cpu_s(proc.pid) - c0
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        _common.stop_child(proc, 10)
    return {'cpu_percent': 100.0 * cpu / wall, 'rate_hz': sent / wall, 'wall_s': wall}


def latency(trials: int) -> dict:
    """Joint_states at a new pose -> its modes message, then the next input change -> in force."""
    import json

    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from zshaper_ros.ros.harness import RosHarness
    from zshaper_ros.ros.mode_map_node import ModeMapNode
    from zshaper_ros.ros.ros_common import reliable_qos
    from zshaper_ros.ros.shaper_node import ShaperNode
    folder = tempfile.mkdtemp(prefix='bench_mode_map.')
    path = os.path.join(folder, 'map.yaml')
    write_map(path)
    ns = '/bench_mm'
    ros = RosHarness('bench_mode_map_latency', namespace=ns)
    got = []
    try:
        shaper = ros.add(ShaperNode(namespace=ns, context=ros.context))
        node = ros.add(ModeMapNode(namespace=ns, context=ros.context,
                                   parameter_overrides=[Parameter('map_file', value=path),
                                                        Parameter('max_rate_hz', value=1e4),
                                                        Parameter('min_change', value=0.0)]))
        d = ros.node
        pose_pub = d.create_publisher(JointState, 'joint_states', reliable_qos(10))
        input_pub = d.create_publisher(Float64MultiArray, 'input', reliable_qos(10))
        d.create_subscription(Float64MultiArray, 'modes',
                              lambda m: got.append((time.perf_counter(), list(m.data))),
                              reliable_qos(10))
        describe = d.create_client(Trigger, f'{ns}/zshaper/describe')
        ros.wait_for_subscribers(pose_pub, 1, 30.0)
        ros.wait_for_subscribers(input_pub, 1, 30.0)
        ros.wait_for_subscribers(node.pub, 2, 30.0)
        input_pub.publish(Float64MultiArray(data=[0.0]))
        ros.spin_for(0.5)
        hops, in_force, settled = [], 0, []
        for k in range(trials + 3):
            n = len(got)
            before = shaper.modes_received
            x = [0.4 * math.cos(k), 0.4 * math.sin(k)]      # inside the map, new each time
            t0 = time.perf_counter()
            pose_pub.publish(JointState(name=['shoulder', 'elbow'], position=x))
            ros.spin_until(lambda: len(got) > n, 10.0, 'the modes message')
            t1, data = got[-1]
            input_pub.publish(Float64MultiArray(data=[0.01 * (k % 2)]))   # the next change
            ros.spin_until(lambda: shaper.modes_received > before, 10.0, 'the shaper')
            first, end = True, time.monotonic() + 5.0
            while True:
                info = json.loads(ros.call(describe, Trigger.Request()).message)
                have = [v for m in info['modes_in_force'] for v in (m['omega_n'], m['zeta'])]
                ok = info['design_source'] == 'scheduled' and len(have) == len(data) and all(
                    abs(a - b) <= 1e-9 * abs(b) for a, b in zip(have, data))
                if ok or time.monotonic() > end:
                    break
                first = False
                ros.spin_for(0.002)
            if k >= 3:
                hops.append(1e3 * (t1 - t0))
                in_force += int(ok and first)
                settled.append(1e3 * (time.perf_counter() - t1) if ok else math.inf)
    finally:
        ros.shutdown()
    pc = _common.percentiles(hops)
    return {'median_ms': statistics.median(hops), 'p99_ms': pc['p99'], 'max_ms': pc['max'],
            'trials': len(hops), 'in_force_after_next_input': in_force,
            'in_force_median_ms': statistics.median(settled), 'in_force_max_ms': max(settled),
            'input_period_ms': 1e3 / RATE_HZ}


def callback_cost(messages: int) -> dict:
    """
    Return the CPU of the node's own work per joint_states message (its callback called here).

    No executor and no transport: what the map adds to a subscriber's cost;
    an evaluation (interpolation, change test) happens at most max_rate_hz
    times a second and is timed on its own.
    """
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from zshaper_ros.ros.mode_map_node import ModeMapNode
    folder = tempfile.mkdtemp(prefix='bench_mode_map.')
    path = os.path.join(folder, 'map.yaml')
    write_map(path)
    ctx = Context()
    rclpy.init(context=ctx)
    node = ModeMapNode(context=ctx, parameter_overrides=[Parameter('map_file', value=path)])
    try:
        msg = JointState(name=list(JOINTS), position=[0.0] * len(JOINTS))
        poses = [[0.1, *_pose(k), 0.2, 0.3, 0.4] for k in range(messages)]
        t0 = time.thread_time()
        for p in poses:
            msg.position = p
        t1 = time.thread_time()
        for p in poses:
            msg.position = p
            node._on_joint_states(msg)
        t2 = time.thread_time()
        arrays = [np.array(p[1:3]) for p in poses]
        t3 = time.thread_time()
        for x in arrays:
            node.scheduler._evaluate(x)      # an evaluation: interpolation and change test
        t4 = time.thread_time()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    us = 1e6 * ((t2 - t1) - (t1 - t0)) / messages
    ev = 1e6 * (t4 - t3) / messages
    rate = float(node.scheduler.max_rate_hz)
    return {'us_per_message': us, 'us_per_evaluation': ev,
            'percent_at_500hz': 1e-4 * (us * RATE_HZ + ev * rate),
            'published': node.published, 'messages': messages}


def run(quick: bool = False) -> dict:
    seconds = 3.0 if quick else 20.0
    folder = tempfile.mkdtemp(prefix='bench_mode_map.')
    path = os.path.join(folder, 'map.yaml')
    write_map(path)
    env = _common.domain_env()
    from zshaper_ros.ros.loopback import ensure_loopback_env
    ensure_loopback_env()
    bindir = os.path.dirname(os.path.abspath(sys.executable))
    node_cmd = [os.path.join(bindir, 'mode_map_node'), '--ros-args', '-p', f'map_file:={path}',
                '--log-level', 'warn']
    node = cpu_percent(node_cmd, seconds, env)
    events = cpu_percent(node_cmd + ['-p', 'executor:=events'], seconds, _common.domain_env())
    bare = cpu_percent([sys.executable, '-c', BARE], seconds, _common.domain_env())
    lat = latency(20 if quick else 200)
    own = callback_cost(2000 if quick else 20000)
    best = min(node['cpu_percent'], events['cpu_percent'])
    result = {'node': node, 'node_events_executor': events, 'bare_subscriber': bare,
              'ratio_to_bare': _common.ratio(node['cpu_percent'], bare['cpu_percent']),
              'events_ratio_to_bare': _common.ratio(events['cpu_percent'], bare['cpu_percent']),
              'goal_percent': 5.0, 'meets_goal': best <= 5.0,
              'latency': lat, 'callback': own, 'points': POINTS, 'seconds': seconds}
    print(f'mode_map_node, {POINTS}-point 2-D map, joint_states at '
          f"{node['rate_hz']:.0f} Hz for {node['wall_s']:.0f} s: "
          f"{node['cpu_percent']:.2f} % of a core, {events['cpu_percent']:.2f} % with "
          f"executor:=events (goal <= 5 %: {'met' if result['meets_goal'] else 'NOT met'}); "
          f"a bare rclpy subscriber {bare['cpu_percent']:.2f} % (ratios "
          f"{result['ratio_to_bare']:.2f}, {result['events_ratio_to_bare']:.2f})")
    print(f"the node's own work (its callback, no transport): {own['us_per_message']:.1f} us "
          f"per message, {own['us_per_evaluation']:.1f} us per evaluation (at most "
          f"max_rate_hz): {own['percent_at_500hz']:.2f} % of a core at 500 Hz")
    print(f'joint_states at a new pose -> its modes message: median '
          f"{lat['median_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms, max {lat['max_ms']:.3f} ms "
          f"over {lat['trials']} trials (500 Hz input period {lat['input_period_ms']:g} ms); "
          'those modes in force in the shaper after the next input change: '
          f"{lat['in_force_after_next_input']}/{lat['trials']} at the first look, all "
          f"within {lat['in_force_max_ms']:.1f} ms of the modes message (median "
          f"{lat['in_force_median_ms']:.1f} ms)")
    return result


if __name__ == '__main__':
    _common.reexec_on_loopback('benchmarks.bench_mode_map')
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true')
    ap.add_argument('--json')
    a = ap.parse_args()
    r = run(a.quick)
    if a.json:
        _common.write_json(a.json, r)
