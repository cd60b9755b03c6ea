# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node as ``ros2 run`` starts it, as a separate process.

The shaper node as ``ros2 run`` starts it: the installed executable
``shaper_node --ros-args --params-file config/shaper.yaml -r input:=...
-r output:=...``, a separate process, driven over real topics with a
test-published /clock; expectations from plain numpy convolution of the
input with the taps the node reports.

That an input message has reached the node is read from its /diagnostics
("messages" count), so the test never relies on delivery timing.
"""
import json
import math
import os
import signal

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from reference import superposed
from rostest_util import (ClockPublisher, Collector, ParamClient, start_executable, stop_process,
                          TEST_DEPTH)
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from zshaper_ros.ros.ros_common import reliable_qos

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

HERE = os.path.dirname(os.path.abspath(__file__))
PARAMS = os.path.join(HERE, '..', 'config', 'shaper.yaml')


def start(ns, extra=()):
    """
    Start the executable in namespace ``ns``.

    The executable in namespace ``ns``; every test uses its own, so a new
    process is not confused with the stale discovery data of a stopped one.
    """
    return start_executable('shaper_node', ros_args=[
        '--params-file', PARAMS, '-p', 'use_sim_time:=true', '-p', 'diagnostics_period:=0.05',
        '-r', f'__ns:={ns}', '-r', 'input:=raw_setpoint', '-r', 'output:=shaped_setpoint',
        *extra])


class Remote:
    """A shaper_node process in its own namespace, with the test's clock and topics."""

    def __init__(self, ros, ns, extra=()):
        self.ros, self.ns = ros, ns
        self.proc = start(ns, extra)
        self.clock = ClockPublisher(ros)
        self.pub = ros.node.create_publisher(Float64MultiArray, f'{ns}/raw_setpoint',
                                             reliable_qos(TEST_DEPTH))
        self.out = Collector(ros, Float64MultiArray, f'{ns}/shaped_setpoint')
        self.diag = Collector(ros, DiagnosticArray, '/diagnostics')
        self.params = ParamClient(ros, f'{ns}/zshaper')
        self.describe_client = ros.node.create_client(Trigger, f'{ns}/zshaper/describe')
        ros.wait_for_subscribers(self.pub, timeout=30)
        ros.wait_for_publishers(f'{ns}/shaped_setpoint', timeout=30)
        self.period_ns = int(round(1e9 / self.params.get(['rate_hz'])['rate_hz']))

    def received(self):
        for m in reversed(self.diag.messages):
            for st in m.status:
                if st.hardware_id == f'{self.ns}/zshaper' and 'stream' in st.name:
                    return int({kv.key: kv.value for kv in st.values}['messages'])
        return 0

    def send(self, values):
        """
        Publish until the node's diagnostics count it.

        Publish until the node's diagnostics count it (a repeat is harmless:
        the same value is held).
        """
        before = self.received()
        msg = Float64MultiArray(data=[float(v) for v in values])
        for attempt in range(20):
            self.pub.publish(msg)
            try:
                return self.ros.spin_until(lambda: self.received() > before, 1.0,
                                           "input seen in the node's diagnostics")
            except TimeoutError:
                if attempt == 19:
                    raise

    def tick(self):
        n = len(self.out)
        self.clock.advance_until(self.period_ns, lambda: len(self.out) > n, timeout=20,
                                 what='output')

    def taps(self):
        res = self.ros.call(self.describe_client, Trigger.Request())
        return np.array(json.loads(res.message)['taps'])

    def close(self):
        for c in (self.out, self.diag):
            self.ros.node.destroy_subscription(c.sub)
        self.ros.node.destroy_publisher(self.pub)
        self.ros.node.destroy_publisher(self.clock.pub)
        return stop_process(self.proc)


def test_installed_executable_shapes_retunes_and_stops_cleanly(ros):
    r = Remote(ros, '/proc1')
    try:
        d = json.loads(ros.call(r.describe_client, Trigger.Request()).message)
        assert d['shaper'] == 'ei' and d['spec']['humps'] == 2 and d['rate_hz'] == 500.0
        assert d['modes'][0]['frequency_hz'] == pytest.approx(4.0)
        h0 = np.array(d['taps'])
        # no /clock before the first input: the first tick (which sets t0)
        # is the first advance, after the node has seen u[0]
        # the input: 0, a step to (1, -2) at tick 5, a retune at tick 40,
        # a second step at tick 60, held to the end
        N = len(h0) + 120
        u = np.zeros((N, 2))
        u[5:] = (1.0, -2.0)
        u[60:] = (0.5, 3.0)
        applied = []
        r.send(u[0])
        for i in range(N):
            if i == 40:
                res = r.params.set_parameters({'omega_n': 2 * math.pi * 6.0, 'humps': 1})
                assert all(x.successful for x in res)
                applied.append((i, r.taps()))
            if i in (5, 60):
                r.send(u[i])
            r.tick()
        y = np.array([list(m.data) for m in r.out.messages])
        np.testing.assert_allclose(y, superposed(u, u[0], h0, applied), atol=1e-12)
        np.testing.assert_allclose(y[-1], u[-1], atol=1e-12)
        refused = r.params.set_parameters({'rate_hz': 3.0})[0]
        assert not refused.successful and 'too low' in refused.reason
    finally:
        code, out, err = r.close()
    assert code == 0, err


def test_sigterm_stops_cleanly_and_bad_configuration_exits_nonzero(ros):
    r = Remote(ros, '/proc2')
    r.proc.send_signal(signal.SIGTERM)
    r.proc.wait(timeout=30)
    code, out, err = r.close()
    assert code == 0, err
    bad = start('/proc3', ['-p', 'shaper:=magic'])
    bad.wait(timeout=60)
    code, out, err = stop_process(bad)
    assert code != 0
    assert 'shaper must be one of' in out + err


def test_installed_executable_follows_a_remapped_modes_topic(ros):
    """
    Check that the installed executable follows a remapped modes topic.

    ``-r modes:=...``: a scheduled mode retunes the process bumplessly (the
    superposition, switched at the first tick its design was ready for); a
    bad message is rejected with its reason and changes nothing.
    """
    from zshaper_ros.core.design import design
    from zshaper_ros.core.realize import realize
    ns = '/proc_modes'
    r = Remote(ros, ns, ['-r', 'modes:=payload_modes'])
    modes_pub = ros.node.create_publisher(Float64MultiArray, f'{ns}/payload_modes',
                                          reliable_qos(TEST_DEPTH))
    try:
        ros.wait_for_subscribers(modes_pub, timeout=30)

        def describe():
            return json.loads(ros.call(r.describe_client, Trigger.Request()).message)

        h0 = r.taps()
        w = 2 * math.pi * 5.5
        N = len(h0) + 200
        u = np.zeros((N, 1))
        u[5:] = 1.0
        u[30:] = 0.2
        applied = []
        r.send(u[0])
        for i in range(N):
            if i in (5, 30):
                r.send(u[i])
            if i == 20:
                modes_pub.publish(Float64MultiArray(data=[w, 0.0]))
            r.tick()
            if i >= 20 and not applied:
                d = describe()
                if d['design_source'] == 'scheduled':
                    applied.append((i, np.array(d['taps'])))
            if i == 20 + N // 4:
                assert applied, 'the scheduled mode was never switched in'
        i, taps = applied[0]
        np.testing.assert_allclose(taps, realize(design('ei', w, humps=2), 500.0).taps,
                                   atol=1e-9)
        y = np.array([list(m.data) for m in r.out.messages])
        np.testing.assert_allclose(y, superposed(u, u[0], h0, applied), atol=1e-12)
        modes_pub.publish(Float64MultiArray(data=[w, float('nan')]))
        ros.spin_until(lambda: describe()['modes_topic']['rejected'] == 1, 20,
                       'the bad modes message rejected')
        d = describe()
        assert 'zeta' in d['modes_topic']['last_rejection']
        assert d['taps'] == taps.tolist() and d['modes_in_force'][0]['omega_n'] == w
    finally:
        ros.node.destroy_publisher(modes_pub)
        code, out, err = r.close()
    assert code == 0, err
