# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The nodes as the real ``ros2`` command line sees them.

The nodes as the real ``ros2`` command line sees them (skipped where no
``ros2`` is on PATH or in this environment's bin directory).

Both nodes run as ``ros2 run`` starts them (separate processes); the test
drives them with ``ros2 param set/get/describe/dump/load`` (``--no-daemon``,
so nothing outlives the test) and reads the design through the node's
``~/describe`` service:

* ``ros2 param dump`` lists every parameter with its value, and that file
  given back with ``--params-file`` at start, or with ``ros2 param load``,
  reproduces the same design (``~/describe`` equal, the same dump);
* ``ros2 param set /zshaper omega_n 30`` is accepted as the double 30.0
  (``ros2 param get`` says so), a string or a bool is refused with the
  reason, ``ros2 param describe`` still reports the double and its range.
"""
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest
from rostest_util import ParamClient, start_executable, stop_process
from std_srvs.srv import Trigger
import yaml

from zshaper_ros.core.params import PLANT, SHAPER

ROS2 = shutil.which('ros2') or (str(Path(sys.executable).parent / 'ros2')
                                if (Path(sys.executable).parent / 'ros2').exists() else None)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(ROS2 is None, reason='the ros2 command line is not installed')]
#: declared by every rclpy node
ROS_OWN = {'use_sim_time', 'start_type_description_service'}


def ros2(*args, check=True, timeout=60):
    """Run ``ros2 args...`` (``--no-daemon``); the completed process."""
    verb = list(args[:2])
    cmd = [ROS2, *verb, '--no-daemon', '--timeout', '5', *args[2:]]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, PYTHONUNBUFFERED='1'))
    if check:
        assert r.returncode == 0, (cmd, r.stdout, r.stderr)
    return r


class Node:
    """A node process in namespace ``ns`` and its parameter client."""

    def __init__(self, ros, executable, ns, name, ros_args=()):
        self.ros, self.ns, self.fqn = ros, ns, f'{ns}/{name}'
        self.proc = start_executable(executable, ros_args=['-r', f'__ns:={ns}', *ros_args])
        self.params = ParamClient(ros, self.fqn)
        self.params.list_parameters()   # waits until the parameter services answer

    def describe(self) -> dict:
        client = self.ros.node.create_client(Trigger, f'{self.fqn}/describe')
        try:
            return json.loads(self.ros.call(client, Trigger.Request()).message)
        finally:
            self.ros.node.destroy_client(client)

    def dump(self, path: Path) -> dict:
        """``ros2 param dump`` into ``path``; its parameters."""
        out = ros2('param', 'dump', self.fqn).stdout
        path.write_text(out)
        return yaml.safe_load(out)[self.fqn]['ros__parameters']

    def stop(self):
        code, out, err = stop_process(self.proc)
        assert code == 0, (code, out, err)


def test_set_get_describe_with_integer_literals(ros):
    n = Node(ros, 'shaper_node', '/cli_set', 'zshaper')
    try:
        r = ros2('param', 'set', n.fqn, 'omega_n', '30')
        assert 'successful' in r.stdout, r.stdout + r.stderr
        assert ros2('param', 'get', n.fqn, 'omega_n').stdout.strip() == 'Double value is: 30.0'
        assert 'successful' in ros2('param', 'set', n.fqn, 'rate_hz', '1000').stdout
        assert 'successful' in ros2('param', 'set', n.fqn, 'extra_omega_n', '[60, 70]').stdout
        assert list(n.params.get(['extra_omega_n'])['extra_omega_n']) == [60.0, 70.0]
        d = n.describe()
        assert [m['omega_n'] for m in d['modes']] == [30.0, 60.0, 70.0] and d['rate_hz'] == 1000.0
        for bad in ('fast', 'true'):
            r = ros2('param', 'set', n.fqn, 'omega_n', bad, check=False)
            assert 'failed' in r.stdout + r.stderr and 'type' in (r.stdout + r.stderr).lower()
        assert n.params.get(['omega_n']) == {'omega_n': 30.0}
        out = ros2('param', 'describe', n.fqn, 'omega_n').stdout
        assert 'Type: double' in out and 'Min value: 0.1' in out and 'Max value: 100000.0' in out
    finally:
        n.stop()


def test_shaper_dump_then_params_file_or_load_reproduce_the_design(ros, tmp_path):
    a = Node(ros, 'shaper_node', '/cli_rt', 'zshaper',
             ['-p', 'streams:=[arm, base]', '-p', 'arm.message_type:=sensor_msgs/msg/JointState',
              '-p', 'base.output:=base/cmd_vel', '-p', 'extra_omega_n:=[62.0]',
              '-p', 'extra_zeta:=[0.02]', '-p', 'rate_hz:=800'])
    try:
        assert a.params.set_atomically({'omega_n': 31.0, 'humps': 3, 'vtol': 0.08}).successful
        saved = a.dump(tmp_path / 'zshaper.params')
        want = a.describe()
    finally:
        a.stop()
    declared = {p.name for p in SHAPER} | ROS_OWN | {
        'arm.message_type', 'arm.input', 'arm.output',
        'base.message_type', 'base.input', 'base.output'}
    flat = {}
    for k, v in saved.items():   # ros2 param dump nests dotted names
        if isinstance(v, dict):
            flat.update({f'{k}.{kk}': vv for kk, vv in v.items()})
        else:
            flat[k] = v
    assert set(flat) == declared
    assert flat['omega_n'] == 31.0 and flat['extra_zeta'] == [0.02] and flat['humps'] == 3
    # the same node again, from the dumped file
    b = Node(ros, 'shaper_node', '/cli_rt', 'zshaper',
             ['--params-file', str(tmp_path / 'zshaper.params')])
    try:
        assert b.describe() == want
        assert b.dump(tmp_path / 'again.params') == saved
    finally:
        b.stop()
    # a node with the defaults, then ros2 param load (read-only ones are refused)
    c = Node(ros, 'shaper_node', '/cli_load', 'zshaper')
    try:
        r = ros2('param', 'load', c.fqn, str(tmp_path / 'zshaper.params'))
        for name in ('omega_n', 'humps', 'extra_omega_n', 'extra_zeta', 'rate_hz'):
            assert f'Set parameter {name} successful' in r.stdout, r.stdout + r.stderr
        assert c.describe() == want
    finally:
        c.stop()


def test_plant_dump_then_params_file_reproduces_it(ros, tmp_path):
    a = Node(ros, 'plant_node', '/cli_plant', 'plant',
             ['-p', 'mass:=2', '-p', 'rate_hz:=1000', '-p', 'lockstep_timeout:=3'])
    try:
        assert 'successful' in ros2('param', 'set', a.fqn, 'stiffness', '700').stdout
        saved = a.dump(tmp_path / 'plant.params')
    finally:
        a.stop()
    assert set(saved) == {p.name for p in PLANT} | ROS_OWN
    assert saved['stiffness'] == 700.0 and saved['rate_hz'] == 1000.0 and saved['mass'] == 2.0
    b = Node(ros, 'plant_node', '/cli_plant', 'plant',
             ['--params-file', str(tmp_path / 'plant.params')])
    try:
        assert b.dump(tmp_path / 'again.params') == saved
    finally:
        b.stop()
