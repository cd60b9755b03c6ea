# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The package uses rclpy's public API only (doc/design.md, "The ROS shell").

A text scan of every module: none of rclpy's internals, and one private
attribute in all, the parameter-override conversion's, in one helper.
"""
import pathlib
import re

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / 'zshaper_ros'

FORBIDDEN = {
    'rclpy.impl': re.compile(r'rclpy\.impl'),
    '_rclpy': re.compile(r'\b_rclpy\b'),
    'take_message': re.compile(r'\btake_message\b'),
    'a hand-made WaitSet': re.compile(r'\bWaitSet\b'),
    'sys.setswitchinterval': re.compile(r'setswitchinterval'),
    "an rclpy entity's handle": re.compile(
        r'\b(self\.)?(sub\w*|node|timer\w*|pub\w*|client\w*|service\w*|context|guard\w*)'
        r'\.handle\b'),
    'an override of Node.subscriptions or waitables':
        re.compile(r'def (subscriptions|waitables)\b'),
}


def _sources():
    return sorted(PACKAGE.rglob('*.py'))


def test_no_module_uses_rclpy_internals():
    found = [f'{p.relative_to(PACKAGE.parent)}:{i}: {what}'
             for p in _sources()
             for i, line in enumerate(p.read_text().splitlines(), 1)
             for what, pattern in FORBIDDEN.items() if pattern.search(line)]
    assert not found, '\n'.join(found)


def test_the_one_private_attribute_is_the_parameter_overrides():
    private = re.compile(r'\bnode\._[a-z]\w*')
    found = [(p.name, m.group(0)) for p in _sources()
             for m in private.finditer(p.read_text())]
    assert found == [('ros_common.py', 'node._parameter_overrides')], found


def test_the_nodes_publishers_are_made_by_the_one_helper():
    """Check that every publisher of the shell comes from ``ros_common.create_publisher``."""
    made = re.compile(r'\b(node|self|self\.node)\.create_publisher\(')
    found = [p.name for p in sorted((PACKAGE / 'ros').glob('*.py'))
             for line in p.read_text().splitlines() if made.search(line)]
    assert found == ['ros_common.py'], found
