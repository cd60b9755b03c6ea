# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The tick schedule, the tick thread and the plant's lockstep watchdog, without ROS.

The tick schedule, the tick thread and the plant's lockstep watchdog,
without ROS.
"""
import threading
import time

import numpy as np
import pytest

from zshaper_ros.core.schedule import (InputWatch, LATENESS_KEPT, lateness_us, LockstepWatchdog,
                                       next_deadline, TickSchedule, TickThread)

RATE = 500.0
P = 2_000_000  # one period, ns
T0 = 7_000_000_123  # any start time


def run(schedule, times):
    """Every (advance, stamp) the callbacks at ``times`` publish."""
    return [schedule.on_time(t) for t in times]


def test_on_time_callbacks_publish_one_tick_each():
    s = TickSchedule(RATE, catch_up_s=0.25)
    out = run(s, [T0 + i * P for i in range(5)])
    assert out == [[(1, T0 + i * P)] for i in range(5)]
    assert s.overruns == 0 and s.ticks == 5


def test_jitter_of_a_microsecond_either_way_is_still_one_tick_per_callback():
    """
    Check that a jitter of a microsecond either way is still one tick per callback.

    A callback 1 us late, then one 1 us early: each lands on its own tick
    (the index is rounded, not truncated), one output each, no overrun.
    """
    s = TickSchedule(RATE, catch_up_s=0.25)
    times = [T0, T0 + P + 1_000, T0 + 2 * P - 1_000, T0 + 3 * P + 1_000, T0 + 4 * P - 1_000,
             T0 + 5 * P]
    out = run(s, times)
    assert [len(o) for o in out] == [1] * len(times)
    assert [o[0] for o in out] == [(1, T0 + i * P) for i in range(len(times))]  # own stamps
    assert s.overruns == 0 and s.ticks == len(times)


def test_a_late_callback_publishes_the_ticks_it_missed_oldest_first():
    s = TickSchedule(RATE, catch_up_s=0.25)
    s.on_time(T0)
    assert s.on_time(T0 + 4 * P) == [(1, T0 + j * P) for j in (1, 2, 3, 4)]
    assert s.overruns == 3 and s.ticks == 5 and s.skipped == 0


def test_a_stall_longer_than_catch_up_skips_the_oldest_ticks():
    s = TickSchedule(RATE, catch_up_s=0.01)          # 5 ticks at 500 Hz
    assert s.catch_up_ticks == 5
    s.on_time(T0)
    out = s.on_time(T0 + 20 * P)
    # six outputs (the latest and the 5 before it); the first advances over the rest
    assert [a for a, _ in out] == [15, 1, 1, 1, 1, 1]
    assert [t for _, t in out] == [T0 + j * P for j in range(15, 21)]
    assert sum(a for a, _ in out) == 20 and s.overruns == 19
    assert s.skipped == 14                           # advanced over, never published


def test_no_catch_up_publishes_only_the_latest():
    s = TickSchedule(RATE, catch_up_s=0.0)
    s.on_time(T0)
    assert s.on_time(T0 + 3 * P) == [(3, T0 + 3 * P)]


def test_an_early_callback_publishes_nothing():
    s = TickSchedule(RATE)
    s.on_time(T0)
    assert s.on_time(T0 + P // 3) == []
    assert s.on_time(T0 + P) == [(1, T0 + P)]
    assert s.overruns == 0


@pytest.mark.parametrize('back_to', [1_000, 0, T0 + P])
def test_the_clock_going_back_rebases_the_timeline(back_to):
    """
    Check that the clock going back rebases the timeline.

    A simulator restarted (to 0, to any time, or a few ticks back): the
    callback at the new time is tick 0 of a new timeline and publishes; the
    next ones are its ticks 1, 2, ...: one tick per period on either timeline.
    """
    s = TickSchedule(RATE, catch_up_s=0.25)
    for i in range(4):
        s.on_time(T0 + i * P)
    assert s.on_time(back_to) == [(1, back_to)]
    assert [s.on_time(back_to + i * P) for i in (1, 2)] == [[(1, back_to + P)],
                                                            [(1, back_to + 2 * P)]]
    assert s.overruns == 0 and s.ticks == 7 and s.clock_resets == 1
    assert s.on_time(back_to + 2 * P) == []          # the same time again: nothing due


def test_start_begins_a_new_timeline_at_the_new_rate_and_keeps_the_counts():
    s = TickSchedule(RATE, catch_up_s=0.25)
    s.on_time(T0)
    s.on_time(T0 + 3 * P)
    s.start(RATE / 2)
    assert s.catch_up_ticks == 62 and s.overruns == 2 and s.ticks == 4
    t1 = T0 + 3 * P + 123
    assert s.on_time(t1) == [(1, t1)]
    assert s.on_time(t1 + 2 * P) == [(1, t1 + 2 * P)]


# --------------------------------------------------------------------------
# the plant's lockstep watchdog (wall seconds)

def test_watchdog_before_the_first_command_advances_every_idle_period():
    w = LockstepWatchdog(idle_period=0.05, lockstep_timeout=1.0, now=10.0)
    assert w.check_period() == pytest.approx(0.025)
    assert w.due(10.04, have_command=False) is None
    assert w.due(10.05, have_command=False) == LockstepWatchdog.ADVANCE
    w.advanced(10.05)
    assert w.due(10.09, have_command=False) is None


def test_watchdog_with_commands_republishes_then_advances_after_the_timeout():
    w = LockstepWatchdog(idle_period=0.05, lockstep_timeout=1.0, now=10.0)
    assert w.due(10.01, have_command=True) is None
    assert w.due(10.06, have_command=True) == LockstepWatchdog.PUBLISH
    w.published(10.06)
    assert w.due(10.08, have_command=True) is None
    assert w.due(11.0, have_command=True) == LockstepWatchdog.ADVANCE


def test_watchdog_check_period_follows_the_shorter_time_and_has_a_floor():
    assert LockstepWatchdog(0.2, 0.04, 0.0).check_period() == pytest.approx(0.02)
    assert LockstepWatchdog(1e-4, 1e-3, 0.0).check_period() == pytest.approx(1e-4)


def test_input_watch_age_and_staleness_on_the_node_clock():
    w = InputWatch(timeout_s=0.5)
    assert w.age_s(T0) != w.age_s(T0) and not w.stale(T0)       # NaN before any input
    w.seen(T0)
    assert w.age_s(T0 + 500_000_000) == pytest.approx(0.5) and not w.stale(T0 + 500_000_000)
    assert w.stale(T0 + 500_000_001)
    w.seen(T0 + 600_000_000)
    assert not w.stale(T0 + 700_000_000)
    assert not InputWatch(0.0).stale(T0) and InputWatch(0.0).age_s(T0) != 0.0


def test_input_watch_age_restarts_when_the_clock_goes_back():
    """
    Check that the input watch's age restarts when the clock goes back.

    A simulator reset to before the input's time: the age restarts from
    there (never negative) and grows on the new timeline.
    """
    w = InputWatch(timeout_s=0.5)
    w.seen(T0)
    assert w.age_s(1_000) == 0.0                     # never negative, even before it is told
    w.clock_went_back(1_000)
    assert w.age_s(1_000) == 0.0
    assert w.age_s(1_000 + 300_000_000) == pytest.approx(0.3)
    assert w.stale(1_000 + 600_000_000)
    fresh = InputWatch(0.5)
    fresh.clock_went_back(1_000)                      # no input yet: still none
    assert fresh.last_ns is None


# -- the tick thread ------------------------------------------------------------

def _calls(n, rate=1000.0, tick=None, **kw):
    """
    Run a TickThread at ``rate`` and return it with the late_ns of its calls.

    A TickThread at ``rate``; returns it and the late_ns of its calls,
    once there are ``n`` (waiting up to 20 s, however loaded the machine).
    """
    seen, done = [], threading.Event()

    def record(late_ns):
        seen.append(late_ns)
        if len(seen) >= n:
            done.set()
        if tick is not None:
            tick(late_ns)
    t = TickThread(record, rate, **kw)
    t.start()
    assert done.wait(20.0), f'only {len(seen)} calls'
    return t, seen


def test_tick_thread_calls_with_how_late_it_is_and_stops():
    t, seen = _calls(20)
    t.stop()
    assert not t.alive
    count = len(seen)
    assert all(isinstance(x, int) and x >= 0 for x in seen)
    time.sleep(0.02)
    assert len(seen) == count        # no call after stop()
    t.stop()                          # stopping twice is harmless


def test_tick_thread_keeps_the_lateness_it_passed_to_each_call():
    t, seen = _calls(20)
    t.stop()
    assert list(t.lateness) == seen            # the same numbers, in order
    late = lateness_us(t.lateness)
    v = np.asarray(seen, float) * 1e-3
    assert late['calls'] == len(seen)
    assert late['p50'] == pytest.approx(float(np.percentile(v, 50)))
    assert late['p99'] == pytest.approx(float(np.percentile(v, 99)))
    assert late['max'] == pytest.approx(float(v.max()))
    assert np.isnan(lateness_us(())['p99']) and lateness_us(())['calls'] == 0
    assert t.lateness.maxlen == LATENESS_KEPT


def test_deadlines_are_absolute_and_a_stall_skips_to_the_latest_one_passed():
    period = 1_000_000
    # on time: the next deadline, nothing passed over
    assert next_deadline(5 * period, period, 5 * period + 10) == (6 * period, 0)
    assert next_deadline(5 * period, period, 6 * period - 1) == (6 * period, 0)
    # a call that ended on or after the next deadline, by less than a period:
    # still that deadline (the next call comes at once, late, nothing missed)
    assert next_deadline(5 * period, period, 6 * period) == (6 * period, 0)
    assert next_deadline(5 * period, period, 7 * period - 1) == (6 * period, 0)
    # a stall of more than a period: the latest deadline passed, the ones
    # between passed over (the tick schedule catches them up)
    assert next_deadline(5 * period, period, 7 * period) == (7 * period, 1)
    assert next_deadline(5 * period, period, 8 * period + 500) == (8 * period, 2)


@pytest.mark.parametrize('periods, passed_over', [(1.5, False), (3.5, True)])
def test_a_long_call_is_followed_at_once_and_only_a_stall_passes_over_deadlines(
        periods, passed_over):
    """
    Check that a long call is followed at once and only a stall passes over deadlines.

    A first call that takes 1.5 periods: the next comes at once for its
    own deadline (late by about half a period), none is passed over.  One
    that stalls 3.5 periods passes over deadlines: counted, and the ticks go
    on.
    """
    period_ns = 50_000_000 if not passed_over else 10_000_000
    first = []

    def tick(late_ns):
        if not first:
            first.append(True)
            time.sleep(periods * period_ns * 1e-9)
    t, seen = _calls(4, rate=1e9 / period_ns, tick=tick)
    t.stop()
    assert (t.late >= 1) == passed_over
    assert seen[1] >= 0.4 * period_ns          # the next call at once, late


def test_tick_thread_exceptions_go_to_on_error_and_ticks_go_on():
    errors = []

    def tick(late_ns):
        raise RuntimeError('boom')
    t, seen = _calls(5, tick=tick, on_error=errors.append)
    t.stop()
    assert len(errors) >= 5 and all(str(e) == 'boom' for e in errors)


def test_tick_thread_new_rate_applies_and_bad_rates_are_refused():
    t, seen = _calls(3, rate=1000.0)
    t.set_rate(250.0)
    assert t.rate_hz == pytest.approx(250.0)
    n = len(seen)
    deadline = time.monotonic() + 20.0
    while len(seen) < n + 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    t.stop()
    assert len(seen) >= n + 3
    for bad in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError):
            t.set_rate(bad)
    never = TickThread(lambda late: None, 100.0)
    never.stop()                      # never started: nothing to join
    assert not never.alive


@pytest.mark.parametrize('catch_up_s, rate_hz, ticks', [
    (0.29, 100.0, 29), (0.57, 100.0, 57), (0.58, 100.0, 58), (0.07, 100.0, 7),
    (0.1, 30.0, 3), (0.3, 10.0, 3), (0.25, 200.0, 50)])
def test_catch_up_spans_whole_ticks_even_when_the_product_falls_just_below(
        catch_up_s, rate_hz, ticks):
    """
    Check that catch-up spans whole ticks even when the product falls just below.

    0.29 s x 100 Hz is 28.999999999999996 in floating point: still 29 ticks
    caught up.  A stall of far more publishes that many missed ticks plus the
    latest, each with its own stamp.
    """
    s = TickSchedule(rate_hz, catch_up_s=catch_up_s)
    assert s.catch_up_ticks == ticks
    period = round(1e9 / rate_hz)
    assert len(s.on_time(T0)) == 1
    out = s.on_time(T0 + (ticks + 40) * period)
    assert len(out) == ticks + 1
    assert [t for _, t in out] == [s.stamp_ns(n) for n in range(40, ticks + 41)]
    assert s.skipped == 39 and out[0][0] == 40
