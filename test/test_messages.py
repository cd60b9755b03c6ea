# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""Message adapters: channel layouts, round trips, rejection of bad input."""
import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, Twist, TwistStamped
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from zshaper_ros.ros.messages import (ADAPTERS, BadMessage, make_adapter, MESSAGE_TYPES,
                                      MessageEncoder, normalize_type_name, PayloadView)
from zshaper_ros.ros.messages import apply_update


def test_registry_and_names():
    assert 'std_msgs/msg/Float64MultiArray' in MESSAGE_TYPES
    assert normalize_type_name('std_msgs/Float64') == 'std_msgs/msg/Float64'
    assert make_adapter('std_msgs/Float64').type_name == 'std_msgs/msg/Float64'
    with pytest.raises(ValueError, match='message_type must be one of'):
        make_adapter('std_msgs/msg/String')
    for name, cls in ADAPTERS.items():
        a = cls()
        assert a.type_name == name
        assert isinstance(a.encode(np.zeros(a.n_channels)), a.msg_class)


def test_float64():
    a = make_adapter('std_msgs/msg/Float64')
    assert a.decode(Float64(data=2.5))[1].tolist() == [2.5]
    assert a.encode(np.array([1.5])).data == 1.5
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(BadMessage, match='non-finite'):
            a.decode(Float64(data=bad))


def test_float64_multiarray_length_fixed_by_first_and_layout_copied():
    a = make_adapter('std_msgs/msg/Float64MultiArray')
    first = Float64MultiArray(data=[1.0, 2.0, 3.0])
    first.layout.dim = [MultiArrayDimension(label='x', size=3, stride=3)]
    index, v = a.decode(first)
    assert index is None and v.tolist() == [1.0, 2.0, 3.0] and a.n_channels == 3
    out = a.encode(np.array([4.0, 5.0, 6.0]))
    assert list(out.data) == [4.0, 5.0, 6.0] and out.layout.dim[0].label == 'x'
    assert a.encode(np.array([7.0, 8.0, 9.0])) is out  # preallocated, reused
    with pytest.raises(BadMessage, match='length changed from 3 to 2'):
        a.decode(Float64MultiArray(data=[1.0, 2.0]))
    with pytest.raises(BadMessage, match='non-finite'):
        a.decode(Float64MultiArray(data=[1.0, math.nan, 2.0]))
    with pytest.raises(BadMessage, match='empty'):
        a.decode(Float64MultiArray(data=[]))
    a.reset()
    assert a.decode(Float64MultiArray(data=[1.0]))[1].tolist() == [1.0]


def js(names, **fields):
    return JointState(name=list(names), **{k: list(map(float, v)) for k, v in fields.items()})


def test_joint_state_by_name_any_order_joints_appear_later():
    a = make_adapter('sensor_msgs/msg/JointState')
    held = np.zeros(0)
    for msg in (js('ab', position=[1, 2], velocity=[0.1, 0.2]),
                js('ba', position=[20, 10], velocity=[0.2, 0.1]),
                js('cab', position=[300, 100, 200], velocity=[3, 1, 2]),
                js('c', effort=[9])):
        index, values = a.decode(msg)
        held = apply_update(held, index, values, a.n_channels)
    out = a.encode(held, Time(sec=3))
    assert out.name == ['a', 'b', 'c']  # order of first appearance
    assert list(out.position) == [100.0, 200.0, 300.0]
    assert list(out.velocity) == [1.0, 2.0, 3.0]
    assert list(out.effort) == []  # only c ever had effort: not complete, left out
    assert out.header.stamp.sec == 3


def test_joint_state_fields_are_independent_channels():
    a = make_adapter('sensor_msgs/msg/JointState')
    index, values = a.decode(js('xy', position=[1, 2]))
    assert index.tolist() == [0, 1] and a.channel_names == ['x.position', 'y.position']
    index, values = a.decode(js('y', velocity=[5]))
    assert index.tolist() == [2] and values.tolist() == [5.0]


@pytest.mark.parametrize('msg,why', [
    (js('ab', position=[1, 2, 3]), 'position has 3 values for 2 names'),
    (js('ab', position=[1, 2], effort=[1]), 'effort has 1 values for 2 names'),
    (js('aa', position=[1, 2]), 'repeated'),
    (js([], position=[]), 'no joint names'),
    (js('ab'), 'no position, velocity or effort'),
    (js('ab', position=[1, math.inf]), 'non-finite'),
])
def test_joint_state_rejections(msg, why):
    a = make_adapter('sensor_msgs/msg/JointState')
    with pytest.raises(BadMessage, match=why):
        a.decode(msg)
    assert a.n_channels == 0  # nothing of it was learned


def test_twist_and_stamped_frame_and_stamp():
    a = make_adapter('geometry_msgs/msg/Twist')
    t = Twist()
    t.linear.x, t.angular.z = 1.0, -2.0
    assert a.decode(t)[1].tolist() == [1.0, 0, 0, 0, 0, -2.0]
    b = make_adapter('geometry_msgs/msg/TwistStamped')
    ts = TwistStamped()
    ts.header.frame_id = 'base_link'
    ts.twist.linear.y = 3.0
    assert b.decode(ts)[1].tolist() == [0, 3.0, 0, 0, 0, 0]
    out = b.encode(np.arange(6.0), Time(sec=7, nanosec=5))
    assert out.header.frame_id == 'base_link' and out.header.stamp.nanosec == 5
    assert out.twist.angular.z == 5.0 and out.twist.linear.x == 0.0


def test_point_stamped():
    a = make_adapter('geometry_msgs/msg/PointStamped')
    p = PointStamped()
    p.header.frame_id = 'map'
    p.point.x, p.point.z = 1.0, 3.0
    assert a.decode(p)[1].tolist() == [1.0, 0.0, 3.0]
    out = a.encode(np.array([4.0, 5.0, 6.0]))
    assert (out.point.x, out.point.y, out.point.z) == (4.0, 5.0, 6.0)
    assert out.header.frame_id == 'map'


def pose(q, frame='map'):
    p = PoseStamped()
    p.header.frame_id = frame
    p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w = q
    return p


def test_pose_quaternion_normalized_and_sign_aligned():
    a = make_adapter('geometry_msgs/msg/PoseStamped')
    q1 = a.decode(pose((0, 0, 0, 2.0)))[1][3:]
    np.testing.assert_allclose(q1, [0, 0, 0, 1])
    # the same rotation with the opposite sign is flipped into the same hemisphere
    s = math.sin(0.1)
    q2 = a.decode(pose((0, 0, -s, -math.cos(0.1))))[1][3:]
    assert np.dot(q1, q2) > 0
    np.testing.assert_allclose(q2, [0, 0, s, math.cos(0.1)])
    # the output is normalized
    o = a.encode(np.array([0, 0, 0, 0, 0, 0.5, 0.5])).pose.orientation
    assert math.isclose(math.hypot(o.x, o.y, o.z, o.w), 1.0)


@pytest.mark.parametrize('q,why', [((0, 0, 0, 0), 'zero quaternion'),
                                   ((0, 0, math.nan, 1), 'non-finite')])
def test_pose_bad_quaternion_rejected(q, why):
    a = make_adapter('geometry_msgs/msg/PoseStamped')
    a.decode(pose((0, 0, 0, 1)))
    with pytest.raises(BadMessage, match=why):
        a.decode(pose(q))
    # the reference for sign alignment is unchanged
    assert a.decode(pose((0, 0, 0, -1)))[1][6] == 1.0


def test_joint_state_output_names_and_values_stay_paired_in_unsorted_order():
    """
    Keep joint names and values paired in an unsorted order.

    Joints first seen in an unsorted order (z, b, m): the output lists
    them in that order, and every value stays with its joint's name.
    """
    a = make_adapter('sensor_msgs/msg/JointState')
    held = np.zeros(0)
    for msg in (js('zb', position=[26, 2]), js('m', position=[13]),
                js('bmz', position=[2.5, 13.5, 26.5])):
        index, values = a.decode(msg)
        held = apply_update(held, index, values, a.n_channels)
    out = a.encode(held)
    assert out.name == ['z', 'b', 'm']
    assert dict(zip(out.name, out.position)) == {'z': 26.5, 'b': 2.5, 'm': 13.5}


def test_message_encoder_makes_new_messages_of_the_adapters_layout():
    enc = MessageEncoder('sensor_msgs/msg/JointState', joints=('b', 'a'))
    first, second = enc([1.0, 2.0], stamp_ns=3_000_000_001), enc([5.0, 6.0])
    assert first is not second and list(first.position) == [1.0, 2.0]
    assert first.name == ['b', 'a'] and first.header.stamp.sec == 3
    assert first.header.stamp.nanosec == 1
    assert enc.position(0.5).position.tolist() == [0.5, 0.0]
    pose = MessageEncoder('geometry_msgs/msg/PoseStamped')
    assert pose.rest.tolist() == [0, 0, 0, 0, 0, 0, 1.0]     # at rest: unit quaternion
    arr = MessageEncoder('std_msgs/msg/Float64MultiArray', channels=3)
    assert arr.n_channels == 3 and list(arr([1.0, 2.0, 3.0]).data) == [1.0, 2.0, 3.0]


def test_payload_view_follows_joint_positions_and_returns_position_and_velocity():
    cmd = make_adapter('sensor_msgs/msg/JointState')
    view = PayloadView(cmd)
    msg = js('ba', position=[2, 1], velocity=[0, 0])
    cmd.decode(msg)
    view.update(msg)
    assert [cmd.channel_names[i] for i in view.positions] == ['b.position', 'a.position']
    out = view.encode(np.array([2.0, 1.0]), np.array([0.2, 0.1]))
    assert out.name == ['b', 'a'] and list(out.position) == [2.0, 1.0]
    assert list(out.velocity) == [0.2, 0.1]
    flat = make_adapter('std_msgs/msg/Float64MultiArray')
    fview = PayloadView(flat)
    m = Float64MultiArray(data=[1.0, 2.0])
    flat.decode(m)
    fview.update(m)
    assert fview.positions.tolist() == [0, 1]
    assert list(fview.encode(np.array([3.0, 4.0]), np.zeros(2)).data) == [3.0, 4.0]
