# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper demo --moveit``: a MoveIt-like client, the proxy and the simulated controller.

Run as the command line runs it, off the design frequency (k = 800 N/m: 4.5
Hz for a shaper designed at 4 Hz).  Expectation from first principles: the
residual a shaped command leaves is the unshaped one's times the shaper's
sensitivity V at the mode (the convolution multiplies the residual's phasor
by sum A_i exp(-s t_i)); the trajectory is shaped exactly, so the measured
ratio is V up to the controller-rate sampling and the interpolation
tolerance.  The undamped unshaped payload never comes within the stopped
velocity tolerance, so MoveIt's client times out; the shaped one succeeds.
"""
import pytest

from rostest_util import check_demo_rows, check_picture, run_zshaper_demo

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

pytest.importorskip('control_msgs.action', reason='control_msgs is not installed '
                    '(ros-jazzy-control-msgs)')


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    return run_zshaper_demo('--moveit', tmp_path_factory.mktemp('demo') / 'moveit.png')


@pytest.mark.slow
@pytest.mark.ros
def test_each_joint_keeps_what_the_sensitivity_curve_promises(result):
    out, _ = result
    check_demo_rows(out['rows'], 'promised_percent', rel=0.03)
    assert out['unshaped_result'].startswith('TIMED_OUT')
    assert out['shaped_result'] == 'SUCCEEDED SUCCESSFUL'
    assert out['added_s'] == pytest.approx(0.375, abs=0.002)   # 2-hump EI: 1.5 periods


@pytest.mark.slow
@pytest.mark.ros
def test_the_picture_is_drawn(result):
    check_picture(result[1])
