# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The scheduled-modes state and its retune-placement policy, without ROS.

The cost a retune of each kind took is what the policy reads
(``BackgroundRetuner.fits``); the tests replace it by a fixed answer so the
placement does not depend on how fast the machine is.
"""
import math
import time

import numpy as np
import pytest

from zshaper_ros.core.design import design_modes
from zshaper_ros.core.limits import OMEGA_N, ZETA
from zshaper_ros.core.modes import HERE, INLINE_SHARE, LATER, ModeScheduler, THREAD
from zshaper_ros.core.realize import realize
from zshaper_ros.core.retune import Family

W = 2 * math.pi
RATE = 100.0
FAMILY = Family('ei', 0.05, 2, 1, RATE)
PARAMS = [(W * 4.0, 0.0)]


@pytest.fixture
def sched():
    s = ModeScheduler(FAMILY, PARAMS)
    yield s
    s.close()


def offer(s, modes, rate=RATE):
    return s.offer([v for m in modes for v in m], rate, OMEGA_N, ZETA)


def finish(s):
    """Wait for the retuner's thread; return the retune switched in (or None)."""
    assert s.retuner.wait_idle(10.0)
    return s.take_ready()


def taps(modes, family=FAMILY):
    return realize(design_modes(family.shaper, [w for w, _ in modes], [z for _, z in modes],
                                vtol=family.vtol, humps=family.humps,
                                derivatives=family.derivatives), family.rate_hz).taps


def cost_limit(monkeypatch, s, cost_s):
    """Make every retune "cost" ``cost_s``: it fits a budget of at least that."""
    monkeypatch.setattr(s.retuner, 'fits', lambda modes, budget: budget >= cost_s)


def test_a_message_is_validated_counted_and_waits(sched):
    assert sched.source == 'parameters' and sched.in_force == PARAMS
    assert not sched.offer([float('nan'), 0.0], RATE, OMEGA_N, ZETA)
    assert not offer(sched, [(W * 60.0, 0.0)])                      # above Nyquist at 100 Hz
    assert sched.rejected == 2 and 'Nyquist' in sched.reason and sched.received == 0
    assert offer(sched, [(W * 5.0, 0.0)]) and sched.waiting == ((W * 5.0, 0.0),)
    assert not offer(sched, [(W * 5.0, 0.0)])                       # the newest again
    assert sched.repeated == 1 and sched.received == 2
    assert offer(sched, [(W * 6.0, 0.0)]) and sched.superseded == 1


def test_placement_follows_the_budget_of_a_period(sched, monkeypatch):
    """
    Place a retune by the budget of a period.

    Before a tick's outputs a retune gets three quarters of a period less
    the time since the deadline, after them one period more; under a timer
    (no period) always the retuner's thread.
    """
    period = 1.0 / RATE
    modes = ((W * 5.0, 0.0),)
    cost_limit(monkeypatch, sched, 0.5 * period)
    assert sched.place(modes, period, 0.0, before_outputs=True) == HERE
    assert sched.place(modes, period, 0.3 * period, before_outputs=True) == LATER
    assert sched.place(modes, period, 0.3 * period) == HERE
    assert sched.place(modes, period, (1.0 + INLINE_SHARE) * period) == THREAD
    assert sched.place(modes, None, 0.0, before_outputs=True) == THREAD
    cost_limit(monkeypatch, sched, 2.0 * period)                  # never fits
    assert sched.place(modes, period, 0.0, before_outputs=True) == LATER
    assert sched.place(modes, period, 0.0) == THREAD


@pytest.mark.parametrize('cost, where', [(0.1, 'before'), (1.2, 'after'), (5.0, 'thread')])
def test_a_retune_is_made_where_it_fits_and_switched_in_once(sched, monkeypatch, cost, where):
    period = 1.0 / RATE
    cost_limit(monkeypatch, sched, cost * period)
    offer(sched, [(W * 5.0, 0.0)])
    deadline = time.monotonic_ns()
    sched.retune(period, deadline, before_outputs=True)
    assert (sched.take_ready() is not None) == (where == 'before')
    sched.retune(period, deadline)                   # after the outputs
    done = sched.take_ready() if where != 'thread' else finish(sched)
    if where == 'before':
        assert done is None and sched.applied == 1
    else:
        assert done is not None and sched.applied == 1
    assert sched.retuned_here == (where != 'thread')
    assert sched.source == 'scheduled' and sched.in_force == [(W * 5.0, 0.0)]
    assert sched.waiting is None and sched.take_ready() is None


def test_a_failed_retune_is_rejected_and_the_modes_in_force_stay_the_newest(sched):
    offer(sched, [(W * 5.0, 0.0)])
    sched.retune()
    assert finish(sched).modes == ((W * 5.0, 0.0),)
    offer(sched, [(W * 45.0, 0.0)])                   # below Nyquist, its upper zero is not
    sched.retune()
    assert finish(sched) is None
    assert sched.rejected == 1 and 'too low' in sched.reason
    assert sched.newest == ((W * 5.0, 0.0),) and sched.in_force == [(W * 5.0, 0.0)]
    assert not offer(sched, [(W * 5.0, 0.0)])         # so these are a repeat


def test_modes_taken_during_a_redesign_are_neither_lost_nor_rolled_back(sched):
    """
    Keep modes taken during a re-design.

    A re-design plans from a snapshot; modes taken before it is put in
    force stay the newest and are retuned in the new family.
    """
    offer(sched, [(W * 5.0, 0.0)])
    sched.retune()
    finish(sched)
    start = sched.snapshot()
    new = Family('ei', 0.05, 3, 1, RATE)
    shaper, _ = sched.design(new, start.newest)       # what the re-design plans
    assert offer(sched, [(W * 6.0, 0.0)])             # meanwhile
    sched.redesigned(new, 'scheduled', start.newest, PARAMS, start)
    assert sched.in_force == [(W * 5.0, 0.0)] and sched.newest == ((W * 6.0, 0.0),)
    sched.retune()
    done = finish(sched)
    assert done.modes == ((W * 6.0, 0.0),) and sched.in_force == [(W * 6.0, 0.0)]
    np.testing.assert_allclose(done.taps.taps, taps(done.modes, new), atol=1e-9)


def test_a_mode_parameter_makes_the_parameters_the_design_again(sched):
    offer(sched, [(W * 5.0, 0.0)])
    sched.retune()
    finish(sched)
    start = sched.snapshot()
    sched.redesigned(FAMILY, 'parameters', None, [(30.0, 0.0)], start, mode_change=True)
    assert sched.source == 'parameters' and sched.newest is None
    assert sched.in_force == [(30.0, 0.0)]
    assert offer(sched, [(W * 5.0, 0.0)])            # scheduled again: not a repeat


def test_modes_waiting_before_a_redesign_of_other_parameters_are_not_lost(sched):
    """
    Keep modes not in force yet when another design parameter changes.

    They are retuned in the new family; a change of the mode parameters,
    newer than them, makes the parameters the design.
    """
    new = Family('ei', 0.05, 3, 1, RATE)
    offer(sched, [(W * 5.0, 0.0)])
    sched.redesigned(new, 'parameters', None, PARAMS, sched.snapshot())
    assert sched.waiting == ((W * 5.0, 0.0),) and sched.newest == ((W * 5.0, 0.0),)
    sched.retune()
    done = finish(sched)
    np.testing.assert_allclose(done.taps.taps, taps(done.modes, new), atol=1e-9)
    offer(sched, [(W * 6.0, 0.0)])
    sched.redesigned(new, 'parameters', None, [(30.0, 0.0)], sched.snapshot(),
                     mode_change=True)
    assert sched.waiting is None and sched.newest is None and sched.source == 'parameters'


def test_on_the_ticking_thread_modes_wait_for_an_input_that_needs_them(sched, monkeypatch):
    """
    Let ticks without a new input leave the modes waiting.

    For at most IDLE_RETUNE_S; a tick with one retunes them before its
    outputs.
    """
    from zshaper_ros.core.modes import IDLE_RETUNE_S
    period = 1.0 / RATE
    cost_limit(monkeypatch, sched, 0.0)
    offer(sched, [(W * 5.0, 0.0)])
    sched.retune(period, time.monotonic_ns(), before_outputs=True, needed=False)
    sched.retune(period, time.monotonic_ns(), needed=False)
    assert sched.waiting is not None and sched.take_ready() is None
    sched.retune(period, time.monotonic_ns(), before_outputs=True, needed=True)
    assert sched.take_ready() is not None and sched.retuned_here == 1
    offer(sched, [(W * 6.0, 0.0)])
    idle = 0
    while sched.waiting is not None:
        idle += 1
        sched.retune(period, time.monotonic_ns(), before_outputs=True, needed=False)
    assert idle == round(IDLE_RETUNE_S * RATE)
    assert sched.take_ready().modes == ((W * 6.0, 0.0),)
