# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""The shaper node's ``modes`` topic in-process, over real topics, ticked by
a test-published /clock (the last tests: by its tick thread).  Expectations from first principles: the outputs
are the superposition of plain numpy convolutions (test_stream's reference)
with the taps the node reports on ``~/describe`` for each retune; the taps
of a scheduled design are those realize() makes for those modes."""
import math

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray

from rostest_util import TEST_DEPTH, Collector
from zshaper_ros.ros import shaper_node
from zshaper_ros.ros.ros_common import reliable_qos
from rclpy.parameter import Parameter
from test_shaper_node import (RATE, Rig, _system_time_node, arr, data, ros,  # noqa: F401
                              step_ramp)                    # (ros: the module's fixture)
from test_stream import superposed
from zshaper_ros.core.design import design_modes
from zshaper_ros.core.realize import realize

W = 2 * math.pi


class ModesRig(Rig):
    """The test rig plus a publisher on the node's ``modes`` topic."""

    def __init__(self, ros, ns, params=None):
        super().__init__(ros, ns, params)
        self.modes_pub = ros.node.create_publisher(
            Float64MultiArray, self.node.modes_sub.topic_name, reliable_qos())
        ros.wait_for_subscribers(self.modes_pub)

    def schedule(self, modes, accepted=True):
        """Publish ``modes`` [(omega_n, zeta), ...]; spin until the node took it
        (accepted: its design is prepared and waits for the next tick) or
        rejected it."""
        node = self.node
        before = (node.modes_received, node.modes_rejected)
        self.modes_pub.publish(Float64MultiArray(data=[float(v) for m in modes for v in m]))
        if accepted:
            self.ros.spin_until(lambda: node.modes_received > before[0]
                                and node._retuner.idle(), what='modes prepared')
        else:
            self.ros.spin_until(lambda: node.modes_rejected > before[1]
                                or (node.modes_received > before[0] and node._retuner.idle()),
                                what='modes taken')


def test_each_modes_message_retunes_bumplessly_from_the_next_tick(ros):
    rig = ModesRig(ros, '/m_bumpless')
    try:
        h0 = rig.taps()
        assert rig.describe()['design_source'] == 'parameters'
        u = step_ramp(len(h0) + 120, ramp_ticks=60)
        schedule = {10: [(W * 4.5, 0.0)], 11: [(W * 4.7, 0.02)], 25: [(W * 5.0, 0.0)],
                    26: [(W * 5.2, 0.0), (W * 11.0, 0.05)], 60: [(W * 6.0, 0.0)]}
        applied = []
        rig.send(arr(u[0]))
        for i, x in enumerate(u):
            if i in schedule:
                rig.schedule(schedule[i])
            if i == 0 or np.any(x != u[i - 1]):
                rig.send(arr(x))
            rig.tick()
            if i in schedule:
                d = rig.describe()
                assert d['design_source'] == 'scheduled'
                assert [(m['omega_n'], m['zeta']) for m in d['modes_in_force']] == schedule[i]
                applied.append((i, np.array(d['taps'])))
                want = realize(design_modes('ei', [w for w, _ in schedule[i]],
                                            [z for _, z in schedule[i]], vtol=0.05, humps=2,
                                            derivatives=1), RATE)
                np.testing.assert_allclose(applied[-1][1], want.taps, atol=1e-9)
        y = data(rig.outs['default'])
        np.testing.assert_allclose(y, superposed(u, u[0], h0, applied), atol=1e-12)
        assert np.max(np.abs(np.diff(y, axis=0))) <= np.max(np.abs(np.diff(u, axis=0))) + 1e-12
        assert rig.node.modes_applied == len(schedule)
    finally:
        rig.close()


def test_a_change_of_the_mode_parameters_makes_them_the_design_again(ros):
    rig = ModesRig(ros, '/m_params')
    try:
        rig.send(arr([0.0]))
        rig.tick()
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        assert rig.describe()['design_source'] == 'scheduled'
        # another design parameter: the scheduled modes stay, with 3 humps
        assert all(r.successful for r in rig.params.set({'humps': 3}))
        d = rig.describe()
        assert d['design_source'] == 'scheduled' and d['spec']['humps'] == 3
        assert d['spec']['omega_n'] == pytest.approx(W * 5.0)
        # a mode parameter: the parameters are the design again
        assert all(r.successful for r in rig.params.set({'omega_n': 30.0}))
        d = rig.describe()
        assert d['design_source'] == 'parameters'
        assert d['modes_in_force'] == [{'omega_n': 30.0, 'frequency_hz': 30.0 / W, 'zeta': 0.0}]
        assert d['spec']['omega_n'] == 30.0 and d['spec']['humps'] == 3
        # scheduled again, then the same omega_n given again: the parameters are
        # the design again (a set of unchanged values otherwise plans nothing)
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        assert rig.describe()['design_source'] == 'scheduled'
        assert all(r.successful for r in rig.params.set({'omega_n': 30.0}))
        d = rig.describe()
        assert d['design_source'] == 'parameters' and d['spec']['omega_n'] == 30.0
    finally:
        rig.close()


BAD = [([float('nan'), 0.0], 'omega_n'),
       ([25.0], 'pairs'),
       ([25.0, 0.0, 30.0], 'pairs'),
       ([], 'at least one'),
       ([-3.0, 0.0], 'omega_n'),
       ([25.0, 1.5], 'zeta'),
       ([W * 150.0, 0.0], 'Nyquist'),          # above Nyquist at 200 Hz
       ([W * 90.0, 0.0], 'too low')]           # below Nyquist, its upper zero is not


def test_a_bad_modes_message_is_rejected_with_a_reason_and_changes_nothing(ros):
    rig = ModesRig(ros, '/m_bad', params={'diagnostics_period': 3600.0})
    try:
        rig.send(arr([1.0]))
        rig.tick()
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        before = rig.describe()
        for i, (values, why) in enumerate(BAD, start=1):
            # rejected on receipt, or (a rate too low for the design) when
            # its preparation fails, reported at the next tick
            received = rig.node.modes_received
            rig.modes_pub.publish(Float64MultiArray(data=values))
            ros.spin_until(lambda: rig.node.modes_rejected >= i or (
                rig.node.modes_received > received and rig.node._retuner.idle()),
                what=f'{values} taken')
            rig.tick()
            d = rig.describe()
            assert d['modes_topic']['rejected'] == i
            assert why in d['modes_topic']['last_rejection'], d['modes_topic']
            assert d['taps'] == before['taps'] and d['design_source'] == 'scheduled'
        status = rig.node.diagnostics().status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == status.WARN and 'rejected modes' in status.message
        assert values['design_source'] == 'scheduled' and values['modes_rejected'] == str(len(BAD))
        assert '5 Hz' in values['modes']
        # the good data goes on: a good message after the bad ones is taken
        rig.schedule([(W * 5.5, 0.0)])
        rig.tick()
        assert rig.describe()['modes_in_force'][0]['omega_n'] == pytest.approx(W * 5.5)
    finally:
        rig.close()


def test_on_the_tick_thread_modes_messages_are_taken_at_the_ticks(ros):
    """On the system clock the tick thread takes the modes messages (the
    executors leave the subscription out of their wait sets): good ones are
    applied, a bad one is rejected with its reason, and after use_sim_time
    the executor takes them again."""
    node = _system_time_node(ros, '/m_thread')
    try:
        assert node.tick_source == 'thread' and node._ticks_group.by_ticks
        assert not node._ticks_group.can_execute(node.modes_sub)
        pub = ros.node.create_publisher(Float64MultiArray, node.modes_sub.topic_name,
                                        reliable_qos())
        ros.wait_for_subscribers(pub)
        inp = ros.node.create_publisher(Float64MultiArray, node.streams[0].sub.topic_name,
                                        reliable_qos())
        ros.wait_for_subscribers(inp)
        inp.publish(arr([0.5]))
        pub.publish(Float64MultiArray(data=[W * 5.0, 0.01]))
        ros.spin_until(lambda: node.modes_applied >= 1, what='modes applied')
        assert node._modes_report()['design_source'] == 'scheduled'
        assert node._modes_report()['modes_in_force'][0]['omega_n'] == W * 5.0
        pub.publish(Float64MultiArray(data=[W * 5.0]))          # odd length
        ros.spin_until(lambda: node.modes_rejected >= 1, what='modes rejected')
        assert 'pairs' in node._modes_report()['modes_topic']['last_rejection']
        node.set_parameters([Parameter('use_sim_time', value=True)])
        assert node.tick_source == 'timer' and not node._ticks_group.by_ticks
        received = node.modes_received
        pub.publish(Float64MultiArray(data=[W * 5.5, 0.0]))
        ros.spin_until(lambda: node.modes_received > received,
                       what='modes taken by the executor')
    finally:
        ros.remove(node)


def test_cheap_retunes_are_made_on_the_tick_thread_after_the_first_of_their_kind(ros):
    """At 50 Hz an omega-only retune fits in three quarters of a period.  The first retune
    designs (a damping ratio not designed yet) and the second is the first
    rescale: both of kinds whose cost is not known yet, made on the
    retuner's thread; the next ones after a tick on the tick thread.  Either
    gives the taps realize() makes for those modes."""
    node = _system_time_node(ros, '/m_inline', rate_hz=50.0)
    try:
        pub = ros.node.create_publisher(Float64MultiArray, node.modes_sub.topic_name,
                                        reliable_qos())
        ros.wait_for_subscribers(pub)
        for i, f in enumerate((3.0, 3.2, 3.4, 3.6)):
            pub.publish(Float64MultiArray(data=[W * f, 0.0]))
            ros.spin_until(lambda: node.modes_applied >= i + 1, what=f'modes {f} Hz applied')
            want = realize(design_modes('ei', [W * f], [0.0], vtol=0.05, humps=2,
                                        derivatives=1), 50.0)
            np.testing.assert_allclose(node.plan.taps.taps, want.taps, atol=1e-9)
        report = node._modes_report()['modes_topic']
        assert report['retuned_on_tick_thread'] == 2
        assert report['applied'] == 4 and report['received'] == 4
    finally:
        ros.remove(node)


def test_a_message_naming_the_newest_modes_again_changes_nothing(ros):
    """Modes sent again (a scheduler publishing at a fixed rate) are counted
    as repeated: no retune, no segment in flight; the parameters' own modes
    sent while the parameters are the design make them scheduled."""
    rig = ModesRig(ros, '/m_repeat')
    try:
        rig.send(arr([0.0]))
        rig.tick()
        w, z = rig.node._modes_in_force[0]
        rig.schedule([(w, z)])           # the parameters' modes, now scheduled
        rig.tick()
        d = rig.describe()
        assert d['design_source'] == 'scheduled' and d['modes_topic']['repeated'] == 0
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        applied, taps = rig.node.modes_applied, rig.describe()['taps']
        for _ in range(3):
            rig.schedule([(W * 5.0, 0.0)])
            rig.tick()
        d = rig.describe()
        assert d['modes_topic']['repeated'] == 3 and rig.node.modes_applied == applied
        assert d['taps'] == taps and d['modes_topic']['received'] == 5
    finally:
        rig.close()


def _tick_until(ros, node, predicate, what, timeout=10.0):
    """Call the node's ticks (its thread stopped) until ``predicate()``."""
    import time
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError(what)
        node._locked_tick()
        ros.spin_once(0.002)


def _node_ticked_by_the_test(ros, ns, monkeypatch):
    """A 50 Hz node whose tick thread is stopped (its subscriptions still
    taken at the ticks, which the test calls), modes taken only when an
    input needs them."""
    monkeypatch.setattr(shaper_node, '_WAIT_FOR_INPUT_S', 3600.0)
    node = _system_time_node(ros, ns, rate_hz=50.0, catch_up=10.0)
    node._thread.stop()
    assert node._ticks_group.by_ticks
    return node


def _tick_topics(ros, node):
    """(stream, modes publisher, input publisher, output collector), matched."""
    stream = node.streams[0]
    modes = ros.node.create_publisher(Float64MultiArray, node.modes_sub.topic_name,
                                      reliable_qos())
    inp = ros.node.create_publisher(Float64MultiArray, stream.sub.topic_name,
                                    reliable_qos(TEST_DEPTH))
    out = Collector(ros, Float64MultiArray, stream.pub.topic_name, depth=TEST_DEPTH)
    ros.wait_for_subscribers(modes)
    ros.wait_for_subscribers(inp)
    ros.wait_for_publishers(stream.pub.topic_name)
    return stream, modes, inp, out


def test_on_the_tick_thread_modes_wait_for_the_input_that_needs_them(ros, monkeypatch):
    """The newest modes wait in their subscription for the input that needs
    them: ticks without input leave them there, and the tick that takes the
    next input takes them and switches them in before its outputs, so that
    input is shaped with them: the outputs are the superposition reference
    with the new taps from that tick on.  The ticks are called by the test
    (the tick thread stopped, its subscriptions still taken at the ticks)."""
    node = _node_ticked_by_the_test(ros, '/m_wait', monkeypatch)
    try:
        stream, modes, inp, out = _tick_topics(ros, node)
        h0 = np.asarray(node.plan.effective.dense())
        # the cost of a retune of this kind known (the first of a kind goes
        # to the retuner's thread): the one below is made on the tick thread
        for f in (4.6, 4.8):
            assert node._retuner.retune_here([(W * f, 0.0)]).error is None
        inp.publish(arr([1.0]))
        _tick_until(ros, node, lambda: stream.received == 1, 'the first input')
        _tick_until(ros, node, lambda: stream.published >= 3, 'ticks after it')
        modes.publish(Float64MultiArray(data=[W * 4.0, 0.0]))    # replaced by the next,
        modes.publish(Float64MultiArray(data=[W * 5.0, 0.0]))    # unseen (keep-last 1)
        ros.spin_for(0.3)                                         # delivered by now
        _tick_until(ros, node, lambda: stream.published >= 6, 'ticks without input')
        assert node.modes_received == 0 and node.modes_applied == 0
        assert node._modes_report()['design_source'] == 'parameters'
        change = stream.published            # the index of the first output with it
        inp.publish(arr([3.0]))
        _tick_until(ros, node, lambda: stream.received == 2, 'the second input')
        assert node.modes_received == 1 and node.modes_applied == 1
        assert node.modes_retuned_on_tick == 1
        assert node._modes_report()['modes_in_force'][0]['omega_n'] == W * 5.0
        want = realize(design_modes('ei', [W * 5.0], [0.0], vtol=0.05, humps=2,
                                    derivatives=1), 50.0)
        np.testing.assert_allclose(node.plan.taps.taps, want.taps, atol=1e-9)
        n = change + len(want.taps) + 5
        _tick_until(ros, node, lambda: stream.published >= n, 'the step through the taps')
        ros.spin_until(lambda: len(out) >= stream.published, what='every output')
        u = np.array([1.0] * change + [3.0] * (len(out) - change))
        np.testing.assert_allclose(data(out)[:, 0], superposed(u, u[0], h0, [
            (change, node.plan.effective.dense())])[:, 0], atol=1e-12)
    finally:
        ros.remove(node)


def _tick_when_due(ros, node, predicate, what, timeout=10.0):
    """:func:`_tick_until`, calling the node's tick only when one is due (as
    its thread does: every call publishes a tick, and takes the inputs
    waiting then)."""
    import time
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError(what)
        sched = node.schedule
        if sched.t0 is not None:
            wait = (sched.stamp_ns(sched.n_last + 1) - node.get_clock().now().nanoseconds) * 1e-9
            if wait > 0.0:
                ros.spin_once(min(wait, 0.002))
                continue
        node._locked_tick()


def test_a_retune_that_does_not_fit_before_the_outputs_is_made_after_them(ros, monkeypatch):
    """The tick that takes an input whose modes' retune would make its
    outputs late (here: every retune "costs" more than the time left before
    the outputs, and less than what is left after them) publishes first with
    the taps in force, then retunes on the tick thread; the new taps are in
    force from the next tick, so that input is shaped with the old ones and
    the next with the new: the superposition reference with the retune
    frozen at the tick after the input."""
    node = _node_ticked_by_the_test(ros, '/m_defer', monkeypatch)
    try:
        period = 1.0 / 50.0
        budgets = []

        def fits(modes, budget_s):
            budgets.append(budget_s)
            return budget_s > period      # only after a tick's outputs
        monkeypatch.setattr(node._retuner, 'fits', fits)
        stream, modes, inp, out = _tick_topics(ros, node)
        h0 = np.asarray(node.plan.effective.dense())
        inp.publish(arr([1.0]))
        _tick_when_due(ros, node, lambda: stream.received == 1, 'the first input')
        _tick_when_due(ros, node, lambda: stream.published >= 3, 'ticks after it')
        modes.publish(Float64MultiArray(data=[W * 5.0, 0.0]))
        ros.spin_for(0.3)                                         # delivered by now
        _tick_when_due(ros, node, lambda: stream.published >= 6, 'ticks without input')
        inp.publish(arr([3.0]))
        _tick_when_due(ros, node, lambda: stream.received == 2, 'the second input')
        change = stream.published - 1        # the output of the tick that took it
        assert len(budgets) == 2 and budgets[0] < period < budgets[1]
        assert node.modes_retuned_on_tick == 1 and node.modes_applied == 0
        _tick_when_due(ros, node, lambda: stream.published >= change + 2, 'the next tick')
        assert node.modes_applied == 1
        h1 = np.asarray(node.plan.effective.dense())
        want = realize(design_modes('ei', [W * 5.0], [0.0], vtol=0.05, humps=2,
                                    derivatives=1), 50.0)
        np.testing.assert_allclose(node.plan.taps.taps, want.taps, atol=1e-9)
        _tick_when_due(ros, node, lambda: stream.published >= change + 4, 'ticks before the third')
        inp.publish(arr([4.0]))
        _tick_when_due(ros, node, lambda: stream.received == 3, 'the third input')
        third = stream.published - 1
        n = third + len(want.taps) + 5
        _tick_when_due(ros, node, lambda: stream.published >= n, 'the steps through the taps')
        ros.spin_until(lambda: len(out) >= stream.published, what='every output')
        u = np.array([1.0] * change + [3.0] * (third - change) + [4.0] * (len(out) - third))
        np.testing.assert_allclose(data(out)[:, 0], superposed(u, u[0], h0, [
            (change + 1, h1)])[:, 0], atol=1e-12)
    finally:
        ros.remove(node)
