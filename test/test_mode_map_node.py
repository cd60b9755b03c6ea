# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``mode_map_node`` over real topics: in this process, and as ``ros2 run`` starts it.

The map is an affine field of the pose over three points, so the modes the
node must publish inside the triangle are known without the node's code:
omega and zeta are the same affine functions of the pose.
"""
from contextlib import contextmanager
import math
from pathlib import Path
import shutil
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticStatus
import pytest
from rclpy.parameter import Parameter
from rostest_util import (Collector, executable_path, ParamClient, reliable_qos,
                          start_executable, stop_process)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
import yaml

from zshaper_ros.core.mode_map import MODE_MAP
from zshaper_ros.ros.mode_map_node import ModeMapNode
from zshaper_ros.ros.shaper_node import ShaperNode

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

ROS2 = shutil.which('ros2') or (str(Path(sys.executable).parent / 'ros2')
                                if (Path(sys.executable).parent / 'ros2').exists() else None)


def f1(a, b):
    return 4.0 + 2.0 * a + 1.0 * b


def f2(a, b):
    return 11.0 + 1.0 * a + 3.0 * b


def z1(a, b):
    return 0.02 + 0.01 * a


def z2(a, b):
    return 0.01 + 0.004 * b


def expected(a, b):
    return [2 * math.pi * f1(a, b), z1(a, b), 2 * math.pi * f2(a, b), z2(a, b)]


def write_map(path: Path) -> Path:
    points = [{'pose': [a, b], 'modes': [{'frequency_hz': f1(a, b), 'zeta': z1(a, b)},
                                         {'frequency_hz': f2(a, b), 'zeta': z2(a, b)}]}
              for a, b in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))]
    path.write_text(yaml.safe_dump({'joints': ['shoulder', 'elbow'], 'points': points}))
    return path


def js(**joints):
    return JointState(name=list(joints), position=[float(v) for v in joints.values()])


@pytest.fixture
def map_file(tmp_path):
    return write_map(tmp_path / 'map.yaml')


@contextmanager
def map_node(ros, ns, map_file, **params):
    """
    Run a ModeMapNode in ``ns`` on ``map_file`` (and ``params``); yield it, connected.

    Yield the node, a collector of its ``modes`` and a publisher on its
    ``joint_states``; the node is removed on the way out.
    """
    node = ros.add(ModeMapNode(namespace=ns, context=ros.context, parameter_overrides=[
        Parameter('map_file', value=str(map_file)),
        *(Parameter(k, value=v) for k, v in params.items())]))
    try:
        modes = Collector(ros, Float64MultiArray, f'{ns}/modes')
        pub = ros.node.create_publisher(JointState, f'{ns}/joint_states', reliable_qos(10))
        ros.wait_for_subscribers(pub)
        ros.wait_for_publishers(f'{ns}/modes')
        yield node, modes, pub
    finally:
        ros.remove(node)


def test_node_publishes_the_interpolated_modes_and_refuses_messages_without_the_pose(
        ros, map_file):
    with map_node(ros, '/mm_in', map_file, max_rate_hz=1000.0) as (node, modes, pub):
        # any order, other joints ignored
        pub.publish(js(wrist=5.0, elbow=0.25, gripper=1.0, shoulder=0.5))
        ros.spin_until(lambda: len(modes) == 1, 10, 'the first modes')
        assert modes.messages[0].data.tolist() == pytest.approx(expected(0.5, 0.25), rel=1e-12)
        d = node.diagnostics().status[0]
        values = {kv.key: kv.value for kv in d.values}
        assert d.level == DiagnosticStatus.OK and values['inside_map'] == 'True'
        assert values['pose'] == '0.5 0.25' and values['published'] == '1'
        # lacking a pose joint: counted, warned, nothing published
        pub.publish(js(wrist=5.0, elbow=0.3))
        ros.spin_until(lambda: node.lacking == 1, 10, 'the message without shoulder')
        ros.spin_for(0.3)
        assert len(modes) == 1 and node.published == 1
        d = node.diagnostics().status[0]
        assert d.level == DiagnosticStatus.WARN and 'shoulder' in d.message
        # the same pose again: below min_change, nothing new
        pub.publish(js(shoulder=0.5, elbow=0.25))
        ros.spin_until(lambda: node.received == 3, 10, 'the repeated pose')
        # outside the triangle: the nearest point's modes, and the diagnostics say so
        pub.publish(js(shoulder=2.0, elbow=-0.1))
        ros.spin_until(lambda: len(modes) == 2, 10, 'the outside modes')
        assert modes.messages[1].data.tolist() == pytest.approx(expected(1.0, 0.0), rel=1e-12)
        node.publish_diagnostics()      # the lacking message was reported before
        d = node.diagnostics().status[0]
        assert d.level == DiagnosticStatus.WARN and 'outside the map' in d.message
        assert node.published == 2 and node.lacking == 1
        # a runtime change of min_change and max_rate_hz, through the parameter services
        pc = ParamClient(ros, node.get_fully_qualified_name())
        assert pc.set_parameters({'min_change': 0.5, 'max_rate_hz': 20})[0].successful
        assert pc.get(['max_rate_hz'])['max_rate_hz'] == 20.0
        assert not pc.set_parameters({'min_change': -1.0})[0].successful
        assert not pc.set_parameters({'map_file': '/elsewhere.yaml'})[0].successful


def test_modes_reach_the_shaper_node(ros, map_file):
    """The map node's publisher and the shaper's modes subscription match (QoS, names)."""
    ns = '/mm_shaper'
    shaper = ros.add(ShaperNode(namespace=ns, context=ros.context))
    node = ros.add(ModeMapNode(namespace=ns, context=ros.context, parameter_overrides=[
        Parameter('map_file', value=str(map_file))]))
    try:
        pub = ros.node.create_publisher(JointState, f'{ns}/joint_states', reliable_qos(10))
        ros.wait_for_subscribers(pub)
        ros.wait_for_subscribers(node.pub)
        mine, theirs = node.pub.qos_profile, shaper.modes_sub.qos_profile
        for what in ('reliability', 'history', 'depth', 'durability'):
            assert getattr(mine, what) == getattr(theirs, what), what
        pub.publish(js(shoulder=0.2, elbow=0.4))
        ros.spin_until(lambda: shaper.modes_received >= 1, 10, 'the shaper taking the modes')
        assert shaper.modes_rejected == 0
    finally:
        ros.remove(node)
        ros.remove(shaper)


def test_bad_map_or_no_map_stops_the_executable_with_one_line(tmp_path, map_file):
    bad = tmp_path / 'bad.yaml'
    doc = yaml.safe_load(map_file.read_text())
    doc['points'][2]['pose'] = doc['points'][0]['pose']
    bad.write_text(yaml.safe_dump(doc))
    for args in (['-p', f'map_file:={bad}'], []):
        r = subprocess.run([executable_path('mode_map_node'), '--ros-args', *args],
                           capture_output=True, text=True, timeout=60)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 1, r
        assert len(lines) == 1 and 'FATAL' in lines[0], r.stderr
        assert ('same pose' in lines[0]) if args else ('map_file' in lines[0])


@pytest.mark.slow
def test_executable_publishes_and_ros2_param_sees_its_table(ros, map_file, tmp_path):
    ns = '/mm_proc'
    proc = start_executable('mode_map_node', ros_args=[
        '-r', f'__ns:={ns}', '-p', f'map_file:={map_file}', '-p', 'pose_joints:=[s, e]',
        '-r', 'joint_states:=/mm_proc_js'])
    try:
        pc = ParamClient(ros, f'{ns}/zshaper_modes')
        assert set(pc.list_parameters()) >= {p.name for p in MODE_MAP}
        modes = Collector(ros, Float64MultiArray, f'{ns}/modes')
        pub = ros.node.create_publisher(JointState, '/mm_proc_js', reliable_qos(10))
        ros.wait_for_subscribers(pub, 1, 30)
        ros.wait_for_publishers(f'{ns}/modes', 1, 30)
        pub.publish(js(e=0.1, s=0.3))
        ros.spin_until(lambda: len(modes) >= 1, 20, 'modes from the executable')
        assert modes.messages[0].data.tolist() == pytest.approx(expected(0.3, 0.1), rel=1e-12)
        if ROS2 is None:
            return

        def ros2(*args):
            cmd = [ROS2, *args[:2], '--no-daemon', '--timeout', '5', *args[2:]]
            return subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        fqn = f'{ns}/zshaper_modes'
        r = ros2('param', 'set', fqn, 'max_rate_hz', '30')     # an integer for a double
        assert 'successful' in r.stdout, r
        assert 'Double value is: 30.0' in ros2('param', 'get', fqn, 'max_rate_hz').stdout
        r = ros2('param', 'set', fqn, 'map_file', '/x.yaml')
        assert 'successful' not in r.stdout, r
        d = ros2('param', 'describe', fqn, 'min_change').stdout
        assert 'Min value: 0.0' in d and 'Max value: 1.0' in d, d
        assert 'Read only: true' in ros2('param', 'describe', fqn, 'map_file').stdout
        out = ros2('param', 'dump', fqn).stdout
        saved = yaml.safe_load(out)[fqn]['ros__parameters']
        assert saved['max_rate_hz'] == 30.0 and saved['pose_joints'] == ['s', 'e']
        assert saved['map_file'] == str(map_file)
        dump = tmp_path / 'modes.params'
        saved['min_change'] = 0.01
        dump.write_text(yaml.safe_dump({fqn: {'ros__parameters': saved}}))
        r = ros2('param', 'load', fqn, str(dump))
        assert 'Set parameter min_change successful' in r.stdout, r
        assert pc.get(['min_change'])['min_change'] == 0.01
    finally:
        code, out, err = stop_process(proc)
        assert code == 0, (code, out, err)
    # from the dumped file at start: the same parameters
    if ROS2 is not None:
        again = start_executable('mode_map_node', ros_args=[
            '-r', f'__ns:={ns}', '--params-file', str(dump)])
        try:
            got = ParamClient(ros, f'{ns}/zshaper_modes').get(['min_change', 'pose_joints'])
            assert got == {'min_change': 0.01, 'pose_joints': ['s', 'e']}
        finally:
            code, out, err = stop_process(again)
            assert code == 0, (code, out, err)


def test_a_pose_held_back_by_the_rate_limit_is_published_when_due(ros, map_file):
    with map_node(ros, '/mm_flush', map_file, max_rate_hz=2.0) as (node, modes, pub):
        pub.publish(js(shoulder=0.1, elbow=0.1))
        ros.spin_until(lambda: len(modes) == 1, 10, 'the first modes')
        pub.publish(js(shoulder=0.2, elbow=0.3))      # within 0.5 s: held back
        ros.spin_until(lambda: node.received == 2, 10, 'the second pose')
        assert node.scheduler.pending is not None
        ros.spin_until(lambda: len(modes) == 2, 10, 'the held-back pose, with no new message')
        assert modes.messages[1].data.tolist() == pytest.approx(expected(0.2, 0.3), rel=1e-12)
        assert node.received == 2
