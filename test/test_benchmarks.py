# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The benchmarks' entry point in --quick mode.

The JSON it writes has the documented shape, and its suppression figures agree with first
principles.  No timing is asserted (speed is the benchmarks' business, not the tests').
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def run_benchmarks(tmp_path, *args, timeout=300) -> dict:
    out = tmp_path / 'results.json'
    proc = subprocess.run([sys.executable, '-m', 'benchmarks', *args, '--quick',
                           '--json', str(out)], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout


@pytest.fixture(scope='module')
def suppression(tmp_path_factory):
    return run_benchmarks(tmp_path_factory.mktemp('suppression'), 'suppression')


def test_suppression_json_shape(suppression):
    data, stdout = suppression
    assert data['rows'] and 'machine' in data and data['command'].startswith(
        'python -m benchmarks suppression')
    for row in data['rows']:
        assert isinstance(row['method'], str)
        assert row['duration_s'] > 0
        assert row['band_5pct'] is None or (len(row['band_5pct']) == 2
                                            and row['band_5pct'][0] < 1 < row['band_5pct'][1])
        assert 0 <= row['worst_percent_30']
        assert len(row['curve_percent']) == len(data['curve_ratios'])
    methods = {r['method'] for r in data['rows']}
    for m in ('step', 'trapezoid', 'trapezoid tuned', 'S-curve', 'step > ZV', 'step > ZVD',
              'step > ZVDD', 'step > EI', 'step > 2-hump EI', 'step > 3-hump EI'):
        assert m in methods
    assert ('ruckig' in methods) == data['ruckig']
    if not data['ruckig']:
        assert 'ruckig not installed' in stdout


def test_equal_duration_groups(suppression):
    """
    Check that every command of a group reaches the target at the same time.

    Within a group every command reaches the target at the same time (to
    1 % of it), shaped ones included (base profile + shaper).
    """
    data, _ = suppression
    groups = {}
    for row in data['rows']:
        groups.setdefault(row['group_periods'], []).append(row['duration_s'])
    for g, durations in groups.items():
        if g > 0:
            assert max(durations) - min(durations) <= 0.01 * max(durations), (g, durations)


def test_ei_shaped_steps_beat_the_step(suppression):
    """
    Check that EI-shaped steps beat the step at every frequency within +-30 %.

    A step leaves 100 % at every frequency (it is the reference); an EI
    shaper designed for V = 5 % keeps the residual at or under 5 % at
    omega_n and within its band, so the shaped step beats the step
    everywhere over +-30 %.
    """
    data, _ = suppression
    rows = {r['method']: r for r in data['rows'] if r['zeta'] == 0}
    step = rows['step']
    assert step['band_5pct'] is None
    assert np.allclose(step['curve_percent'], 100.0)
    for name in ('step > EI', 'step > 2-hump EI', 'step > 3-hump EI'):
        r = rows[name]
        assert r['at_omega_n_percent'] <= 5.0 + 1e-6
        assert r['worst_percent_30'] < step['worst_percent_30']
        assert max(r['curve_percent']) < 100.0
        lo, hi = r['band_5pct']
        assert lo < 1.0 < hi
    # wider with more humps, and the 2-hump EI covers +-30 % (the paper's claim)
    bands = [rows[n]['band_5pct'] for n in ('step > EI', 'step > 2-hump EI', 'step > 3-hump EI')]
    widths = [b[1] - b[0] for b in bands]
    assert widths == sorted(widths)
    assert bands[1][0] <= 0.7 and bands[1][1] >= 1.3


def test_trapezoid_residual_from_first_principles(suppression):
    """
    Check the trapezoid's residual against the box-kernel formula.

    A trapezoidal velocity profile is a step through two uniform (box)
    kernels, accel time Ta and D - Ta; a box of width W multiplies the
    residual by |sin(omega W / 2) / (omega W / 2)| (undamped).  The
    benchmark's curve (1 kHz samples, exact residual) matches that
    continuous formula closely.
    """
    data, _ = suppression
    omega_n = data['setup']['omega_n']
    r = np.asarray(data['curve_ratios'])
    for row in data['rows']:
        if row['method'] != 'trapezoid' or row['zeta'] != 0:
            continue
        D = row['duration_s']
        Ta = D / 3.0
        w = r * omega_n

        def box(W):
            return np.abs(np.sin(w * W / 2) / (w * W / 2))
        expected = 100 * box(Ta) * box(D - Ta)
        assert np.allclose(row['curve_percent'], expected, atol=0.3), (D, row['curve_percent'])


def test_simulation_agrees_with_the_formula(suppression):
    data, _ = suppression
    for check in data['check']:
        assert check['max_abs_difference_percent'] < 1e-6


def test_unknown_benchmark_is_refused(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'benchmarks', 'nonesuch'], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'unknown benchmark' in proc.stderr


def test_absent_benchmark_is_reported(tmp_path):
    """Name a benchmark module missing from the checkout instead of failing on it."""
    shutil.copytree(os.path.join(REPO, 'benchmarks'), tmp_path / 'benchmarks',
                    ignore=shutil.ignore_patterns('__pycache__', 'bench_trajectory.py'))
    out = tmp_path / 'results.json'
    proc = subprocess.run([sys.executable, '-m', 'benchmarks', 'trajectory', '--quick',
                           '--json', str(out)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(out.read_text())['available'] is False
    assert 'trajectory: not available (benchmarks/bench_trajectory.py' in proc.stdout


def test_box_profile_is_the_convolution():
    """The closed form of a step through boxes equals numerical convolution."""
    from benchmarks.bench_suppression import box_profile

    dt = 1e-4
    t = np.arange(0, 1.2, dt)
    widths = [0.5, 0.3, 0.1]
    u = (t >= 0).astype(float)
    for W in widths:
        k = np.ones(int(round(W / dt))) / round(W / dt)
        u = np.convolve(u, k)[:len(t)]
    assert np.max(np.abs(box_profile(widths, t) - u)) < 1e-3
    assert box_profile(widths, [0.0, sum(widths), 2.0]).tolist() == [0.0, 1.0, 1.0]
    assert math.isclose(float(box_profile(widths, [sum(widths) / 2])[0]), 0.5, abs_tol=1e-12)


def test_node_grid_quick_cell(tmp_path):
    """
    Run one tiny cell of the node grid and check the JSON's shape.

    One tiny cell of the node grid (bare, shaper, shaper on the
    EventsExecutor, bare again, each its own process): the JSON has every role with its
    measures and ratios (values not asserted: timing is the benchmark's).
    """
    data, _ = run_benchmarks(tmp_path, 'node', timeout=240)
    (cell,) = data['cells']
    assert set(cell['roles']) == {'bare', 'shaper', 'shaper events', 'bare again'}
    for role in cell['roles'].values():
        assert role['published'] > 0
        for key in ('cpu_per_msg_us', 'achieved', 'period_ms', 'ratio'):
            assert key in role
        assert set(role['ratio']) == {'cpu_per_msg', 'achieved', 'p50', 'p99', 'max'}
    assert cell['roles']['bare']['ratio']['cpu_per_msg'] == 1.0
    assert set(data['summary']['goals']) == {
        'shaper_cpu_le_1.2', 'shaper_p99_le_bare', 'shaper_p99_le_either_bare',
        'events_cpu_le_0.7', 'shaper_p99_le_bare_within_noise', 'events_cpu_le_0.7_within_noise'}
    assert set(data['summary']['judged']) == {'shaper_cpu', 'shaper_p99', 'events_cpu',
                                              'events_p99'}


def test_node_grid_timer_role(tmp_path):
    """``--timer`` adds the shaper ticking from an rclpy timer: its thread never ticks."""
    out = tmp_path / 'node.json'
    proc = subprocess.run([sys.executable, '-m', 'benchmarks.bench_node', '--quick', '--timer',
                           '--json', str(out)], cwd=REPO, capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (cell,) = json.loads(out.read_text())['cells']
    roles = cell['roles']
    assert set(roles) == {'bare', 'shaper', 'shaper events', 'shaper timer', 'bare again'}
    assert roles['shaper timer']['published'] > 0
    assert roles['shaper']['tick_late_us']['calls'] > 0       # the default: its thread ticks
    assert roles['shaper timer']['tick_late_us']['calls'] == 0


def test_retune_quick(tmp_path):
    """
    ``retune --quick``: every case, the paced stream and the node part are in its JSON.

    The node part's runs all ran (each its own process), the bare node's two
    among them, and the ratios are taken from them (values not asserted).
    """
    data, stdout = run_benchmarks(tmp_path, 'retune', timeout=600)
    assert [r['case'] for r in data['rows']] == ['omega', 'zeta', 'three']
    for r in data['rows']:
        assert r['retunes'] > 0 and 0 < r['min_ms'] <= r['median_ms'] <= r['max_ms']
    assert data['every_tick']['goal_ratio'] == 1.5
    node = data['node']
    runs = {r['modes']: r for r in node['runs']}
    assert set(runs) == {'none', 'every tick', 'bare node, none', 'bare node, every tick',
                         'same every tick', 'none, 1 kHz input', 'every tick, 1 kHz input'}
    assert runs['bare node, every tick']['modes_received'] > 0
    assert runs['same every tick']['repeated'] > 0 and runs['every tick']['modes_applied'] > 0
    bare = (runs['bare node, every tick']['cpu_s'] - runs['bare node, none']['cpu_s']) / \
        runs['bare node, every tick']['modes_received']
    same = (runs['same every tick']['cpu_s'] - runs['none']['cpu_s']) / \
        runs['same every tick']['modes_received']
    assert math.isclose(node['bare_per_message_ms'], 1e3 * bare)
    assert math.isclose(node['same_per_message_ratio'], same / bare)
    glide = runs['every tick']
    assert node['retunes'] == glide['modes_applied'] and node['inputs'] == glide['inputs'] > 0
    # judged on what the shell adds (a message naming nothing new) and on the policy
    # of one retune per input, not on the retunes' own cost
    assert node['met'] == (node['same_per_message_ratio'] <= node['goal_ratio']
                           and node['retunes'] <= node['most_retunes'])
    assert node['most_retunes'] < 2 * node['inputs']
    assert glide['inputs'] <= 1.2 * glide['input_hz'] * glide['wall_s'] + 10  # not the outputs
    assert node['executor'] == 'single'
    assert {r['spun_by'] for r in node['runs']} == {'SingleThreadedExecutor'}
    assert '(SingleThreadedExecutor, the bare node too)' in stdout
    assert 'nothing to retune' in stdout


def test_retune_node_part_on_the_events_executor(tmp_path):
    """
    ``bench_retune.py --executor events``: the shaper and the bare node spin the EventsExecutor.

    Every run of the node part ran and the shaper node shaped on it.
    """
    out = tmp_path / 'retune.json'
    proc = subprocess.run([sys.executable, os.path.join('benchmarks', 'bench_retune.py'),
                           '--quick', '--executor', 'events', '--json', str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    node = json.loads(out.read_text())['node']
    assert node['executor'] == 'events' and node['met'] is None
    assert {r['spun_by'] for r in node['runs']} == {'EventsExecutor'}
    runs = {r['modes']: r for r in node['runs']}
    assert len(runs) == 7 and runs['bare node, every tick']['modes_received'] > 0
    assert runs['every tick']['outputs'] > 0 and runs['every tick']['modes_applied'] > 0
    assert '(EventsExecutor, the bare node too)' in proc.stdout


def _node_runs(same_s: float, glide_s: float, applied: int, inputs: int = 1000) -> dict:
    """Return the node part's runs by label: 10 s each, 10 000 messages where there are any."""
    def run(cpu_s, received=0, applied=0, inputs=inputs):
        return {'cpu_s': cpu_s, 'wall_s': 10.0, 'modes_received': received,
                'modes_applied': applied, 'inputs': inputs}
    return {'none': run(2.0), 'every tick': run(glide_s, 10000, applied),
            'bare node, none': run(1.0), 'bare node, every tick': run(4.0, 10000),
            'same every tick': run(same_s, 10000), 'none, 1 kHz input': run(5.0),
            'every tick, 1 kHz input': run(9.0, 10000, 5000)}


def test_modes_goal_is_on_what_the_shell_adds():
    """
    Judge the node part on a message naming nothing new and on one retune per input.

    The bare node's message costs 0.3 ms.  The node's, with nothing to retune,
    0.39 ms (1.3x: met) or 0.48 ms (1.6x: missed); the retunes the new modes
    cause, their own cost, are not judged here (their ratio is reported);
    more retunes than inputs (plus the idle ones, plus one a round) miss.
    """
    from benchmarks.bench_retune import node_figures

    f = node_figures(_node_runs(same_s=5.9, glide_s=8.0, applied=1000), rounds=4)
    assert f['bare_per_message_ms'] == pytest.approx(0.3)
    assert f['same_per_message_ratio'] == pytest.approx(1.3)
    assert f['per_message_ratio'] == pytest.approx(2.0)       # reported, not judged
    assert f['cpu_per_retune_ms'] == pytest.approx(2.1)       # (0.6 - 0.39) ms x 10 messages
    assert f['most_retunes'] == pytest.approx(1000 + 4 + 100)
    assert f['met']
    assert not node_figures(_node_runs(same_s=6.8, glide_s=8.0, applied=1000), rounds=4)['met']
    assert node_figures(_node_runs(same_s=5.9, glide_s=8.0, applied=1104), rounds=4)['met']
    assert not node_figures(_node_runs(same_s=5.9, glide_s=8.0, applied=1105), rounds=4)['met']


def _cell(bare_again: float, shaper: float, events_cpu: float) -> dict:
    def role(p99, cpu):
        return {'ratio': {'p99': p99, 'cpu_per_msg': cpu}, 'period_ms': {'p99': p99}}
    return {'roles': {'bare': role(1.0, 1.0), 'bare again': role(bare_again, bare_again),
                      'shaper': role(shaper, 0.6), 'shaper events': role(shaper, events_cpu)}}


def test_node_grid_judges_against_its_own_noise():
    """
    Judge the node grid against the noise of the bare node run twice.

    The bare node against itself sets the noise: with log ratios of
    +-5 % (and one hiccup, which the robust sigma ignores), a shaper 4 %
    above the bare in one cell is within the noise, 30 % above is not; the
    grid's geometric mean and its bound come from the cells' logs.
    """
    from benchmarks.bench_node import NOISE_SIGMAS, noise_sigma, summarize

    again = [math.exp(0.05), math.exp(-0.05)] * 5 + [1.6]
    cells = [_cell(a, 0.95, 0.6) for a in again]
    sigma = noise_sigma(cells, 'p99')
    assert sigma == pytest.approx(1.4826 * 0.05)
    s = summarize(cells)
    assert s['judged']['shaper_p99']['beyond_noise'] == 0
    assert s['judged']['shaper_p99']['met_strictly'] == len(cells)
    assert s['goals']['shaper_p99_le_bare_within_noise']
    cells[0] = _cell(again[0], 1.04, 0.72)
    s = summarize(cells)
    assert s['judged']['shaper_p99']['met_strictly'] == len(cells) - 1
    assert s['judged']['shaper_p99']['beyond_noise'] == 0
    assert s['judged']['events_cpu']['beyond_noise'] == 0
    assert not s['goals']['shaper_p99_le_bare']
    logs = [math.log(1.04)] + [math.log(0.95)] * (len(cells) - 1)
    mean = sum(logs) / len(logs)
    assert s['judged']['shaper_p99']['geomean'] == pytest.approx(math.exp(mean))
    assert s['judged']['shaper_p99']['geomean_upper'] == pytest.approx(
        math.exp(mean + NOISE_SIGMAS * sigma / math.sqrt(len(cells))))
    cells[1] = _cell(again[1], 1.3, 0.6)
    s = summarize(cells)
    assert s['judged']['shaper_p99']['beyond_noise'] == 1
    assert not s['goals']['shaper_p99_le_bare_within_noise']


def test_shaper_executable_on_the_events_executor():
    """
    Run the shaper executable on rclpy's EventsExecutor.

    ``executor: events``: the executable spins on rclpy's EventsExecutor,
    shapes (a held input comes out unchanged once the shaper has settled)
    and stops cleanly on SIGINT.
    """
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from std_msgs.msg import Float64MultiArray
    from rostest_util import Collector, RosHarness, reliable_qos, start_executable, stop_process

    ros = RosHarness('events_executor_test')
    ns = '/events_exec'
    proc = start_executable('shaper_node', ros_args=[
        '-p', 'executor:=events', '-p', 'rate_hz:=200.0', '-r', f'__ns:={ns}'])
    try:
        pub = ros.node.create_publisher(Float64MultiArray, f'{ns}/input', reliable_qos())
        out = Collector(ros, Float64MultiArray, f'{ns}/output')
        ros.wait_for_subscribers(pub, timeout=30)
        ros.wait_for_publishers(f'{ns}/output', timeout=30)

        def settled():
            pub.publish(Float64MultiArray(data=[2.5, -1.0]))
            return len(out) > 100 and list(out.messages[-1].data) == [2.5, -1.0]
        ros.spin_until(settled, timeout=30)
    finally:
        code, _, err = stop_process(proc)
        ros.shutdown()
    assert code == 0, err[-2000:]


def test_tick_cost_quick(tmp_path):
    """
    Run the tick benchmark quickly and check its JSON.

    The tick benchmark times the node's tick back to back and after each
    sleep, and plain Python the same ways (values not asserted: timing is
    the benchmark's).
    """
    data, stdout = run_benchmarks(tmp_path, 'tick', timeout=120)
    assert [r['gap_ms'] for r in data['rows']] == [0.0, 1.0, 2.0, 4.0]
    for r in data['rows']:
        assert r['tick_us'] > 0.0 and r['plain_us'] > 0.0
    assert data['rows'][0]['tick_ratio'] == 1.0
    assert 'node tick us' in stdout
