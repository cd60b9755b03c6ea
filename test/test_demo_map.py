# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper demo --map --map-fast`` as a user runs it: the map it writes and its table.

Expectations from first principles: the plant's mode at pose x is
sqrt((k + slope x) / m); the identified map points must be that mode at their
poses; the shaper scheduled by the map must leave less than the fixed one
(designed at pose 0) on every move, and at most V of the move (what V allows
a shaped step) on each.
"""
import json
import math
import os
import subprocess

import pytest

from rostest_util import executable_path
from zshaper_ros.core.mode_map import load_map

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow


@pytest.mark.slow
@pytest.mark.ros
def test_demo_map_fast_path(tmp_path):
    path = tmp_path / 'modes.yaml'
    r = subprocess.run([executable_path('zshaper'), 'demo', '--map', '--map-fast', '--quiet',
                        '--json', '--map-file', str(path)], capture_output=True, text=True,
                       timeout=1200, env=dict(os.environ, PYTHONUNBUFFERED='1'))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    cfg = out['config']
    m = load_map(str(path))
    assert [p.pose[0] for p in m.points] == [0.0, 1.0]
    for p in m.points:
        k = cfg['stiffness'] + cfg['stiffness_slope'] * p.pose[0]
        f = math.sqrt(k / cfg['mass']) / (2 * math.pi)
        assert p.modes[0].frequency_hz == pytest.approx(f, rel=0.005)
    rows = {r['target']: r for r in out['rows']}
    assert set(rows) == {1.0, 0.5}
    vtol = 100 * cfg['vtol']
    for row in rows.values():
        assert row['scheduled_percent'] < row['fixed_percent'], row
    assert max(r['scheduled_percent'] for r in rows.values()) <= vtol
    # between the map points the map is the chord of the plant's sqrt(k(x)) curve
    assert rows[0.5]['map_hz'] < rows[0.5]['plant_hz']
    assert out['modes_published'] > 2
