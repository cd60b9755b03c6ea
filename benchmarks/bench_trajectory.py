# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Trajectory shaping speed: a 7-joint, 1000-point trajectory shaped whole.

Run:  .venv/bin/python benchmarks/bench_trajectory.py [--quick]

doc/design.md ("benchmarks/bench_trajectory.py") describes what is measured and how.
"""
from __future__ import annotations

import math
import statistics
import sys
import time

import numpy as np
from zshaper_ros.core.design import design, design_modes
from zshaper_ros.core.trajectory import interpolate, make_trajectory, to_ns, TrajectoryShaper

try:
    from . import _common
except ImportError:     # run as a script: benchmarks/ is on sys.path
    import _common

GOAL_S = 0.020
N_POINTS, N_JOINTS, DURATION = 1000, 7, 10.0


def planner_trajectory(fields: str, n_points: int = N_POINTS, n_joints: int = N_JOINTS,
                       duration: float = DURATION):
    """
    Make a rest-to-rest move of every joint, sampled like a planner's output.

    A rest-to-rest move of every joint (different distances), sampled
    like a planner's output; ``fields`` 'p', 'pv' or 'pva'.
    """
    t = np.linspace(0.0, duration, n_points)
    u = t / duration
    dist = np.linspace(-1.2, 1.5, n_joints)
    s = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
    ds = (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / duration
    dds = (60 * u - 180 * u ** 2 + 120 * u ** 3) / duration ** 2
    P = 0.3 + s[:, None] * dist
    V = ds[:, None] * dist if 'v' in fields else None
    A = dds[:, None] * dist if 'a' in fields else None
    names = [f'joint_{j + 1}' for j in range(n_joints)]
    return make_trajectory(names, to_ns(t), P, V, A)


def shapers():
    w = 2 * math.pi * 4.0
    return [
        ('zv', design('zv', w)),
        ('ei', design('ei', w)),
        ('ei humps=2', design('ei', w, humps=2)),
        ('ei humps=2 zeta=0.05', design('ei', w, zeta=0.05, humps=2)),
        ('ei humps=2, 2 modes', design_modes('ei', [w, 2 * math.pi * 2.5], humps=2)),
    ]


def _time(fn, repeats: int) -> tuple[float, float]:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def run(quick: bool = False) -> dict:
    """Measure every case; returns {"goal_ms", "rows": [...]} (times in ms)."""
    repeats = 5 if quick else 21
    rows = []
    for fields, kind in (('pv', 'cubic'), ('pva', 'quintic'), ('p', 'linear')):
        traj = planner_trajectory(fields)
        for label, shaper in shapers():
            out = TrajectoryShaper().shape(traj, shaper)
            t_shape, best = _time(lambda: TrajectoryShaper().shape(traj, shaper), repeats)
            t_base, _ = _time(lambda: interpolate(traj, out.times_ns), repeats)
            rows.append({
                'input': kind, 'shaper': label, 'impulses': len(shaper),
                'points_out': out.n_points, 'median_ms': t_shape * 1e3, 'best_ms': best * 1e3,
                'baseline_ms': t_base * 1e3, 'ratio': t_shape / t_base,
                'goal_met': kind == 'linear' or best <= GOAL_S,
            })
    # what the node does per trajectory: read the message, shape, write the shaped one
    from zshaper_ros.ros.messages import trajectory_from_msg, trajectory_to_msg
    traj = planner_trajectory('pv')
    msg = trajectory_to_msg(traj)
    label, shaper = shapers()[2]

    def node_path():
        t, stamp_ns = trajectory_from_msg(msg)
        return trajectory_to_msg(TrajectoryShaper().shape(t, shaper, 0), stamp_ns)
    t_node, best_node = _time(node_path, repeats)
    messages = {'input': 'cubic', 'shaper': label, 'median_ms': t_node * 1e3,
                'best_ms': best_node * 1e3}
    result = {'goal_ms': GOAL_S * 1e3, 'points': N_POINTS, 'joints': N_JOINTS, 'rows': rows,
              'with_messages': messages}
    _print(result)
    return result


def _print(result: dict) -> None:
    header = (f"{'input':<8} {'shaper':<22} {'impulses':>8} {'points out':>10} "
              f"{'shape (best)':>18} {'baseline':>10} {'ratio':>7}  goal")
    print(f"{result['joints']} joints x {result['points']} points, {DURATION:g} s, output "
          'every 10 ms')
    print(header)
    print('-' * len(header))
    for r in result['rows']:
        goal = '-' if r['input'] == 'linear' else ('ok' if r['goal_met'] else 'MISSED')
        print(f"{r['input']:<8} {r['shaper']:<22} {r['impulses']:>8} {r['points_out']:>10} "
              f"{r['median_ms']:>8.2f} ({r['best_ms']:.2f}) ms {r['baseline_ms']:>7.2f} ms "
              f"{r['ratio']:>6.1f}x  {goal}")
    print('-' * len(header))
    print('shape: one TrajectoryShaper.shape call, median (best); baseline: the controller-style '
          'interpolation\nof the input at the same output times; ratio = shape / baseline.  '
          f"Goal: best <= {result['goal_ms']:g} ms for cubic and quintic input\n(linear input "
          'gets extra points around its kinks and has no goal).')
    m = result['with_messages']
    print(f"with the messages (read JointTrajectory, shape, write the shaped one; {m['input']}, "
          f"{m['shaper']}): {m['median_ms']:.2f} ({m['best_ms']:.2f}) ms")
    missed = [f"{r['input']} {r['shaper']}" for r in result['rows'] if not r['goal_met']]
    print('all goals met' if not missed else f"goals missed: {', '.join(missed)}")


def main(argv=None) -> int:
    return _common.quick_main(__doc__, run, argv)


if __name__ == '__main__':
    sys.exit(main())
