# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node's ``modes`` topic in-process, over real topics.

Ticked by a test-published /clock (``timer``) or by the node's own tick
thread (``thread``, the default tick source).  Expectations from first
principles: the outputs are the superposition of plain numpy convolutions
(test/reference.py) with the taps the node reports on ``~/describe`` for
each retune; the taps of a scheduled design are those realize() makes for
those modes.
"""
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter
from reference import superposed
from shaper_rig import arr, data, ModesRig, RATE, step_ramp, system_time_node
from std_msgs.msg import Float64MultiArray

from zshaper_ros.core.design import design_modes
from zshaper_ros.core.realize import realize
from zshaper_ros.ros.ros_common import reliable_qos

#: the harness publishes a test-driven /clock (``ros.clock``)
TEST_CLOCK = True
W = 2 * math.pi
SOURCES = pytest.mark.parametrize('thread', [False, True], ids=['timer', 'thread'])


def realized(modes, rate=RATE, humps=2, vtol=0.05):
    """Return the taps realize() makes for ``modes`` in the default family."""
    return realize(design_modes('ei', [w for w, _ in modes], [z for _, z in modes],
                                vtol=vtol, humps=humps, derivatives=1), rate).taps


def test_each_modes_message_retunes_bumplessly_from_the_next_tick(ros):
    with ModesRig(ros, '/m_bumpless') as rig:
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


@SOURCES
def test_a_change_of_the_mode_parameters_makes_them_the_design_again(ros, thread):
    with ModesRig(ros, f'/m_params_{thread:d}', thread=thread) as rig:
        rig.send(arr([0.0]))
        rig.tick()
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        assert rig.describe()['design_source'] == 'scheduled'
        # another design parameter: the scheduled modes stay, with 3 humps
        assert all(r.successful for r in rig.params.set_parameters({'humps': 3}))
        d = rig.describe()
        assert d['design_source'] == 'scheduled' and d['spec']['humps'] == 3
        assert d['spec']['omega_n'] == pytest.approx(W * 5.0)
        # a mode parameter: the parameters are the design again
        assert all(r.successful for r in rig.params.set_parameters({'omega_n': 30.0}))
        d = rig.describe()
        assert d['design_source'] == 'parameters'
        assert d['modes_in_force'] == [{'omega_n': 30.0, 'frequency_hz': 30.0 / W, 'zeta': 0.0}]
        assert d['spec']['omega_n'] == 30.0 and d['spec']['humps'] == 3
        # scheduled again, then the same omega_n given again: the parameters are
        # the design again (a set of unchanged values otherwise plans nothing)
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        assert rig.describe()['design_source'] == 'scheduled'
        assert all(r.successful for r in rig.params.set_parameters({'omega_n': 30.0}))
        d = rig.describe()
        assert d['design_source'] == 'parameters' and d['spec']['omega_n'] == 30.0


BAD = [([float('nan'), 0.0], 'omega_n'),
       ([25.0], 'pairs'),
       ([25.0, 0.0, 30.0], 'pairs'),
       ([], 'at least one'),
       ([-3.0, 0.0], 'omega_n'),
       ([25.0, 1.5], 'zeta'),
       ([W * 150.0, 0.0], 'Nyquist'),          # above Nyquist at 200 Hz
       ([W * 90.0, 0.0], 'too low')]           # below Nyquist, its upper zero is not


@SOURCES
def test_a_bad_modes_message_is_rejected_with_a_reason_and_changes_nothing(ros, thread):
    with ModesRig(ros, f'/m_bad_{thread:d}', params={'diagnostics_period': 3600.0},
                  thread=thread) as rig:
        rig.send(arr([1.0]))
        rig.tick()
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        before = rig.describe()
        for i, (values, why) in enumerate(BAD, start=1):
            # rejected on receipt, or (a rate too low for the design) when
            # its preparation fails, reported at the next tick
            rig.publish_modes(values)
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


@SOURCES
def test_a_message_naming_the_newest_modes_again_changes_nothing(ros, thread):
    """
    Check that a message naming the newest modes again changes nothing.

    Modes sent again (a scheduler publishing at a fixed rate) are counted
    as repeated: no retune, no segment in flight; the parameters' own modes
    sent while the parameters are the design make them scheduled.
    """
    with ModesRig(ros, f'/m_repeat_{thread:d}', thread=thread) as rig:
        rig.send(arr([0.0]))
        rig.tick()
        (w, z), = rig.in_force()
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


def test_on_the_tick_thread_modes_are_applied_and_a_bad_one_rejected(ros):
    """
    Check that on the tick thread modes are applied and a bad one rejected.

    On the system clock (the tick thread) each good ``modes`` message is
    switched in with the taps realize() makes, a bad one is rejected with its
    reason; after use_sim_time a timer ticks and messages are still taken.
    """
    node = system_time_node(ros, '/m_thread', rate_hz=50.0)
    try:
        assert node.tick_source == 'thread'
        pub = ros.node.create_publisher(Float64MultiArray, node.modes_sub.topic_name,
                                        reliable_qos())
        ros.wait_for_subscribers(pub)
        for i, f in enumerate((3.0, 3.2, 3.4, 3.6, 5.0)):
            pub.publish(Float64MultiArray(data=[W * f, 0.0]))
            ros.spin_until(lambda: node.modes_applied >= i + 1, what=f'modes {f} Hz applied')
            np.testing.assert_allclose(node.plan.taps.taps, realized([(W * f, 0.0)], 50.0),
                                       atol=1e-9)
        assert node.modes_received == 5 and node.modes_retuned_on_tick <= 5
        pub.publish(Float64MultiArray(data=[W * 5.0]))          # odd length
        ros.spin_until(lambda: node.modes_rejected >= 1, what='modes rejected')
        status = node.diagnostics().status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert 'pairs' in status.message and values['design_source'] == 'scheduled'
        node.set_parameters([Parameter('use_sim_time', value=True)])
        assert node.tick_source == 'timer'
        received = node.modes_received
        pub.publish(Float64MultiArray(data=[W * 5.5, 0.0]))
        ros.spin_until(lambda: node.modes_received > received, what='modes taken')
    finally:
        ros.remove(node)


@SOURCES
def test_a_modes_message_during_a_parameter_redesign_is_neither_lost_nor_rolled_back(
        ros, thread):
    """
    Check that a modes message during a parameter redesign is neither lost nor rolled back.

    A ``modes`` message that arrives while a parameter change is being
    re-designed (after its validation, before it is put in force) stays the
    newest: it is retuned in the new family and put in force, not dropped
    and not replaced by the modes the re-design started from.
    """
    with ModesRig(ros, f'/m_race_{thread:d}', thread=thread) as rig:
        node = rig.node
        rig.send(arr([0.0]))
        rig.tick()
        rig.schedule([(W * 5.0, 0.0)])
        rig.tick()
        assert rig.in_force() == [(W * 5.0, 0.0)]
        late = [(W * 6.0, 0.0)]

        def meanwhile(params):
            # runs between the node's validation and its post-set callback
            received = node.modes_received
            rig.modes_pub.publish(Float64MultiArray(data=[W * 6.0, 0.0]))
            ros.spin_until(lambda: node.modes_received > received, what='modes received')
        node.add_post_set_parameters_callback(meanwhile)
        try:
            assert node.set_parameters([Parameter('humps', value=3)])[0].successful
        finally:
            node.remove_post_set_parameters_callback(meanwhile)
        ros.spin_until(lambda: not rig.modes_topic()['pending'], what='the late modes retuned')
        rig.tick()
        d = rig.describe()
        assert d['design_source'] == 'scheduled' and d['spec']['humps'] == 3
        assert rig.in_force() == late
        np.testing.assert_allclose(d['taps'], realized(late, humps=3), atol=1e-9)
        assert d['modes_topic']['received'] == 2 and d['modes_topic']['rejected'] == 0


def test_a_parameter_set_then_modes_at_the_same_parameters_design_nothing_new(ros):
    """Check that a parameter re-design and a ``modes`` retune share one design cache."""
    with ModesRig(ros, '/m_cache') as rig:
        cache = rig.node.shaping.modes.cache
        rig.send(arr([0.0]))
        rig.tick()
        assert rig.node.set_parameters([Parameter('zeta', value=0.0371)])[0].successful
        made, hits = len(cache), cache.hits
        rig.schedule([(W * 4.0, 0.0371)])            # the parameters' own mode ...
        rig.schedule([(W * 4.6, 0.0371)])            # ... and another omega_n at its damping
        rig.tick()
        assert rig.in_force() == [(W * 4.6, 0.0371)]
        assert len(cache) == made and cache.hits == hits + 2
        np.testing.assert_allclose(rig.describe()['taps'], realized([(W * 4.6, 0.0371)]),
                                   atol=1e-12)
