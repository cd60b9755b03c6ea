# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node in-process, over real topics, ticked by a test-published /clock.

The shaper node in-process, over real topics (DDS on loopback), ticked by
a test-published /clock so every tick is exact.

Expectations are computed independently of stream.py: plain numpy
convolution of the recorded input with the taps the node reports on
``~/describe``, superposed at retunes as doc/design.md says ("Streaming and
bumpless retuning").
"""
import json
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped, Twist, TwistStamped
import numpy as np
from plant_rig import make_plant
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
from reference import fir, superposed
from rostest_util import Collector, ParamClient, publisher_event_handlers, TEST_DEPTH
from sensor_msgs.msg import JointState
from shaper_rig import arr, data, drive, PERIOD_NS, RATE, Rig, step_ramp, system_time_node
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger
from zshaper_ros.ros.ros_common import reliable_qos
from zshaper_ros.ros.shaper_node import ShaperNode

#: the harness publishes a test-driven /clock (``ros.clock``)
TEST_CLOCK = True

#: both tick sources: a timer on the test's /clock, and the node's tick thread
SOURCES = pytest.mark.parametrize('thread', [False, True], ids=['timer', 'thread'])


def test_step_and_ramp_sample_for_sample(ros):
    with Rig(ros, '/t_step') as rig:
        assert len(rig.outs['default']) == 0  # nothing before the first input
        d = rig.describe()
        for key in ('amplitudes', 'times', 'duration', 'zero_frequencies_hz', 'taps'):
            assert key in d
        assert d['rate_hz'] == RATE and d['enabled'] is True
        h = np.array(d['taps'])
        assert h.sum() == pytest.approx(1.0) and len(h) > 20
        u = step_ramp(len(h) + 60)
        y, _ = drive(rig, u)
        np.testing.assert_allclose(y, fir(h, u, u[0]), atol=1e-12)
        np.testing.assert_allclose(y[-1], u[-1], atol=1e-12)


def test_describe_is_the_cli_json_of_the_same_design(ros):
    import subprocess
    from rostest_util import executable_path
    with Rig(ros, '/t_cli', params={'omega_n': 30.0, 'zeta': 0.02, 'humps': 3}) as rig:
        d = rig.describe()
        cli = subprocess.run([executable_path('zshaper'), 'design', '--shaper', 'ei',
                              '--omega-n', '30.0', '--zeta', '0.02', '--humps', '3',
                              '--rate-hz', str(RATE), '--json'],
                             check=True, capture_output=True, text=True).stdout
        assert d.pop('enabled') is True
        assert d.pop('design_source') == 'parameters'
        assert d.pop('modes_in_force') == [{'omega_n': 30.0, 'frequency_hz': 30.0 / (2 * math.pi),
                                            'zeta': 0.02}]
        assert d.pop('modes_topic')['received'] == 0
        assert d == json.loads(cli)


def test_retune_and_enable_mid_motion_is_the_superposition(ros):
    with Rig(ros, '/t_retune') as rig:
        h0 = rig.taps()
        u = step_ramp(len(h0) + 80)
        changes = {12: {'omega_n': 2 * math.pi * 5.0}, 20: {'enabled': False},
                   23: {'enabled': True}, 30: {'shaper': 'zvd', 'derivatives': 2}}
        y, applied = drive(rig, u, changes)
        np.testing.assert_allclose(y, superposed(u, u[0], h0, applied), atol=1e-12)
        # continuous: no output step larger than the input's own
        assert np.max(np.abs(np.diff(y, axis=0))) <= np.max(np.abs(np.diff(u, axis=0))) + 1e-12
        np.testing.assert_allclose(y[-1], u[-1], atol=1e-12)
        assert rig.node.streams[0].core.frozen_segments == 0


def test_rate_change_retimes_and_retunes_bumplessly(ros):
    with Rig(ros, '/t_rate') as rig:
        h0 = rig.taps()
        u = step_ramp(len(h0) + 40)
        y, applied = drive(rig, u, {15: {'rate_hz': RATE / 2}})
        assert len(applied[0][1]) < len(h0)  # the same design has fewer taps at half the rate
        np.testing.assert_allclose(y, superposed(u, u[0], h0, applied), atol=1e-12)
        assert rig.node.overruns == 0  # one tick per new period: the timer was retimed


@SOURCES
def test_atomic_set_is_one_redesign(ros, thread):
    with Rig(ros, f'/t_atomic_{thread:d}', thread=thread) as rig:
        segs = []
        u = step_ramp(30)
        rig.send(arr(u[0]))
        for i, x in enumerate(u):
            if i == 10:
                r = rig.params.set_atomically({'omega_n': 20.0, 'zeta': 0.05, 'humps': 3})
                assert r.successful, r.reason
                segs.append(rig.node.streams[0].core.frozen_segments)
            rig.send(arr(x))
            rig.tick()
        assert segs == [1]  # one freeze for three values
        d = rig.describe()
        assert d['spec']['omega_n'] == 20.0 and d['spec']['humps'] == 3


REFUSED = [
    ({'rate_hz': 5.0}, 'too low'),
    ({'omega_n': -1.0}, ''),
    ({'zeta': 1.5}, ''),
    ({'shaper': 'magic'}, 'shaper must be one of'),
    ({'extra_omega_n': [30.0, 40.0], 'extra_zeta': [0.1]}, 'extra_zeta'),
    ({'message_type': 'std_msgs/msg/Float64'}, 'read-only'),
]


@SOURCES
def test_refused_values_change_nothing_and_ranges_are_described(ros, thread):
    with Rig(ros, f'/t_refuse_{thread:d}', thread=thread) as rig:
        before = rig.describe()
        for values, why in REFUSED:
            r = rig.params.set_atomically(values)
            assert not r.successful, values
            assert why.lower() in r.reason.lower(), (values, r.reason)
            assert rig.describe() == before
        results = rig.params.set_parameters({'rate_hz': 5.0})
        assert not results[0].successful and 'lowest rate' in results[0].reason
        assert rig.params.get(['rate_hz'])['rate_hz'] == RATE
        d = rig.params.describe(['omega_n', 'zeta', 'humps', 'rate_hz', 'message_type',
                                 'streams', 'extra_omega_n'])
        assert d['omega_n'].floating_point_range[0].from_value > 0
        assert 'rad/s' in d['omega_n'].description
        assert d['zeta'].floating_point_range[0].to_value < 1.0
        assert d['humps'].integer_range[0].from_value == 1
        assert d['message_type'].read_only and d['streams'].read_only
        assert d['extra_omega_n'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
        # extra modes that are valid: the design lasts the sum of both
        ok = rig.params.set_atomically({'extra_omega_n': [60.0], 'extra_zeta': [0.02]})
        assert ok.successful, ok.reason
        assert len(rig.describe()['modes']) == 2
        cleared = rig.params.set_atomically(
            {'extra_omega_n': [], 'extra_zeta': []},
            types={'extra_omega_n': Parameter.Type.DOUBLE_ARRAY,
                   'extra_zeta': Parameter.Type.DOUBLE_ARRAY})
        assert cleared.successful, cleared.reason
        assert rig.describe() == before


def _late_callback(ros, ns, params, late):
    """
    Feed 0 then 1 and let one callback come ``late`` ticks late.

    Feed 0 then 1, let one callback come ``late`` ticks late; the rig and
    the FIR of the held input over those ticks.
    """
    rig = Rig(ros, ns, params)
    try:
        h = rig.taps()
        rig.send(arr([0.0]))
        rig.tick()
        rig.send(arr([1.0]))
        rig.tick(ticks=late)  # one callback for `late` ticks
        held = np.array([0.0] + [1.0] * late)[:, None]
        return rig, fir(h, held, [0.0])[:, 0]
    except BaseException:
        rig.close()
        raise


def test_late_callback_publishes_every_missed_tick(ros):
    rig, expected = _late_callback(ros, '/t_late', {}, 5)
    try:
        ros.spin_until(lambda: len(rig.outs['default']) >= 6, what='caught-up outputs')
        y = data(rig.outs['default'])[:, 0]
        assert rig.node.overruns == 4
        np.testing.assert_allclose(y, expected, atol=1e-12)  # sample for sample
    finally:
        rig.close()


def test_long_stall_publishes_only_up_to_catch_up_ticks(ros):
    rig, expected = _late_callback(ros, '/t_stall', {'catch_up': 2.0 / RATE}, 6)
    try:
        ros.spin_until(lambda: len(rig.outs['default']) >= 4, what='caught-up outputs')
        ros.spin_for(0.2)
        y = data(rig.outs['default'])[:, 0]
        assert rig.node.overruns == 5
        # the first tick, then the last three of the six: time is not stretched
        np.testing.assert_allclose(y, np.concatenate([expected[:1], expected[-3:]]), atol=1e-12)
    finally:
        rig.close()


def test_jittered_callbacks_publish_one_output_per_tick(ros):
    """
    Check that jittered callbacks publish one output per tick.

    The first callback 1 us late (it starts the node's timeline), the next
    ones on time, so 1 us early on that timeline: still exactly one output
    per tick, no overrun, sample for sample.
    """
    with Rig(ros, '/t_jitter') as rig:
        h = rig.taps()
        rig.send(arr([0.0]))
        rig.tick(period_ns=PERIOD_NS + 1_000)
        rig.send(arr([1.0]))
        rig.tick(period_ns=PERIOD_NS - 1_000)
        for _ in range(4):
            rig.tick()
        y = data(rig.outs['default'])[:, 0]
        assert len(y) == 6 and rig.node.overruns == 0 and rig.node.ticks == 6
        held = np.array([0.0] + [1.0] * 5)[:, None]
        np.testing.assert_allclose(y, fir(h, held, [0.0])[:, 0], atol=1e-12)


@SOURCES
def test_diagnostics_is_a_query_and_publishing_marks_rejections_reported(ros, thread):
    with Rig(ros, f'/t_diagq_{thread:d}', params={'diagnostics_period': 3600.0},
             thread=thread) as rig:
        rig.send(arr([0.0]))
        rig.send(arr([math.nan]), accepted=False)
        stream = lambda m: [x for x in m.status if 'stream' in x.name][0]  # noqa: E731
        first, again = rig.node.diagnostics(), rig.node.diagnostics()
        assert stream(first).level == stream(again).level == DiagnosticStatus.WARN
        assert stream(first).message == stream(again).message
        rig.node.publish_diagnostics()
        assert stream(rig.node.diagnostics()).level == DiagnosticStatus.OK


@SOURCES
def test_reset_forgets_and_next_input_initializes(ros, thread):
    with Rig(ros, f'/t_reset_{thread:d}', thread=thread) as rig:
        rig.send(arr([0.0, 0.0]))
        rig.tick()
        rig.send(arr([1.0, 1.0]))
        for _ in range(3):
            rig.tick()
        assert ros.call(rig.reset_client, Trigger.Request()).success
        # an output of the tick thread may still be on its way: all of them in first
        sent = rig.node.streams[0].published
        ros.spin_until(lambda: len(rig.outs['default']) >= sent, what='outputs sent')
        n = len(rig.outs['default'])
        rig.tick(expect_output=False)
        assert len(rig.outs['default']) == n  # nothing before the next first input
        rig.send(arr([5.0, 6.0, 7.0]))  # a new length is fine after a reset
        rig.tick()
        assert list(rig.outs['default'].messages[-1].data) == [5.0, 6.0, 7.0]


def test_bad_input_rejected_counted_and_shaping_goes_on(ros):
    rig = Rig(ros, '/t_bad', params={'diagnostics_period': 0.05})
    diags = Collector(ros, DiagnosticArray, '/diagnostics')
    try:
        h = rig.taps()
        s = rig.node.streams[0]
        u = [[0.0, 0.0]] * 2 + [[1.0, 2.0]] * 10
        rig.send(arr(u[0]))
        bad = [arr([math.nan, 1.0]), arr([1.0, 2.0, 3.0]), arr([math.inf, 0.0])]
        for i, x in enumerate(u):
            rig.send(arr(x))
            if i in (3, 5, 7):
                rig.send(bad[(i - 3) // 2], accepted=False)
            rig.tick()
        assert s.rejected == 3
        y = data(rig.outs['default'])
        np.testing.assert_allclose(y, fir(h, np.array(u), u[0]), atol=1e-12)

        def stream_status():  # the first status published after the last rejection
            for m in diags.messages:
                for st in m.status:
                    if st.hardware_id.startswith('/t_bad') and 'stream' in st.name and \
                            {kv.key: kv.value for kv in st.values}['rejected'] == '3':
                        return st
            return None
        st = ros.spin_until(stream_status, what='diagnostics counting 3 rejections')
        design = [x for m in diags.messages for x in m.status
                  if x.hardware_id.startswith('/t_bad') and 'design' in x.name][-1]
        dv = {kv.key: kv.value for kv in design.values}
        assert dv['type'] == 'ei' and float(dv['delay_s']) > 0
        assert 0.5 < float(dv['insensitivity']) < 1.0 and 'tick_overruns' in dv
        values = {kv.key: kv.value for kv in st.values}
        assert values['rejected'] == '3' and int(values['messages']) >= 2
        assert 'input_age_s' in values and st.level == DiagnosticStatus.WARN

        def recovered():  # a later report with no new rejection is OK again
            return any(x.level == DiagnosticStatus.OK
                       and {kv.key: kv.value for kv in x.values}['rejected'] == '3'
                       for m in diags.messages for x in m.status
                       if x.hardware_id.startswith('/t_bad') and 'stream' in x.name)
        ros.spin_until(recovered, what='diagnostics OK once rejections stop')
    finally:
        ros.node.destroy_subscription(diags.sub)
        rig.close()


STREAMS = {
    'f': ('std_msgs/msg/Float64', 'f/input', 'f/output'),
    'a': ('std_msgs/msg/Float64MultiArray', 'a/input', 'a/output'),
    'j': ('sensor_msgs/msg/JointState', 'j/input', 'j/output'),
    't': ('geometry_msgs/msg/Twist', 't/input', 't/output'),
    'ts': ('geometry_msgs/msg/TwistStamped', 'ts/input', 'ts/output'),
    'p': ('geometry_msgs/msg/PointStamped', 'p/input', 'p/output'),
    'q': ('geometry_msgs/msg/PoseStamped', 'q/input', 'q/output'),
}


def twist(cls, vx):
    m = cls()
    (m.twist if cls is TwistStamped else m).linear.x = float(vx)
    if cls is TwistStamped:
        m.header.frame_id = 'base'
    return m


def point(x):
    m = PointStamped()
    m.header.frame_id = 'map'
    m.point.x = float(x)
    return m


def pose(x, yaw, sign=1.0):
    m = PoseStamped()
    m.header.frame_id = 'odom'
    m.pose.position.x = float(x)
    m.pose.orientation.z = sign * math.sin(yaw / 2)
    m.pose.orientation.w = sign * math.cos(yaw / 2)
    return m


def test_the_publishers_add_no_event_handlers_to_the_executors_wake_ups(ros):
    """
    Check that the nodes' publishers carry no QoS-event handlers, each a cost of every wake-up.

    A plain rclpy node has those of its parameter-events publisher; the shaper node with
    two streams and the plant node (publishers of their own: outputs, diagnostics, the
    clock) have no more.
    """
    bare = ros.add(Node('t_events_bare', context=ros.context))
    shaper = system_time_node(ros, '/t_events', streams=['a', 'b'])
    plant = make_plant(ros, '/t_events_plant')
    own = publisher_event_handlers(bare)
    assert own > 0                    # what rclpy gives a publisher by default
    assert len(list(shaper.publishers)) >= 3 and len(list(plant.publishers)) >= 3
    assert publisher_event_handlers(shaper) == own
    assert publisher_event_handlers(plant) == own


def test_every_message_type_end_to_end(ros):
    with Rig(ros, '/t_types', streams=STREAMS) as rig:
        assert rig.params.get(['j.message_type'])['j.message_type'] == 'sensor_msgs/msg/JointState'
        h = rig.taps()
        first = {
            'f': Float64(data=0.0), 'a': arr([0.0, 0.0]),
            'j': JointState(name=['b', 'a'], position=[0.0, 0.0]),
            't': twist(Twist, 0.0), 'ts': twist(TwistStamped, 0.0), 'p': point(0.0),
            'q': pose(0.0, 0.0),
        }
        after = {
            'f': Float64(data=1.0), 'a': arr([1.0, -1.0]),
            'j': JointState(name=['c', 'a', 'b'], position=[3.0, 1.0, 2.0],
                            velocity=[0.3, 0.1, 0.2]),
            't': twist(Twist, 1.0), 'ts': twist(TwistStamped, 1.0), 'p': point(1.0),
            'q': pose(1.0, 1.0, sign=-1.0),  # a flipped-sign quaternion: same rotation
        }
        for name, msg in first.items():
            rig.send(msg, name)
        rig.tick()
        for name, msg in after.items():
            rig.send(msg, name)
        N = len(h) + 5
        for _ in range(N):
            rig.tick()
        step = fir(h, np.array([0.0] + [1.0] * N)[:, None], [0.0])[:, 0]
        out = {n: c.messages for n, c in rig.outs.items()}
        assert all(len(m) == N + 1 for m in out.values())
        np.testing.assert_allclose([m.data for m in out['f']], step, atol=1e-12)
        np.testing.assert_allclose([m.data[1] for m in out['a']], -step, atol=1e-12)
        for n in ('t', 'ts'):
            lin = [(m.twist if n == 'ts' else m).linear.x for m in out[n]]
            np.testing.assert_allclose(lin, step, atol=1e-12)
        assert out['ts'][-1].header.frame_id == 'base'
        np.testing.assert_allclose([m.point.x for m in out['p']], step, atol=1e-12)
        assert out['p'][-1].header.frame_id == 'map'
        # stamps are the tick times
        stamps = [m.point.x for m in out['p']]
        t_ns = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in out['p']]
        assert np.all(np.diff(t_ns) == PERIOD_NS) and len(stamps) == len(t_ns)
        # JointState: a, b in their first order, c appended; c started at 3
        last = out['j'][-1]
        assert last.name == ['b', 'a', 'c']
        np.testing.assert_allclose(last.position, [2.0, 1.0, 3.0], atol=1e-12)
        np.testing.assert_allclose([m.position[1] for m in out['j']], step, atol=1e-12)
        # velocity: none before the second message; then every joint has one,
        # each channel's history initialized to its first value (no ramp from 0)
        assert list(out['j'][0].velocity) == []
        for m in out['j'][1:]:
            np.testing.assert_allclose(m.velocity, [0.2, 0.1, 0.3], atol=1e-12)
        # Pose: unit quaternion along the shortest arc, ending at the target
        for m in out['q']:
            o = m.pose.orientation
            assert math.isclose(math.hypot(o.x, o.y, o.z, o.w), 1.0, rel_tol=1e-12)
            assert o.w > 0  # stayed in the first input's hemisphere
        o = out['q'][-1].pose.orientation
        assert o.z == pytest.approx(math.sin(0.5)) and o.w == pytest.approx(math.cos(0.5))
        assert out['q'][-1].header.frame_id == 'odom'
        np.testing.assert_allclose([m.pose.position.x for m in out['q']], step, atol=1e-12)


def test_bad_joint_state_and_quaternion_rejected(ros):
    with Rig(ros, '/t_badtypes', streams={k: STREAMS[k] for k in ('j', 'q')}) as rig:
        rig.send(JointState(name=['a'], position=[1.0]), 'j')
        rig.send(pose(0.0, 0.0), 'q')
        rig.tick()
        rig.send(JointState(name=['a', 'b'], position=[1.0]), 'j', accepted=False)
        rig.send(JointState(name=['a'], position=[math.nan]), 'j', accepted=False)
        zero = pose(5.0, 0.0)
        zero.pose.orientation.w = 0.0
        rig.send(zero, 'q', accepted=False)
        nan = pose(5.0, 0.0)
        nan.pose.orientation.x = math.nan
        rig.send(nan, 'q', accepted=False)
        rig.tick()
        assert rig.by_name['j'].rejected == 2 and rig.by_name['q'].rejected == 2
        assert list(rig.outs['j'].messages[-1].position) == [1.0]
        assert rig.outs['q'].messages[-1].pose.position.x == 0.0


# --------------------------------------------------------------------------
# the parameter set -> design step, without ROS

def test_plan_design_refusals_name_the_parameter():
    from zshaper_ros.core.params import SHAPER_DEFAULTS as DEFAULTS
    from zshaper_ros.core.plan import MAX_TAPS, plan_design
    cases = [({'extra_omega_n': [30.0], 'extra_zeta': [0.1, 0.2]}, 'extra_zeta'),
             ({'extra_omega_n': [0.0]}, 'extra_omega_n'),
             ({'rate_hz': math.nan}, 'rate_hz'),
             ({'rate_hz': 8.0}, 'lowest rate that works'),
             ({'omega_n': 0.1, 'humps': 3, 'rate_hz': 20000.0}, f'at most {MAX_TAPS}'),
             ({'humps': 0}, 'humps')]
    for change, why in cases:
        with pytest.raises(ValueError, match=why):
            plan_design(dict(DEFAULTS, **change))


def test_plan_design_effective_taps():
    from zshaper_ros.core.params import SHAPER_DEFAULTS as DEFAULTS
    from zshaper_ros.core.plan import plan_design
    on = plan_design(DEFAULTS)
    assert on.effective.length == len(on.taps.taps) and on.report['taps'] == on.taps.taps.tolist()
    for change in ({'enabled': False}, {'shaper': 'none'}):
        off = plan_design(dict(DEFAULTS, **change))
        assert off.effective.dense().tolist() == [1.0]
    # two modes: the product of both shapers, lasting the sum of their durations
    two = plan_design(dict(DEFAULTS, extra_omega_n=[60.0]))
    other = plan_design(dict(DEFAULTS, omega_n=60.0))
    assert two.shaper.duration == pytest.approx(on.shaper.duration + other.shaper.duration)
    assert len(two.shaper.modes) == 2


def test_tick_thread_output_is_the_fir_sample_for_sample(ros):
    """
    Check that the tick thread's output is the FIR sample for sample.

    On the system clock the tick thread ticks (the default): after a step
    of the held input the outputs are the step through the taps, one per
    tick, none missing (a stall is caught up: catch_up 10 s).
    """
    node = system_time_node(ros, '/t_thread', catch_up=10.0)
    try:
        assert node.tick_source == 'thread'
        stream = node.streams[0]
        pub = ros.node.create_publisher(Float64MultiArray, stream.sub.topic_name,
                                        reliable_qos(TEST_DEPTH))
        out = Collector(ros, Float64MultiArray, stream.pub.topic_name, depth=TEST_DEPTH)
        ros.wait_for_subscribers(pub)
        ros.wait_for_publishers(stream.pub.topic_name)
        h = np.asarray(node.plan.effective.dense())
        pub.publish(arr([1.0, -2.0]))
        ros.spin_until(lambda: len(out) >= 5, what='outputs of the first input')
        pub.publish(arr([3.0, 2.0]))
        ros.spin_until(lambda: stream.received >= 2, what='the step')

        def through():              # the step's first output and a tap sequence after it
            y = data(out)
            moved = np.flatnonzero(np.any(np.abs(y - [1.0, -2.0]) > 1e-12, axis=1))
            return len(moved) > 0 and len(y) - int(moved[0]) >= len(h)
        ros.spin_until(through, timeout=20.0, what='the step through the taps')
        y = data(out)
        moved = np.flatnonzero(np.any(np.abs(y - [1.0, -2.0]) > 1e-12, axis=1))
        j0 = int(moved[0])
        assert np.allclose(y[:j0], [1.0, -2.0], atol=1e-12)
        step = np.cumsum(h)[:, None] * np.array([2.0, 4.0]) + [1.0, -2.0]
        n = min(len(step), len(y) - j0)
        assert n == len(step)
        np.testing.assert_allclose(y[j0:j0 + n], step, atol=1e-12)
        diag = {kv.key: kv.value for kv in node.diagnostics().status[0].values}
        assert diag['tick_source'] == 'thread'
    finally:
        ros.remove(node)


def test_tick_thread_shapes_inputs_and_warns_of_an_incompatible_publisher(ros):
    """
    Check that the tick thread shapes inputs and warns of an incompatible publisher.

    On the tick thread (the default) the inputs still arrive through an
    ordinary subscription, whose QoS events rclpy handles: a best-effort
    publisher on the (reliable) input gets rclpy's incompatible-QoS warning
    on /rosout, and a reliable one's inputs are shaped.
    """
    from rcl_interfaces.msg import Log
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    node = system_time_node(ros, '/t_events')
    try:
        stream = node.streams[0]
        assert node.tick_source == 'thread'
        logs = Collector(ros, Log, '/rosout', depth=100)
        ros.spin_for(0.2)
        ros.node.create_publisher(Float64MultiArray, stream.sub.topic_name,
                                  QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        ros.spin_until(lambda: any('incompatible QoS' in m.msg and m.name.endswith('zshaper')
                                   for m in logs.messages), timeout=10.0,
                       what='the incompatible-QoS warning')
        # a reliable publisher's inputs are shaped at the ticks
        pub = ros.node.create_publisher(Float64MultiArray, stream.sub.topic_name,
                                        reliable_qos(TEST_DEPTH))
        ros.wait_for_subscribers(pub)
        pub.publish(arr([2.0]))
        ros.spin_until(lambda: stream.received == 1 and stream.published > 0,
                       what='the input taken at a tick')
    finally:
        ros.remove(node)


def test_the_events_executor_serves_inputs_and_modes_on_either_tick_source(ros):
    """
    Check that the EventsExecutor serves inputs and modes on either tick source.

    Under rclpy's EventsExecutor the inputs and ``modes`` arrive through
    their callbacks and are shaped by the tick thread; with ``use_sim_time``
    set a timer ticks and the callbacks go on.
    """
    import threading
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    node = ShaperNode(namespace='/t_events_ex', context=ros.context,
                      parameter_overrides=[Parameter('rate_hz', value=RATE)])
    ex = EventsExecutor(context=ros.context)
    ex.add_node(node)
    stop = Future()
    spinner = threading.Thread(target=lambda: [ex.spin_until_future_complete(stop, 0.1)
                                               for _ in iter(lambda: stop.done(), True)],
                               daemon=True)
    spinner.start()
    try:
        stream = node.streams[0]
        assert node.tick_source == 'thread'
        pub = ros.node.create_publisher(Float64MultiArray, stream.sub.topic_name,
                                        reliable_qos(TEST_DEPTH))
        out = Collector(ros, Float64MultiArray, stream.pub.topic_name, depth=TEST_DEPTH)
        ros.wait_for_subscribers(pub)
        ros.wait_for_publishers(stream.pub.topic_name)
        pub.publish(arr([1.5, -0.5]))
        ros.spin_until(lambda: stream.received == 1 and len(out) > 0, what='the input shaped')
        assert np.allclose(data(out)[-1], [1.5, -0.5], atol=1e-12)
        modes = ros.node.create_publisher(Float64MultiArray, node.modes_sub.topic_name,
                                          reliable_qos(TEST_DEPTH))
        ros.wait_for_subscribers(modes)
        modes.publish(arr([2 * math.pi * 5.0, 0.0]))
        ros.spin_until(lambda: node.modes_applied == 1, what='the modes switched in at a tick')
        node.set_parameters([Parameter('use_sim_time', value=True)])
        assert node.tick_source == 'timer'
        pub.publish(arr([2.5, 0.5]))
        ros.spin_until(lambda: stream.received == 2, what='the input taken by its callback')
    finally:
        stop.set_result(True)
        spinner.join(5.0)
        ex.remove_node(node)
        ex.shutdown()
        node.destroy_node()


def test_sim_time_or_tick_thread_false_tick_from_a_timer(ros):
    """
    Check that with use_sim_time or tick_thread false a timer ticks.

    use_sim_time (also set later) and tick_thread false tick from a timer
    on the node clock: with /clock stopped, nothing ticks.
    """
    off = system_time_node(ros, '/t_timer', tick_thread=False)
    node = system_time_node(ros, '/t_later')
    try:
        assert off.tick_source == 'timer' and node.tick_source == 'thread'
        client = ParamClient(ros, '/t_later/zshaper')
        client.set_or_raise({'use_sim_time': True})
        ros.spin_until(lambda: node.tick_source == 'timer', what='timer ticks')
        ros.clock.advance(PERIOD_NS)
        ros.spin_for(0.1)
        before = node.ticks
        ros.spin_for(0.2)                        # /clock stands still: no ticks
        assert node.ticks == before
        ros.clock.advance_until(5 * PERIOD_NS, lambda: node.ticks >= before + 1, what='tick')
        client.set_or_raise({'use_sim_time': False})
        ros.spin_until(lambda: node.tick_source == 'thread', what='thread ticks')
        n = node.ticks
        ros.spin_until(lambda: node.ticks >= n + 5, what='ticks on the system clock')
    finally:
        ros.remove(off)
        ros.remove(node)


@SOURCES
def test_joint_state_fields_of_the_same_joints_go_to_their_own_channels(ros, thread):
    """
    Check that joint state fields of the same joints go to their own channels.

    Positions of two joints, then a message with only their velocities:
    the velocities get channels of their own (``<joint>.velocity``); the
    positions are held where they were, never overwritten by them.
    """
    js = 'sensor_msgs/msg/JointState'
    with Rig(ros, f'/t_js_fields_{thread:d}', params={'message_type': js},
             streams={'default': (js, 'input', 'output')}, thread=thread) as rig:
        rig.send(JointState(name=['a', 'b'], position=[1.0, 2.0]))
        rig.tick()
        rig.send(JointState(name=['a', 'b'], velocity=[-5.0, -7.0]))
        rig.tick(3)
        rig.send(JointState(name=['a', 'b'], position=[1.0, 2.0]))
        rig.tick(3)
        last = rig.outs['default'].messages[-1]
        assert list(last.name) == ['a', 'b']
        np.testing.assert_allclose(last.position, [1.0, 2.0], atol=1e-12)
        np.testing.assert_allclose(last.velocity, [-5.0, -7.0], atol=1e-12)
        status = rig.node.diagnostics().status[1]
        assert {kv.key: kv.value for kv in status.values}['channels'] == '4'


def test_a_tick_kept_waiting_for_the_lock_stays_on_the_tick_grid(ros):
    """
    Check that a tick thread's call kept waiting is stamped at its deadline.

    The test holds the node's lock for 1.5 to 2 periods, a dozen times, so
    that the tick thread's call waits for it and the next call follows at
    once: both are ticks of the same timeline, stamped on its grid (no clock
    reset, every stamp a whole number of periods from the first).
    """
    pt = 'geometry_msgs/msg/PointStamped'
    with Rig(ros, '/t_lock_wait', params={'message_type': pt},
             streams={'default': (pt, 'input', 'output')}, thread=True) as rig:
        rig.send(PointStamped())
        rig.tick(3)
        shaping = rig.node.shaping
        for i in range(12):
            with shaping.lock:        # the release falls at another phase of the period each time
                time.sleep((1.5 + i / 24) / RATE)
            rig.tick(2)
        assert shaping.schedule.clock_resets == 0
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                           for m in rig.outs['default'].messages], dtype=np.int64)
        offsets = stamps - stamps[0]
        np.testing.assert_array_less(np.abs(offsets - np.round(offsets / PERIOD_NS) * PERIOD_NS),
                                     2)     # the node rounds each tick's time to the ns
        assert np.all(np.diff(stamps) > 0)
