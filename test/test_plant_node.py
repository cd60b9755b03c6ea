# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
plant_node through real topics and parameter services.

Expectations come from the pure model (zshaper_ros.core.plant, itself tested
against the analytic solution): the node must publish exactly what
TwoMassPlant computes for the commands it received.  Time is always
simulated - either the test publishes /clock (real-time mode with
use_sim_time) or the plant is the clock (simulation mode) and the test
answers every new time with one command, as a shaper with use_sim_time does.
"""
import math
import os

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from plant_rig import (DT_NS, Encoder, expected, make_plant, move, RATE, Responder,  # noqa: F401
                       run_lockstep, values_of)
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rostest_util import (ClockPublisher, Collector, ParamClient, start_executable, stop_process,
                          TEST_DEPTH)
from std_srvs.srv import Trigger

from zshaper_ros.core.plant import SpringParams, TwoMassPlant
from zshaper_ros.ros.messages import MESSAGE_TYPES, MessageEncoder
from zshaper_ros.ros.ros_common import reliable_qos

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# -- tests --------------------------------------------------------------------

def test_lockstep_payload_is_the_model(ros):
    ns = '/lock'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE)
    enc = Encoder('std_msgs/msg/Float64MultiArray')
    cmd = move(2, 300)
    try:
        got = run_lockstep(ros, plant, ns, [enc(u) for u in cmd])
    finally:
        ros.remove(plant)
    pos, _ = expected(cmd)
    np.testing.assert_array_equal(values_of('std_msgs/msg/Float64MultiArray', got), pos)


def test_live_stiffness_change_through_set_parameters(ros):
    ns = '/live'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE, lockstep_timeout=600.0)
    params = ParamClient(ros, f'{ns}/plant')
    enc = Encoder('std_msgs/msg/Float64MultiArray')
    cmd = move(2, 200)

    def change():
        res = params.set_parameters({'stiffness': 1068.0, 'damping': 1.5})
        assert all(r.successful for r in res), [r.reason for r in res]

    try:
        got = run_lockstep(ros, plant, ns, [enc(u) for u in cmd], pause=(80, change))
        assert params.get(['stiffness', 'damping']) == {'stiffness': 1068.0, 'damping': 1.5}
    finally:
        ros.remove(plant)
    model = TwoMassPlant()
    first, _ = model.simulate(cmd[:80], 1 / RATE)
    model.set_params(stiffness=1068.0, damping=1.5)
    rest, _ = model.simulate(cmd[80:], 1 / RATE)
    np.testing.assert_array_equal(values_of('std_msgs/msg/Float64MultiArray', got),
                                  np.vstack((first, rest)))


def test_nan_command_is_rejected_counted_and_the_loop_goes_on(ros):
    ns = '/nan'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE)
    diags = Collector(ros, DiagnosticArray, '/diagnostics')
    enc = Encoder('std_msgs/msg/Float64MultiArray')
    cmd = move(2, 120)
    msgs = [enc(u) for u in cmd]
    msgs[40].data[1] = math.nan
    msgs[41].data[0] = math.inf
    try:
        got = run_lockstep(ros, plant, ns, msgs)
        assert plant.rejected == 2 and plant.accepted == len(msgs) - 2

        def warned():
            return any(s.level == DiagnosticStatus.WARN and
                       {kv.key: kv.value for kv in s.values}.get('rejected') == '2'
                       for a in diags.messages for s in a.status if s.name.startswith(ns))
        ros.spin_until(warned, 10, 'a WARN diagnostics status counting 2 rejections')
    finally:
        ros.node.destroy_subscription(diags.sub)
        ros.remove(plant)
    held = cmd.copy()
    held[40:42] = cmd[39]                 # the rejected ticks keep the held command
    pos, _ = expected(held)
    np.testing.assert_array_equal(values_of('std_msgs/msg/Float64MultiArray', got), pos)


def test_stale_stamped_command_does_not_advance(ros):
    ns = '/stale'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE,
                       message_type='sensor_msgs/msg/JointState', lockstep_timeout=600.0)
    enc = Encoder('sensor_msgs/msg/JointState')
    cmd = move(2, 30)
    try:
        got = run_lockstep(ros, plant, ns, [enc(u) for u in cmd], stamped=True)
        steps, now = plant.steps, plant.sim.now_ns
        late = enc(cmd[-1], now - DT_NS)       # answers the previous tick
        pub = ros.node.create_publisher(type(late), f'{ns}/command', reliable_qos(TEST_DEPTH))
        ros.wait_for_subscribers(pub)
        accepted = plant.accepted
        pub.publish(late)
        ros.spin_until(lambda: plant.accepted == accepted + 1, 10, 'the late command')
        assert plant.steps == steps and plant.sim.now_ns == now
        ros.node.destroy_publisher(pub)
    finally:
        ros.remove(plant)
    pos, vel = expected(cmd)
    assert [list(m.name) for m in got] == [['a', 'b']] * len(cmd)
    np.testing.assert_array_equal([m.position for m in got], pos)
    np.testing.assert_array_equal([m.velocity for m in got], vel)
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in got]
    assert np.all(np.diff(stamps) == DT_NS)


@pytest.mark.parametrize('type_name', MESSAGE_TYPES)
def test_every_message_type_passes_through(ros, type_name):
    """Real-time mode on a simulated clock the test publishes."""
    ns = '/t_' + type_name.split('/')[-1].lower()
    plant = make_plant(ros, ns, message_type=type_name, use_sim_time=True, rate_hz=RATE)
    enc = Encoder(type_name)
    cmd = move(enc.n_channels, 40, type_name)
    clock = ClockPublisher(ros)
    payload = Collector(ros, plant.adapter.msg_class, f'{ns}/payload')
    pub = ros.node.create_publisher(plant.adapter.msg_class, f'{ns}/command',
                                    reliable_qos(TEST_DEPTH))
    try:
        ros.wait_for_subscribers(pub)
        clock.publish()
        ros.spin_until(lambda: plant.last_tick_ns == clock.now_ns, 10, 'the first tick')
        for i, u in enumerate(cmd):
            pub.publish(enc(u, clock.now_ns))
            ros.spin_until(lambda: plant.accepted == i + 1, 10, f'command {i}')
            clock.advance(DT_NS)
            ros.spin_until(lambda: len(payload) == i + 1, 10, f'payload {i}')
    finally:
        ros.node.destroy_publisher(clock.pub)
        ros.node.destroy_publisher(pub)
        ros.node.destroy_subscription(payload.sub)
        ros.remove(plant)
    pos, vel = expected(cmd)
    msgs = payload.messages
    assert all(type(m) is plant.adapter.msg_class for m in msgs)
    if type_name == 'sensor_msgs/msg/JointState':
        np.testing.assert_array_equal([m.position for m in msgs], pos)
        np.testing.assert_array_equal([m.velocity for m in msgs], vel)
    else:
        np.testing.assert_array_equal(values_of(type_name, msgs), pos)
    if enc.adapter.stamped:
        t = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs]
        assert t == [clock.now_ns - DT_NS * (len(msgs) - 1 - i) for i in range(len(msgs))]


def test_parameters_descriptors_ranges_and_reset(ros):
    ns = '/params'
    plant = make_plant(ros, ns, use_sim_time=True)
    params = ParamClient(ros, f'{ns}/plant')
    try:
        d = params.describe(['mass', 'stiffness', 'damping', 'message_type', 'simulate_clock'])
        assert d['stiffness'].floating_point_range[0].from_value > 0
        assert d['damping'].floating_point_range[0].from_value == 0.0
        assert d['message_type'].read_only and d['simulate_clock'].read_only
        assert 'N/m' in d['stiffness'].description
        assert params.get(['mass', 'stiffness', 'damping', 'message_type']) == {
            'mass': 1.0, 'stiffness': 632.0, 'damping': 0.0,
            'message_type': 'std_msgs/msg/Float64MultiArray'}
        for bad in ({'stiffness': -1.0}, {'mass': 0.0}, {'damping': -0.1},
                    {'message_type': 'sensor_msgs/msg/JointState'}):
            res = params.set_parameters(bad)
            assert not res[0].successful and res[0].reason, bad
        assert plant.plant.params == SpringParams()
        # ~/reset: payload at rest at the base
        plant.plant.reset([1.0])
        plant.plant.position = np.array([1.2])
        plant.plant.velocity = np.array([3.0])
        cli = ros.node.create_client(Trigger, f'{ns}/plant/reset')
        res = ros.call(cli, Trigger.Request())
        assert res.success
        assert plant.plant.position.tolist() == [1.0] and plant.plant.velocity.tolist() == [0.0]
        ros.node.destroy_client(cli)
    finally:
        ros.remove(plant)


@pytest.mark.slow
def test_plant_node_as_ros2_run_starts_it(ros):
    """The installed entry point with a params file and remapped topics."""
    ns = '/proc'
    proc = start_executable('plant_node', ros_args=[
        '--params-file', os.path.join(ROOT, 'config', 'plant.yaml'),
        '-p', 'simulate_clock:=true', '-p', 'stiffness:=1068.0',
        '-r', f'command:={ns}/cmd', '-r', f'payload:={ns}/out'])
    enc = Encoder('std_msgs/msg/Float64MultiArray')
    cmd = move(2, 100)
    try:
        params = ParamClient(ros, '/plant')
        got_params = params.get(['stiffness', 'mass', 'rate_hz', 'simulate_clock'])
        payload = Collector(ros, enc.adapter.msg_class, f'{ns}/out', depth=5000)
        resp = Responder(ros, f'{ns}/cmd', [enc(u) for u in cmd])
        ros.wait_for_subscribers(resp.pub, timeout=30)
        ros.spin_until(lambda: payload.sub.get_publisher_count() >= 1, 30, 'payload publisher')
        resp.active = True
        ros.spin_until(lambda: len(payload) >= len(cmd), 60, 'all payloads')
        resp.close(ros)
        ros.node.destroy_subscription(payload.sub)
    finally:
        code, out, err = stop_process(proc)
    assert got_params == {'stiffness': 1068.0, 'mass': 1.0, 'rate_hz': 500.0,
                          'simulate_clock': True}
    assert code == 0, err
    pos, _ = expected(cmd, SpringParams(stiffness=1068.0))
    np.testing.assert_array_equal(values_of(enc.adapter.type_name, payload.messages[:len(cmd)]),
                                  pos)


def _clock_ns(msg):
    return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


def test_simulated_clock_runs_idle_then_waits_then_times_out(ros):
    """
    Check that the simulated clock runs idle, then waits, then times out.

    Before any command the clock advances by whole periods (nothing is
    published on payload); once commands flow it waits for them, repeating
    the current time (a lost /clock cannot stall the loop); without commands
    for lockstep_timeout (set live here) it advances with the held command.
    """
    ns = '/idle'
    clocks = Collector(ros, Clock, '/clock')
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE, idle_period=0.005,
                       lockstep_timeout=600.0)
    params = ParamClient(ros, f'{ns}/plant')
    payload = Collector(ros, plant.adapter.msg_class, f'{ns}/payload')
    enc = Encoder('std_msgs/msg/Float64MultiArray')
    try:
        ros.spin_until(lambda: len(clocks) >= 5, 10, 'idle clock advances')
        t = [_clock_ns(m) for m in clocks.messages]
        assert np.all(np.diff(t) == DT_NS) and len(payload) == 0
        resp = Responder(ros, f'{ns}/command', [enc([0.0, 0.0]), enc([0.05, -0.02])])
        ros.wait_for_subscribers(resp.pub)
        resp.active = True
        ros.spin_until(lambda: resp.i == 2 and plant.steps == 2, 10, 'two commands')
        now = plant.sim.now_ns

        def repeats():
            return [_clock_ns(m) for m in clocks.messages].count(now)
        ros.spin_until(lambda: repeats() >= 3, 10, 'the time repeated while waiting')
        assert max(_clock_ns(m) for m in clocks.messages) == now and plant.steps == 2
        assert all(r.successful for r in params.set_parameters({'lockstep_timeout': 0.05}))
        ros.spin_until(lambda: len(payload) >= 4, 10, 'payloads with the held command')
        assert plant.sim.now_ns > now
        resp.close(ros)
    finally:
        ros.node.destroy_subscription(clocks.sub)
        ros.node.destroy_subscription(payload.sub)
        ros.remove(plant)
    cmd = np.array([[0.0, 0.0]] + [[0.05, -0.02]] * 3)
    pos, _ = expected(cmd)
    np.testing.assert_array_equal(values_of('std_msgs/msg/Float64MultiArray',
                                            payload.messages[:4]), pos)


def test_real_time_mode_on_the_wall_clock(ros):
    """
    Check the real-time mode on the wall clock.

    Default mode, no sim time: integrates on its own timer, publishes
    nothing before the first command, then one payload per tick.
    """
    ns = '/wall'
    plant = make_plant(ros, ns, rate_hz=200.0)
    payload = Collector(ros, plant.adapter.msg_class, f'{ns}/payload')
    pub = ros.node.create_publisher(plant.adapter.msg_class, f'{ns}/command',
                                    reliable_qos(TEST_DEPTH))
    enc = Encoder('std_msgs/msg/Float64MultiArray')
    try:
        ros.wait_for_subscribers(pub)
        ros.spin_until(lambda: plant.last_tick_ns is not None, 10, 'the timer')
        assert len(payload) == 0
        pub.publish(enc([0.0, 1.0]))
        ros.spin_until(lambda: plant.accepted == 1, 10, 'the first command')
        pub.publish(enc([0.1, 1.0]))
        ros.spin_until(lambda: len(payload) >= 20, 20, 'payloads')
    finally:
        ros.node.destroy_publisher(pub)
        ros.node.destroy_subscription(payload.sub)
        ros.remove(plant)
    x = values_of('std_msgs/msg/Float64MultiArray', payload.messages)
    assert np.all(np.isfinite(x))
    assert np.all(x[:, 1] == 1.0)                       # at rest where it started
    assert np.all((x[:, 0] >= -1e-12) & (x[:, 0] <= 0.2 + 1e-12))   # within the step's swing


def test_joint_appearing_later_joins_at_rest(ros):
    ns = '/joints'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE,
                       message_type='sensor_msgs/msg/JointState')
    one = MessageEncoder('sensor_msgs/msg/JointState', joints=('a',))
    two = MessageEncoder('sensor_msgs/msg/JointState', joints=('b', 'a'))   # any order
    a = 0.1 * np.clip(np.arange(60) / 20.0, 0.0, 1.0)
    msgs = [one([x]) for x in a[:25]] + [two([-0.3, x]) for x in a[25:]]
    try:
        got = run_lockstep(ros, plant, ns, msgs, stamped=True)
    finally:
        ros.remove(plant)
    pos_a, vel_a = expected(a)
    assert [list(m.name) for m in got] == [['a']] * 25 + [['a', 'b']] * 35
    np.testing.assert_array_equal([m.position[0] for m in got], pos_a)
    np.testing.assert_array_equal([m.velocity[0] for m in got], vel_a)
    assert all(m.position[1] == -0.3 and m.velocity[1] == 0.0 for m in got[25:])


def test_a_change_refused_after_validation_changes_nothing(ros):
    """
    Check that a change refused after validation changes nothing.

    The plant validates in its on-set callback and applies only after the
    set: when a later on-set callback refuses the change, nothing moved.
    """
    from rcl_interfaces.msg import SetParametersResult
    plant = make_plant(ros, '/veto', simulate_clock=True, rate_hz=RATE)
    try:
        plant.add_on_set_parameters_callback(
            lambda ps: SetParametersResult(successful=False, reason='vetoed'))
        timer, rate = plant.timer, plant.rate_hz
        r = plant.set_parameters_atomically([Parameter('stiffness', value=700.0),
                                             Parameter('rate_hz', value=250.0),
                                             Parameter('idle_period', value=0.2)])
        assert not r.successful and r.reason == 'vetoed'
        assert plant.plant.params.stiffness == 632.0 and plant.rate_hz == rate
        assert plant.sim.rate_hz == rate and plant.watchdog.idle_period == 0.05
        assert plant.timer is timer
    finally:
        ros.remove(plant)


def test_changes_apply_after_the_set_with_one_timer_restart(ros):
    for simulate in (False, True):
        plant = make_plant(ros, f'/apply{int(simulate)}', simulate_clock=simulate,
                           rate_hz=RATE)
        try:
            timer = plant.timer
            r = plant.set_parameters_atomically([Parameter('stiffness', value=700.0),
                                                 Parameter('rate_hz', value=250.0),
                                                 Parameter('lockstep_timeout', value=2)])
            assert r.successful, r.reason
            assert plant.plant.params.stiffness == 700.0 and plant.rate_hz == 250.0
            assert plant.sim.rate_hz == 250.0 and plant.watchdog.lockstep_timeout == 2.0
            assert plant.get_parameter('lockstep_timeout').value == 2.0   # an int taken as
            assert plant.timer is not timer                               # the double
            period = plant.timer.timer_period_ns
            assert period == (plant.watchdog.check_period() * 1e9 if simulate else 4_000_000)
        finally:
            ros.remove(plant)
