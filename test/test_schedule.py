"""The tick schedule and the plant's lockstep watchdog, without ROS."""
import pytest

from zshaper_ros.schedule import LockstepWatchdog, TickSchedule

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
    """A callback 1 us late, then one 1 us early: each lands on its own tick
    (the index is rounded, not truncated), one output each, no overrun."""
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
    assert s.overruns == 3 and s.ticks == 5


def test_a_stall_longer_than_catch_up_skips_the_oldest_ticks():
    s = TickSchedule(RATE, catch_up_s=0.01)          # 5 ticks at 500 Hz
    assert s.catch_up_ticks == 5
    s.on_time(T0)
    out = s.on_time(T0 + 20 * P)
    # six outputs (the latest and the 5 before it); the first advances over the rest
    assert [a for a, _ in out] == [15, 1, 1, 1, 1, 1]
    assert [t for _, t in out] == [T0 + j * P for j in range(15, 21)]
    assert sum(a for a, _ in out) == 20 and s.overruns == 19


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


def test_the_clock_going_back_rebases_the_timeline():
    s = TickSchedule(RATE)
    for i in range(4):
        s.on_time(T0 + i * P)
    assert s.on_time(1_000) == []                    # a simulator restarted
    assert s.on_time(1_000 + P) == [(1, 1_000 + P)]  # its tick 1 on the new timeline
    assert s.overruns == 0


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
