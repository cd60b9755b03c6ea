# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper identify`` through the real nodes.

A plant node (simulation mode, two modes at seeded random frequencies and
dampings, measurement noise) and a shaper node run in this process; the
command line runs as its own process, as a user starts it.  Identification
must find the plant's modes; its recommendation, applied with ``--apply``,
must leave at most the target residual at every mode for a step through the
shaper, against the step without it.  Then the failures: a response that
never comes, a response that has nothing to do with the excitation, and NaN
samples.  Last, seeded random plants through the installed executables as
``ros2 run`` starts them: in lockstep with the unstamped default type, and on
the wall clock, directly and through a relay that delays the commands 0-2 ms,
stalls now and then for 20-50 ms and adds noise to the answers.
"""
import json
import math
import os
import signal
import subprocess

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rostest_util import (Collector, executable_path, ParamClient, reliable_qos,
                          start_executable, stop_process)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from zshaper_ros.core.plant import extra_modes, SpringParams, TwoMassPlant
from zshaper_ros.ros.plant_node import PlantNode
from zshaper_ros.ros.shaper_node import ShaperNode

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

RATE = 500.0
JS = 'sensor_msgs/msg/JointState'


def zshaper(*args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen([executable_path('zshaper'), 'identify', *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(ros, proc, timeout=120.0):
    """
    Spin the in-process nodes until the command line exits.

    Spin the in-process nodes until the command line exits; its
    (returncode, stdout, stderr).
    """
    ros.spin_until(lambda: proc.poll() is not None, timeout, 'zshaper identify to finish')
    out, err = proc.communicate()
    return proc.returncode, out, err


def mode_amplitudes(x, dt, modes):
    """
    Fit the free-oscillation amplitudes of ``modes`` in ``x``.

    Amplitudes at the first sample of the free oscillations of ``modes``
    ((omega, zeta) pairs) in ``x``, fitted together (with an offset).
    """
    t = dt * np.arange(len(x))
    cols = [np.ones_like(t)]
    for w, z in modes:
        wd, decay = w * math.sqrt(1 - z * z), np.exp(-z * w * t)
        cols += [decay * np.cos(wd * t), decay * np.sin(wd * t)]
    c, *_ = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)
    return [math.hypot(c[1 + 2 * i], c[2 + 2 * i]) for i in range(len(modes))]


def test_identify_apply_then_a_step_leaves_at_most_the_target(ros, tmp_path):
    rng = np.random.default_rng(2024)
    f = np.sort(rng.uniform(2.0, 20.0, 2))
    while f[1] / f[0] < 1.3:
        f = np.sort(rng.uniform(2.0, 20.0, 2))
    z = rng.uniform(0.0, 0.2, 2)
    gain = 0.4
    w0 = 2 * math.pi * f[0]
    spring = {'mass': 1.0, 'stiffness': w0 * w0, 'damping': 2 * z[0] * w0}
    ns = '/idt'
    plant = ros.add(PlantNode(namespace=ns, context=ros.context, parameter_overrides=[
        Parameter('simulate_clock', value=True), Parameter('rate_hz', value=RATE),
        Parameter('message_type', value=JS),
        *(Parameter(k, value=v) for k, v in spring.items()),
        Parameter('extra_frequency_hz', value=[float(f[1])]),
        Parameter('extra_zeta', value=[float(z[1])]), Parameter('extra_gain', value=[gain]),
        Parameter('noise_std', value=1e-3), Parameter('noise_seed', value=5)]))
    shaper = ros.add(ShaperNode(namespace=ns, context=ros.context,
                                cli_args=['--ros-args', '-r', 'output:=command'],
                                parameter_overrides=[Parameter('use_sim_time', value=True),
                                                     Parameter('message_type', value=JS),
                                                     Parameter('shaper', value='none')]))
    samples = tmp_path / 'samples.csv'
    try:
        proc = zshaper('--command-topic', f'{ns}/command', '--response-topic', f'{ns}/payload',
                       '--command-type', JS, '--joint', 'j', '--hold', '0',
                       '--use-sim-time', '--duration', '8', '--json',
                       '--quiet', '--save', str(samples), '--apply', f'{ns}/zshaper')
        code, out, err = finish(ros, proc)
        assert code == 0, err
        result = json.loads(out)
        found = result['modes']
        assert len(found) == 2, result
        for m, fi, zi in zip(found, f, z):
            assert abs(m['frequency_hz'] / fi - 1) <= 0.005, (m, fi)
            assert abs(m['zeta'] - zi) <= 0.005 + 0.1 * zi, (m, zi)
            assert m['frequency_std_hz'] > 0
        rec = result['recommended']
        assert result['applied'] == {'node': f'{ns}/zshaper', 'successful': True, 'reason': ''}
        params = ParamClient(ros, f'{ns}/zshaper').get(list(rec))
        assert params == rec

        # a step through the shaper, from rest, measured without the noise
        assert ParamClient(ros, f'{ns}/plant').set_parameters({'noise_std': 0.0})[0].successful
        ros.call(ros.node.create_client(Trigger, f'{ns}/plant/reset'), Trigger.Request())
        cmd = Collector(ros, JointState, f'{ns}/command', depth=10000)
        pay = Collector(ros, JointState, f'{ns}/payload', depth=10000)
        pub = ros.node.create_publisher(JointState, f'{ns}/input', reliable_qos())
        ros.wait_for_subscribers(pub)
        pub.publish(JointState(name=['j'], position=[0.0]))
        ros.spin_until(lambda: len(pay) >= 50, 30, 'the plant at rest under the shaper')
        start = len(pay)
        pub.publish(JointState(name=['j'], position=[0.05]))
        ros.spin_until(lambda: len(pay) >= start + 3 * RATE, 60, '3 s of the shaped step')
    finally:
        ros.remove(shaper)
        ros.remove(plant)
    u = np.array([m.position[0] for m in cmd.messages])
    y = np.array([m.position[0] for m in pay.messages])
    n = min(len(u), len(y))
    u, y = u[:n], y[:n]
    done = int(np.flatnonzero(np.abs(u - 0.05) > 1e-12)[-1]) + 1   # shaped command complete
    assert done < n - RATE
    true_modes = [(w0, z[0]), (2 * math.pi * f[1], z[1])]
    window = int(RATE)
    shaped = mode_amplitudes(y[done:done + window] - 0.05, 1 / RATE, true_modes)
    # the unshaped step on the same plant (the pure model), its window starting
    # when its command arrives, as the shaped one's does (eq. 1, and the demo)
    model = TwoMassPlant(SpringParams(**spring), extra_modes([f[1]], [z[1]], [gain]))
    model.reset([0.0])
    raw, _ = model.simulate(np.full(window, 0.05), 1 / RATE)
    unshaped = mode_amplitudes(raw - 0.05, 1 / RATE, true_modes)
    for i in range(2):
        assert shaped[i] <= rec['vtol'] * unshaped[i], (i, shaped, unshaped)

    # offline, from the saved samples: the same modes
    proc = zshaper('--from', str(samples), '--json')
    code, out, err = finish(ros, proc)
    assert code == 0, err
    again = json.loads(out)['modes']
    for a, b in zip(again, found):
        assert a['frequency_hz'] == pytest.approx(b['frequency_hz'], rel=1e-9)


def test_response_that_never_comes_is_one_line_and_the_command_returns(ros):
    cmd = Collector(ros, Float64MultiArray, '/silent/command')
    proc = zshaper('--command-topic', '/silent/command', '--response-topic', '/silent/none',
                   '--hold', '0.3', '--timeout', '3', '--quiet')   # discovery has time
    code, out, err = finish(ros, proc, 60)
    ros.spin_for(0.2)
    ros.node.destroy_subscription(cmd.sub)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'no message on /silent/none' in lines[0], err
    assert 'Traceback' not in err
    assert cmd.messages and cmd.messages[-1].data[0] == 0.3
    assert max(abs(m.data[0] - 0.3) for m in cmd.messages) > 0   # it did excite


def test_no_hold_and_no_response_fails_before_commanding(ros):
    cmd = Collector(ros, Float64MultiArray, '/silent2/command')
    proc = zshaper('--command-topic', '/silent2/command', '--response-topic', '/silent2/none',
                   '--timeout', '1')
    code, _, err = finish(ros, proc, 60)
    ros.node.destroy_subscription(cmd.sub)
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert 'no message on /silent2/none within 1 s' in err
    assert cmd.messages == []


def test_uncorrelated_response_recommends_nothing(ros):
    rng = np.random.default_rng(9)
    pub = ros.node.create_publisher(Float64MultiArray, '/unc/payload', reliable_qos())
    timer = ros.node.create_timer(1 / 200.0, lambda: pub.publish(
        Float64MultiArray(data=[float(0.01 * rng.standard_normal())])))
    try:
        proc = zshaper('--command-topic', '/unc/command', '--response-topic', '/unc/payload',
                       '--hold', '0', '--rate-hz', '200', '--duration', '4', '--f-min', '2',
                       '--f-max', '20', '--tail', '0.5', '--json', '--quiet')
        code, out, err = finish(ros, proc, 90)
    finally:
        ros.node.destroy_timer(timer)
        ros.node.destroy_publisher(pub)
    # noise may leave a mode or two, but never one evidenced enough to shape
    assert code == 1, err
    assert 'no mode identified' in err or 'every mode found is weakly evidenced' in err, err
    assert len(err.strip().splitlines()) == 1
    result = json.loads(out)
    assert result['recommended'] is None and all(m['weak'] for m in result['modes'])


def test_nan_samples_are_dropped_and_counted_offline(tmp_path):
    from zshaper_ros.core import identify as ident
    from zshaper_ros.cli.identify import write_samples
    u = np.concatenate((np.zeros(250), ident.chirp(12.0, RATE, 1.0, 30.0, 0.01), np.zeros(500)))
    model = TwoMassPlant(SpringParams(1.0, (2 * math.pi * 7.0) ** 2, 2 * 0.04 * 2 * math.pi * 7))
    model.reset([0.0])
    y, _ = model.simulate(u, 1 / RATE)
    y = y + 1e-3 * np.random.default_rng(1).standard_normal(len(y))
    y[::50] = np.nan
    t = np.arange(len(u)) / RATE
    path = tmp_path / 'nan.csv'
    write_samples(str(path), {'command': (t, u), 'response': (t + 1 / RATE, y)},
                  {'method': 'chirp', 'f_min': 1.0, 'f_max': 30.0, 'rate_hz': RATE})
    out = subprocess.run([executable_path('zshaper'), 'identify', '--from', str(path),
                          '--json'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result['dropped'] == {'command': 0, 'response': len(y[::50])}
    assert result['modes'][0]['frequency_hz'] == pytest.approx(7.0, rel=0.005)
    assert 'nan' in path.read_text()


def test_bad_options_are_one_line(capsys):
    from zshaper_ros.cli.main import main
    for args, text in ((['--from', '/nonexistent.csv'], 'cannot read'),
                       (['--command-topic', '/a'], '--response-topic'),
                       (['--from', 'x.csv', '--vtol', '2'], '--vtol')):
        assert main(['identify', *args]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and text in err, err


def test_ctrl_c_returns_the_command_to_its_start(ros):
    cmd = Collector(ros, Float64MultiArray, '/intr/command')
    # a response that keeps coming (so no timeout), unrelated to the command
    pub = ros.node.create_publisher(Float64MultiArray, '/intr/payload', reliable_qos())
    timer = ros.node.create_timer(0.01, lambda: pub.publish(Float64MultiArray(data=[0.0])))
    try:
        proc = zshaper('--command-topic', '/intr/command', '--response-topic', '/intr/payload',
                       '--hold', '-0.2', '--duration', '30', '--amplitude', '0.05', '--quiet')
        ros.spin_until(lambda: len(cmd) > 300, 60, 'the excitation under way')
        proc.send_signal(signal.SIGINT)
        code, _, err = finish(ros, proc, 30)
        ros.spin_for(0.3)
    finally:
        ros.node.destroy_timer(timer)
        ros.node.destroy_publisher(pub)
        ros.node.destroy_subscription(cmd.sub)
    assert code == 130 and 'returned to its start' in err and 'Traceback' not in err, err
    values = np.array([m.data[0] for m in cmd.messages])
    assert values[-1] == -0.2
    assert np.max(np.abs(np.diff(values))) < 0.05 * 2 * math.pi * 30 / RATE * 1.5  # no jump


# --------------------------------------------------------------------------
# seeded random plants through the installed executables

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def two_mode_plant(seed):
    """Return the plant node's parameters and the true modes (f Hz, zeta) of a 2-mode plant."""
    rng = np.random.default_rng(seed)
    f1, z1 = rng.uniform(2.5, 6.0), rng.uniform(0.01, 0.08)
    f2, z2, g2 = rng.uniform(8.0, 16.0), rng.uniform(0.02, 0.12), rng.uniform(0.3, 0.7)
    w = 2 * math.pi * f1
    params = [f'stiffness:={w * w!r}', f'damping:={2 * z1 * w!r}',
              f'extra_frequency_hz:=[{f2!r}]', f'extra_zeta:=[{z2!r}]',
              f'extra_gain:=[{g2!r}]', 'noise_std:=0.0001', f'noise_seed:={seed}']
    return [a for p in params for a in ('-p', p)], [(f1, z1), (f2, z2)]


def assert_found(result, truth):
    strong = [m for m in result['modes'] if not m['weak']]
    assert len(strong) == len(truth), result['modes']
    for m, (f, z) in zip(strong, truth):
        assert abs(m['frequency_hz'] / f - 1) <= 0.005, (m, f)
        assert abs(m['zeta'] - z) <= 0.005 + 0.1 * z, (m, z)
    assert result['recommended'] is not None


def identify_against(plant_args, identify_args, relay_seed=None, timeout=240.0):
    """Run plant_node (and the relay), then ``zshaper identify --json``; return its result."""
    procs = [start_executable('plant_node', plant_args)]
    if relay_seed is not None:
        procs.append(subprocess.Popen([executable_path('python3'),
                                       os.path.join(ROOT, 'benchmarks', 'bench_identify.py'),
                                       'relay', str(relay_seed), JS],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    try:
        r = subprocess.run([executable_path('zshaper'), 'identify', '--json', '--quiet',
                            *identify_args], capture_output=True, text=True, timeout=timeout)
    finally:
        for p in procs:
            stop_process(p)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.slow
@pytest.mark.ros
def test_lockstep_unstamped_answers_are_timed_by_the_plant_period():
    """
    Check that unstamped answers go on the plant's period.

    The default type has no stamp: the answers go on the plant's period,
    not on their racing arrival, and the modes come out exact.
    """
    args, truth = two_mode_plant(31)
    result = identify_against(args + ['-p', 'simulate_clock:=true'],
                              ['--command-topic', 'command', '--response-topic', 'payload',
                               '--use-sim-time', '--hold', '0', '--duration', '15'])
    assert_found(result, truth)
    assert result['timing']['response_time_base'] == 'the plant period (lockstep)'
    assert result['timing']['lost_ticks'] == 0
    # one period of hold, plus the few ticks the anchor of the answers' grid may be off
    assert 1 / RATE - 1e-4 <= result['delay_s'] <= 4 / RATE + 1e-4


@pytest.mark.slow
@pytest.mark.ros
def test_real_time_plant_answers_from_the_start_no_hold_needed():
    """
    Check that a real-time plant answers from the start, no hold needed.

    On the wall clock the plant publishes from the start, so identify
    reads the hold itself; the default run reports its time base and jitter.
    """
    args, truth = two_mode_plant(32)
    result = identify_against(args, ['--command-topic', 'command', '--response-topic',
                                     'payload', '--duration', '15'])
    assert result['timing']['response_time_base'] == 'arrival'
    assert result['timing']['arrival_jitter_s'] >= 0.0
    assert result['identified'] and result['modes']


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize('seed', [33, 34])
def test_real_time_through_a_delaying_relay_on_the_applied_stamps(seed):
    """
    Check that the modes hold on the applied stamps through a delaying relay.

    Commands 0-2 ms late with stalls, noisy answers: on what the plant
    says it applied, stamped, the modes hold and the loop delay is measured.
    """
    args, truth = two_mode_plant(seed)
    result = identify_against(args + ['-r', '__ns:=/plant', '-p', f'message_type:={JS}'],
                              ['--command-topic', 'command', '--response-topic', 'payload',
                               '--command-type', JS, '--joint', 'j', '--hold', '0',
                               '--applied-topic', 'applied', '--duration', '20'],
                              relay_seed=seed)
    assert_found(result, truth)
    timing = result['timing']
    assert timing['command_time_base'] == 'stamps of applied'
    assert timing['response_time_base'] == 'header stamps'
    assert timing['loop_delay_s'] > 0.0 and timing['loop_matched'] > 1000
