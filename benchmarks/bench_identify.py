# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Identification: success rate over many plants, the baselines, and the time it takes.

Run:  .venv/bin/python -m benchmarks identify [--quick] [--json FILE]
      .venv/bin/python benchmarks/bench_identify.py [plants|nodes|speed ...] [--quick]
      [--plants N] [--json FILE]

* ``plants``: seeded random plants (1-3 modes, 2-20 Hz, at least 20 % apart,
  zeta 0.005-0.15, gains 0.2-1; the plant node's model, noise 1e-4), a 30 s
  logarithmic chirp 1-30 Hz at 500 Hz, in two loops simulated here: lockstep
  (the plant answers every command one period later) and real time (commands
  reach the plant 0-2 ms late, the plant's ticks jitter and stall for 20-50 ms
  now and then, the response is stamped; identified once on the publication
  times, once on the applied stamps).  A pass: every true mode within 0.5 %
  and +-(0.005 + 10 % zeta), no other mode.  The recommendation is judged
  against the baselines by the worst residual vibration (eq. 1) at the true
  modes over +-10 %.
* ``nodes``: the same through the installed nodes (plant_node, ``zshaper
  identify`` as subprocesses): lockstep (``simulate_clock``), and real time
  through :func:`relay` (random 0-2 ms delays, 20-50 ms stalls, noise).
* ``speed``: CPU time per identification against record length and rate
  (modes up to 150 Hz at 2 kHz), and the Welch estimate of the same record as
  the baseline measured in the same run.

The baselines are described in doc/identify.md and printed with the table.
"""
from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
from scipy import signal

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from zshaper_ros.core import identify as ident  # noqa: E402
from zshaper_ros.core.analysis import residual_vibration  # noqa: E402
from zshaper_ros.core.design import design, design_modes  # noqa: E402
from zshaper_ros.core.plant import (extra_modes, MeasurementNoise, SpringParams,  # noqa: E402
                                    TwoMassPlant)

RATE = 500.0
F_MIN, F_MAX = 1.0, 30.0
AMPLITUDE = 0.01
NOISE = 1e-4
BASELINE = ('Klipper-style: the highest bin of the Welch PSD (Kaiser beta 6, 0.5 s segments, '
            '50 % overlap) of the vibration y - u in 1-30 Hz is the one frequency; zeta is '
            'fixed at 0.1 (Klipper estimates no damping); one mode only. Against it: EI '
            '(V 5 %) and 2-hump EI (V 5 %) designed at that peak with zeta 0.1')


# --------------------------------------------------------------------------
# plants and loops

def random_plant(seed: int) -> list[tuple[float, float, float]]:
    """Return 1-3 modes (f Hz, zeta, gain), 2-20 Hz and 20 % apart; the first has gain 1."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 4))
    while True:
        f = np.sort(np.exp(rng.uniform(math.log(2.0), math.log(20.0), count)))
        if count == 1 or np.min(f[1:] / f[:-1]) > 1.2:
            break
    z = rng.uniform(0.005, 0.15, count)
    g = np.concatenate(([1.0], rng.uniform(0.2, 1.0, count - 1)))
    return [(float(a), float(b), float(c)) for a, b, c in zip(f, z, g)]


def make_plant(modes) -> TwoMassPlant:
    (f0, z0, _), *extra = modes
    w = 2 * math.pi * f0
    plant = TwoMassPlant(SpringParams(1.0, w * w, 2 * z0 * w),
                         extra_modes([m[0] for m in extra], [m[1] for m in extra],
                                     [m[2] for m in extra]))
    plant.reset([0.0])
    return plant


def excitation(duration: float = 30.0, rate: float = RATE, f_min=F_MIN, f_max=F_MAX):
    return np.concatenate((np.zeros(int(0.5 * rate)),
                           ident.chirp(duration, rate, f_min, f_max, AMPLITUDE),
                           np.zeros(int(2 * rate))))


def lockstep(modes, seed: int, duration: float = 30.0):
    """Return the record of a lockstep loop: command k at t_k, its answer at t_k + 1/RATE."""
    u = excitation(duration)
    y, _ = make_plant(modes).simulate(u, 1 / RATE)
    t = np.arange(len(u)) / RATE
    return {'command': (t, u), 'response': (t + 1 / RATE, MeasurementNoise(NOISE, seed)(y))}


def real_time(modes, seed: int, duration: float = 30.0):
    """
    Return the records of a real-time loop (publication and applied time bases).

    The commands are published on a jittered timer; each reaches the plant
    0-2 ms later; the plant ticks on its own jittered clock, stalls for 20-50
    ms about once in 5 s, and applies the latest command that has arrived.
    """
    rng = np.random.default_rng(10_000 + seed)
    u = excitation(duration)
    sent = np.arange(len(u)) / RATE + rng.uniform(0.0, 0.3e-3, len(u))
    arrive = np.maximum.accumulate(sent + rng.uniform(0.0, 2e-3, len(u)))
    ticks, tt = [], 0.0
    while tt < sent[-1] + 0.2:
        tt += 1 / RATE + rng.uniform(-0.2e-3, 0.3e-3)
        if rng.random() < 1.0 / (5.0 * RATE):
            tt += rng.uniform(0.02, 0.05)
        ticks.append(tt)
    ticks = np.array(ticks)
    latest = np.searchsorted(arrive, ticks, side='right') - 1
    held = np.where(latest >= 0, u[np.maximum(latest, 0)], 0.0)
    plant = make_plant(modes)
    y = np.empty(len(ticks))
    last = 0.0
    for j, (tj, v) in enumerate(zip(ticks, held)):
        y[j] = plant.step([v], tj - last)[0][0]
        last = tj
    y = MeasurementNoise(NOISE, seed)(y)
    return ({'command': (sent, u), 'response': (ticks, y)},
            {'command': (ticks, held), 'response': (ticks, y)},
            ident.loop_timing(sent, u, ticks, held))


def judge(modes, found_modes) -> str:
    """Return pass, spurious, missing, off or nothing for modes found against the truth."""
    got = sorted(found_modes, key=lambda m: m['frequency_hz'])
    if not got:
        return 'nothing'
    truth = sorted(modes)
    if len(got) > len(truth):
        return 'spurious'
    if len(got) < len(truth):
        return 'missing'
    for (f, z, _), m in zip(truth, got):
        if abs(m['frequency_hz'] / f - 1) >= 0.005 or abs(m['zeta'] - z) >= 0.005 + 0.1 * z:
            return 'off'
    return 'pass'


def worst_at_truth(shaper, modes, band: float = 0.10) -> float:
    """Return the worst residual vibration of ``shaper`` over each true mode's +-band."""
    worst = 0.0
    for f, z, _ in modes:
        w = 2 * math.pi * f * np.linspace(1 - band, 1 + band, 81)
        v = residual_vibration(shaper.amplitudes, shaper.times, w, z)
        worst = max(worst, float(np.max(v)))
    return worst


def psd_peak(u, y, rate=RATE) -> float:
    """Return the baseline's frequency: the Welch PSD peak of y - u (see BASELINE)."""
    n = int(0.5 * rate)
    f, p = signal.welch(y - u, rate, window=('kaiser', 6.0), nperseg=n, noverlap=n // 2)
    band = (f >= F_MIN) & (f <= F_MAX)
    return float(f[band][np.argmax(p[band])])


def recommended_shaper(rec: dict):
    return design_modes(rec['shaper'], [rec['omega_n']] + rec['extra_omega_n'],
                        [rec['zeta']] + rec['extra_zeta'], vtol=rec['vtol'], humps=rec['humps'],
                        derivatives=rec['derivatives'])


def assess(modes, record, keep_weak=False) -> dict:
    (tc, u), (tr, y) = record['command'], record['response']
    c0 = time.process_time()
    found = ident.identify(tc, u, tr, y, rate_hz=RATE, f_min=F_MIN, f_max=F_MAX)
    cpu = time.process_time() - c0
    strong = [m for m in found.modes if keep_weak or not m.weak]
    row = {'verdict': judge(modes, [m.as_dict() for m in strong]), 'cpu_s': cpu,
           'delay_s': found.delay_s, 'weak': sum(m.weak for m in found.modes),
           'found': [(m.frequency_hz, m.zeta, m.evidence) for m in found.modes]}
    rec = ident.recommend(strong).recommended
    row['ours_V'] = worst_at_truth(recommended_shaper(rec), modes) if rec else math.nan
    row['ours_ms'] = 1e3 * recommended_shaper(rec).duration if rec else math.nan
    return row


def baselines(modes, record) -> dict:
    (tc, u), (tr, y) = record['command'], record['response']
    fk = psd_peak(np.interp(tr - 1 / RATE, tc, u), y)
    wk = 2 * math.pi * fk
    return {'psd_peak_hz': fk,
            'ei_V': worst_at_truth(design('ei', wk, 0.1, vtol=0.05, humps=1), modes),
            'ei2_V': worst_at_truth(design('ei', wk, 0.1, vtol=0.05, humps=2), modes),
            'ei_ms': 1e3 * design('ei', wk, 0.1, vtol=0.05, humps=1).duration,
            'ei2_ms': 1e3 * design('ei', wk, 0.1, vtol=0.05, humps=2).duration}


def plants(count: int) -> dict:
    rows = []
    for seed in range(count):
        modes = random_plant(seed)
        ls = lockstep(modes, seed)
        pub, applied, timing = real_time(modes, seed)
        row = {'seed': seed, 'modes': modes, 'lockstep': assess(modes, ls),
               'real_time_published': assess(modes, pub),
               'real_time_applied': assess(modes, applied), 'loop': timing}
        row.update(baselines(modes, ls))
        rows.append(row)
        print(f"plant {seed:2d} {len(modes)} mode(s): lockstep {row['lockstep']['verdict']}, "
              f"real time {row['real_time_published']['verdict']} (published) "
              f"{row['real_time_applied']['verdict']} (applied)", file=sys.stderr, flush=True)
    return {'rows': rows, 'summary': _summary(rows, ('lockstep', 'real_time_published',
                                                     'real_time_applied'))}


def _summary(rows, loops) -> dict:
    out = {}
    for loop in loops:
        got = [r[loop] for r in rows if loop in r]
        verdicts = [g['verdict'] for g in got]
        ours = [g['ours_V'] for g in got]
        out[loop] = {'plants': len(got), 'passed': verdicts.count('pass'),
                     **{v: verdicts.count(v) for v in ('spurious', 'missing', 'off', 'nothing',
                                                       'error')},
                     'weak_flagged': sum(g.get('weak', 0) for g in got),
                     'ours_V_median': float(np.nanmedian(ours)) if got else math.nan,
                     'ours_V_max': float(np.nanmax(ours)) if got else math.nan,
                     'ours_within_5pct': int(np.sum(np.array(ours) <= 0.05 + 1e-9))}
    for key in ('ei_V', 'ei2_V'):
        v = [r[key] for r in rows if key in r]
        if v:
            out[key] = {'median': float(np.median(v)), 'max': float(np.max(v)),
                        'within_5pct': int(np.sum(np.array(v) <= 0.05))}
    return out


# --------------------------------------------------------------------------
# speed

def speed(quick: bool) -> dict:
    """Return the CPU time of identify against record length and rate (modes up to 150 Hz)."""
    modes = [(37.3, 0.03, 1.0), (112.4, 0.05, 0.5)]
    cases = [(2000.0, d) for d in ((10.0, 30.0) if quick else (10.0, 20.0, 30.0, 60.0))]
    cases += [] if quick else [(500.0, 30.0), (1000.0, 30.0)]
    rows = []
    for rate, duration in cases:
        f_max = min(150.0, 0.3 * rate)
        u = excitation(duration, rate, 10.0, f_max)
        y, _ = make_plant(modes).simulate(u, 1 / rate)
        y = MeasurementNoise(NOISE, 0)(y)
        t = np.arange(len(u)) / rate
        c0 = time.process_time()
        ident.frf_estimate(u, y, rate)
        base = time.process_time() - c0
        c0 = time.process_time()
        found = ident.identify(t, u, t + 1 / rate, y, rate_hz=rate, f_min=10.0, f_max=f_max)
        cpu = time.process_time() - c0
        ok = judge([m for m in modes if m[0] <= f_max], [m.as_dict() for m in found.modes])
        rows.append({'rate_hz': rate, 'duration_s': duration, 'samples': len(u), 'cpu_s': cpu,
                     'welch_cpu_s': base, 'ratio': cpu / max(base, 1e-9), 'verdict': ok,
                     'cpu_per_1e4_samples_s': cpu / len(u) * 1e4})
        print(f'speed {rate:g} Hz {duration:g} s: {cpu:.2f} s CPU ({ok})', file=sys.stderr,
              flush=True)
    return {'rows': rows, 'blas_threads': os.environ.get('OPENBLAS_NUM_THREADS', 'default')}


# --------------------------------------------------------------------------
# through the installed nodes

def relay(argv=None) -> int:
    """
    Run a relay node: commands delayed 0-2 ms (stalls of 20-50 ms), answers with noise.

    ``relay SEED [TYPE]``: ``command`` -> ``plant/command`` with a random
    delay (order kept), ``plant/payload`` -> ``payload`` (Gaussian noise 1e-4
    on every position) and ``plant/applied`` -> ``applied`` at once; TYPE is
    Float64MultiArray (default) or JointState.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from zshaper_ros.ros.ros_common import reliable_qos
    argv = list(argv or sys.argv[2:])
    seed = int(argv[0])
    cls = JointState if len(argv) > 1 and 'JointState' in argv[1] else Float64MultiArray
    field = 'position' if cls is JointState else 'data'
    rng = np.random.default_rng(seed)
    rclpy.init()
    node = rclpy.create_node('relay')
    out_cmd = node.create_publisher(cls, 'plant/command', reliable_qos(100))
    out_pay = node.create_publisher(cls, 'payload', reliable_qos(100))
    out_app = node.create_publisher(JointState, 'applied', reliable_qos(100))
    queue: list = []
    state = {'free': 0.0, 'n': 0}

    def on_command(msg):
        now = time.monotonic()
        if rng.random() < 1.0 / 2500.0:          # about once in 5 s at 500 Hz
            state['free'] = now + rng.uniform(0.02, 0.05)
        due = max(now + rng.uniform(0.0, 0.002), state['free'])
        state['n'] += 1
        heapq.heappush(queue, (due, state['n'], msg))

    def on_payload(msg):
        setattr(msg, field, [float(v) + float(rng.normal(0.0, NOISE))
                             for v in getattr(msg, field)])
        out_pay.publish(msg)

    def flush():
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            out_cmd.publish(heapq.heappop(queue)[2])

    node.create_subscription(cls, 'command', on_command, reliable_qos(100))
    node.create_subscription(cls, 'plant/payload', on_payload, reliable_qos(100))
    node.create_subscription(JointState, 'plant/applied', out_app.publish, reliable_qos(100))
    node.create_timer(0.0005, flush)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, Exception):  # noqa: BLE001 - the relay ends with its process
        pass
    return 0


def _bin(name: str) -> str:
    here = os.path.dirname(sys.executable)
    path = os.path.join(here, name)
    return path if os.path.exists(path) else name


def through_nodes(seed: int, loop: str, applied: bool = True,
                  rtype: str = 'sensor_msgs/msg/JointState') -> dict:
    """
    Identify plant ``seed`` through the installed nodes; returns the verdict and the JSON.

    Lockstep runs the default unstamped type; real time runs ``rtype``
    (default the stamped JointState: its answers carry their tick) through
    the relay, on the applied stamps.
    """
    modes = random_plant(seed)
    (f0, z0, _), *extra = modes
    w = 2 * math.pi * f0

    def arr(i):
        return '[' + ','.join(repr(m[i]) for m in extra) + ']' if extra else '[]'
    params = ['-p', f'stiffness:={w * w!r}', '-p', f'damping:={2 * z0 * w!r}',
              '-p', f'extra_frequency_hz:={arr(0)}', '-p', f'extra_zeta:={arr(1)}',
              '-p', f'extra_gain:={arr(2)}', '-p', f'noise_std:={NOISE!r}',
              '-p', f'noise_seed:={seed}']
    env = dict(os.environ)
    procs = []
    cmd = [_bin('zshaper'), 'identify', '--command-topic', 'command', '--response-topic',
           'payload', '--f-min', '1', '--f-max', '30', '--duration', '30', '--json', '--quiet']
    if loop == 'lockstep':
        params += ['-p', 'simulate_clock:=true']
        cmd += ['--use-sim-time', '--hold', '0']
        procs.append(subprocess.Popen([_bin('plant_node'), '--ros-args'] + params,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=env))
    else:
        params += ['-p', f'message_type:={rtype}']
        cmd += ['--command-type', rtype] + (['--joint', 'j', '--hold', '0']
                                            if 'JointState' in rtype else [])
        procs.append(subprocess.Popen([_bin('plant_node'), '--ros-args', '-r', '__ns:=/plant']
                                      + params, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, env=env))
        procs.append(subprocess.Popen([sys.executable, os.path.abspath(__file__), 'relay',
                                       str(seed), rtype], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, env=env))
        if applied:
            cmd += ['--applied-topic', 'applied']
    try:
        time.sleep(2.0)
        w0 = time.monotonic()
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
        wall = time.monotonic() - w0
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    try:
        out = json.loads(r.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return {'seed': seed, 'modes': modes, 'verdict': 'error', 'stderr': r.stderr[-300:]}
    strong = [m for m in out['modes'] if not m.get('weak')]
    rec = out.get('recommended')
    return {'seed': seed, 'modes': modes, 'verdict': judge(modes, strong), 'wall_s': wall,
            'found': [(m['frequency_hz'], m['zeta'], m['evidence'], m['weak'])
                      for m in out['modes']],
            'delay_s': out['delay_s'], 'timing': out.get('timing'),
            'weak': sum(bool(m.get('weak')) for m in out['modes']),
            'ours_V': worst_at_truth(recommended_shaper(rec), modes) if rec else math.nan}


def nodes(count: int, loops=('lockstep', 'real_time')) -> dict:
    rows = []
    for seed in range(count):
        row = {'seed': seed}
        for loop in loops:
            row[loop] = through_nodes(seed, loop)
            print(f"nodes plant {seed:2d} {loop}: {row[loop]['verdict']} "
                  + json.dumps(row[loop], default=str), file=sys.stderr, flush=True)
        rows.append(row)
    summary = _summary(rows, loops)
    rt = [r['real_time'].get('timing') or {} for r in rows if 'real_time' in r]
    for key in ('loop_delay_s', 'loop_jitter_s', 'loop_stalls', 'response_jitter_s'):
        v = [t[key] for t in rt if t.get(key) is not None]
        if v:
            summary[key + '_median'] = float(np.median(v))
            summary[key + '_max'] = float(np.max(v))
    return {'rows': rows, 'summary': summary}


# --------------------------------------------------------------------------

def _table(result: dict) -> str:
    lines = []
    for part in ('plants', 'nodes'):
        if part not in result:
            continue
        lines.append(f'{part}: success rate (every true mode within 0.5 % and '
                     f'+-(0.005 + 10 % zeta), no other mode)')
        lines.append(f"  {'loop':22s} {'passed':>8} {'spurious':>8} {'missing':>7} "
                     f"{'off':>4} {'nothing':>7} {'error':>5} {'weak':>5} "
                     f"{'V at truth med/max %':>21}")
        for loop, s in result[part]['summary'].items():
            if not isinstance(s, dict) or 'plants' not in s:
                continue
            lines.append(f"  {loop:22s} {s['passed']:3d}/{s['plants']:<4d} {s['spurious']:8d} "
                         f"{s['missing']:7d} {s['off']:4d} {s['nothing']:7d} {s['error']:5d} "
                         f"{s['weak_flagged']:5d} {100 * s['ours_V_median']:10.2f}/"
                         f"{100 * s['ours_V_max']:<9.2f}")
        for key in ('ei_V', 'ei2_V'):
            s = result[part]['summary'].get(key)
            if s:
                lines.append(f'  baseline {key[:-2].upper():12s} at the PSD peak: V at truth '
                             f"median {100 * s['median']:.1f} %, max {100 * s['max']:.1f} %, "
                             f"within 5 % in {s['within_5pct']}")
        for key, v in result[part]['summary'].items():
            if not isinstance(v, dict):
                lines.append(f'  {key}: {v:.4g}')
    if 'speed' in result:
        lines.append(f'speed (CPU per identification, BLAS threads '
                     f"{result['speed']['blas_threads']}):")
        for r in result['speed']['rows']:
            lines.append(f"  {r['rate_hz']:6.0f} Hz {r['duration_s']:5.0f} s "
                         f"{r['samples']:7d} samples: {r['cpu_s']:6.2f} s "
                         f"({1e3 * r['cpu_per_1e4_samples_s']:.0f} ms per 1e4 samples; "
                         f"{r['ratio']:.0f}x the Welch estimate) {r['verdict']}")
    lines.append('baseline: ' + BASELINE)
    return '\n'.join(lines)


def run(quick: bool = False, parts=('plants', 'speed'), count: int = 0,
        loops=('lockstep', 'real_time')) -> dict:
    """Run the parts (``plants``, ``nodes``, ``speed``); print the table; return the results."""
    count = count or (3 if quick else 20)
    result: dict = {'baseline': BASELINE}
    if 'plants' in parts:
        result['plants'] = plants(count)
    if 'nodes' in parts:
        result['nodes'] = nodes(min(count, 2) if quick else count, loops)
    if 'speed' in parts:
        result['speed'] = speed(quick)
    print(_table(result))
    return result


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == 'relay':
        return relay(argv[1:])
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('parts', nargs='*', default=['plants', 'speed'],
                   help='what to run: plants, nodes, speed (default: plants speed)')
    p.add_argument('--quick', action='store_true', help='a few plants')
    p.add_argument('--plants', type=int, default=0, help='plants per loop (default 20)')
    p.add_argument('--loops', nargs='+', default=['lockstep', 'real_time'],
                   choices=['lockstep', 'real_time'], help='loops of the nodes part')
    p.add_argument('--json', metavar='FILE', help='also write the result as JSON')
    args = p.parse_args(argv)
    result = run(args.quick, tuple(args.parts) or ('plants', 'speed'), args.plants,
                 tuple(args.loops))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, default=lambda x: None if x != x else x)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
