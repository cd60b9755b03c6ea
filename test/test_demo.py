# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Test ``zshaper demo``: the shaper and plant nodes in lockstep.

The shaper node and the plant node run in lockstep, through real topics and
parameter services.  Expectations come from first principles: the plant's
residual after a tap-shaped step, relative to the unshaped step's, is exactly
the taps' residual vibration at the mode, and the paper's claim (V <= 5 % over
632 ... 1068 N/m) is checked on the measurement with the margin realization at
the controller rate may add.  doc/design.md ("The demos") derives the bounds.
"""
import json
import math
import subprocess

import numpy as np
import pytest
from rcl_interfaces.msg import SetParametersResult
from rostest_util import executable_path
from zshaper_ros.cli.demo import DemoConfig, PAPER_STIFFNESS, run_demo, sweep
from zshaper_ros.cli.rigs import LockstepRig, segment
from zshaper_ros.core.analysis import taps_vibration
from zshaper_ros.core.plant import SpringParams, TwoMassPlant
from zshaper_ros.ros.loopback import ensure_loopback_env

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow


def margin(k, rate_hz, mass=1.0):
    """(w dt)^2 for the mode of stiffness k."""
    return (SpringParams(mass, k).omega_n / rate_hz) ** 2


def check_row(row, design, rate_hz, damping=0.0):
    m = margin(row.stiffness, rate_hz)
    taps = np.asarray(design['taps'])
    mode = SpringParams(1.0, row.stiffness, damping)
    predicted = 100 * float(taps_vibration(taps, rate_hz, mode.omega_n, mode.zeta))
    assert row.predicted_percent == pytest.approx(predicted, rel=1e-12)
    assert row.shaped_percent == pytest.approx(predicted, rel=1e-6, abs=1e-9)
    if damping == 0.0:
        assert row.shaped_peak_percent == pytest.approx(predicted, rel=m / 4, abs=1e-6)
        x = mode.omega_n / rate_hz / 2
        assert row.unshaped_percent == pytest.approx(100 * math.sin(x) / x, rel=1e-9)
    nonzero = np.flatnonzero(taps)
    assert row.delay_s == pytest.approx(nonzero[-1] / rate_hz, abs=1e-12)


def test_paper_sweep_through_the_nodes():
    cfg = DemoConfig()                       # the paper's: 2-hump EI, V = 5 %, 4 Hz, 500 Hz
    assert len(cfg.stiffness) >= 5 and min(cfg.stiffness) == 632 and max(cfg.stiffness) == 1068
    rows, design = run_demo(cfg)
    assert [r.stiffness for r in rows] == list(PAPER_STIFFNESS)
    for r in rows:
        check_row(r, design, cfg.rate_hz)
        m = margin(r.stiffness, cfg.rate_hz)
        assert r.shaped_percent <= 5.0 * (1 + 1e-6) + 100 * m / 8, r
        assert r.unshaped_percent > 99.0, r
        assert r.frequency_hz == pytest.approx(math.sqrt(r.stiffness) / (2 * math.pi))
    # the sweep spans +30 % in frequency
    assert rows[-1].frequency_hz / rows[0].frequency_hz == pytest.approx(1.3, abs=0.005)


def _moves(rows):
    """
    Return the command and payload of every move from its first tick of motion.

    Command and payload of every move from its first tick of motion (when
    the driver publishes a move depends on wall time - service calls while
    the loop runs - so absolute simulated times are not compared).
    """
    out = []
    for r in rows:
        for name in ('unshaped', 'shaped'):
            rec = r.records[name]
            out.append((rec.end - rec.start, rec.command[rec.start:], rec.payload[rec.start:]))
    return out


def test_lockstep_simulation_is_deterministic():
    cfg = DemoConfig(stiffness=(850.0,), window_s=0.3)    # JointState, the demo's default
    first, _ = run_demo(cfg)
    second, _ = run_demo(cfg)
    for (n1, c1, p1), (n2, c2, p2) in zip(_moves(first), _moves(second)):
        assert n1 == n2
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_array_equal(p1, p2)
    assert [r.as_dict() for r in first] == [r.as_dict() for r in second]


def test_live_changes_of_shaper_and_stiffness_during_a_run():
    """
    Change the shaper and the stiffness between moves in one rig.

    One rig; the shaper is re-designed and the stiffness changed through
    SetParameters between moves; every move matches its own taps.
    """
    ensure_loopback_env()
    ei = DemoConfig(stiffness=(741.0,), window_s=0.3)
    plant = {'stiffness': 632.0, 'rate_hz': ei.rate_hz}
    with LockstepRig(ei.shaper_params(), plant, ei.message_type, namespace='/live_demo') as rig:
        rig.start(0.0)
        rows_ei, design_ei = sweep(rig, ei)
        zv = DemoConfig(shaper='zv', stiffness=(741.0, 959.0), window_s=0.3)
        rows_zv, design_zv = sweep(rig, zv)
        zvd = DemoConfig(shaper='zvd', omega_n=2 * math.pi * 4.6, stiffness=(850.0,),
                         window_s=0.3)
        rows_zvd, design_zvd = sweep(rig, zvd)
        assert rig.plant.plant.params.stiffness == 850.0
        assert rig.shaper.plan.config['shaper'] == 'zvd'
        damped = DemoConfig(zeta=0.04, damping=2.5, stiffness=(741.0, 959.0), window_s=0.3)
        rows_damped, design_damped = sweep(rig, damped)
        assert rig.plant.plant.params.damping == 2.5
        # lockstep: the shaper's timer saw every simulated tick exactly once
        # (one command per period), none skipped
        assert rig.shaper.overruns == 0
        assert rig.plant.steps == len(rig.payloads) and rig.plant.rejected == 0
    for rows, design in ((rows_ei, design_ei), (rows_zv, design_zv), (rows_zvd, design_zvd)):
        for r in rows:
            check_row(r, design, ei.rate_hz)
    for r in rows_damped:
        check_row(r, design_damped, ei.rate_hz, damping=2.5)
    assert design_zv['shaper'] == 'zv' and design_zvd['shaper'] == 'zvd'
    # at 741 N/m (4.33 Hz) ZV, designed at 4 Hz, leaves far more than the EI
    assert rows_zv[0].shaped_percent > 3 * rows_ei[0].shaped_percent
    assert rows_zv[1].shaped_percent > rows_zv[0].shaped_percent


def test_cli_demo_json_and_plot(tmp_path):
    png = tmp_path / 'demo.png'
    res = subprocess.run([executable_path('zshaper'), 'demo', '--json', '--stiffness', '632',
                          '1068', '--window', '0.3', '--plot', str(png)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    rows = out['rows']
    assert [r['stiffness'] for r in rows] == [632.0, 1068.0]
    for r in rows:
        assert set(r) >= {'stiffness', 'frequency_hz', 'unshaped_percent', 'shaped_percent',
                          'delay_s'}
        assert r['shaped_percent'] < 5.0 and r['unshaped_percent'] > 99.0
    assert 'k = 1068 N/m' in res.stderr             # the progress lines
    assert png.stat().st_size > 10_000


def test_cli_demo_refuses_bad_options():
    res = subprocess.run([executable_path('zshaper'), 'demo', '--humps', '0'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and 'humps' in res.stderr


def test_segment_finds_start_and_end():
    cmd = [0, 0, 0.2, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0]
    pay = np.arange(len(cmd), dtype=float)
    rec = segment(cmd, pay, 0.0, 1.0, 100.0)
    assert (rec.start, rec.end) == (2, 5) and rec.transition_s == pytest.approx(0.03)
    assert rec.times()[2] == pytest.approx(0.01)
    assert segment(cmd[:5], pay[:5], 0.0, 1.0, 100.0) is None      # not there yet
    assert segment([0, 0], [0, 0], 0.0, 1.0, 100.0) is None          # not started
    back = segment([1.0, 0.4, 0.0, 0.0], [1.0, 0.9, 0.2, 0.1], 1.0, 0.0, 100.0)
    np.testing.assert_allclose(back.progress(), [0.0, 0.1, 0.8, 0.9])


def test_stiffness_change_in_the_middle_of_a_move_is_exact():
    """
    Change the stiffness in the middle of a move and check the payload exactly.

    Through the real shaper and plant: the payload is exactly the pure
    model's for the recorded commands, the spring changing at the step the
    SetParameters call landed on.
    """
    ensure_loopback_env()
    cfg = DemoConfig(stiffness=(632.0,))
    # a loaded machine may stall the shaper for a second: the plant must not
    # step on without its command, or the record is off by one step
    plant = {'stiffness': 632.0, 'rate_hz': cfg.rate_hz, 'lockstep_timeout': 60.0}
    with LockstepRig(cfg.shaper_params(), plant, cfg.message_type, namespace='/mid') as rig:
        seen = []                      # the plant's step count when the change lands

        def spy(params):
            seen.append(rig.plant.steps)
            return SetParametersResult(successful=True)
        rig.plant.add_on_set_parameters_callback(spy)
        rig.start(0.0)
        n0, origin = rig.command(0.1)
        rig.wait_ticks(80)
        rig.set_parameters('plant', stiffness=1068.0)
        changed_at, = seen
        rec = rig.collect(n0, origin, 0.1, 0.3)
        n = min(len(rig.commands), len(rig.payloads))
        commands, payloads = np.array(rig.commands[:n]), np.array(rig.payloads[:n])
    assert n0 < changed_at < n0 + rec.end           # during the shaped transition
    model = TwoMassPlant()
    first, _ = model.simulate(commands[:changed_at], 1 / cfg.rate_hz)
    model.set_params(stiffness=1068.0)
    rest, _ = model.simulate(commands[changed_at:], 1 / cfg.rate_hz)
    np.testing.assert_array_equal(payloads, np.concatenate((first, rest)))
