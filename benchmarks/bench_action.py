# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
MoveIt's path: how long the FollowJointTrajectory proxy takes to forward a goal.

Run:  .venv/bin/python -m benchmarks action [--quick]

A client sends a 7-joint, 1000-point, 10 s cubic goal (positions and
velocities, as MoveIt sends) to the shaper node's proxy, which shapes it
(2-hump EI for 4 Hz) and forwards it to a controller that accepts it; all
three in one process and executor, DDS on loopback.  Figures: ``forward``,
the proxy's own receipt (goal callback) -> shaped goal sent; ``via proxy``,
client send -> the controller's goal callback; the baseline ``direct``, the
same goal sent straight to the controller in the same run; ``shape``, the
shaping call alone.  Goal: forward <= 20 ms, judged on the best of the
repeats; medians next to it.  Compare ratios rather than absolute figures.
"""
from __future__ import annotations

import statistics
import sys
import time

from . import _common

GOAL_MS = 20.0


def _goal(FJT, traj):
    from zshaper_ros.ros.messages import trajectory_to_msg
    g = FJT.Goal()
    g.trajectory = trajectory_to_msg(traj)
    return g


def run(quick: bool = False) -> dict:
    """Measure; returns {"goal_ms", "forward_ms", "via_proxy_ms", "direct_ms", "shape_ms"}."""
    try:
        from control_msgs.action import FollowJointTrajectory as FJT
    except ImportError:
        print('action: not available (control_msgs is not installed)')
        return {'available': False}
    from rclpy.action import ActionClient, ActionServer, GoalResponse
    from rclpy.parameter import Parameter

    from benchmarks.bench_trajectory import planner_trajectory
    from zshaper_ros.core.params import FOLLOW_JOINT_TRAJECTORY_TYPE
    from zshaper_ros.core.trajectory import TrajectoryShaper
    from zshaper_ros.ros.harness import RosHarness
    from zshaper_ros.ros.loopback import ensure_loopback_env
    from zshaper_ros.ros.shaper_node import ShaperNode

    ensure_loopback_env()
    repeats = 5 if quick else 20
    traj = planner_trajectory('pv')
    goal = _goal(FJT, traj)
    arrived = []

    def on_goal(g):
        arrived.append(time.perf_counter())
        return GoalResponse.ACCEPT

    def execute(handle):
        handle.succeed()
        return FJT.Result()

    with RosHarness('bench_action') as ros:
        ActionServer(ros.node, FJT, '/bench_controller', execute, goal_callback=on_goal)
        node = ros.add(ShaperNode(node_name='bench_zshaper', context=ros.context,
                                  parameter_overrides=[
                                      Parameter('message_type',
                                                value=FOLLOW_JOINT_TRAJECTORY_TYPE),
                                      Parameter('humps', value=2)],
                                  cli_args=['--ros-args', '-r', 'input:=/bench_shaped',
                                            '-r', 'output:=/bench_controller']))
        stream = node.streams[0]
        shaper = node.plan.shaper
        results = {'via proxy': [], 'direct': [], 'forward': []}
        clients = {'via proxy': ActionClient(ros.node, FJT, '/bench_shaped'),
                   'direct': ActionClient(ros.node, FJT, '/bench_controller')}
        for c in clients.values():
            ros.spin_until(c.server_is_ready, 20.0, 'the action servers')
        for k in range(repeats + 1):
            for name, client in clients.items():
                stream.reset()
                n = len(arrived)
                t0 = time.perf_counter()
                sent = client.send_goal_async(goal)
                ros.spin_until(lambda: len(arrived) > n and sent.done(), 30.0, 'the goal')
                done = sent.result().get_result_async()
                ros.spin_until(done.done, 30.0, 'the result')
                if k:      # the first round warms up
                    results[name].append((arrived[n] - t0) * 1e3)
                    if name == 'via proxy':
                        results['forward'].append(stream.last_forward_ms)
    shape = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        TrajectoryShaper().shape(traj, shaper)
        shape.append((time.perf_counter() - t0) * 1e3)
    out = {'goal_ms': GOAL_MS, 'joints': traj.n_joints, 'points': traj.n_points,
           'repeats': repeats}
    for name, values in (*results.items(), ('shape', shape)):
        key = name.replace(' ', '_') + '_ms'
        out[key] = {'best': min(values), 'median': statistics.median(values)}
    out['goal_met'] = out['forward_ms']['best'] <= GOAL_MS
    _print(out)
    return out


def _print(r: dict) -> None:
    print(f"FollowJointTrajectory proxy, {r['joints']} joints x {r['points']} points, "
          f"{r['repeats']} goals each")
    for key, label in (('forward_ms', 'forward (receipt -> shaped goal sent)'),
                       ('via_proxy_ms', 'via proxy (client -> controller)'),
                       ('direct_ms', 'direct (client -> controller, baseline)'),
                       ('shape_ms', 'shape (the shaping call alone)')):
        v = r[key]
        print(f"  {label:<42} best {v['best']:7.2f} ms   median {v['median']:7.2f} ms")
    ratio = r['via_proxy_ms']['median'] / r['direct_ms']['median']
    print(f'  via proxy / direct (medians): {ratio:.1f}x')
    print(f"goal: forward <= {r['goal_ms']:g} ms (best): "
          f"{'met' if r['goal_met'] else 'MISSED'}")


def main(argv=None) -> int:
    return _common.quick_main(__doc__, run, argv)


if __name__ == '__main__':
    sys.exit(main())
