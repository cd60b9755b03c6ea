# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Node throughput: the shaper node against a bare republisher.

Cell by cell over rates x channels x message types, in one run.

    .venv/bin/python -m benchmarks node [--quick] [--json FILE]
    .venv/bin/python -m benchmarks.bench_node [--rates 1000] [--channels 64] \
        [--types Float64MultiArray] [--seconds 5] [--profile DIR]

(the second form runs chosen cells; both keep DDS on loopback.)

doc/design.md ("benchmarks/bench_node.py") describes what is measured and how.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time

import numpy as np

if __package__ in (None, ''):  # run as a script
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
    __package__ = 'benchmarks'  # noqa: A001

from . import _common  # noqa: E402

RATES = (250.0, 500.0, 1000.0)
CHANNELS = (1, 8, 64, 256)
TYPES = ('Float64MultiArray', 'JointState')
INPUT_HZ = 100.0
#: (label, child role, executor, shaper parameters)
ROLES = (('bare', 'bare', 'single', {}), ('shaper', 'shaper', 'single', {}),
         ('shaper events', 'shaper', 'events', {}), ('bare again', 'bare', 'single', {}))
#: with --timer: the shaper ticking from an rclpy timer on its executor (no goal: the
#: thread's trade-off, doc/design.md "The ROS shell")
TIMER_ROLE = ('shaper timer', 'shaper', 'single', {'tick_thread': False})
GOAL_CPU, GOAL_EVENTS_CPU = 1.2, 0.7
#: rounds of all the roles per cell (each role's window split among them)
ROUNDS = 2
#: a cell misses a goal beyond the noise where its ratio exceeds the goal by
#: more than this many standard deviations of the bare node against itself
NOISE_SIGMAS = 2.0


def _pooled(runs: list[tuple[dict, list[int]]]) -> tuple[dict, np.ndarray]:
    """
    Pool one role's rounds into one measurement.

    One role's rounds as one: CPU, wall time and messages summed, the
    periods of every round together (none across two rounds), and how late
    the tick thread woke (the mean of the rounds' p50 and p99, the largest
    max).
    """
    res = {k: sum(r[k] for r, _ in runs) for k in ('cpu_s', 'wall_s', 'published')}
    periods = np.concatenate([np.diff(np.asarray(rec, dtype=np.int64)) for _, rec in runs])
    late = [r['tick_late_us'] for r, _ in runs if r.get('tick_late_us')]
    if late:
        res['tick_late_us'] = {'p50': float(np.mean([x['p50'] for x in late])),
                               'p99': float(np.mean([x['p99'] for x in late])),
                               'max': float(max(x['max'] for x in late)),
                               'calls': int(sum(x.get('calls', 0) for x in late))}
    return res, periods


def _role_stats(res: dict, periods_ns: np.ndarray, received: int, rate: float) -> dict:
    periods_ms = periods_ns * 1e-6
    pub = max(res['published'], 1)
    return {'cpu_s': res['cpu_s'], 'wall_s': res['wall_s'], 'published': res['published'],
            'received': received,
            'cpu_per_msg_us': 1e6 * res['cpu_s'] / pub,
            'cpu_percent': 100.0 * res['cpu_s'] / res['wall_s'],
            'achieved': res['published'] / (res['wall_s'] * rate),
            'period_ms': _common.percentiles(periods_ms),
            'tick_late_us': res.get('tick_late_us')}


def measure_cell(rate: float, channels: int, type_key: str, seconds: float, warmup: float,
                 roles=ROLES, profile_dir: str | None = None, rounds: int = 1) -> dict:
    """
    Measure one cell: every role against the same driver, on a fresh domain.

    In ``rounds`` rounds of all the roles one after the other, each window
    ``seconds / rounds`` (slow changes of a shared machine's load then fall on
    every role alike), pooled per role.
    """
    from benchmarks import _ros

    type_name = _ros.TYPES[type_key]
    domain = _ros.fresh_domain()
    driver = _ros.Driver(type_name, channels, INPUT_HZ, domain)
    out = {'rate_hz': rate, 'channels': channels, 'type': type_key, 'roles': {},
           'rounds': rounds}
    window = seconds / rounds
    runs = {label: [] for label, *_ in roles}
    try:
        time.sleep(0.5)
        for k in range(rounds):
            for label, role, executor, params in roles:
                args = ['--role', role, '--type', type_name, '--rate', str(rate),
                        '--seconds', str(window), '--warmup', str(warmup),
                        '--executor', executor, '--params', json.dumps(params)]
                if profile_dir:
                    args += ['--profile', os.path.join(
                        profile_dir, f"{label.replace(' ', '_')}_{rate:g}_{channels}_{type_key}"
                        f'_{k}.prof')]
                runs[label].append(_ros.run_child(driver, domain, args,
                                                  timeout=window + warmup + 60))
    finally:
        driver.close()
    for label, role_runs in runs.items():
        res, periods = _pooled(role_runs)
        out['roles'][label] = _role_stats(res, periods, sum(len(r) for _, r in role_runs), rate)
    bare = out['roles']['bare']
    for label, s in out['roles'].items():
        s['ratio'] = {
            'cpu_per_msg': _common.ratio(s['cpu_per_msg_us'], bare['cpu_per_msg_us']),
            'achieved': _common.ratio(s['achieved'], bare['achieved']),
            'p50': _common.ratio(s['period_ms']['p50'], bare['period_ms']['p50']),
            'p99': _common.ratio(s['period_ms']['p99'], bare['period_ms']['p99']),
            'max': _common.ratio(s['period_ms']['max'], bare['period_ms']['max']),
        }
    return out


HEADER = (f"{'rate':>5} {'ch':>4} {'type':<18} {'role':<14} {'CPU/msg us':>10} {'x bare':>7} "
          f"{'rate %':>7} {'p50 ms':>7} {'p99 ms':>7} {'x bare':>7} {'max ms':>7} "
          f"{'wake p99 us':>11}")


def print_cell(cell: dict) -> None:
    for label, s in cell['roles'].items():
        pm, r = s['period_ms'], s['ratio']
        print(f"{cell['rate_hz']:>5g} {cell['channels']:>4} {cell['type']:<18} {label:<14} "
              f"{s['cpu_per_msg_us']:>10.1f} {r['cpu_per_msg']:>7.2f} "
              f"{100 * s['achieved']:>7.2f} {pm['p50']:>7.3f} {pm['p99']:>7.3f} "
              f"{r['p99']:>7.2f} {pm['max']:>7.2f} {_wake(s):>11}", flush=True)


def _wake(role: dict) -> str:
    late = role.get('tick_late_us')
    return '' if not late or not late.get('calls') else f"{late['p99']:.0f}"


def noise_sigma(cells: list[dict], key: str) -> float:
    """
    Estimate how much one node's ``key`` ratio moves between two runs of a cell.

    From the bare node run twice in every cell: a robust standard deviation of
    log(bare again / bare) over the grid (1.4826 x the median absolute value,
    so that one hiccup does not set it).
    """
    d = [abs(math.log(c['roles']['bare again']['ratio'][key])) for c in cells
         if 'bare again' in c['roles']]
    return 1.4826 * statistics.median(d) if d else float('nan')


def _judged(ratios: list[float], goal: float, sigma: float) -> dict:
    """
    Judge ratios against a goal, strictly and within the noise.

    A cell misses beyond the noise where log(ratio / goal) > NOISE_SIGMAS x
    sigma; over the grid, the geometric mean of the ratios and its
    NOISE_SIGMAS-sigma upper bound (the cells' noise independent).
    """
    logs = [math.log(r / goal) for r in ratios]
    n = len(logs)
    mean = statistics.fmean(logs) if n else float('nan')
    bound = NOISE_SIGMAS * sigma
    return {'cells': n, 'met_strictly': sum(x <= 0.0 for x in logs),
            'beyond_noise': sum(x > bound for x in logs),
            'geomean': goal * math.exp(mean) if n else float('nan'),
            'geomean_upper': goal * math.exp(mean + bound / math.sqrt(n)) if n else float('nan')}


def summarize(cells: list[dict]) -> dict:
    def ratios(role, key):
        return [c['roles'][role]['ratio'][key] for c in cells if role in c['roles']]

    def worst(role, key):
        v = ratios(role, key)
        return max(v) if v else float('nan')

    def within_bare(role):
        # p99 at most the larger of the two bare runs' in the same cell
        v = [c['roles'][role]['period_ms']['p99'] / max(
            c['roles'][b]['period_ms']['p99'] for b in ('bare', 'bare again')
            if b in c['roles']) for c in cells if role in c['roles']]
        return max(v) if v else float('nan')

    s = {'shaper_cpu_ratio_max': worst('shaper', 'cpu_per_msg'),
         'shaper_p99_ratio_max': worst('shaper', 'p99'),
         'shaper_p99_to_either_bare_max': within_bare('shaper'),
         'events_cpu_ratio_max': worst('shaper events', 'cpu_per_msg'),
         'events_p99_ratio_max': worst('shaper events', 'p99'),
         'bare_again_p99_ratio_max': worst('bare again', 'p99'),
         'bare_again_cpu_ratio_max': worst('bare again', 'cpu_per_msg')}
    noise = {'p99_sigma': noise_sigma(cells, 'p99'),
             'cpu_sigma': noise_sigma(cells, 'cpu_per_msg'), 'sigmas': NOISE_SIGMAS}
    s['noise'] = noise
    s['judged'] = {
        'shaper_cpu': _judged(ratios('shaper', 'cpu_per_msg'), GOAL_CPU, noise['cpu_sigma']),
        'shaper_p99': _judged(ratios('shaper', 'p99'), 1.0, noise['p99_sigma']),
        'events_cpu': _judged(ratios('shaper events', 'cpu_per_msg'), GOAL_EVENTS_CPU,
                              noise['cpu_sigma']),
        'events_p99': _judged(ratios('shaper events', 'p99'), 1.0, noise['p99_sigma']),
    }
    j = s['judged']
    s['goals'] = {
        'shaper_cpu_le_1.2': s['shaper_cpu_ratio_max'] <= GOAL_CPU,
        'shaper_p99_le_bare': s['shaper_p99_ratio_max'] <= 1.0,
        'shaper_p99_le_either_bare': s['shaper_p99_to_either_bare_max'] <= 1.0,
        'events_cpu_le_0.7': s['events_cpu_ratio_max'] <= GOAL_EVENTS_CPU,
        # no cell beyond the noise, and the grid's geometric mean within the goal
        'shaper_p99_le_bare_within_noise': (j['shaper_p99']['beyond_noise'] == 0
                                            and j['shaper_p99']['geomean_upper'] <= 1.0),
        'events_cpu_le_0.7_within_noise': (j['events_cpu']['beyond_noise'] == 0
                                           and j['events_cpu']['geomean_upper']
                                           <= GOAL_EVENTS_CPU),
    }
    return s


def print_summary(summary: dict, width: int) -> None:
    s, j, noise = summary, summary['judged'], summary['noise']
    print('-' * width)
    print(f"worst over the grid: shaper CPU/msg {s['shaper_cpu_ratio_max']:.2f}x bare "
          f"(goal <= {GOAL_CPU}), shaper p99 period {s['shaper_p99_ratio_max']:.2f}x bare "
          f"(goal <= 1; {s['shaper_p99_to_either_bare_max']:.2f}x the larger of the two "
          f"bare runs'); EventsExecutor CPU/msg {s['events_cpu_ratio_max']:.2f}x bare "
          f'(goal <= {GOAL_EVENTS_CPU}); the bare node run again: p99 up to '
          f"{s['bare_again_p99_ratio_max']:.2f}x, CPU/msg up to "
          f"{s['bare_again_cpu_ratio_max']:.2f}x its first run")
    print(f'noise (the bare node against itself, a robust sigma of the log ratio): '
          f"p99 {100 * noise['p99_sigma']:.1f} %, CPU/msg {100 * noise['cpu_sigma']:.1f} %; "
          f'a cell misses beyond the noise above the goal x exp({NOISE_SIGMAS:g} sigma)')
    for key, label, goal in (('shaper_cpu', 'shaper CPU/msg', GOAL_CPU),
                             ('shaper_p99', 'shaper p99 period', 1.0),
                             ('events_cpu', 'EventsExecutor CPU/msg', GOAL_EVENTS_CPU),
                             ('events_p99', 'EventsExecutor p99 period', 1.0)):
        x = j[key]
        print(f"  {label:<26} goal <= {goal:g}x: met strictly in {x['met_strictly']}/{x['cells']} "
              f"cells, beyond the noise in {x['beyond_noise']}; over the grid "
              f"{x['geomean']:.2f}x (geometric mean, at most {x['geomean_upper']:.2f}x)")


def run(quick: bool = False, rates=None, channels=None, types=None, seconds=None,
        warmup=None, profile_dir=None, rounds=None, timer: bool = False) -> dict:
    """
    Run the grid of cells and print a row per role and cell as it goes.

    The grid (``quick``: one tiny cell, short windows, one round); prints
    a row per role and cell as it goes.  ``timer``: the shaper ticking from
    a timer too (:data:`TIMER_ROLE`).
    """
    roles = ROLES[:3] + (TIMER_ROLE,) + ROLES[3:] if timer else ROLES
    rates = rates or ((250.0,) if quick else RATES)
    channels = channels or ((1,) if quick else CHANNELS)
    types = types or (('Float64MultiArray',) if quick else TYPES)
    seconds = seconds or (0.5 if quick else 5.0)
    warmup = warmup or (0.5 if quick else 1.0)
    rounds = rounds or (1 if quick else ROUNDS)
    print(f'input at {INPUT_HZ:g} Hz; {seconds:g} s measured per node in {rounds} round(s) of '
          f'the roles, each after {warmup:g} s of warm-up; ratios to the bare republisher in '
          'the same cell')
    print(HEADER)
    print('-' * len(HEADER))
    cells = []
    for t in types:
        for r in rates:
            for c in channels:
                cell = measure_cell(float(r), int(c), t, seconds, warmup, roles=roles,
                                    profile_dir=profile_dir, rounds=rounds)
                print_cell(cell)
                cells.append(cell)
    summary = summarize(cells)
    print_summary(summary, len(HEADER))
    return {'cells': cells, 'summary': summary, 'seconds': seconds, 'warmup': warmup,
            'rounds': rounds, 'input_hz': INPUT_HZ}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true')
    p.add_argument('--rates', type=float, nargs='+')
    p.add_argument('--channels', type=int, nargs='+')
    p.add_argument('--types', nargs='+', choices=TYPES)
    p.add_argument('--seconds', type=float)
    p.add_argument('--rounds', type=int, help=f'rounds of the roles per cell (default {ROUNDS})')
    p.add_argument('--profile', metavar='DIR', help='cProfile every measured window into DIR')
    p.add_argument('--timer', action='store_true',
                   help='also the shaper ticking from an rclpy timer (tick_thread: false)')
    p.add_argument('--json', metavar='FILE')
    a = p.parse_args(argv)
    _common.reexec_on_loopback('benchmarks.bench_node', argv)
    if a.profile:
        os.makedirs(a.profile, exist_ok=True)
    res = run(a.quick, a.rates, a.channels, a.types, a.seconds, profile_dir=a.profile,
              rounds=a.rounds, timer=a.timer)
    _common.write_json(a.json, res)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
