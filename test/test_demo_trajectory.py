# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper demo --trajectory``, run as the command line runs it.

A planner-like trajectory through the shaper node's trajectory stream into the plant node.

Expectation from first principles: for a linear mode the residual vibration
left by a shaped command is the unshaped command's times the shaper's
sensitivity V at the mode (the convolution with the impulses multiplies the
residual's phasor by sum A_i exp(-s t_i)); the plant samples the command at
its rate (first-order hold, a factor common to both), so the measured ratio
is V up to that sampling and the 1e-4 interpolation tolerance.
"""
import json
import os
import subprocess

import pytest
from rostest_util import executable_path

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    png = tmp_path_factory.mktemp('demo') / 'trajectory.png'
    cmd = [executable_path('zshaper'), 'demo', '--trajectory', '--stiffness', '800', '--json',
           '--quiet']
    try:
        import matplotlib  # noqa: F401  (the optional extra)
        cmd += ['--plot', str(png)]
    except ImportError:
        png = None
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=os.environ)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), png


def test_each_joint_keeps_what_the_sensitivity_curve_promises(result):
    out, _ = result
    assert len(out['rows']) == 6
    for r in out['rows']:
        assert r['unshaped_percent'] > 0.05                  # the move excites the mode
        assert r['shaped_percent'] == pytest.approx(r['predicted_percent'], rel=0.02), r
    assert out['design']['shaped_end_s'] == pytest.approx(
        out['design']['raw_end_s'] + out['design']['duration_s'], abs=1e-9)


def test_the_picture_is_drawn(result):
    _, png = result
    if png is None:
        pytest.skip('matplotlib is not installed')
    assert png.stat().st_size > 10_000
