# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node test rig: a node in-process, its publishers, collectors and clients.

Ticked by a test-published /clock (sim time), or by the node's tick thread.
"""
import json

import numpy as np
from rclpy.parameter import Parameter
from rostest_util import Collector, ParamClient, TEST_DEPTH
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from zshaper_ros.ros.ros_common import reliable_qos
from zshaper_ros.ros.shaper_node import ShaperNode

RATE = 200.0
PERIOD_NS = int(1e9 / RATE)


class Rig:
    """
    A ShaperNode in namespace ``ns`` with its test publishers and clients.

    Sim time, an input publisher and an output collector per stream, and a
    parameter client.  ``thread``: on the system clock, ticked by the node's
    tick thread (the default tick source) instead of the test's /clock.
    """

    def __init__(self, ros, ns, params=None, streams=None, thread=False):
        self.ros, self.ns, self.thread = ros, ns, thread
        overrides = [Parameter('use_sim_time', value=not thread),
                     Parameter('rate_hz', value=RATE)]
        overrides += [Parameter(k, value=v) for k, v in (params or {}).items()]
        streams = streams or {'default': ('std_msgs/msg/Float64MultiArray', 'input', 'output')}
        if list(streams) != ['default']:
            overrides.append(Parameter('streams', value=list(streams)))
            for name, (t, _, _) in streams.items():
                overrides.append(Parameter(f'{name}.message_type', value=t))
        self.node = ros.add(ShaperNode(namespace=ns, context=ros.context,
                                       parameter_overrides=overrides))
        self.by_name = {s.name: s for s in self.node.streams}
        self.pubs, self.outs = {}, {}
        for s in self.node.streams:
            cls = s.adapter.msg_class
            self.pubs[s.name] = ros.node.create_publisher(cls, s.sub.topic_name,
                                                          reliable_qos(TEST_DEPTH))
            self.outs[s.name] = Collector(ros, cls, s.pub.topic_name)
        for s in self.node.streams:
            ros.wait_for_subscribers(self.pubs[s.name])
            ros.wait_for_publishers(s.pub.topic_name)
        self.params = ParamClient(ros, f'{ns}/zshaper')
        self.describe_client = ros.node.create_client(Trigger, f'{ns}/zshaper/describe')
        self.reset_client = ros.node.create_client(Trigger, f'{ns}/zshaper/reset')
        # the node's time stays 0 until the first tick's /clock: that tick sets t0

    def send(self, msg, stream='default', accepted=True):
        """Publish and spin until the node has accepted (or rejected) it."""
        s = self.by_name[stream]
        count = (lambda: s.received) if accepted else (lambda: s.rejected)
        before = count()
        for attempt in range(20):  # a repeat is harmless: the same value is held
            self.pubs[stream].publish(msg)
            try:
                return self.ros.spin_until(lambda: count() > before, 0.5,
                                           'input accepted' if accepted else 'input rejected')
            except TimeoutError:
                if attempt == 19:
                    raise

    def tick(self, ticks=1, expect_output=True, period_ns=PERIOD_NS):
        """Advance the clock; spin until every initialized stream published."""
        want = {n: len(c) + (1 if self.by_name[n].core.initialized and expect_output else 0)
                for n, c in self.outs.items()}
        ticks_before = self.node.ticks
        if self.thread:
            self.ros.spin_until(lambda: self.node.ticks >= ticks_before + ticks, what='tick')
        else:
            self.ros.clock.advance_until(ticks * period_ns,
                                         lambda: self.node.ticks >= ticks_before + ticks,
                                         what='tick')
        self.ros.spin_until(lambda: all(len(self.outs[n]) >= w for n, w in want.items()),
                            what='output')

    def describe(self):
        res = self.ros.call(self.describe_client, Trigger.Request())
        assert res.success
        return json.loads(res.message)

    def taps(self):
        return np.array(self.describe()['taps'])

    def close(self):
        self.ros.remove(self.node)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def arr(values):
    return Float64MultiArray(data=[float(v) for v in values])


def data(collector):
    return np.array([list(m.data) for m in collector.messages])


def drive(rig, u, changes=None):
    """
    Feed u[i] before tick i (u[0] also initializes).

    ``changes`` maps a tick index to a parameter dict set just before it.
    Returns the outputs and, for every change, (tick, taps in force from it
    on) as the node reports them; the clock follows the node's rate_hz.
    """
    changes = changes or {}
    period, applied = PERIOD_NS, []
    rig.send(arr(u[0]))
    for i, x in enumerate(u):
        if i in changes:
            results = rig.params.set_parameters(changes[i])
            assert all(r.successful for r in results), [r.reason for r in results]
            now = rig.params.get(['enabled', 'rate_hz'])
            period = int(round(1e9 / now['rate_hz']))
            applied.append((i, rig.taps() if now['enabled'] else np.array([1.0])))
        if i == 0 or np.any(x != u[i - 1]):
            rig.send(arr(x))
        rig.tick(period_ns=period)
    return data(rig.outs['default']), applied


def step_ramp(N, ramp_ticks=40):
    """
    Return two channels: a unit step at tick 3, and a ramp.

    The ramp: 0.02 a tick from tick 5 for ``ramp_ticks`` ticks.
    """
    n = np.arange(N, dtype=float)
    return np.stack([np.where(n >= 3, 1.0, 0.0), 0.02 * np.clip(n - 5, 0, ramp_ticks)], axis=1)


def system_time_node(ros, ns, **params):
    overrides = [Parameter('rate_hz', value=RATE)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(ShaperNode(namespace=ns, context=ros.context, parameter_overrides=overrides))


class ModesRig(Rig):
    """The test rig plus a publisher on the node's ``modes`` topic."""

    def __init__(self, ros, ns, params=None, thread=False):
        super().__init__(ros, ns, params, thread=thread)
        self.modes_pub = ros.node.create_publisher(
            Float64MultiArray, self.node.modes_sub.topic_name, reliable_qos())
        ros.wait_for_subscribers(self.modes_pub)

    def modes_topic(self):
        """Return ``~/describe``'s ``modes_topic`` counts."""
        return self.describe()['modes_topic']

    def publish_modes(self, values):
        """
        Publish ``modes`` data; spin until the node took it.

        Taken: counted received or rejected, and no retune of it pending.
        """
        before = self.modes_topic()
        self.modes_pub.publish(Float64MultiArray(data=[float(v) for v in values]))

        def taken():
            now = self.modes_topic()
            return (now['rejected'] > before['rejected']
                    or (now['received'] > before['received'] and not now['pending']))
        return self.ros.spin_until(taken, what=f'modes {list(values)} taken')

    def schedule(self, modes):
        """Publish ``modes`` [(omega_n, zeta), ...] (see :meth:`publish_modes`)."""
        self.publish_modes([v for m in modes for v in m])

    def in_force(self):
        """Return the (omega_n, zeta) pairs ``~/describe`` says are in force."""
        return [(m['omega_n'], m['zeta']) for m in self.describe()['modes_in_force']]
