# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Faults, through the installed executables as real processes.

Faults, through real processes: the installed ``shaper_node`` and
``plant_node`` executables started as ``ros2 run`` starts them, killed,
restarted, starved, flooded and given a clock that jumps back.

What holds (the README's "Guarantees" lists the same with measured figures):

* the plant killed (SIGKILL) and restarted mid-move: the shaper publishes
  every tick meanwhile; the new plant starts at rest at its first command;
* the shaper killed (SIGKILL) and restarted: nothing is published before the
  first new input, and the first output *is* that input; from there on the
  output is the FIR of the new inputs (no jump from zero, no stale state);
* the input publisher gone: the output holds the last input exactly, and
  the stream's /diagnostics status reports the input's age and turns WARN
  ("input stale") once it exceeds ``input_timeout``;
* simulation time jumping backwards (a simulator reset): every output is
  finite and inside the input's range, the ticks go on one per period on the
  new timeline (stamped with it), the filter continues without a jump;
* a retune flood (SetParameters back to back for 10 s): every request is
  answered, no tick is lost beyond catch-up, memory stays bounded, the design
  in force at the end is the last one accepted;
* an input flood at 20x the controller rate: the latest value wins (the
  output settles exactly on the last input), no tick is lost beyond
  catch-up, memory stays bounded.

"No tick lost" is read from the output stamps (the tick times): they lie on
the controller-rate grid, and no two consecutive ones are further apart than
the catch-up span; never from wall-clock throughput.  Under a test-driven
/clock the tests wait for each output, so nothing here depends on the speed
of the machine.  Memory is the process's resident set (VmRSS of
/proc/<pid>/status), compared between early and late in the same run.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import tempfile
import time

from benchmarks.soak import rss_kib
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rostest_util import (ClockPublisher, Collector, executable_path, param_msg, ParamClient,
                          start_executable, stop_process, TEST_DEPTH)
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from zshaper_ros.ros.ros_common import reliable_qos

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

POINT = 'geometry_msgs/msg/PointStamped'


# --------------------------------------------------------------------------
# helpers

def ros_args(ns: str, params: dict, remaps: dict) -> list[str]:
    args = ['-r', f'__ns:={ns}']
    for k, v in params.items():
        args += ['-p', f'{k}:={v}']
    for k, v in remaps.items():
        args += ['-r', f'{k}:={v}']
    return args


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def xyz(msg) -> tuple[float, float, float]:
    return (msg.point.x, msg.point.y, msg.point.z)


def point(x: float, y: float = 0.0, z: float = 0.0) -> PointStamped:
    m = PointStamped()
    m.header.frame_id = 'base'
    m.point.x, m.point.y, m.point.z = float(x), float(y), float(z)
    return m


def fir(h, u, u0):
    """y[n] = sum_k h[k] u[n-k], the input before n = 0 held at ``u0``."""
    h = np.asarray(h, float)
    u = np.asarray(u, float)
    padded = np.concatenate([np.repeat(np.atleast_2d(u0), len(h) - 1, axis=0), u])
    return np.array([h[::-1] @ padded[n:n + len(h)] for n in range(len(u))])


def tick_gaps(stamps, period_ns: int) -> np.ndarray:
    """
    Return the gaps between consecutive stamps, in ticks.

    Gaps between consecutive stamps, in ticks; AssertionError unless every
    stamp lies on the tick grid of the first and they strictly increase.
    """
    s = np.asarray(stamps, dtype=np.int64)
    assert len(s) >= 2, 'too few outputs'
    offsets = (s - s[0]) / period_ns
    # the node stamps tick j at t0 + round(j * 1e9 / rate): within 1 ns of the grid
    assert np.all(np.abs((s - s[0]) - np.round(offsets) * period_ns) <= 1), \
        'stamps off the tick grid'
    gaps = np.diff(np.round(offsets).astype(np.int64))
    assert gaps.min() >= 1, 'stamps not strictly increasing'
    return gaps


def diag_entries(collector, hw: str, kind: str):
    """
    Return the diagnostic entries of one kind of node ``hw``'s statuses.

    (header stamp ns, level, message, values) of every status of node
    ``hw`` whose name has ``kind`` (``"design"``, ``"stream"``), in order.
    """
    out = []
    for m in collector.messages:
        for st in m.status:
            if st.hardware_id == hw and kind in st.name:
                out.append((stamp_ns(m), st.level, st.message,
                            {kv.key: kv.value for kv in st.values}))
    return out


class Shaper:
    """
    An installed ``shaper_node`` seen from the test's harness.

    An installed ``shaper_node`` in namespace ``ns``, its input and output
    topics, diagnostics and services, seen from the test's harness.
    """

    def __init__(self, ros, ns: str, params: dict, msg_type=PointStamped, depth: int = 1000):
        self.ros, self.ns, self.params = ros, ns, dict(params)
        self.hw = f'{ns}/zshaper'
        self.msg_type = msg_type
        self.start()
        self.pub = ros.node.create_publisher(msg_type, f'{ns}/raw', reliable_qos(TEST_DEPTH))
        self.out = Collector(ros, msg_type, f'{ns}/shaped', depth=depth)
        self.diag = Collector(ros, DiagnosticArray, '/diagnostics')
        self.describe_client = ros.node.create_client(Trigger, f'{ns}/zshaper/describe')

    def start(self) -> None:
        """
        Start the node as ``ros2 run`` starts it, its log into a file.

        As ``ros2 run`` starts it, its log into a file (a pipe nobody
        reads while the node runs would fill up and block its logger).
        """
        self.log = tempfile.TemporaryFile(mode='w+')
        args = ros_args(self.ns, self.params, {'input': 'raw', 'output': 'shaped'})
        self.proc = subprocess.Popen([executable_path('shaper_node'), '--ros-args', *args],
                                     stdout=self.log, stderr=subprocess.STDOUT, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED='1'))

    def log_tail(self, chars: int = 3000) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()[-chars:]

    def wait_ready(self) -> None:
        """
        Wait until this process's /diagnostics arrive.

        Until this process's /diagnostics arrive (discovery is complete
        both ways once a status of this very process is here).
        """
        self.ros.wait_for_subscribers(self.pub, timeout=30)
        self.ros.wait_for_publishers(f'{self.ns}/shaped', timeout=30)
        self.ros.spin_until(lambda: self.streams(), timeout=30, what=f'diagnostics of {self.hw}')

    def streams(self):
        return diag_entries(self.diag, self.hw, ': stream')

    def design_status(self):
        return diag_entries(self.diag, self.hw, ': design')

    def received(self) -> int:
        s = self.streams()
        return int(s[-1][3]['messages']) if s else 0

    def send(self, msg) -> None:
        """
        Publish until the node's diagnostics count it.

        Publish until the node's diagnostics count it (a repeat holds the
        same value: harmless).
        """
        before = self.received()
        for attempt in range(20):
            self.pub.publish(msg)
            try:
                self.ros.spin_until(lambda: self.received() > before, 1.0, 'input counted')
                return
            except TimeoutError:
                if attempt == 19:
                    raise

    def describe(self) -> dict:
        return json.loads(self.ros.call(self.describe_client, Trigger.Request()).message)

    def rss(self) -> int:
        return rss_kib(self.proc.pid)

    def close(self):
        """Stop the process: ``(exit code, its log)``."""
        for c in (self.out, self.diag):
            self.ros.node.destroy_subscription(c.sub)
        if self.pub is not None:
            self.ros.node.destroy_publisher(self.pub)
        code = stop_process(self.proc)[0]
        return code, self.log_tail()


def drive_ticks(ros, clock: ClockPublisher, out: Collector, period_ns: int,
                count: int = 1) -> None:
    """Advance a test-driven /clock ``count`` periods, one output each."""
    for _ in range(count):
        n = len(out)
        clock.advance_until(period_ns, lambda: len(out) > n, timeout=20, what='output')


def first_payload(collector) -> str:
    return '(%.6f, %.6f, %.6f)' % xyz(collector.messages[0]) if collector.messages else 'none'


def values(out: Collector) -> np.ndarray:
    if out.messages and isinstance(out.messages[0], PointStamped):
        return np.array([xyz(m) for m in out.messages])
    return np.array([list(m.data) for m in out.messages])


# --------------------------------------------------------------------------
# the plant killed and restarted mid-move

def test_plant_killed_and_restarted_mid_move(ros):
    """
    Check that a plant killed and restarted mid-move starts at rest at its first command.

    Real time (wall clock) for both nodes: the shaper's ticks go on while
    the plant is dead; the restarted plant starts at rest at its first
    command (the shaper's output when it came up), not at zero.
    """
    ns, rate = '/f_plant', 200
    period = 1_000_000_000 // rate
    sh = Shaper(ros, ns, {'message_type': POINT, 'rate_hz': float(rate), 'catch_up': 2.0,
                          'qos_depth': 1000, 'diagnostics_period': 0.1})
    plant_args = ros_args(ns, {'message_type': POINT, 'rate_hz': float(rate)},
                          {'command': 'shaped', 'payload': 'payload'})
    payload = Collector(ros, PointStamped, f'{ns}/payload')
    plant = start_executable('plant_node', plant_args)
    plant2 = None
    try:
        sh.wait_ready()
        ros.wait_for_publishers(f'{ns}/payload', timeout=30)
        # a move: x ramps 0 -> 1 over 2 s (setpoints at 50 Hz), y = 2x, z = -x
        sh.send(point(0.0))
        ros.spin_until(lambda: len(payload) > 5, timeout=30, what='payload')
        t_start = time.monotonic()
        phase, restart_x = 'alive', None
        while True:
            t = time.monotonic() - t_start
            x = min(1.0, t / 2.0)
            sh.pub.publish(point(x, 2 * x, -x))
            if phase == 'alive' and t > 0.5:
                plant.send_signal(signal.SIGKILL)
                plant.wait(timeout=10)
                phase, killed_at = 'dead', len(sh.out)
            elif phase == 'dead' and t > 1.2 and sh.out.messages[-1].point.x >= 0.3:
                # (the recorder may lag the shaper on a loaded machine: the
                # restart waits for a command far enough from zero to tell)
                ros.spin_for(0.05)   # whatever the old plant had in flight
                payload.clear()
                restart_x = sh.out.messages[-1].point.x
                restarted_at = len(sh.out)
                plant2 = start_executable('plant_node', plant_args)
                phase = 'restarted'
            if phase == 'restarted' and len(payload) > 100 and t > 2.8:
                break
            assert t < 60, 'the restarted plant published nothing'
            ros.spin_for(0.02)
        ros.spin_for(0.3)
        # the shaper went on at rate: every tick from before the kill to the end
        gaps = tick_gaps([stamp_ns(m) for m in sh.out.messages], period)
        catch_up_ticks = 2.0 * rate
        print(f'plant killed: {restarted_at - killed_at} shaper ticks published while it was '
              f"dead, {len(sh.out)} in all, worst gap {gaps.max()} tick(s); the new plant's "
              f'first payload received {first_payload(payload)}, the command at the restart '
              f'{restart_x:.6f}')
        assert gaps.max() <= catch_up_ticks, f'ticks lost: a gap of {gaps.max()} ticks'
        assert len(sh.out) - killed_at > 0.5 * rate  # it published while the plant was dead
        y = values(sh.out)
        assert np.isfinite(y).all()
        # the new plant started at rest at its first command (a shaped command
        # of after the restart), not at zero: its payload stays with the
        # commands it got.  An undamped payload started at zero under a base
        # at restart_x >= 0.25 would swing by that much for ever (first
        # samples published before this recorder matched can be missed, the
        # swing cannot).
        p = np.array([xyz(m) for m in payload.messages])
        assert np.isfinite(p).all()
        assert restart_x >= 0.25
        assert np.all(p[:, 0] >= restart_x - 0.05) and np.all(p[:, 0] <= 1.05), \
            (p[:, 0].min(), p[:, 0].max(), restart_x)
        np.testing.assert_allclose(p[:, 1], 2 * p[:, 0], atol=1e-12)
        np.testing.assert_allclose(p[:, 2], -p[:, 0], atol=1e-12)
    finally:
        code2 = stop_process(plant2)[0] if plant2 is not None else 0
        stop_process(plant)
        ros.node.destroy_subscription(payload.sub)
        code, log = sh.close()
    assert code == 0, log
    assert code2 == 0


# --------------------------------------------------------------------------
# the shaper killed (SIGKILL) and restarted

def test_shaper_killed_and_restarted_starts_from_the_first_new_input(ros):
    ns, rate = '/f_kill', 500
    period = 1_000_000_000 // rate
    clock = ClockPublisher(ros, start_ns=5_000_000_000)
    sh = Shaper(ros, ns, {'use_sim_time': 'true', 'diagnostics_period': 0.05},
                msg_type=Float64MultiArray)
    try:
        sh.wait_ready()
        sh.send(Float64MultiArray(data=[0.0, 0.0]))
        drive_ticks(ros, clock, sh.out, period, 5)
        sh.send(Float64MultiArray(data=[1.0, -2.0]))
        drive_ticks(ros, clock, sh.out, period, 40)       # mid-move
        stale = values(sh.out)[-1]
        assert 0.0 < stale[0] < 1.0
        sh.proc.send_signal(signal.SIGKILL)
        sh.proc.wait(timeout=10)
        ros.spin_for(0.1)
        sh.out.clear()
        sh.diag.clear()
        sh.start()                                        # same names, same topics
        ros.spin_until(lambda: sh.streams(), timeout=30, what="the new process's diagnostics")
        # the new process publishes nothing before its first input ...
        for _ in range(5):
            clock.advance(period)
            ros.spin_for(0.02)
        assert len(sh.out) == 0
        h = np.array(sh.describe()['taps'])
        # ... and then shapes from it: u1 held, a step at tick 30, held on
        N = len(h) + 60
        u = np.zeros((N, 2))
        u[:] = (0.7, 0.4)
        u[30:] = (-1.5, 3.0)
        for i in range(N):
            if i in (0, 30):
                sh.send(Float64MultiArray(data=list(u[i])))
            drive_ticks(ros, clock, sh.out, period)
        y = values(sh.out)
        # the first output is the first input, and the last the held one: exactly
        assert y[0].tolist() == u[0].tolist()
        np.testing.assert_allclose(y, fir(h, u, u[0]), atol=1e-12)
        assert y[-1].tolist() == u[-1].tolist()
    finally:
        ros.node.destroy_publisher(clock.pub)
        code, log = sh.close()
    assert code == 0, log


# --------------------------------------------------------------------------
# the input publisher gone

def test_input_gone_holds_the_last_value_and_diagnostics_warn_after_input_timeout(ros):
    ns, rate, timeout_s = '/f_gone', 500, 0.5
    period = 1_000_000_000 // rate
    clock = ClockPublisher(ros, start_ns=2_000_000_000)
    sh = Shaper(ros, ns, {'use_sim_time': 'true', 'diagnostics_period': 0.05,
                          'input_timeout': timeout_s}, msg_type=Float64MultiArray)
    try:
        sh.wait_ready()
        sh.send(Float64MultiArray(data=[0.0]))
        drive_ticks(ros, clock, sh.out, period, 3)
        sh.send(Float64MultiArray(data=[2.5]))
        t_last = clock.now_ns                              # the node got it at this time
        ros.node.destroy_publisher(sh.pub)                 # the publisher is gone
        sh.pub = None
        duration = sh.describe()['duration']
        ticks = int(math.ceil((duration + 2 * timeout_s) * rate))
        checked = {'ok': 0, 'warn': 0}
        for i in range(ticks):
            drive_ticks(ros, clock, sh.out, period)
            if i % 25 == 0:    # a report stamped at this time: its age and level
                now = clock.now_ns
                st = ros.spin_until(
                    lambda: [e for e in sh.streams() if e[0] >= now], timeout=10,
                    what='a diagnostics report at this time')[0]
                age = float(st[3]['input_age_s'])
                assert age == pytest.approx((st[0] - t_last) * 1e-9, abs=1e-6)
                if age > timeout_s:
                    assert st[1] == DiagnosticStatus.WARN, st
                    assert 'input stale' in st[2], st
                    checked['warn'] += 1
                else:
                    assert st[1] == DiagnosticStatus.OK, st
                    checked['ok'] += 1
        assert checked['ok'] and checked['warn']
        y = values(sh.out)[:, 0]
        settled = y[3 + int(math.ceil(duration * rate)) + 1:]
        assert len(settled) > timeout_s * rate
        assert settled.tolist() == [2.5] * len(settled)   # held, exactly
    finally:
        ros.node.destroy_publisher(clock.pub)
        code, log = sh.close()
    assert code == 0, log


# --------------------------------------------------------------------------
# simulation time jumping backwards

@pytest.mark.parametrize('reset_to_ns', [1_000_000_000, 0], ids=['to_1s', 'to_0'])
def test_sim_time_jumping_back_resumes_on_the_new_timeline(ros, reset_to_ns):
    ns, rate = f'/f_back{reset_to_ns // 1_000_000_000}', 500
    period = 1_000_000_000 // rate
    clock = ClockPublisher(ros, start_ns=100_000_000_000)
    sh = Shaper(ros, ns, {'use_sim_time': 'true', 'message_type': POINT,
                          'diagnostics_period': 0.05})
    try:
        sh.wait_ready()
        h = np.array(sh.describe()['taps'])
        M = 40                         # ticks before the reset: mid-move
        N = M + len(h) + 60
        u = np.zeros((N, 3))
        u[5:] = (1.0, -1.0, 0.5)
        u[M + 20:] = (-0.5, 2.0, 0.0)  # a new move on the new timeline
        sh.send(point(*u[0]))
        for i in range(N):
            if i in (5, M + 20):
                sh.send(point(*u[i]))
            if i == M:   # the simulator restarts its clock: that time is tick 0 of its timeline
                reset_index = len(sh.out)
                clock.now_ns = reset_to_ns
                clock.advance_until(0, lambda: len(sh.out) > reset_index, timeout=20,
                                    what='the first tick on the new timeline')
            else:
                drive_ticks(ros, clock, sh.out, period)
        y = values(sh.out)
        assert np.isfinite(y).all()
        lo, hi = u.min(axis=0), u.max(axis=0)
        assert np.all(y >= lo - 1e-12) and np.all(y <= hi + 1e-12)
        # one output per period on either timeline, stamped on it
        stamps = [stamp_ns(m) for m in sh.out.messages]
        assert np.all(tick_gaps(stamps[:reset_index], period) == 1)
        assert np.all(tick_gaps(stamps[reset_index:], period) == 1)
        assert stamps[reset_index] == reset_to_ns and len(y) == N
        # the filter went on through the reset: one tick per period of either timeline
        np.testing.assert_allclose(y, fir(h, u, u[0]), atol=1e-12)
        np.testing.assert_allclose(y[-1], u[-1], atol=1e-12)
        # the input's age is measured on the new timeline too: never negative
        now = clock.now_ns
        # a report of the new timeline (one of the old, stamped later, is not)
        st = ros.spin_until(lambda: [e for e in sh.streams() if now <= e[0] < now + 10**10],
                            timeout=10, what='a report after the reset')[0]
        assert 0.0 <= float(st[3]['input_age_s']) < 1.0
    finally:
        ros.node.destroy_publisher(clock.pub)
        code, log = sh.close()
    assert code == 0, log


# --------------------------------------------------------------------------
# floods

def _sine(t: float) -> tuple[float, float, float]:
    return (math.sin(2 * math.pi * 0.7 * t), 0.5 * math.cos(2 * math.pi * 1.3 * t), 0.0)


def _rss_bounded(samples: list[int], what: str) -> None:
    """
    Check that the resident set stays bounded over the run.

    The resident set late in the run is no larger than early in it plus a
    margin well below what a per-event leak would add.
    """
    early, late = samples[0], samples[-1]
    assert late - early < 8 * 1024, f'{what}: RSS grew from {early} to {late} kB ({samples})'


def test_retune_flood_every_request_answered_rate_kept_memory_bounded(ros):
    ns, rate, catch_up, seconds = '/f_retune', 500, 2.0, 10.0
    period = 1_000_000_000 // rate
    sh = Shaper(ros, ns, {'message_type': POINT, 'catch_up': catch_up, 'qos_depth': 1000,
                          'diagnostics_period': 0.2}, depth=2000)
    client = ros.node.create_client(SetParameters, f'{ns}/zshaper/set_parameters')
    params = ParamClient(ros, f'{ns}/zshaper')
    rng = np.random.default_rng(8)
    try:
        sh.wait_ready()
        sh.send(point(*_sine(0.0)))
        # the flood's own client, once with resends (right after discovery a
        # server may take a request before its answer can reach the client):
        # the value in force again, which changes nothing
        omega = params.get(['omega_n'])['omega_n']
        warm = ros.call(client, SetParameters.Request(parameters=[param_msg('omega_n', omega)]))
        assert warm.results[0].successful
        t0 = time.monotonic()
        sent = answered = accepted = refused = 0
        last_accepted = {'omega_n': 25.13, 'humps': 2}
        rss, lat = [], []
        next_input, next_rss = 0.0, t0 + 1.0
        while time.monotonic() - t0 < seconds:
            # every fifth request asks for something impossible: refused
            if sent % 5 == 4:
                change = {'omega_n': float(rng.choice([2.0e5, 5.0e3]))}
            else:
                change = {'omega_n': float(rng.uniform(15.0, 40.0)),
                          'humps': int(rng.integers(1, 4))}
            req = SetParameters.Request(parameters=[param_msg(k, v) for k, v in change.items()])
            future = client.call_async(req)
            t_req = time.monotonic()
            sent += 1
            deadline = time.monotonic() + 20.0
            while not future.done():
                if time.monotonic() > deadline:
                    raise AssertionError(f'request {sent} ({change}) not answered in 20 s; '
                                         f"the node's log ends: {sh.log_tail()}")
                ros.spin_once(0.001)
                t = time.monotonic() - t0
                if t >= next_input:                 # the input keeps moving, 50 Hz
                    sh.pub.publish(point(*_sine(t)))
                    next_input = t + 0.02
            results = future.result().results
            lat.append(time.monotonic() - t_req)
            answered += 1
            if all(r.successful for r in results):
                accepted += 1
                last_accepted = change
            else:
                assert not any(r.successful for r in results)
                assert all(r.reason for r in results)
                refused += 1
            if time.monotonic() >= next_rss:        # once a second
                rss.append(sh.rss())
                next_rss += 1.0
        rss.append(sh.rss())
        ros.spin_for(0.5)
        print(f'retune flood: {sent} requests in {seconds:g} s, {answered} answered, '
              f'{accepted} accepted, {refused} refused; RSS kB {rss}; '
              f'answer ms median {np.median(lat)*1e3:.1f} max {max(lat)*1e3:.1f}')
        assert answered == sent and refused > 0 and accepted > 0
        # the design in force is the last accepted one
        got = params.get(['omega_n', 'humps'])
        assert got['omega_n'] == last_accepted['omega_n']
        assert got['humps'] == last_accepted['humps']
        d = sh.describe()
        assert d['modes'][0]['omega_n'] == pytest.approx(last_accepted['omega_n'], rel=1e-12)
        assert d['spec']['humps'] == last_accepted['humps']
        # every tick published (with catch-up), none lost beyond it
        gaps = tick_gaps([stamp_ns(m) for m in sh.out.messages], period)
        print(f'retune flood: {len(sh.out)} outputs, worst gap {gaps.max()} tick(s)')
        assert gaps.max() <= catch_up * rate, f'ticks lost: a gap of {gaps.max()} ticks'
        assert np.isfinite(values(sh.out)).all()
        _rss_bounded(rss, 'retune flood')
    finally:
        ros.node.destroy_client(client)
        code, log = sh.close()
    assert code == 0, log


def test_input_flood_at_20x_the_rate_latest_value_wins(ros):
    """
    Check that under an input flood at 20x the rate the latest value wins.

    100 Hz controller, inputs at 2 kHz (20x) for 4 s: a ramp, so the held
    input only ever grows and, with nonnegative taps, so does the output.
    """
    ns, rate, catch_up, seconds = '/f_flood', 100, 2.0, 4.0
    period = 1_000_000_000 // rate
    sh = Shaper(ros, ns, {'message_type': POINT, 'rate_hz': float(rate), 'catch_up': catch_up,
                          'qos_depth': 1000, 'diagnostics_period': 0.2})
    try:
        sh.wait_ready()
        sh.send(point(0.0))
        start_rss = sh.rss()
        t0 = time.monotonic()
        sent, rss, next_rss = 0, [], t0 + 1.0
        while True:
            t = time.monotonic() - t0
            if t >= seconds:
                break
            due = int(t * 20 * rate)
            while sent < due:                       # catch up with the 20x schedule
                sent += 1
                sh.pub.publish(point(sent * 1e-4, -sent * 1e-4, 1.0))
            if time.monotonic() >= next_rss:        # once a second
                rss.append(sh.rss())
                next_rss += 1.0
            ros.spin_once(0.0)
        last = sent * 1e-4
        sh.pub.publish(point(last, -last, 1.0))     # the last value, repeated
        ros.spin_until(lambda: sh.out.messages and abs(sh.out.messages[-1].point.x - last) < 1e-12,
                       timeout=20, what='the output settling on the last input')
        ros.spin_for(0.2)
        rss.append(sh.rss())
        received = sh.received()
        print(f'input flood: {sent + 1} inputs in {seconds:g} s at {rate} Hz ticks '
              f'({(sent + 1) / (seconds * rate):.1f} per tick), {received} counted by the '
              f'node; RSS kB {start_rss} before, {rss}')
        y = values(sh.out)
        assert np.isfinite(y).all()
        assert np.all(np.diff(y[:, 0]) >= -1e-12) and np.all(y[:, 0] <= last + 1e-12)
        assert np.all(np.diff(y[:, 1]) <= 1e-12) and np.all(y[:, 1] >= -last - 1e-12)
        np.testing.assert_allclose(y[-1], (last, -last, 1.0), rtol=0, atol=1e-12)
        gaps = tick_gaps([stamp_ns(m) for m in sh.out.messages], period)
        print(f'input flood: {len(sh.out)} outputs, worst gap {gaps.max()} tick(s)')
        assert gaps.max() <= catch_up * rate, f'ticks lost: a gap of {gaps.max()} ticks'
        _rss_bounded(rss, 'input flood')
    finally:
        code, log = sh.close()
    assert code == 0, log
