# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""The plant node test rig: a plant in-process and a stand-in shaper in lockstep."""
import numpy as np
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from rostest_util import Collector, TEST_DEPTH
from zshaper_ros.core.plant import SpringParams, TwoMassPlant
from zshaper_ros.ros.messages import make_adapter, MessageEncoder
from zshaper_ros.ros.plant_node import PlantNode
from zshaper_ros.ros.ros_common import reliable_qos

RATE = 500.0
DT_NS = 2_000_000


def make_plant(ros, ns, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(PlantNode(namespace=ns, context=ros.context, parameter_overrides=overrides))


def Encoder(type_name):
    """Two channels where the type allows (JointState joints a and b)."""
    return MessageEncoder(type_name, channels=2, joints=('a', 'b'))


def move(n_channels, n_ticks, type_name=''):
    """
    Return commands: channel 0 moves 0 -> 0.1 over 20 ticks.

    Channel 1 (if any) steps to -0.05; a quaternion (PoseStamped) stays the
    identity.
    """
    cmd = np.zeros((n_ticks, n_channels))
    cmd[:, 0] = 0.1 * np.clip(np.arange(n_ticks) / 20.0, 0.0, 1.0)
    if n_channels > 1:
        cmd[5:, 1] = -0.05
    if type_name.endswith('PoseStamped'):
        cmd[:, 1] = 0.0
        cmd[:, 3:] = (0.0, 0.0, 0.0, 1.0)
    return cmd


def expected(cmd, params=SpringParams(), dt=1 / RATE):
    return TwoMassPlant(params).simulate(cmd, dt)


class Responder:
    """
    Stand in for a shaper with use_sim_time: one command per new /clock time.

    In order; ``pause_at`` holds back command i until resumed.
    """

    def __init__(self, ros, topic, msgs, stamped=None):
        self.msgs, self.i, self.last, self.active = list(msgs), 0, -1, False
        self.pause_at = None
        self.stamped = stamped
        self.pub = ros.node.create_publisher(type(self.msgs[0]), topic, reliable_qos(TEST_DEPTH))
        self.sub = ros.node.create_subscription(Clock, '/clock', self._on_clock,
                                                reliable_qos(10))

    def _on_clock(self, msg):
        t = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        if (not self.active or t <= self.last or self.i >= len(self.msgs)
                or self.i == self.pause_at):
            return
        self.last = t
        m = self.msgs[self.i]
        if self.stamped:
            m.header.stamp = msg.clock
        self.pub.publish(m)
        self.i += 1

    def close(self, ros):
        ros.node.destroy_subscription(self.sub)
        ros.node.destroy_publisher(self.pub)


def run_lockstep(ros, plant, ns, msgs, stamped=False, pause=None):
    """Drive a simulation-mode plant with ``msgs``; returns the payloads."""
    payload = Collector(ros, plant.adapter.msg_class, f'{ns}/payload', depth=5000)
    resp = Responder(ros, f'{ns}/command', msgs, stamped)
    ros.wait_for_subscribers(resp.pub)
    ros.spin_until(lambda: payload.sub.get_publisher_count() >= 1, 10, 'payload publisher')
    if pause is not None:
        resp.pause_at = pause[0]
    resp.active = True
    if pause is not None:
        ros.spin_until(lambda: resp.i == pause[0], 30, 'commands before the pause')
        ros.spin_until(lambda: plant.steps == pause[0], 30, 'steps before the pause')
        pause[1]()
        resp.pause_at = None
    ros.spin_until(lambda: len(payload) >= len(msgs), 60, 'all payloads')
    resp.close(ros)
    ros.node.destroy_subscription(payload.sub)
    return payload.messages[:len(msgs)]


def values_of(type_name, msgs):
    dec = make_adapter(type_name)
    return np.array([dec.decode(m)[1] for m in msgs])
