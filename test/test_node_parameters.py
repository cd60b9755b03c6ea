# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What ROS's parameter tools see of both nodes.

What ROS's parameter tools see of both nodes, through the parameter
services the ``ros2 param`` command line uses (these always run; the same
with the real command line is in test_ros2_cli.py):

* every parameter has a value from its declaration on (GetParameters of all
  names at once answers every one: rclpy answers nothing at all when one
  name has no value), so saving all parameters and giving them back, with
  ``--params-file`` at start or through SetParameters, reproduces the design;
* an integer literal for a double parameter is the double it means, through
  SetParameters, SetParametersAtomically and parameters files, for every
  double parameter of both nodes; a string or a bool is refused with the
  reason, and the descriptors still say double with the range.
"""
import contextlib
import json
import math

import pytest
from rcl_interfaces.msg import ParameterType
from rostest_util import ParamClient
from std_srvs.srv import Trigger
import yaml

from zshaper_ros.core.params import PLANT, SHAPER
from zshaper_ros.ros.plant_node import PlantNode
from zshaper_ros.ros.shaper_node import ShaperNode

NODES = {'shaper': (ShaperNode, SHAPER, 'zshaper'), 'plant': (PlantNode, PLANT, 'plant')}


def start(ros, kind, ns, params_file=None, overrides=()):
    cls, _, name = NODES[kind]
    args = ['--ros-args', '--params-file', str(params_file)] if params_file else None
    node = ros.add(cls(namespace=ns, context=ros.context, cli_args=args,
                       parameter_overrides=list(overrides)))
    return node, ParamClient(ros, f'{ns}/{name}')


@contextlib.contextmanager
def running(ros, kind, ns, params_file=None, overrides=()):
    """:func:`start`, then remove the node again."""
    node, client = start(ros, kind, ns, params_file, overrides)
    try:
        yield node, client
    finally:
        ros.remove(node)


def dump(client) -> dict:
    """All parameters at once, as ``ros2 param dump`` reads them."""
    names = client.list_parameters()
    values = client.get(names)
    assert set(values) == set(names)
    return {n: (list(v) if isinstance(v, (list, tuple)) or hasattr(v, 'tolist') else v)
            for n, v in values.items()}


def describe(ros, ns):
    client = ros.node.create_client(Trigger, f'{ns}/zshaper/describe')
    try:
        return json.loads(ros.call(client, Trigger.Request()).message)
    finally:
        ros.node.destroy_client(client)


def int_in_range(p):
    """Return an integer inside the parameter's range (None if there is none)."""
    lo, hi = p.limits
    k = math.ceil(lo) if p.default < 1 else int(p.default)
    k = min(max(k, math.ceil(lo)), math.floor(hi))
    return k if lo <= k <= hi else None


@pytest.mark.parametrize('kind', list(NODES))
def test_get_parameters_of_all_names_answers_every_one(ros, kind, tmp_path):
    with running(ros, kind, f'/np_all_{kind}') as (node, client):
        values = dump(client)
        table = NODES[kind][1]
        for p in table:
            assert p.name in values, p.name
            if p.is_array:
                assert values[p.name] == list(p.default) == []
                d = client.describe([p.name])[p.name]
                assert d.type in (ParameterType.PARAMETER_DOUBLE_ARRAY,
                                  ParameterType.PARAMETER_STRING_ARRAY)
            else:
                assert values[p.name] == p.default, p.name


@pytest.mark.parametrize('kind', list(NODES))
def test_integer_literals_are_the_doubles_they_mean(ros, kind):
    with running(ros, kind, f'/np_int_{kind}') as (node, client):
        doubles = [p for p in NODES[kind][1] if p.kind == 'double' and not p.read_only]
        assert doubles
        for p in doubles:
            k = int_in_range(p)
            if k is None:  # no integer in range (vtol): refused for the range, not the type
                r = client.set_parameters({p.name: 0})[0]
                assert not r.successful and 'type' not in r.reason.lower(), r.reason
                assert 'range' in r.reason.lower() or '[' in r.reason, r.reason
                continue
            r = client.set_parameters({p.name: k})[0]
            assert r.successful, (p.name, r.reason)
            got = client.get([p.name])[p.name]
            assert isinstance(got, float) and got == float(k), p.name
            a = client.set_atomically({p.name: k})
            assert a.successful, (p.name, a.reason)
        # several at once, and an array of integers for a double array
        if kind == 'shaper':
            a = client.set_atomically({'omega_n': 30, 'rate_hz': 1000, 'extra_omega_n': [60, 70],
                                       'extra_zeta': [0, 0]})
            assert a.successful, a.reason
            got = client.get(['omega_n', 'rate_hz', 'extra_omega_n', 'extra_zeta'])
            assert got['omega_n'] == 30.0 and isinstance(got['rate_hz'], float)
            assert list(got['extra_omega_n']) == [60.0, 70.0]
            assert all(isinstance(v, float) for v in got['extra_zeta'])
            d = describe(ros, f'/np_int_{kind}')
            assert d['rate_hz'] == 1000.0 and len(d['modes']) == 3
            assert client.set_parameters({'extra_zeta': []})[0].successful   # [] of any type
            assert client.set_parameters({'extra_omega_n': []})[0].successful
            assert len(describe(ros, f'/np_int_{kind}')['modes']) == 1


@pytest.mark.parametrize('kind', list(NODES))
def test_strings_and_bools_for_numbers_are_refused_with_a_reason(ros, kind):
    with running(ros, kind, f'/np_bad_{kind}') as (node, client):
        before = dump(client)
        for p in NODES[kind][1]:
            if p.kind not in ('double', 'integer') or p.read_only:
                continue
            for bad in ('30', True):
                r = client.set_parameters({p.name: bad})[0]
                assert not r.successful and 'type' in r.reason.lower(), (p.name, bad, r.reason)
                a = client.set_atomically({p.name: bad})
                assert not a.successful and a.reason, (p.name, bad)
            d = client.describe([p.name])[p.name]
            want = (ParameterType.PARAMETER_DOUBLE if p.kind == 'double'
                    else ParameterType.PARAMETER_INTEGER)
            assert d.type == want, p.name
            bounds = d.floating_point_range if p.kind == 'double' else d.integer_range
            assert (bounds[0].from_value, bounds[0].to_value) == tuple(p.limits), p.name
        assert dump(client) == before


def test_parameters_file_with_integer_literals(ros, tmp_path):
    f = tmp_path / 'ints.params'
    f.write_text(yaml.safe_dump({
        '/np_file/zshaper': {'ros__parameters': {
            'omega_n': 30, 'rate_hz': 1000, 'zeta': 0, 'catch_up': 1, 'diagnostics_period': 2,
            'extra_omega_n': [60], 'extra_zeta': []}},
        '/np_file/plant': {'ros__parameters': {
            'mass': 2, 'stiffness': 700, 'damping': 1, 'rate_hz': 1000, 'idle_period': 1,
            'lockstep_timeout': 3}}}))
    shaper, sc = start(ros, 'shaper', '/np_file', f)
    plant, pc = start(ros, 'plant', '/np_file', f)
    try:
        got = sc.get(['omega_n', 'rate_hz', 'zeta', 'catch_up', 'diagnostics_period',
                      'extra_omega_n', 'extra_zeta'])
        assert got['omega_n'] == 30.0 and got['rate_hz'] == 1000.0
        assert all(isinstance(got[n], float) for n in ('omega_n', 'rate_hz', 'zeta',
                                                       'catch_up', 'diagnostics_period'))
        assert list(got['extra_omega_n']) == [60.0] and list(got['extra_zeta']) == []
        assert shaper.plan.config['rate_hz'] == 1000.0 and len(shaper.plan.shaper.modes) == 2
        assert shaper.schedule.catch_up_ticks == 1000
        doubles = [p.name for p in PLANT if p.kind == 'double']
        got = pc.get(doubles)
        given = {'mass': 2.0, 'stiffness': 700.0, 'damping': 1.0, 'rate_hz': 1000.0,
                 'idle_period': 1.0, 'lockstep_timeout': 3.0}
        assert got == {n: given.get(n, p.default) for p in PLANT for n in [p.name]
                       if n in doubles}
        assert all(isinstance(v, float) for v in got.values())
        assert plant.plant.params.stiffness == 700.0 and plant.rate_hz == 1000.0
    finally:
        ros.remove(shaper)
        ros.remove(plant)


def test_all_parameters_saved_and_given_back_reproduce_the_design(ros, tmp_path):
    """
    Check that all parameters saved and given back reproduce the design.

    Save every parameter (GetParameters of all names), start a node from
    that file, and load it into a third through SetParameters (what ``ros2
    param dump``, ``--params-file`` and ``ros2 param load`` do).
    """
    from rclpy.parameter import Parameter
    node, client = start(ros, 'shaper', '/np_rt_a', overrides=[
        Parameter('streams', value=['arm', 'base']),
        Parameter('arm.message_type', value='sensor_msgs/msg/JointState'),
        Parameter('base.output', value='base/cmd_vel')])
    try:
        for change in ({'omega_n': 30.5, 'humps': 3, 'vtol': 0.08},
                       {'extra_omega_n': [62.0], 'extra_zeta': [0.02]},
                       {'rate_hz': 800.0, 'shaper': 'ei', 'zeta': 0.05}):
            assert client.set_atomically(change).successful
        saved = dump(client)
        want = describe(ros, '/np_rt_a')
    finally:
        ros.remove(node)
    assert saved['arm.message_type'] == 'sensor_msgs/msg/JointState'
    assert saved['base.output'] == 'base/cmd_vel' and saved['extra_zeta'] == [0.02]
    f = tmp_path / 'saved.params'
    f.write_text(yaml.safe_dump({'/np_rt_b/zshaper': {'ros__parameters': saved}}))
    b, bc = start(ros, 'shaper', '/np_rt_b', f)
    try:
        assert describe(ros, '/np_rt_b') == want
        assert dump(bc) == saved
        assert [(s.name, s.type_name, s.pub.topic_name) for s in b.streams] == [
            ('arm', 'sensor_msgs/msg/JointState', '/np_rt_b/arm/output'),
            ('base', 'std_msgs/msg/Float64MultiArray', '/np_rt_b/base/cmd_vel')]
    finally:
        ros.remove(b)
    c, cc = start(ros, 'shaper', '/np_rt_c')
    try:
        names = sorted(set(saved) & set(cc.list_parameters()))   # a dump's order
        described = cc.describe(names)
        for n in names:   # one at a time, in order, as ros2 param load sets them
            if not described[n].read_only:
                r = cc.set_parameters({n: saved[n]})[0]
                assert r.successful, (n, r.reason)
        assert describe(ros, '/np_rt_c') == want
    finally:
        ros.remove(c)
