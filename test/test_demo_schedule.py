# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Scheduled modes on a plant whose mode ramps up (4 -> 6 Hz), through the nodes.

Through the demo's lockstep rig (shaper node, plant node, real topics and services): the
modes published on the shaper's ``modes`` topic keep the residual vibration within V at
every point of the ramp; a fixed shaper designed at 4 Hz does not.

Expectations from first principles, as in test_demo: the plant's residual
after a tap-shaped step, relative to the unshaped step's, is the taps'
residual vibration at the plant's mode (``taps_vibration``), so the measured
residual equals what the taps in force predict, and the scheduled taps are
the realization of a design for exactly the plant's mode (V = 0 there, to
the realization's bound).  The continuous 2-hump EI designed at 4 Hz keeps
V <= 5 % only up to about 1.36 x 4 Hz, so at 6 Hz it must exceed V.
"""
import json
import math
import subprocess

import pytest
from rostest_util import executable_path
from zshaper_ros.cli.demo_schedule import format_table, run_schedule, ScheduleConfig
from zshaper_ros.core.analysis import residual_vibration
from zshaper_ros.core.design import design

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

RATE = 250.0


def test_scheduled_modes_keep_the_residual_within_v_along_the_ramp():
    cfg = ScheduleConfig(start_hz=4.0, end_hz=6.0, points=5, rate_hz=RATE, window_s=0.4)
    rows = run_schedule(cfg)
    assert [r['frequency_hz'] for r in rows] == pytest.approx([4.0, 4.5, 5.0, 5.5, 6.0])
    for r in rows:
        w = 2 * math.pi * r['frequency_hz']
        assert r['stiffness'] == pytest.approx(w ** 2)
        for label in ('fixed', 'scheduled'):
            assert r[f'{label}_percent'] == pytest.approx(r[f'{label}_predicted_percent'],
                                                          rel=1e-6, abs=1e-7), (label, r)
        # the scheduled design cancels the plant's mode exactly (to the
        # realization's bound), far within V
        assert r['scheduled_percent'] <= 1e-6, r
        assert r['unshaped_percent'] > 99.0
    # the fixed 4 Hz design leaves more than V at the top of the ramp, as its
    # continuous curve says it must
    fixed = design('ei', 2 * math.pi * 4.0, humps=2)
    v6 = float(residual_vibration(fixed.amplitudes, fixed.times, 2 * math.pi * 6.0))
    assert v6 > 0.05
    assert rows[-1]['fixed_percent'] > 5.0
    assert max(r['fixed_percent'] for r in rows) > 5.0
    assert 'worst over the ramp' in format_table(rows, cfg)


def test_cli_demo_schedule_table_json_and_picture(tmp_path):
    png = tmp_path / 'schedule.png'
    res = subprocess.run([executable_path('zshaper'), 'demo', '--schedule', '--json',
                          '--schedule-points', '2', '--rate-hz', str(RATE), '--window', '0.3',
                          '--plot', str(png), '--quiet'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert [r['frequency_hz'] for r in out['rows']] == pytest.approx([4.0, 6.0])
    assert out['rows'][1]['fixed_percent'] > 5.0 >= out['rows'][1]['scheduled_percent']
    assert png.exists() and png.stat().st_size > 1000
