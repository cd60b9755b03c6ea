# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper identify --map``: a short run through a plant node, then the offline refusals.

The plant node (simulation mode) runs in this process, the command line as
its own process; the pose comes from a JointState topic the test publishes.
The map file must be created with the identified mode at that pose; the
same samples again (``--from``) at a pose within the tolerance replace the
point, elsewhere add one; a map with another mode count or other joints is
refused with one line and left as it was.
"""
import math
import os
import subprocess

import pytest
from rclpy.parameter import Parameter
from rostest_util import executable_path, reliable_qos
from sensor_msgs.msg import JointState
import yaml

from zshaper_ros.core.mode_map import load_map
from zshaper_ros.ros.plant_node import PlantNode

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

JS = 'sensor_msgs/msg/JointState'


def zshaper(*args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen([executable_path('zshaper'), 'identify', *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def offline(*args):
    p = zshaper(*args)
    out, err = p.communicate(timeout=120)
    return p.returncode, out, err


@pytest.fixture(scope='module')
def identified(ros, tmp_path_factory):
    """One short identification with --map --pose-topic: the map file and the samples."""
    folder = tmp_path_factory.mktemp('idmap')
    ns = '/idmap'
    f_hz = 5.0
    w = 2 * math.pi * f_hz
    plant = ros.add(PlantNode(namespace=ns, context=ros.context, parameter_overrides=[
        Parameter('simulate_clock', value=True), Parameter('message_type', value=JS),
        Parameter('stiffness', value=w * w), Parameter('damping', value=2 * 0.03 * w)]))
    pose = ros.node.create_publisher(JointState, f'{ns}/joint_states', reliable_qos(10))
    timer = ros.node.create_timer(0.05, lambda: pose.publish(
        JointState(name=['other', 'shoulder', 'elbow'], position=[9.0, 0.3, -0.2])))
    map_file, samples = folder / 'sub' / 'map.yaml', folder / 'samples.csv'
    os.makedirs(map_file.parent)
    try:
        proc = zshaper('--command-topic', f'{ns}/command', '--response-topic',
                       f'{ns}/payload', '--command-type', JS, '--joint', 'j', '--hold', '0',
                       '--use-sim-time', '--duration', '3', '--tail', '0.5', '--max-modes', '1',
                       '--quiet', '--save', str(samples), '--map', str(map_file),
                       '--pose-topic', f'{ns}/joint_states', '--pose-joints', 'shoulder',
                       'elbow')
        ros.spin_until(lambda: proc.poll() is not None, 180, 'zshaper identify --map')
        out, err = proc.communicate()
    finally:
        ros.node.destroy_timer(timer)
        ros.remove(plant)
    assert proc.returncode == 0, err
    return {'map': map_file, 'samples': samples, 'out': out, 'f_hz': f_hz}


@pytest.mark.slow
def test_the_map_is_created_with_the_identified_mode_at_the_pose(identified):
    m = load_map(str(identified['map']))
    assert m.joints == ('shoulder', 'elbow') and len(m.points) == 1
    p = m.points[0]
    assert p.pose == (0.3, -0.2)
    assert p.modes[0].frequency_hz == pytest.approx(identified['f_hz'], rel=0.01)
    assert p.modes[0].zeta == pytest.approx(0.03, abs=0.01)
    assert p.modes[0].frequency_std_hz is not None
    assert f"map {identified['map']}: point 1 added at pose [0.3, -0.2]" in identified['out']


@pytest.mark.slow
def test_replace_add_and_refusals_offline(identified, tmp_path):
    path = tmp_path / 'map.yaml'
    path.write_text(identified['map'].read_text())
    base = ['--from', str(identified['samples']), '--max-modes', '1', '--map', str(path),
            '--pose-joints', 'shoulder', 'elbow']
    code, out, err = offline(*base, '--pose', '0.3004', '-0.2')     # within 1e-3: replaced
    assert code == 0, err
    assert 'point 1 replaced at pose [0.3004, -0.2] (1 point(s))' in out
    code, out, err = offline(*base, '--pose', '0.8', '0.1', '--json')
    assert code == 0, err
    assert 'point 2 added' in err and len(load_map(str(path)).points) == 2
    before = path.read_text()
    for extra, words in ((['--pose', '0.5'], '--pose has 1 value(s) for 2 joint(s)'),
                         (['--pose-joints', 'elbow', 'shoulder', '--pose', '1', '2'],
                          'differ from the map'),
                         ([], '--map needs the pose')):
        args = base[:-3] + extra if extra[:1] == ['--pose-joints'] else base + extra
        code, out, err = offline(*args)
        lines = err.strip().splitlines()
        assert code == 1 and len(lines) == 1 and words in lines[0], (args, err)
    # a map of two modes refuses a one-mode point
    doc = yaml.safe_load(before)
    for p in doc['points']:
        p['modes'].append({'frequency_hz': 40.0, 'zeta': 0.01})
    path.write_text(yaml.safe_dump(doc))
    two = path.read_text()
    code, out, err = offline(*base, '--pose', '2', '2')
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1, err
    assert '1 mode(s) identified, the map has 2' in lines[0]
    assert path.read_text() == two
