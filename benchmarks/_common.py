# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What the benchmarks share (no rclpy import).

The machine's description, DDS on loopback, ROS_DOMAIN_IDs of their own, percentiles and
tables.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import subprocess
import sys

import numpy as np

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
LOOPBACK = os.path.join(REPO, 'scripts', 'loopback.sh')
#: Set in the environment of a process tree already kept on loopback.
ON_LOOPBACK = 'ZSHAPER_BENCH_LOOPBACK'

_domains = itertools.count()


def machine() -> dict:
    """Cores, CPU model, Python and numpy versions (nothing naming the host)."""
    model = platform.processor() or ''
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'cores': os.cpu_count(), 'cpu': model, 'python': platform.python_version(),
            'numpy': np.__version__, 'system': f'{platform.system()} {platform.machine()}'}


def write_json(path, result: dict) -> None:
    """
    Write ``result`` and the machine it was measured on as JSON to ``path``.

    ``result`` and the machine it was measured on, as JSON in ``path``
    (nothing without a path).
    """
    if path:
        with open(path, 'w') as f:
            json.dump({**result, 'machine': machine()}, f, indent=1, default=float)


def on_loopback() -> bool:
    return os.environ.get(ON_LOOPBACK) == '1'


def loopback_argv(argv: list[str]) -> list[str]:
    """
    Return ``argv`` run through scripts/loopback.sh.

    ``argv`` run through scripts/loopback.sh (a private network namespace
    with only ``lo`` where allowed, else discovery restricted to localhost).
    """
    return ['bash', LOOPBACK, *argv]


def reexec_on_loopback(module: str, argv=None) -> None:
    """
    Re-execute ``python -m module argv`` through scripts/loopback.sh unless on it.

    Unless already there, replace this process by ``python -m module
    argv`` run through scripts/loopback.sh, in the repository root.
    """
    if on_loopback():
        return
    env = dict(os.environ, **{ON_LOOPBACK: '1'})
    cmd = loopback_argv([sys.executable, '-m', module, *(sys.argv[1:] if argv is None else argv)])
    os.chdir(REPO)
    os.execvpe(cmd[0], cmd, env)


def domain_env(**extra) -> dict:
    """
    Return an environment with a ROS_DOMAIN_ID of its own and DDS on loopback.

    An environment with a ROS_DOMAIN_ID of its own (a fresh one for every
    call, so that sequential runs never see each other's late discovery
    traffic) and DDS on loopback.
    """
    env = dict(os.environ)
    base = int(env.get('ZSHAPER_BENCH_DOMAIN_BASE', os.getpid() % 50))
    env['ROS_DOMAIN_ID'] = str((base + next(_domains)) % 100 + 1)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.update({k: str(v) for k, v in extra.items()})
    return env


def run_python(args: list[str], timeout: float, env: dict | None = None) -> str:
    """
    Run ``python -m ...`` on loopback in a domain of its own and return stdout.

    ``python -m ...`` (this interpreter) in the repository root, its own
    ROS_DOMAIN_ID, on loopback; returns stdout (raises with stderr on failure).
    """
    cmd = [sys.executable, *args]
    if not on_loopback():
        cmd = loopback_argv(cmd)
    proc = subprocess.run(cmd, cwd=REPO, env=env or domain_env(), capture_output=True,
                          text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc.stdout


def stop_child(proc: subprocess.Popen, timeout: float) -> None:
    """Stop a benchmark's child process: SIGTERM, then kill it if not gone within ``timeout`` s."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def percentiles(values, qs=(50, 99)) -> dict:
    """p50/p99/max (and count) of ``values``; NaN where there are none."""
    v = np.asarray(values, dtype=float)
    out = {f'p{q}': float(np.percentile(v, q)) if v.size else float('nan') for q in qs}
    out['max'] = float(v.max()) if v.size else float('nan')
    out['n'] = int(v.size)
    return out


def ratio(a: float, b: float) -> float:
    return float(a) / float(b) if b else float('nan')


def quick_main(doc: str, run, argv=None) -> int:
    """
    Parse ``[--quick]`` and call ``run(quick)``; return 0.

    The ``main`` of a benchmark whose only option is ``--quick``; ``doc``'s first
    line (the module docstring's summary) describes it.
    """
    ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='fewer repetitions')
    args = ap.parse_args(argv)
    run(args.quick)
    return 0
