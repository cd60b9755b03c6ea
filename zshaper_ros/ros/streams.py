# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node's streams: one input topic to one output topic each.

:class:`SetpointStream` holds the newest input (the latest-value slot the
ticks read) and publishes at the ticks; :class:`TrajectoryStream` shapes each
joint trajectory whole on arrival.  :func:`make_stream` chooses the class by
message type (:data:`STREAM_CLASSES`).  doc/design.md, "The ROS shell".
"""
from __future__ import annotations

from .messages import (BadMessage, make_adapter, normalize_type_name, trajectory_from_msg,
                       trajectory_to_msg, TRAJECTORY_TYPE)
from .ros_common import count_rejection, create_publisher
from ..core.design import identity
from ..core.params import FOLLOW_JOINT_TRAJECTORY_TYPE
from ..core.schedule import InputWatch
from ..core.stream import ShaperStream
from ..core.trajectory import TrajectoryError, TrajectoryShaper

__all__ = ['StreamBase', 'SetpointStream', 'TrajectoryStream', 'STREAM_CLASSES', 'make_stream',
           'impulses_in_force', 'follow_joint_trajectory']


class StreamBase:
    """What every stream counts for /diagnostics, and how it refuses a message."""

    #: whether the stream publishes at the ticks
    ticks = False
    stamped = False

    def __init__(self, node, shaping, name: str, input_timeout: float) -> None:
        self.node, self.shaping, self.name = node, shaping, name
        self.received = self.rejected = self.published = 0
        self.rejected_reported = 0  # rejections already counted in a diagnostics report
        self.last_reason = ''
        self.input = InputWatch(input_timeout)

    def reject(self, what: str, exc: Exception) -> None:
        """Count a refused message, keep its reason and warn (throttled)."""
        count_rejection(self, what, exc)

    def tick(self, k: int, stamp) -> None:
        """Advance ``k`` ticks (lock held)."""

    def retune(self, plan) -> None:
        """Take the design ``plan`` from the next tick on (lock held)."""

    @property
    def initialized(self) -> bool:
        return self.received > 0


class SetpointStream(StreamBase):
    """Setpoints decoded by the callback into the held input; published at the ticks."""

    ticks = True

    def __init__(self, node, shaping, name, type_name, input_topic, output_topic, qos) -> None:
        super().__init__(node, shaping, name, node.get_parameter('input_timeout').value)
        self.adapter = make_adapter(type_name)
        self.type_name = self.adapter.type_name
        self.stamped = self.adapter.stamped
        self.core = ShaperStream(shaping.plan.effective)
        cls = self.adapter.msg_class
        self.pub = create_publisher(node, cls, output_topic, qos)
        self.sub = node.create_subscription(cls, input_topic, self.on_input, qos)

    def on_input(self, msg) -> None:
        """Decode an input (a subscription callback) into the latest-value slot."""
        with self.shaping.lock:
            try:
                index, values = self.adapter.decode(msg)
            except BadMessage as exc:
                self.reject('input', exc)
                return
            self.core.set_input(values, index)
            self.shaping.fresh = True
            self.received += 1
            self.input.seen(self.node.get_clock().now().nanoseconds)

    @property
    def initialized(self) -> bool:
        return self.core.initialized

    def tick(self, k: int, stamp) -> None:
        if self.core.initialized:
            self.pub.publish(self.adapter.encode(self.core.tick(k), stamp))
            self.published += 1

    def retune(self, plan) -> None:
        self.core.retune(plan.effective)

    def reset(self) -> None:
        self.core.reset()
        self.adapter.reset()

    def status_values(self) -> dict:
        return {'channels': self.core.n_channels}


class TrajectoryStream(StreamBase):
    """
    Each trajectory shaped whole with the design in force, published once.

    A zero stamp starts at the node clock at receipt, which is when a
    replacement of a trajectory still executing takes over.
    """

    def __init__(self, node, shaping, name, type_name, input_topic, output_topic, qos) -> None:
        from trajectory_msgs.msg import JointTrajectory
        super().__init__(node, shaping, name, 0.0)   # one message per move: never stale
        self.type_name = TRAJECTORY_TYPE
        self.core = TrajectoryShaper(node.get_parameter('trajectory_dt').value)
        self.replaced = 0
        self.pub = create_publisher(node, JointTrajectory, output_topic, qos)
        self.sub = node.create_subscription(JointTrajectory, input_topic, self.on_input, qos)

    def shaper(self, plan=None):
        """Return the impulses in force (none: a single one, the input unchanged)."""
        return impulses_in_force(plan or self.shaping.plan)

    def on_input(self, msg) -> None:
        plan = self.shaping.for_input()    # the modes waiting switched in first
        get = self.node.get_parameter
        now = self.node.get_clock().now().nanoseconds
        try:
            traj, stamp_ns = trajectory_from_msg(
                msg, get('trajectory_joints').value or None,
                get('allow_nonzero_velocity_at_trajectory_end').value)
            if stamp_ns and stamp_ns + int(traj.times_ns[-1]) < now:
                raise BadMessage(f'stamped {stamp_ns * 1e-9:.9f} s, it ends '
                                 f'{(now - stamp_ns - traj.times_ns[-1]) * 1e-9:.3f} s in '
                                 'the past')
            self.core.dt = get('trajectory_dt').value
            shaped = self.core.shape(traj, self.shaper(plan), stamp_ns or now)
        except (BadMessage, TrajectoryError) as exc:
            self.reject('trajectory', exc)
            return
        self.received += 1
        self.replaced += int(shaped.replaced)
        self.input.seen(now)
        self.pub.publish(trajectory_to_msg(shaped, stamp_ns, msg.header.frame_id))
        self.published += 1

    def reset(self) -> None:
        self.core.reset()

    def status_values(self) -> dict:
        names = self.core.joint_names or ()
        until = self.core.executing_until_ns
        return {'joints': len(names), 'replacements': self.replaced,
                'executing_until_s': float('nan') if until is None else until * 1e-9,
                'trajectory_dt_s': self.core.dt}


def impulses_in_force(plan):
    """Return the impulses a trajectory is shaped with (disabled: the input unchanged)."""
    active = plan.config['enabled'] and plan.config['shaper'] != 'none'
    return plan.shaper if active else identity()


def follow_joint_trajectory(node, shaping, name, type_name, input_topic, output_topic, qos):
    """Return the FollowJointTrajectory proxy (control_msgs is loaded only here)."""
    from .trajectory_action import TrajectoryActionProxy

    def shaper():
        return impulses_in_force(shaping.for_input())   # the modes waiting switched in first
    return TrajectoryActionProxy(node, name, input_topic, output_topic, shaper)


#: The stream class of a message type (normalized name); any other: SetpointStream.
STREAM_CLASSES = {TRAJECTORY_TYPE: TrajectoryStream,
                  FOLLOW_JOINT_TRAJECTORY_TYPE: follow_joint_trajectory}


def make_stream(node, shaping, name, type_name, input_topic, output_topic, qos) -> StreamBase:
    """Return the stream of ``type_name`` from ``input_topic`` to ``output_topic``."""
    cls = STREAM_CLASSES.get(normalize_type_name(type_name), SetpointStream)
    return cls(node, shaping, name, type_name, input_topic, output_topic, qos)
