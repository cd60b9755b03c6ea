# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper demo --map --map-fast`` as a user runs it: the map it writes and its table.

Expectations from first principles: the plant's mode at pose x is
sqrt((k + slope x) / m); the identified map points must be that mode at their
poses; the scheduled shaper must leave at most V at a move's target that is a
map point, and the fixed one (designed at pose 0) more than V at pose 1,
where the mode is 50 % higher.
"""
import json
import math
import os
import subprocess

import pytest

from rostest_util import executable_path
from zshaper_ros.core.mode_map import load_map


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
    assert rows[1.0]['fixed_percent'] > 2 * vtol
    assert rows[1.0]['scheduled_percent'] <= vtol
    assert rows[0.5]['scheduled_percent'] < rows[0.5]['fixed_percent']
    assert out['modes_published'] > 2
