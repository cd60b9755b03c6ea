# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Latency: from an input message to the first output that reflects it.

Measured against a relay and a bare republisher in the same run.

    .venv/bin/python -m benchmarks latency [--quick] [--json FILE]

doc/design.md ("benchmarks/bench_latency.py") describes what is measured and how.
"""
from __future__ import annotations

import json
import math
import os
import random
import sys
import threading
import time

import numpy as np

if __package__ in (None, ''):  # run as a script
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
    __package__ = 'benchmarks'  # noqa: A001

from . import _common  # noqa: E402

RATES = (250.0, 500.0, 1000.0)
CHANNELS = 8
MODE_HZ = 10.0
#: trials per role and rate: a p99 of that many is about their second largest
TRIALS = 200
ROLES = (('relay', 'relay', 'single'), ('bare', 'bare', 'single'),
         ('shaper', 'shaper', 'single'), ('shaper events', 'shaper', 'events'))


class _Trials:
    """
    The driver's side of the trials.

    The level, the pending step, the latencies measured.
    """

    def __init__(self):
        self.level = 0.0
        self.old = 0.0
        self.t_send = None
        self.hit = threading.Event()
        self.latencies_ms: list[float] = []

    def on_output(self, msg, now_ns):
        if self.t_send is None or self.hit.is_set():
            return
        if abs(msg.data[0] - self.old) > 1e-9:
            self.latencies_ms.append((now_ns - self.t_send) * 1e-6)
            self.hit.set()


def _trial_loop(driver, trials: _Trials, n: int, settle_s: float, period_s: float):
    from std_msgs.msg import Float64MultiArray

    def send():
        driver.pub.publish(Float64MultiArray(data=[trials.level] * CHANNELS))

    for i in range(n):
        trials.old = trials.level
        trials.hit.clear()
        trials.level = 1.0 - trials.level
        trials.t_send = time.monotonic_ns()
        send()
        trials.hit.wait(timeout=2.0)
        time.sleep(settle_s + random.random() * period_s)
    trials.t_send = None


def measure_rate(rate: float, trials_n: int, roles=ROLES) -> dict:
    from benchmarks import _ros

    out = {'rate_hz': rate, 'roles': {}}
    settle = 0.15 + 0.03
    seconds = trials_n * (settle + 1.0 / rate + 0.01) + 1.0
    params = {'omega_n': 2.0 * math.pi * MODE_HZ}
    for label, role, executor in roles:
        domain = _ros.fresh_domain()
        trials = _Trials()
        driver = _ros.Driver(_ros.FLOAT64_MULTI_ARRAY, 0, 0.0, domain, raw=False,
                             on_output=trials.on_output)

        def hold():
            from std_msgs.msg import Float64MultiArray
            driver.pub.publish(Float64MultiArray(data=[trials.level] * CHANNELS))
        driver.node.create_timer(1.0 / 50.0, hold)
        try:
            args = ['--role', role, '--type', _ros.FLOAT64_MULTI_ARRAY, '--rate', str(rate),
                    '--seconds', str(seconds), '--warmup', '0.5', '--executor', executor,
                    '--params', json.dumps(params)]
            _ros.run_child(driver, domain, args, timeout=seconds + 60,
                           during=lambda: _trial_loop(driver, trials, trials_n, settle,
                                                      1.0 / rate))
        finally:
            driver.close()
        lat = _common.percentiles(trials.latencies_ms)
        lat['mean'] = float(np.mean(trials.latencies_ms)) if trials.latencies_ms else math.nan
        lat['missed'] = trials_n - len(trials.latencies_ms)
        out['roles'][label] = lat
    relay = out['roles']['relay']
    period_ms = 1000.0 / rate
    for label in ('shaper', 'shaper events'):
        s = out['roles'].get(label)
        if s is None:
            continue
        s['minus_bare_p50_ms'] = s['p50'] - out['roles']['bare']['p50']
        s['goal_met'] = bool(s['p50'] <= relay['p50'] + period_ms
                             and s['p99'] <= relay['p99'] + period_ms)
    return out


def run(quick: bool = False, trials: int | None = None) -> dict:
    rates = (250.0,) if quick else RATES
    n = trials or (3 if quick else TRIALS)
    print(f'latency, input step -> first output reflecting it (ms), {CHANNELS} channels, '
          f'{n} trials per role; goal: shaper <= relay + one period')
    header = (f"{'rate':>5} {'role':<14} {'p50':>7} {'p99':>7} {'max':>7} {'mean':>7} "
              f"{'- bare p50':>10}  goal")
    print(header)
    print('-' * len(header))
    results = []
    for r in rates:
        res = measure_rate(r, n)
        results.append(res)
        for label, s in res['roles'].items():
            extra = (f"{s['minus_bare_p50_ms']:>10.3f}  {'met' if s['goal_met'] else 'MISSED'}"
                     if 'goal_met' in s else f"{'':>10}")
            print(f"{r:>5g} {label:<14} {s['p50']:>7.3f} {s['p99']:>7.3f} {s['max']:>7.3f} "
                  f"{s['mean']:>7.3f} {extra}", flush=True)
    return {'rates': results, 'channels': CHANNELS, 'trials': n, 'mode_hz': MODE_HZ}


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true')
    p.add_argument('--trials', type=int, help=f'trials per role and rate (default {TRIALS})')
    p.add_argument('--json', metavar='FILE')
    a = p.parse_args(argv)
    _common.reexec_on_loopback('benchmarks.bench_latency', argv)
    res = run(a.quick, a.trials)
    _common.write_json(a.json, res)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
