# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The package's ROS harness, used by the demo rig and every integration test.

Waiting that runs out names what it waited for, a refused parameter names the node and the
reason, and leaving the harness tears everything down.
"""
import pytest
from rclpy.parameter import Parameter
from zshaper_ros.ros.harness import ParamClient, RosHarness
from zshaper_ros.ros.shaper_node import ShaperNode


def test_spin_until_returns_the_value_or_names_what_it_waited_for():
    with RosHarness('harness_test') as ros:
        assert ros.spin_until(lambda: 42, 0.1) == 42
        with pytest.raises(TimeoutError, match='the impossible'):
            ros.spin_until(lambda: False, 0.05, 'the impossible')


def test_parameters_set_and_refused_through_the_services():
    with RosHarness('harness_test2', namespace='/t_harness') as ros:
        node = ros.add(ShaperNode(namespace='/t_harness', context=ros.context,
                                  parameter_overrides=[Parameter('shaper', value='zv')]))
        params = ParamClient(ros, node.get_fully_qualified_name())
        params.set_or_raise({'omega_n': 20.0})
        assert params.get(['omega_n']) == {'omega_n': 20.0}
        with pytest.raises(ValueError, match=r'/t_harness/zshaper refused humps: '):
            params.set_or_raise({'humps': 0})
        assert params.get(['humps'])['humps'] != 0
        context = ros.context
    assert not context.ok()          # the context is shut down on leaving
