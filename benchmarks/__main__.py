# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Run the benchmarks: ``python -m benchmarks [NAME ...] [--quick] [--json FILE]``.

Run from the repository root with the project's environment, e.g.
``.venv/bin/python -m benchmarks suppression --json results.json``.
``python -m benchmarks --help`` lists the benchmarks (:data:`EPILOG`), and
doc/design.md ("Benchmarks") says what each measures.
"""
from __future__ import annotations

import argparse
import glob
import importlib
import json
import os
import sys
import time

from . import _common

#: name -> (module, needs ROS, part of ``all``)
KNOWN = {
    'suppression': ('benchmarks.bench_suppression', False, True),
    'design': ('benchmarks.bench_design', False, True),
    'latency': ('benchmarks.bench_latency', True, True),
    'node': ('benchmarks.bench_node', True, True),
    'tick': ('benchmarks.bench_tick', True, True),
    'identify': ('benchmarks.bench_identify', True, True),
    'retune': ('benchmarks.bench_retune', True, True),
    'trajectory': ('benchmarks.bench_trajectory', True, True),
    'mode_map': ('benchmarks.bench_mode_map', True, True),
    'action': ('benchmarks.bench_action', True, True),
    'soak': ('benchmarks.soak', True, False),
}
HERE = os.path.dirname(os.path.abspath(__file__))
#: the --help text after the options: the names, what ``all`` runs, the JSON
EPILOG = """\
Names (default ``all``):

  suppression  shaped commands vs trapezoid / S-curve / ruckig at equal move time (no ROS)
  design       design time vs a time-domain scipy solve of the same constraints (no ROS)
  latency      input message -> first output reflecting it, vs a bare republisher
  node         CPU per message, rate and period jitter over rates x channels x message
               types, vs a bare republisher in the same run
  tick         what the node's tick costs back to back and after a sleep of a period
  action       FollowJointTrajectory proxy: receipt -> shaped goal forwarded, vs direct
  mode_map     mode_map_node's CPU at 500 Hz joint_states (50-point 2-D map) vs a bare
               subscriber; joint_states -> the shaper holding the new pose's modes
  identify, retune, trajectory, soak, and any benchmarks/bench_<name>.py with
               ``run(quick) -> dict``: run where present, "not available" otherwise

``all`` runs every available benchmark except ``soak`` (a long run by nature;
name it explicitly).  ROS benchmarks run with DDS on loopback: this command
re-executes itself through scripts/loopback.sh (a private network namespace
where allowed, else discovery restricted to localhost), and every ROS child
process gets a ROS_DOMAIN_ID of its own.

--json FILE writes one JSON object: for one benchmark its results (e.g.
``suppression``: ``{"rows": [...], ...}``), for several ``{name: results}``;
both with ``machine`` (cores, CPU model, Python) and ``command``."""


def registry() -> dict:
    """KNOWN plus every benchmarks/bench_<name>.py found (assumed to need ROS)."""
    reg = dict(KNOWN)
    modules = {m for m, _, _ in reg.values()}
    for path in sorted(glob.glob(os.path.join(HERE, 'bench_*.py'))):
        mod = 'benchmarks.' + os.path.basename(path)[:-3]
        if mod not in modules:
            reg[os.path.basename(path)[len('bench_'):-3]] = (mod, True, True)
    return reg


def available(module: str) -> bool:
    rel = module.split('.', 1)[1].replace('.', os.sep) + '.py'
    return os.path.exists(os.path.join(HERE, rel))


def _run_one(name: str, module: str, args) -> dict:
    mod = importlib.import_module(module)
    if not hasattr(mod, 'run'):
        return {'available': False, 'reason': f'{module} has no run(quick)'}
    if name == 'suppression' and not args.quick:
        return mod.run(args.quick, plot_path=args.plot or mod.PLOT_PATH)
    if name == 'suppression' and args.plot:
        return mod.run(args.quick, plot_path=args.plot)
    return mod.run(args.quick)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    reg = registry()
    p = argparse.ArgumentParser(prog='python -m benchmarks',
                                description=__doc__.strip().split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=EPILOG)
    p.add_argument('names', nargs='*', metavar='NAME', default=['all'],
                   help=f"benchmarks to run: {', '.join(reg)} or all (default)")
    p.add_argument('--quick', action='store_true',
                   help='short runs (structure, not figures: what the tests use)')
    p.add_argument('--json', metavar='FILE', help='write the results as one JSON object')
    p.add_argument('--plot', metavar='FILE.png',
                   help='suppression: draw the picture here (default without --quick: '
                        'doc/suppression.png)')
    args = p.parse_args(argv)
    names = []
    for n in args.names:
        if n == 'all':
            names += [k for k, (m, _, in_all) in reg.items() if in_all and available(m)]
        elif n in reg:
            names.append(n)
        else:
            p.error(f"unknown benchmark {n!r} (choose from {', '.join(reg)}, all)")
    names = list(dict.fromkeys(names))

    if any(reg[n][1] and available(reg[n][0]) for n in names) and not _common.on_loopback():
        # keep DDS on loopback for the whole process tree
        env = dict(os.environ, **{_common.ON_LOOPBACK: '1'})
        cmd = _common.loopback_argv([sys.executable, '-m', 'benchmarks', *argv])
        os.chdir(_common.REPO)
        os.execvpe(cmd[0], cmd, env)

    machine = _common.machine()
    print(f"machine: {machine['cores']} cores, {machine['cpu']}, Python {machine['python']}, "
          f"numpy {machine['numpy']}")
    results = {}
    for name in names:
        module = reg[name][0]
        print(f'\n=== {name} ===', flush=True)
        if not available(module):
            print(f"{name}: not available ({module.replace('.', '/')}.py is not in this "
                  'checkout)')
            results[name] = {'available': False}
            continue
        t0 = time.monotonic()
        results[name] = _run_one(name, module, args)
        print(f'({name}: {time.monotonic() - t0:.1f} s)', flush=True)
    command = 'python -m benchmarks ' + ' '.join(argv)
    if args.json:
        out = dict(results[names[0]]) if len(names) == 1 else dict(results)
        out['machine'], out['command'] = machine, command
        with open(args.json, 'w') as f:
            json.dump(out, f, indent=1, default=float)
        print(f'\nresults: {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
