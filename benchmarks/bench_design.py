# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Design speed: the z-domain design against a time-domain scipy solve.

Both solve the same constraints (scipy.optimize for the time domain), timed in the same run.

Run:  .venv/bin/python -m benchmarks design [--quick] [--json FILE]
      (or .venv/bin/python benchmarks/bench_design.py [--quick])

doc/design.md ("benchmarks/bench_design.py") describes what is measured and how.
"""
from __future__ import annotations

import math
import os
import statistics
import sys
import time


sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))

from timedomain_ei import ei_timedomain, placement_seed, zvd_timedomain  # noqa: E402
from zshaper_ros.core.design import design  # noqa: E402

try:
    from . import _common  # noqa: E402
except ImportError:     # run as a script: benchmarks/ is on sys.path
    import _common  # noqa: E402

UNDAMPED_GOAL_S = 1e-4
DAMPED_GOAL_S = 5e-3
RATIO_GOAL = 100.0


def per_call(fn, batch: int, repeats: int) -> tuple[float, float]:
    """
    Return (median, best) of the mean time of one call over ``repeats`` batches.

    (median, best) over ``repeats`` batches of the mean time of one call;
    each call gets a fresh argument (its index) so nothing can be cached.
    """
    times = []
    k = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn(k)
            k += 1
        times.append((time.perf_counter() - t0) / batch)
    return statistics.median(times), min(times)


def cases():
    """(label, design keyword arguments, time-domain solver calls)."""
    out = []
    for zeta in (0.0, 0.1):
        out.append((f'zv     zeta={zeta}', {'shaper': 'zv', 'zeta': zeta},
                    {'scipy': lambda z=zeta: zvd_timedomain(z, 0)}))
        for n in (1, 2, 3):
            out.append((f'zvd n={n} zeta={zeta}', {'shaper': 'zvd', 'zeta': zeta,
                                                   'derivatives': n},
                        {'scipy': lambda z=zeta, n=n: zvd_timedomain(z, n)}))
    for zeta in (0.0, 0.05, 0.1, 0.2, 0.3):
        for h in (1, 2, 3):
            solvers = {'scipy': lambda z=zeta, h=h: ei_timedomain(z, 0.05, h)}
            if zeta > 0:
                solvers['seeded'] = lambda z=zeta, h=h: ei_timedomain(
                    z, 0.05, h, seed=placement_seed(z, 0.05, h))
            out.append((f'ei H={h} zeta={zeta}', {'shaper': 'ei', 'zeta': zeta,
                                                  'vtol': 0.05, 'humps': h}, solvers))
    # where the exact EI no longer exists the refinement gives up within its
    # budget and the placement is returned (scipy would only fail, slowly)
    for zeta, h in ((0.5, 3), (0.9, 1)):
        out.append((f'ei H={h} zeta={zeta}', {'shaper': 'ei', 'zeta': zeta, 'vtol': 0.05,
                                              'humps': h}, {}))
    return out


def run(quick: bool = False) -> dict:
    """Time every case, print the table; returns ``{"rows": [...], "goals_met"}``."""
    rep = 3 if quick else 7
    rows = []
    header = (f"{'case':<20} {'method':<12} {'design (best)':>19} {'scipy seeded':>13} "
              f"{'scipy crude':>12} {'ratio':>7}  goal")
    print(header)
    print('-' * len(header))
    failures = []
    for label, kw, solvers in cases():
        damped = kw['zeta'] > 0
        method = design(omega_n=1.0, **kw).method
        batch = 20 if method in ('refined', 'placement') else 400
        t_design, t_best = per_call(lambda k: design(omega_n=1.0 + 1e-6 * k, **kw), batch, rep)
        t_ref = {}
        ok = {}
        for name, solve in solvers.items():
            ok[name] = bool(solve().converged)
            t_ref[name] = per_call(lambda k: solve(), 1, max(2, rep // 2))[0]
        base = 'seeded' if ok.get('seeded') else 'scipy'
        ratio = t_ref[base] / t_design if base in t_ref else math.nan
        goal_t = DAMPED_GOAL_S if damped else UNDAMPED_GOAL_S
        met = t_design < goal_t and (damped or ratio >= RATIO_GOAL)
        if not met:
            failures.append(label)

        def cell(name):
            if name not in t_ref:
                return '-'
            return f'{t_ref[name] * 1e3:.2f} ms' + ('' if ok[name] else ' (x)')
        timing = f'{t_design * 1e6:.1f} ({t_best * 1e6:.1f}) us'
        ratio_text = '-' if math.isnan(ratio) else f'{ratio:.0f}x'
        print(f"{label:<20} {method:<12} {timing:>19} {cell('seeded'):>13} "
              f"{cell('scipy'):>12} {ratio_text:>7}  {'ok' if met else 'MISSED'}")
        rows.append({'case': label, 'method': method, 'design_s': t_design,
                     'design_best_s': t_best,
                     'scipy_seeded_s': t_ref.get('seeded'), 'scipy_s': t_ref.get('scipy'),
                     'scipy_converged': ok, 'ratio': None if math.isnan(ratio) else ratio,
                     'goal_met': met})
    print('-' * len(header))
    print('design: one design() call, median over batches (best batch); scipy seeded: one '
          'least-squares solve started from the z-domain placement\n(x = did not converge); '
          'scipy crude: from a crude undamped start, continued in zeta;\nratio = scipy '
          '(seeded where it converges) / design, medians.  Goals: '
          f'undamped < {UNDAMPED_GOAL_S * 1e3:g} ms and >= {RATIO_GOAL:g}x, damped < '
          f'{DAMPED_GOAL_S * 1e3:g} ms.')
    print('all goals met' if not failures else f"goals missed: {', '.join(failures)}")
    return {'rows': rows, 'goals_met': not failures,
            'goals': {'undamped_s': UNDAMPED_GOAL_S, 'damped_s': DAMPED_GOAL_S,
                      'ratio': RATIO_GOAL}}


def main(argv=None) -> int:
    return _common.quick_main(__doc__, run, argv)


if __name__ == '__main__':
    sys.exit(main())
