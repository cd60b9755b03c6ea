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
import pytest
from rostest_util import check_demo_rows, check_picture, run_zshaper_demo

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    return run_zshaper_demo('--trajectory', tmp_path_factory.mktemp('demo') / 'trajectory.png')


def test_each_joint_keeps_what_the_sensitivity_curve_promises(result):
    out, _ = result
    check_demo_rows(out['rows'], 'predicted_percent', rel=0.02)
    assert out['design']['shaped_end_s'] == pytest.approx(
        out['design']['raw_end_s'] + out['design']['duration_s'], abs=1e-9)


def test_the_picture_is_drawn(result):
    check_picture(result[1])
