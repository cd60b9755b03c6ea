# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node's trajectory streams over real topics.

The shaper node's trajectory streams over real topics: in-process with a
test-published /clock (so "now" at receipt is exact), and the installed
executable as ``ros2 run`` starts it, its output remapped to a controller's
``joint_trajectory`` topic.

Expectations come from the independent reference of test_trajectory.py
(segment polynomials solved from their end conditions, the convolution
summed directly), never from the node's own core.
"""
import math
import os
import sys

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rostest_util import (ClockPublisher, Collector, ParamClient, reliable_qos, RosHarness,
                          start_executable, stop_process)
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from trajectory_reference import Curve, curves_of, shaped

from zshaper_ros.core.design import design
from zshaper_ros.ros.shaper_node import ShaperNode

TYPE = 'trajectory_msgs/msg/JointTrajectory'
HERE = os.path.dirname(os.path.abspath(__file__))
PARAMS = os.path.join(HERE, '..', 'config', 'shaper.yaml')


@pytest.fixture(scope='module')
def ros():
    h = RosHarness('trajectory_node_test')
    h.clock = ClockPublisher(h, start_ns=100_000_000_000)
    h.clock.publish()
    yield h
    h.shutdown()


def msg_of(t, P, V=None, A=None, names=('shoulder', 'elbow'), stamp_ns=0, effort=None):
    m = JointTrajectory()
    m.header.stamp = Time(sec=stamp_ns // 10 ** 9, nanosec=stamp_ns % 10 ** 9)
    m.header.frame_id = 'base_link'
    m.joint_names = list(names)
    for i, ti in enumerate(t):
        ns = int(round(ti * 1e9))
        p = JointTrajectoryPoint(time_from_start=Duration(sec=ns // 10 ** 9,
                                                          nanosec=ns % 10 ** 9))
        p.positions = [float(x) for x in P[i]]
        if V is not None:
            p.velocities = [float(x) for x in V[i]]
        if A is not None:
            p.accelerations = [float(x) for x in A[i]]
        if effort is not None:
            p.effort = [float(x) for x in effort[i]]
        m.points.append(p)
    return m


def arrays(msg):
    T = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    P = np.array([list(p.positions) for p in msg.points])
    V = np.array([list(p.velocities) for p in msg.points])
    A = np.array([list(p.accelerations) for p in msg.points])
    return T, P, V, A


class Rig:
    """An in-process shaper node on JointTrajectory, with its topics and parameter client."""

    def __init__(self, ros, ns, params=None):
        self.ros, self.ns = ros, ns
        overrides = [Parameter('use_sim_time', value=True),
                     Parameter('message_type', value=TYPE),
                     Parameter('diagnostics_period', value=0.05)]
        overrides += [Parameter(k, value=v) for k, v in (params or {}).items()]
        self.node = ros.add(ShaperNode(namespace=ns, context=ros.context,
                                       parameter_overrides=overrides))
        self.pub = ros.node.create_publisher(JointTrajectory, f'{ns}/input', reliable_qos())
        self.out = Collector(ros, JointTrajectory, f'{ns}/output')
        self.params = ParamClient(ros, f'{ns}/zshaper')
        ros.wait_for_subscribers(self.pub)
        ros.wait_for_publishers(f'{ns}/output')
        # the node has the test's clock
        ros.clock.advance_until(0, lambda: self.node.get_clock().now().nanoseconds
                                == ros.clock.now_ns, 10.0, "the node on the test's clock")

    @property
    def stream(self):
        return self.node.streams[0]

    def send(self, msg, accepted=True):
        """Publish; wait until the node has counted it (accepted or rejected)."""
        s = self.stream
        before = s.received + s.rejected
        n_out = len(self.out)
        self.pub.publish(msg)
        self.ros.spin_until(lambda: s.received + s.rejected > before, 10.0, 'the trajectory')
        if accepted:
            self.ros.spin_until(lambda: len(self.out) > n_out, 10.0, 'the shaped trajectory')
            return self.out.messages[-1]
        self.ros.spin_for(0.1)
        assert len(self.out) == n_out        # nothing published
        return None

    def shaper(self):
        return self.node.plan.shaper


T1 = np.array([0.0, 0.25, 0.6, 1.0])
P1 = np.array([[0.0, 1.0], [0.2, 0.8], [0.7, 0.3], [1.0, 0.0]])
V1 = np.array([[0.0, 0.0], [1.2, -1.0], [1.0, -1.3], [0.0, 0.0]])


def test_each_trajectory_is_shaped_whole_and_published_once(ros):
    rig = Rig(ros, '/t_traj_once', {'shaper': 'ei', 'humps': 2})
    out = rig.send(msg_of(T1, P1, V1))
    ros.spin_for(0.2)
    assert len(rig.out) == 1                          # once, not at the controller rate
    assert out.header.stamp.sec == 0 and out.header.stamp.nanosec == 0   # zero stays zero
    assert out.header.frame_id == 'base_link'
    assert list(out.joint_names) == ['shoulder', 'elbow']
    H = rig.shaper()
    T, P, V, A = arrays(out)
    assert T[-1] == pytest.approx(T1[-1] + H.duration, abs=1e-9)
    np.testing.assert_array_equal(P[0], P1[0])
    np.testing.assert_array_equal(P[-1], P1[-1])
    curves = curves_of(T1, P1, V1)
    for j, c in enumerate(curves):
        for d, got in enumerate((P, V, A)):
            ref = np.array([shaped(c, H, tk, d) for tk in T])
            np.testing.assert_allclose(got[:, j], ref, rtol=0, atol=1e-8)
    assert np.all(np.diff(T) <= 0.01 + 1e-12)


def test_a_stamp_is_kept_and_trajectory_dt_spaces_the_points(ros):
    rig = Rig(ros, '/t_traj_stamp')
    d = rig.params.describe(['trajectory_dt'])['trajectory_dt']
    assert d.type == ParameterType.PARAMETER_DOUBLE and not d.read_only
    assert 's' in d.description and d.floating_point_range
    assert rig.params.set_parameters({'trajectory_dt': 0.004})[0].successful
    start = ros.clock.now_ns + 500_000_000
    out = rig.send(msg_of(T1, P1, V1, stamp_ns=start))
    assert out.header.stamp.sec * 10 ** 9 + out.header.stamp.nanosec == start
    T = arrays(out)[0]
    assert T[0] == 0.0 and np.max(np.diff(T)) <= 0.004 + 1e-12
    assert not rig.params.set_parameters({'trajectory_dt': 0.0})[0].successful


def test_a_trajectory_arriving_while_the_last_executes_continues_it(ros):
    rig = Rig(ros, '/t_traj_replace', {'shaper': 'zvd'})
    t0 = ros.clock.now_ns
    first = rig.send(msg_of(T1, P1, V1))
    H = rig.shaper()
    old = curves_of(T1, P1, V1, offset=t0 * 1e-9)
    # 0.4 s later a new trajectory starts where the old input is then
    ros.clock.advance_until(400_000_000, lambda: rig.node.get_clock().now().nanoseconds
                            == ros.clock.now_ns)
    t_new = ros.clock.now_ns
    s = [c.state(t_new * 1e-9) for c in old]
    T2 = np.array([0.0, 0.5])
    P2 = np.array([[s[0][0], s[1][0]], [-0.3, 0.4]])
    V2 = np.array([[s[0][1], s[1][1]], [0.0, 0.0]])
    second = rig.send(msg_of(T2, P2, V2))
    assert rig.stream.replaced == 1
    T, P, V, A = arrays(second)
    new = curves_of(T2, P2, V2, offset=t_new * 1e-9)
    for j in range(2):
        u = old[j].then(t_new * 1e-9, new[j])
        ref = np.array([shaped(u, H, t_new * 1e-9 + tk) for tk in T])
        np.testing.assert_allclose(P[:, j], ref, rtol=0, atol=1e-8)
        # continuous with what the first shaped trajectory commands then
        for d, got in enumerate((P[0, j], V[0, j])):
            assert got == pytest.approx(shaped(old[j], H, t_new * 1e-9 - 1e-9, d), abs=1e-6)
    assert first.points  # the first was published in full


def test_retuning_applies_to_the_next_trajectory(ros):
    rig = Rig(ros, '/t_traj_retune', {'shaper': 'zv'})
    a = rig.send(msg_of(T1, P1, V1))
    assert rig.params.set_parameters({'shaper': 'ei', 'humps': 3})[0].successful
    ros.spin_for(0.1)
    assert len(rig.out) == 1                  # a retune publishes nothing by itself
    ros.clock.advance_until(5_000_000_000, lambda: rig.node.get_clock().now().nanoseconds
                            == ros.clock.now_ns)
    b = rig.send(msg_of(T1, P1, V1))
    assert arrays(a)[0][-1] == pytest.approx(1.0 + design('zv', 2 * math.pi * 4).duration)
    assert arrays(b)[0][-1] == pytest.approx(1.0 + design('ei', 2 * math.pi * 4, humps=3)
                                             .duration)
    # disabled: the input's curve itself, sampled, no longer
    assert rig.params.set_parameters({'enabled': False})[0].successful
    ros.clock.advance_until(5_000_000_000, lambda: rig.node.get_clock().now().nanoseconds
                            == ros.clock.now_ns)
    c = rig.send(msg_of(T1, P1, V1))
    T, P, _, _ = arrays(c)
    assert T[-1] == pytest.approx(1.0)
    ref = Curve.jtc(T1, P1[:, 0], V1[:, 0])
    np.testing.assert_allclose(P[:, 0], [ref.at(tk) for tk in T], atol=1e-9)


BAD = [
    ('joints differ', {'names': ('shoulder', 'wrist')}, 'do not match the expected joints'),
    ('no joints', {'names': ()}, 'no joint names'),
    ('repeated joint', {'names': ('shoulder', 'shoulder')}, 'repeated joint names'),
    ('no points', {'t': [], 'P': []}, 'no points'),
    ('time not increasing', {'t': [0.0, 0.5, 0.5, 1.0]}, 'not strictly increasing'),
    ('positions size', {'P': [[0, 0], [1], [1, 1], [1, 1]]}, 'positions for 2 joint names'),
    ('velocities size', {'V': [[0, 0], [1, 1, 1], [0, 0], [0, 0]]}, 'velocities for 2'),
    ('nan', {'P': [[0, 0], [math.nan, 1], [1, 1], [1, 1]]}, 'must be finite'),
    ('inf', {'V': [[0, 0], [math.inf, 1], [0, 0], [0, 0]]}, 'must be finite'),
    ('moving at the end', {'V': [[0, 0], [1, 1], [1, 1], [0.5, 0]]}, 'is not zero'),
    ('effort', {'effort': [[0, 0]] * 4}, 'effort is given'),
    ('ends in the past', {'stamp_ns': 1_000_000_000}, 'in the past'),
]


def test_bad_trajectories_are_refused_with_the_reason_and_the_stream_goes_on(ros):
    rig = Rig(ros, '/t_traj_bad', {'trajectory_joints': ['elbow', 'shoulder']})
    diag = Collector(ros, DiagnosticArray, '/diagnostics')
    base = {'t': [0.0, 0.3, 0.6, 1.0], 'P': [[0, 0], [0.1, 0.1], [0.5, 0.5], [1, 1]],
            'V': [[0, 0], [1, 1], [1, 1], [0, 0]]}
    for k, (label, change, reason) in enumerate(BAD, start=1):
        kw = {**base, **change}
        t, P, V = kw.pop('t'), kw.pop('P'), kw.pop('V')
        rig.send(msg_of(t, P, V, **kw), accepted=False)
        assert rig.stream.rejected == k, label
        assert reason in rig.stream.last_reason, (label, rig.stream.last_reason)

    def reported():
        for m in reversed(diag.messages):
            for st in m.status:
                if st.hardware_id == '/t_traj_bad/zshaper' and 'stream' in st.name:
                    return st
        return None
    ros.spin_until(lambda: reported() is not None and
                   {kv.key: kv.value for kv in reported().values}['rejected'] == str(len(BAD)),
                   10.0, 'the rejections in /diagnostics')
    st = reported()
    assert st.level == b'\x01' or st.level == 1
    # the good data is shaped as ever
    good = rig.send(msg_of(base['t'], np.array(base['P'], float), np.array(base['V'], float)))
    assert good.points


@pytest.mark.slow
def test_the_executable_sits_between_a_planner_and_a_controller(ros):
    """
    Check that the executable sits between a planner and a controller.

    ``ros2 run zshaper_ros shaper_node`` with the trajectory stream,
    input from a planner's topic, output remapped to the controller's.
    """
    ns = '/t_traj_process'
    proc = start_executable('shaper_node', ros_args=[
        '--params-file', PARAMS, '-p', f'message_type:={TYPE}', '-p', 'trajectory_dt:=0.02',
        '-r', f'__ns:={ns}', '-r', 'input:=planned_trajectory',
        '-r', 'output:=/arm_controller/joint_trajectory'])
    try:
        pub = ros.node.create_publisher(JointTrajectory, f'{ns}/planned_trajectory',
                                        reliable_qos())
        out = Collector(ros, JointTrajectory, '/arm_controller/joint_trajectory')
        ros.wait_for_subscribers(pub, timeout=30)
        ros.wait_for_publishers('/arm_controller/joint_trajectory', timeout=30)
        msg = msg_of(T1, P1, V1)
        reset = ros.node.create_client(Trigger, f'{ns}/zshaper/reset')
        for attempt in range(20):        # the first message may precede discovery's end
            if attempt:
                # the node may have taken the last one (its output lost to discovery): from
                # rest again, or this one would replace it mid-motion
                ros.call(reset, Trigger.Request())
            pub.publish(msg)
            try:
                ros.spin_until(lambda: len(out) > 0, 1.0, 'the shaped trajectory')
                break
            except TimeoutError:
                if attempt == 19:
                    raise
        got = out.messages[0]
        H = design('ei', 2 * math.pi * 4.0, humps=2)     # config/shaper.yaml
        T, P, _, _ = arrays(got)
        assert T[-1] == pytest.approx(1.0 + H.duration, abs=1e-9)
        assert np.max(np.diff(T)) <= 0.02 + 1e-12
        c = curves_of(T1, P1, V1)[1]
        np.testing.assert_allclose(P[:, 1], [shaped(c, H, tk) for tk in T], atol=1e-8)
    finally:
        code, _, err = stop_process(proc)
    assert code == 0, err


def test_a_trajectory_stream_next_to_a_setpoint_stream(ros):
    """
    Check a trajectory stream next to a setpoint stream in one node.

    Named streams of both kinds in one node: the setpoint stream ticks,
    the trajectory stream publishes once per trajectory, a retune reaches
    both, /diagnostics reports both.
    """
    from std_msgs.msg import Float64MultiArray
    ns = '/t_traj_mixed'
    node = ros.add(ShaperNode(namespace=ns, context=ros.context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('rate_hz', value=100.0),
        Parameter('streams', value=['arm', 'gripper']),
        Parameter('arm.message_type', value=TYPE),
        Parameter('gripper.message_type', value='std_msgs/msg/Float64MultiArray')]))
    arm_pub = ros.node.create_publisher(JointTrajectory, f'{ns}/arm/input', reliable_qos())
    grip_pub = ros.node.create_publisher(Float64MultiArray, f'{ns}/gripper/input',
                                         reliable_qos())
    arm_out = Collector(ros, JointTrajectory, f'{ns}/arm/output')
    grip_out = Collector(ros, Float64MultiArray, f'{ns}/gripper/output')
    for p in (arm_pub, grip_pub):
        ros.wait_for_subscribers(p)
    ros.clock.advance_until(0, lambda: node.get_clock().now().nanoseconds == ros.clock.now_ns)
    grip_pub.publish(Float64MultiArray(data=[0.5]))
    ros.spin_until(lambda: node.streams[1].received == 1, 10.0, 'the gripper setpoint')
    for _ in range(5):
        ros.clock.advance_until(10_000_000, lambda: True)
    ros.spin_until(lambda: len(grip_out) >= 3, 10.0, 'ticks of the setpoint stream')
    arm_pub.publish(msg_of(T1, P1, V1))
    ros.spin_until(lambda: len(arm_out) == 1, 10.0, 'the shaped trajectory')
    params = ParamClient(ros, f'{ns}/zshaper')
    assert params.set_parameters({'humps': 1})[0].successful
    ros.clock.advance_until(5_000_000_000, lambda: node.get_clock().now().nanoseconds
                            == ros.clock.now_ns)
    arm_pub.publish(msg_of(T1, P1, V1))
    ros.spin_until(lambda: len(arm_out) == 2, 10.0, 'the second shaped trajectory')
    assert arrays(arm_out.messages[1])[0][-1] == pytest.approx(
        1.0 + design('ei', 2 * math.pi * 4.0, humps=1).duration)
    status = {st.name.split('stream ')[-1]: {kv.key: kv.value for kv in st.values}
              for st in node.diagnostics().status if 'stream' in st.name}
    assert status['arm']['message_type'] == TYPE and status['arm']['published'] == '2'
    assert status['gripper']['channels'] == '1'


def test_a_moving_last_point_is_taken_when_allowed(ros):
    rig = Rig(ros, '/t_traj_moving_end')
    moving = msg_of([0.0, 0.5], [[0, 0], [0.2, 0.1]], [[0, 0], [0.5, 0.2]])
    rig.send(moving, accepted=False)
    assert 'is not zero' in rig.stream.last_reason
    results = rig.params.set_parameters({'allow_nonzero_velocity_at_trajectory_end': True})
    assert results[0].successful
    out = rig.send(moving)
    T, P, _, _ = arrays(out)
    np.testing.assert_array_equal(P[-1], [0.2, 0.1])     # held there after the end


@pytest.mark.parametrize('thread', [True, False], ids=['thread', 'timer'])
def test_modes_taken_shape_the_next_trajectory(ros, thread):
    """
    Check that modes taken shape the next trajectory.

    A trajectory arriving after a ``modes`` message is shaped with those
    modes, not the design before them: on the system clock (the tick thread)
    and under use_sim_time with /clock standing still (no tick comes: the
    trajectory itself switches them in).
    """
    import json
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    ns = f'/t_traj_modes_{thread:d}'
    node = ros.add(ShaperNode(namespace=ns, context=ros.context, parameter_overrides=[
        Parameter('message_type', value=TYPE), Parameter('shaper', value='ei'),
        Parameter('humps', value=2), Parameter('rate_hz', value=100.0),
        Parameter('use_sim_time', value=not thread)]))
    describe = ros.node.create_client(Trigger, f'{ns}/zshaper/describe')

    def modes_topic():
        return json.loads(ros.call(describe, Trigger.Request()).message)['modes_topic']
    try:
        assert node.tick_source == ('thread' if thread else 'timer')
        w = 2 * math.pi * 6.0
        modes = ros.node.create_publisher(Float64MultiArray, f'{ns}/modes', reliable_qos())
        pub = ros.node.create_publisher(JointTrajectory, f'{ns}/input', reliable_qos())
        out = Collector(ros, JointTrajectory, f'{ns}/output')
        ros.wait_for_subscribers(modes)
        ros.wait_for_subscribers(pub)
        ros.wait_for_publishers(f'{ns}/output')
        modes.publish(Float64MultiArray(data=[w, 0.0]))
        ros.spin_until(lambda: modes_topic()['received'] == 1 and not modes_topic()['pending'],
                       what='the modes taken and retuned')
        pub.publish(msg_of(T1, P1, V1))
        ros.spin_until(lambda: len(out) == 1, 10.0, 'the shaped trajectory')
        assert node.modes_applied == 1 and modes_topic()['applied'] == 1
        T, _, _, _ = arrays(out.messages[0])
        assert T[-1] == pytest.approx(1.0 + design('ei', w, humps=2).duration)
    finally:
        ros.remove(node)


def test_an_action_stream_without_control_msgs_is_one_clear_error(ros, monkeypatch):
    monkeypatch.setitem(sys.modules, 'control_msgs.action', None)
    with pytest.raises(ValueError, match='needs control_msgs'):
        ShaperNode(node_name='no_control_msgs', context=ros.context, parameter_overrides=[
            Parameter('message_type', value='control_msgs/action/FollowJointTrajectory')])
