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
    Yield one ROS harness per test module, shut down after its last test.

    Its own context, executor and helper node, named after the module; with
    a test-driven /clock (``ros.clock``) where the module sets
    ``TEST_CLOCK = True``.
    """
    from rostest_util import ClockPublisher, RosHarness
    harness = RosHarness(request.module.__name__.rpartition('.')[2])
    if getattr(request.module, 'TEST_CLOCK', False):
        harness.clock = ClockPublisher(harness)
    yield harness
    harness.shutdown()


def pytest_collection_modifyitems(config, items):
    """Mark every test that uses the ``ros`` harness ``ros`` (it starts nodes)."""
    for item in items:
        if 'ros' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.ros)
