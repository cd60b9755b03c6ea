# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Cost of retunes at 1 kHz.

Design + realization + switch, and a stream of 64 channels retuned on every tick against
the same stream without retunes.

Run:  .venv/bin/python benchmarks/bench_retune.py [--quick] [--executor events] [--json FILE]
(or ``python -m benchmarks retune``).

Cases (each retune goes through :class:`zshaper_ros.core.retune.Retuner` and
:meth:`zshaper_ros.core.stream.ShaperStream.retune`, as the shaper node's
``modes`` topic does; a stream of 6 channels):

doc/design.md ("benchmarks/bench_retune.py") describes what is measured and how.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import statistics
import sys
import time

if __package__ in (None, ''):  # run as a script
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
    __package__ = 'benchmarks'  # noqa: A001

importlib.import_module('zshaper_ros')   # first: its BLAS thread setting precedes numpy

import numpy as np  # noqa: E402
from zshaper_ros.core.modes import IDLE_RETUNE_S  # noqa: E402
from zshaper_ros.core.retune import Family, Retuner  # noqa: E402
from zshaper_ros.core.stream import ShaperStream, SparseTaps  # noqa: E402

from . import _common  # noqa: E402

RATE = 1000.0
W = 2.0 * math.pi
GOALS = {'omega': 0.3e-3, 'zeta': 1.0e-3, 'three': 5.0e-3, 'cpu_ratio': 1.5}


def _retune_times(modes_seq, channels: int = 6, gap_s: float = 0.0) -> list[float]:
    """
    Time each retune (design + realization + switch) along ``modes_seq``.

    Returns the wall and the thread's CPU seconds of each, with ``gap_s``
    of sleep before each.
    """
    retuner = Retuner(Family('ei', 0.05, 2, 1, RATE))
    shaper, taps = retuner.retune(modes_seq[0])
    stream = ShaperStream(SparseTaps(taps))
    u = np.zeros(channels)
    stream.set_input(u)
    stream.tick()
    out, cpu = [], []
    for modes in modes_seq[1:]:
        if gap_s:
            time.sleep(gap_s)
        c0, t0 = time.thread_time(), time.perf_counter()
        _, taps = retuner.retune(modes)
        stream.retune(SparseTaps(taps))
        out.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        u += 1e-3
        stream.set_input(u)
        stream.tick()
    return out, cpu


def _summary(name: str, measured, goal: float, worst: bool = False) -> dict:
    times, cpu = measured
    med = statistics.median(times)
    p99 = float(np.percentile(times, 99))
    # the worst retune by its CPU time: a maximum of a hundred wall times on a
    # shared machine is set by whichever other process the scheduler ran then
    judged = max(cpu) if worst else med
    return {'case': name, 'retunes': len(times), 'min_ms': 1e3 * min(times),
            'median_ms': 1e3 * med, 'p99_ms': 1e3 * p99,
            'max_ms': 1e3 * max(times), 'cpu_median_ms': 1e3 * statistics.median(cpu),
            'cpu_max_ms': 1e3 * max(cpu), 'goal_ms': 1e3 * goal,
            'judged': 'CPU max' if worst else 'median', 'met': bool(judged <= goal)}


def retune_cases(quick: bool) -> list[dict]:
    n = 200 if quick else 1000
    omega = [[(f * W, 0.0)] for f in np.linspace(4.0, 6.0, n + 1)]
    up = np.round(np.arange(0.0, 0.3001, 0.01), 4)
    down = np.round(np.arange(0.295, 0.0, -0.01), 4)     # new values on the way back
    zs = np.concatenate([up, down])
    zeta = [[(5.0 * W * (1.0 + 1e-4 * i), float(z))] for i, z in enumerate(zs)]
    m = 30 if quick else 100
    three = []
    for i in range(m + 1):
        s = 1.0 + 0.2 * i / m
        three.append([(4 * W * s, 0.02 + 0.0001 * i), (11 * W * s, 0.05 + 0.0001 * i),
                      (23 * W * s, 0.1 - 0.0001 * i)])
    return [_summary('omega', _retune_times(omega), GOALS['omega']),
            _summary('zeta', _retune_times(zeta), GOALS['zeta']),
            _summary('three', _retune_times(three), GOALS['three'], worst=True)]


def apart(quick: bool, gap_s: float = 0.01) -> dict:
    """
    Time omega-only retunes after idling against back to back.

    omega-only retunes with ``gap_s`` of idling before each (as in the node
    when inputs come at 100 Hz) against back to back: what a retune costs
    when the processor's caches went cold meanwhile.
    """
    n = 100 if quick else 300
    seq = [[(f * W, 0.0)] for f in np.linspace(4.0, 6.0, n + 1)]
    back = statistics.median(_retune_times(seq)[1])
    idle = statistics.median(_retune_times(seq, gap_s=gap_s)[1])
    return {'gap_ms': 1e3 * gap_s, 'retunes': n, 'cpu_median_ms_back_to_back': 1e3 * back,
            'cpu_median_ms_apart': 1e3 * idle, 'ratio': idle / back}


def _paced(seconds: float, channels: int, mode: str) -> dict:
    """
    Run a stream of ``channels`` at 1 kHz in real time for ``seconds``.

    ``mode``: "none" (no retunes), "designed" (a retune every tick, designs
    made before), "full" (a retune every tick, designed and realized then).
    """
    ticks = int(seconds * RATE)
    period = 1.0 / RATE
    freq = 4.0 + 2.0 * np.abs(np.sin(np.linspace(0.0, 2 * math.pi, ticks)))
    retuner = Retuner(Family('ei', 0.05, 2, 1, RATE))
    pre = None
    if mode == 'designed':
        pre = [SparseTaps(retuner.retune([(f * W, 0.0)])[1]) for f in freq]
    _, taps = retuner.retune([(freq[0] * W, 0.0)])
    stream = ShaperStream(SparseTaps(taps))
    u = np.zeros(channels)
    stream.set_input(u)
    late = 0
    c0 = time.process_time()
    start = time.perf_counter()
    for n in range(ticks):
        due = start + n * period
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)
        if mode == 'full':
            stream.retune(SparseTaps(retuner.retune([(freq[n] * W, 0.0)])[1]))
        elif mode == 'designed':
            stream.retune(pre[n])
        u[:] = math.sin(n * 1e-3)
        stream.set_input(u)
        stream.tick()
        if time.perf_counter() > due + period:
            late += 1
    cpu = time.process_time() - c0
    return {'mode': mode, 'ticks': ticks, 'cpu_s': cpu, 'cpu_per_tick_us': 1e6 * cpu / ticks,
            'late_ticks': late, 'kept': 1.0 - late / ticks,
            'pending_ticks': stream.pending_ticks}


def every_tick(quick: bool, channels: int = 64) -> dict:
    seconds = 2.0 if quick else 10.0
    runs = {m: _paced(seconds, channels, m) for m in ('none', 'designed', 'full')}
    base = runs['none']['cpu_s']
    return {'channels': channels, 'seconds': seconds, 'runs': list(runs.values()),
            'cpu_ratio_full': runs['full']['cpu_s'] / base,
            'cpu_ratio_designed': runs['designed']['cpu_s'] / base,
            'goal_ratio': GOALS['cpu_ratio'],
            'met': bool(runs['designed']['cpu_s'] / base <= GOALS['cpu_ratio'])}


WARMUP_S = 1.0


def _node_role(seconds: float, executor: str = 'single') -> dict:
    """
    Run the shaper node at 1 kHz as a child process and measure it.

    Child process: the shaper node at 1 kHz on ``executor`` (``single`` or
    ``events``, as its ``executor`` parameter names them); CPU and outputs
    over ``seconds`` after a warm-up, and what its modes topic saw.
    """
    import rclpy
    from rclpy.parameter import Parameter
    from zshaper_ros.ros.shaper_node import ShaperNode

    from ._ros import executor_parameter, make_executor, Window

    rclpy.init()
    node = ShaperNode(parameter_overrides=[
        Parameter('rate_hz', value=RATE),
        Parameter('executor', value=executor_parameter(executor))])
    ex = make_executor(executor)
    ex.add_node(node)

    def outputs():
        return sum(s.published for s in node.streams)

    def counts():
        return {'outputs': outputs(), 'inputs': sum(s.received for s in node.streams),
                'modes_applied': node.modes_applied,
                'modes_received': node.modes_received, 'modes_rejected': node.modes_rejected,
                'repeated': node.modes_repeated, 'superseded': node.modes_superseded,
                'overruns': node.overruns, 'on_tick_thread': node.modes_retuned_on_tick}

    window = Window(lambda: (counts(), time.process_time(), time.monotonic()), outputs,
                    WARMUP_S, seconds)
    window.spin(ex, window.done)
    marks = window.marks
    (before, c0, w0), (after, c1, w1) = marks['start'], marks['end']
    out = {'cpu_s': c1 - c0, 'wall_s': w1 - w0, 'tick_source': node.tick_source,
           'spun_by': type(ex).__name__,
           **{k: after[k] - before[k] for k in after}}
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return out


def _bare_role(seconds: float, executor: str = 'single') -> dict:
    """
    Run a bare rclpy node on the node's topics as a child process and measure it.

    The baseline of what a ``modes`` message costs any rclpy node: the shaper
    node's ``input`` and ``modes`` subscriptions with the same QoS, on the same
    executor, with callbacks that only count.  CPU over ``seconds`` after a warm-up.
    """
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from zshaper_ros.ros.ros_common import reliable_qos

    from ._ros import make_executor, Window

    rclpy.init()
    node = Node('bench_retune_bare')
    got = {'inputs': 0, 'modes_received': 0}

    def count(key):
        def on_message(_msg):
            got[key] += 1
        return on_message
    node.create_subscription(Float64MultiArray, 'input', count('inputs'), reliable_qos())
    node.create_subscription(Float64MultiArray, 'modes', count('modes_received'),
                             reliable_qos(1))
    ex = make_executor(executor)
    ex.add_node(node)
    window = Window(lambda: (dict(got), time.process_time(), time.monotonic()),
                    lambda: got['inputs'] > 0, WARMUP_S, seconds)
    window.spin(ex, window.done)
    (before, c0, w0), (after, c1, w1) = window.marks['start'], window.marks['end']
    out = {'cpu_s': c1 - c0, 'wall_s': w1 - w0, 'spun_by': type(ex).__name__,
           **{k: after[k] - before[k] for k in after}}
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return out


def _driver(channels: int, stop, settings: dict) -> None:
    """
    Publish the inputs and, if asked, a mode on every tick.

    Publish ``channels`` on ``input`` at ``settings["input_hz"]`` and, while
    ``settings["modes"]`` is "glide" or "same", a mode on ``modes`` at 1 kHz:
    gliding 4 -> 6 -> 4 Hz ("glide") or 4 Hz every time ("same").
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from zshaper_ros.ros.ros_common import reliable_qos

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node('bench_retune_driver', context=ctx)
    inp = node.create_publisher(Float64MultiArray, 'input', reliable_qos())
    modes = node.create_publisher(Float64MultiArray, 'modes', reliable_qos())
    k = {'tick': 0, 'input': 0, 'modes': 0}
    base = [float(i) for i in range(channels)]

    def on_tick():
        k['tick'] += 1
        every = max(1, round(RATE / settings['input_hz']))
        if k['tick'] % every == 0:
            k['input'] += 1
            inp.publish(Float64MultiArray(data=[0.001 * k['input'] + b for b in base]))
        kind = settings['modes']
        if kind != 'none':
            k['modes'] += 1
            f = 4.0 + 2.0 * abs(math.sin(k['modes'] * 1e-3)) if kind == 'glide' else 4.0
            modes.publish(Float64MultiArray(data=[f * W, 0.0]))

    node.create_timer(1.0 / RATE, on_tick)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


#: the runs: (label, input rate Hz, modes sent, child role); a run without
#: modes first for each input rate, the baseline of the runs with them; the
#: bare node's two runs are the baseline of what a modes message costs, made
#: right after the node's two (the four of the goal's ratio close in time)
NODE_RUNS = (('none', 100.0, 'none', 'node'), ('every tick', 100.0, 'glide', 'node'),
             ('bare node, none', 100.0, 'none', 'bare'),
             ('bare node, every tick', 100.0, 'glide', 'bare'),
             ('same every tick', 100.0, 'same', 'node'),
             ('none, 1 kHz input', 1000.0, 'none', 'node'),
             ('every tick, 1 kHz input', 1000.0, 'glide', 'node'))
#: rounds of all the runs, one after the other (the machine's speed drifts
#: over seconds: it falls on every run alike, the more rounds the better)
NODE_ROUNDS = 4


def through_the_node(quick: bool, channels: int = 64, executor: str = 'single') -> dict:
    """
    Measure the shaper node with a modes message on every tick against without.

    Inputs at 100 Hz and at 1 kHz: :data:`NODE_ROUNDS` rounds of
    :data:`NODE_RUNS`, each run a node process of its own, the shaper node
    and the bare node both on ``executor``; CPU and outputs summed over the
    rounds.
    """
    import subprocess
    import threading

    seconds = 3.0 if quick else 10.0
    rounds = 1 if quick else NODE_ROUNDS
    stop = threading.Event()
    settings = {'input_hz': 100.0, 'modes': 'none'}
    driver = threading.Thread(target=_driver, args=(channels, stop, settings), daemon=True)
    driver.start()
    time.sleep(1.0)
    runs = {}
    try:
        for _ in range(rounds):
            for label, input_hz, kind, role in NODE_RUNS:
                settings.update(input_hz=input_hz, modes='none')
                time.sleep(0.2)
                settings['modes'] = kind
                out = subprocess.run([sys.executable, __file__, '--role', role, '--seconds',
                                      str(seconds / rounds), '--executor', executor],
                                     check=True, capture_output=True,
                                     text=True, timeout=seconds + 60).stdout
                r = json.loads(out.strip().splitlines()[-1])
                if label not in runs:
                    runs[label] = dict(r, modes=label, input_hz=input_hz, role=role)
                else:
                    for key, value in r.items():
                        if isinstance(value, (int, float)):
                            runs[label][key] += value
    finally:
        settings['modes'] = 'none'
        stop.set()
        driver.join(timeout=5)
    for r in runs.values():
        r['rate_kept'] = r['outputs'] / (r['wall_s'] * RATE) if 'outputs' in r else None
    out = {'channels': channels, 'seconds': seconds, 'rounds': rounds, 'executor': executor,
           'runs': list(runs.values()), **node_figures(runs, rounds)}
    if executor != 'single':
        out['met'] = None    # the goal is judged on the default executor (doc/design.md)
    return out


def node_figures(runs: dict, rounds: int) -> dict:
    """
    Return the node part's figures and whether its goal is met, from its runs by label.

    The goal (doc/design.md, "benchmarks/bench_retune.py") is on what the shell
    adds: a message naming nothing new costs the node at most 1.5x what it
    costs the bare node, and new modes are retuned once per input.
    """
    def ratio(a, b):
        return runs[a]['cpu_s'] / runs[b]['cpu_s']

    def per_message_ms(a, b):
        """CPU each modes message adds: run ``a`` (with them) against ``b`` (without)."""
        return 1e3 * (runs[a]['cpu_s'] - runs[b]['cpu_s']) / max(1, runs[a]['modes_received'])

    node_ms = per_message_ms('every tick', 'none')
    bare_ms = per_message_ms('bare node, every tick', 'bare node, none')
    against_bare = node_ms / bare_ms if bare_ms > 0 else float('inf')
    same_ms = per_message_ms('same every tick', 'none')     # nothing to retune
    same_ratio = same_ms / bare_ms if bare_ms > 0 else float('inf')
    glide = runs['every tick']
    # the policy's bound: one retune per input, one per IDLE_RETUNE_S without
    # inputs, and one per round for an input taken just before its window
    most = glide['inputs'] + rounds + glide['wall_s'] / IDLE_RETUNE_S
    applied = glide['modes_applied']
    return {'cpu_ratio': ratio('every tick', 'none'),
            'bare_cpu_ratio': ratio('bare node, every tick', 'bare node, none'),
            'per_message_ms': node_ms, 'bare_per_message_ms': bare_ms,
            'per_message_ratio': against_bare,
            'same_per_message_ms': same_ms, 'same_per_message_ratio': same_ratio,
            'goal_ratio': GOALS['cpu_ratio'],
            'retunes': applied, 'inputs': glide['inputs'], 'most_retunes': most,
            # what the retunes add to the node, each (their own cost, cold after the
            # 10 ms between inputs: the `apart` case)
            'cpu_per_retune_ms': (node_ms - same_ms) * glide['modes_received'] / max(1, applied),
            'met': bool(same_ratio <= GOALS['cpu_ratio'] and applied <= most),
            'cpu_ratio_same_modes': ratio('same every tick', 'none'),
            'cpu_ratio_input_1khz': ratio('every tick, 1 kHz input', 'none, 1 kHz input')}


def run(quick: bool = False, node: bool = True, executor: str = 'single') -> dict:
    """
    Run all cases, print them as tables and return a JSON-ready dict.

    All cases, printed as tables; a JSON-ready dict with ``rows`` (the retune cases),
    ``every_tick`` (the paced stream runs) and ``node`` (through the shaper
    node on ``executor``; None when ``node`` is false or ROS is missing).
    """
    result = {'rows': retune_cases(quick), 'apart': apart(quick),
              'every_tick': every_tick(quick), 'node': None}
    if node:
        try:
            import rclpy  # noqa: F401
        except ImportError:
            rclpy = None
        if rclpy is not None:
            result['node'] = through_the_node(quick, executor=executor)
    _print(result)
    return result


#: the node part's executors, as printed
_EXECUTORS = {'single': 'SingleThreadedExecutor', 'events': 'EventsExecutor'}


def _print(result: dict) -> None:
    print('wall time of each retune (CPU time of the thread in the last two columns):')
    print(f"{'case':8s} {'retunes':>8s} {'min ms':>7s} {'median ms':>10s} {'p99 ms':>8s} "
          f"{'max ms':>8s} {'goal ms':>8s}  judged   met    {'CPU med':>8s} {'CPU max':>8s}")
    for r in result['rows']:
        print(f"{r['case']:8s} {r['retunes']:8d} {r['min_ms']:7.3f} {r['median_ms']:10.3f} "
              f"{r['p99_ms']:8.3f} "
              f"{r['max_ms']:8.3f} {r['goal_ms']:8.3f}  {r['judged']:7s}  {str(r['met']):5s}  "
              f"{r['cpu_median_ms']:8.3f} {r['cpu_max_ms']:8.3f}")
    a = result['apart']
    print(f"omega-only retunes {a['gap_ms']:g} ms apart (idle between): CPU median "
          f"{a['cpu_median_ms_apart']:.3f} ms, back to back {a['cpu_median_ms_back_to_back']:.3f} "
          f"ms ({a['ratio']:.1f}x)")
    e = result['every_tick']
    print(f"\n{e['channels']} channels at 1 kHz for {e['seconds']:g} s, paced in real time:")
    print(f"{'retunes':10s} {'CPU s':>7s} {'us/tick':>8s} {'late ticks':>10s} {'kept':>7s}")
    for r in e['runs']:
        print(f"{r['mode']:10s} {r['cpu_s']:7.3f} {r['cpu_per_tick_us']:8.1f} "
              f"{r['late_ticks']:10d} {100 * r['kept']:6.2f}%")
    print(f"CPU ratio, a retune every tick (designs made before: the stream's own cost) / none: "
          f"{e['cpu_ratio_designed']:.2f} (goal <= {e['goal_ratio']:g}: {e['met']})")
    print(f'CPU ratio, a retune every tick (designed and realized then) / none: '
          f"{e['cpu_ratio_full']:.2f} (no goal: a design and realization cost several stream "
          f'ticks)')
    n = result.get('node')
    if n:
        print(f"\nthe shaper node at 1 kHz, {n['channels']} channels, {n['seconds']:g} s per "
              f"run in {n['rounds']} round(s), modes messages at 1 kHz or none "
              f"({_EXECUTORS[n['executor']]}, the bare node too):")
        print(f"{'modes':24s} {'input Hz':>8s} {'CPU s':>7s} {'% core':>7s} {'rate kept':>9s} "
              f"{'applied':>8s} {'on tick':>8s} {'superseded':>10s} {'repeated':>8s} "
              f"{'overruns':>8s}")
        for r in n['runs']:
            head = (f"{r['modes']:24s} {r['input_hz']:8g} {r['cpu_s']:7.3f} "
                    f"{100 * r['cpu_s'] / r['wall_s']:7.1f}")
            if r['role'] == 'bare':
                print(f"{head} {'-':>9s} {'received':>8s} {r['modes_received']:8d}")
                continue
            print(f"{head} {100 * r['rate_kept']:8.2f}% {r['modes_applied']:8d} "
                  f"{r['on_tick_thread']:8d} {r['superseded']:10d} {r['repeated']:8d} "
                  f"{r['overruns']:8d}")
        print('CPU a modes message adds (inputs at 100 Hz), the same mode in every message '
              f"(nothing to retune): the node {n['same_per_message_ms']:.3f} ms, a bare rclpy "
              f"node with the same subscriptions {n['bare_per_message_ms']:.3f} ms: "
              f"{n['same_per_message_ratio']:.2f}x (goal <= {n['goal_ratio']:g}), "
              f"and with a new mode in every message {n['retunes']} retunes for "
              f"{n['inputs']} inputs (goal: one per input, at most {n['most_retunes']:.0f}): "
              f"{'judged on the default executor only' if n['met'] is None else n['met']}")
        print(f"  a new mode in every message: the node {n['per_message_ms']:.3f} ms, "
              f"{n['per_message_ratio']:.2f}x the bare node's; each retune adds "
              f"{n['cpu_per_retune_ms']:.3f} ms (no goal: the retunes' own cost, cold, as in "
              f"'apart')")
        print(f"CPU ratio, modes every tick / none: the node {n['cpu_ratio']:.2f}, the bare "
              f"node {n['bare_cpu_ratio']:.2f} (no goal: rclpy's executor alone costs that)")
        print(f"  the same mode every tick / none: {n['cpu_ratio_same_modes']:.2f}; "
              f'inputs at 1 kHz (a retune needed at every tick), modes every tick / none: '
              f"{n['cpu_ratio_input_1khz']:.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true', help='fewer retunes, 2 s paced runs')
    p.add_argument('--json', metavar='FILE', help='also write the result as JSON')
    p.add_argument('--no-node', action='store_true', help='skip the run through the node')
    p.add_argument('--executor', choices=tuple(_EXECUTORS), default='single',
                   help='executor of the node part, for the shaper and the bare node alike '
                        '(default single: SingleThreadedExecutor, what rclpy.spin uses)')
    p.add_argument('--role', choices=('node', 'bare'), help=argparse.SUPPRESS)
    p.add_argument('--seconds', type=float, default=10.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role is not None:
        role = _node_role if args.role == 'node' else _bare_role
        print(json.dumps(role(args.seconds, args.executor)), flush=True)
        return 0
    if not args.no_node:
        _common.reexec_on_loopback('benchmarks.bench_retune', argv)
    result = run(args.quick, node=not args.no_node, executor=args.executor)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
