# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Test-wide settings: DDS on loopback, a domain of the run's own, the repository on the path.

They hold even when pytest is started directly rather than through scripts/test.sh; the
repository root on the import path lets tests use the benchmarks' helpers.
"""
import os
import sys

import pytest
from zshaper_ros.ros.loopback import ensure_loopback_env

ensure_loopback_env(force=True)
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))


@pytest.fixture(scope='module')
def ros(request):
    """
    Give each test module one ROS harness, shut down after its last test.

    One ROS harness per test module (its own context, executor and helper
    node, named after the module), shut down after the module's last test.
    """
    from rostest_util import RosHarness
    harness = RosHarness(request.module.__name__.rpartition('.')[2])
    yield harness
    harness.shutdown()


def pytest_collection_modifyitems(config, items):
    """Mark every test that uses the ``ros`` harness ``ros`` (it starts nodes)."""
    for item in items:
        if 'ros' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.ros)
