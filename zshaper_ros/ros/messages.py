# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Message adapters: ROS messages <-> channel vectors.

The streaming core (:mod:`zshaper_ros.core.stream`) and the plant simulation work
on plain float vectors, one entry per *channel*.  An adapter turns a message of
one ROS type into channel values and a channel vector back into a message of
the same type (:func:`make_adapter`); both the shaper node and the plant node
use them.  :func:`trajectory_from_msg` and :func:`trajectory_to_msg` read and
write whole joint trajectories (no adapter: a trajectory is shaped as a whole).
:class:`MessageEncoder` makes new messages of a type from channel vectors;
:class:`PayloadView` is the plant's view of a command type.

doc/design.md ("Message adapters") gives the usage, the channel layout of every
type and what the adapters reject.
"""
from __future__ import annotations

import array
import copy
from typing import Optional, Sequence

from builtin_interfaces.msg import Time
import numpy as np

from ..core.params import MESSAGE_TYPES, STREAM_TYPES, TRAJECTORY_TYPE
from ..core.stream import apply_update

__all__ = ['BadMessage', 'Adapter', 'ADAPTERS', 'MESSAGE_TYPES', 'make_adapter',
           'normalize_type_name', 'apply_update', 'stamp', 'MessageEncoder', 'PayloadView',
           'TRAJECTORY_TYPE', 'STREAM_TYPES', 'trajectory_from_msg', 'trajectory_to_msg',
           'time_ns']


class BadMessage(ValueError):
    """A message that cannot be shaped; ``str()`` says why."""


def normalize_type_name(name: str) -> str:
    """``pkg/msg/Name`` for ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = str(name).strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    return '/'.join(parts)


def stamp(nanoseconds: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds."""
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def _float_field(msg, field: str, n: int) -> np.ndarray:
    """
    Zero the float64[] ``field`` of ``msg`` and return a writable view onto it.

    Set the float64[] ``field`` of ``msg`` to n zeros and return a writable
    numpy view onto the array the message stores (rclpy keeps float64[]
    fields as ``array.array('d')``), so encoding writes in place.
    """
    setattr(msg, field, array.array('d', bytes(8 * n)))
    stored = getattr(msg, field)
    return np.frombuffer(stored, dtype=np.float64) if n else np.zeros(0)


def _check_finite(values: np.ndarray) -> np.ndarray:
    if not np.isfinite(values).all():
        raise BadMessage('non-finite value (NaN or Inf) in message')
    return values


class Adapter:
    """
    The base adapter: a fixed number of channels of one message type.

    Base adapter: a fixed number of channels read by ``_read`` and written
    by ``_write``.  Subclasses define :attr:`type_name`, :attr:`msg_class`,
    :attr:`channel_names` and the two hooks.
    """

    type_name: str = ''
    msg_class: type = type(None)
    stamped: bool = False

    def __init__(self) -> None:
        self._out = self.msg_class()
        self.reset()

    # -- what every adapter offers -----------------------------------------
    @property
    def n_channels(self) -> int:
        return len(self.channel_names)

    def reset(self) -> None:
        """Forget what earlier messages taught (frame_id and subclass state)."""
        self.frame_id = ''

    def decode(self, msg) -> tuple[Optional[np.ndarray], np.ndarray]:
        """``(index, values)`` of a message; raises :class:`BadMessage`."""
        values = _check_finite(self._read(msg))
        if self.stamped:
            self.frame_id = msg.header.frame_id
        return None, values

    def encode(self, values: np.ndarray, stamp=None):
        """
        Fill the preallocated output message from channel ``values`` and return it.

        The preallocated output message filled from channel ``values``
        (length ``n_channels``); ``stamp`` goes into the header if stamped.
        """
        self._write(self._out, values)
        if self.stamped:
            if stamp is not None:
                self._out.header.stamp = stamp
            self._out.header.frame_id = self.frame_id
        return self._out

    def prototype(self, channels: int = 1, joints: Optional[Sequence[str]] = None):
        """
        Make a new message of this type at rest at zero.

        A new message of this type at rest at zero (``channels`` entries
        for a variable layout; the joints named ``joints`` for JointState).
        """
        return self.msg_class()

    # -- hooks ---------------------------------------------------------------
    channel_names: list = []

    def _read(self, msg) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _write(self, out, values: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


# --------------------------------------------------------------------------
# fixed layouts: a list of (object path, attribute) pairs

class _FixedAdapter(Adapter):
    """Adapter for a message whose channels are named float fields."""

    #: (sub-object, attribute) pairs relative to :meth:`_root`
    fields: list[tuple[str, str]] = []

    @staticmethod
    def _root(msg):
        return msg

    @property
    def channel_names(self) -> list[str]:  # type: ignore[override]
        return [f'{p}.{a}' if p else a for p, a in self.fields]

    def _read(self, msg) -> np.ndarray:
        base = self._root(msg)
        return np.array([getattr(getattr(base, p) if p else base, a) for p, a in self.fields],
                        dtype=np.float64)

    def _write(self, out, values: np.ndarray) -> None:
        base = self._root(out)
        for (p, a), v in zip(self.fields, values.tolist()):
            setattr(getattr(base, p) if p else base, a, v)


def _xyz(prefix: str) -> list[tuple[str, str]]:
    return [(prefix, c) for c in 'xyz']


class Float64Adapter(_FixedAdapter):
    from std_msgs.msg import Float64 as msg_class
    type_name = 'std_msgs/msg/Float64'
    fields = [('', 'data')]


class TwistAdapter(_FixedAdapter):
    from geometry_msgs.msg import Twist as msg_class
    type_name = 'geometry_msgs/msg/Twist'
    fields = _xyz('linear') + _xyz('angular')


class TwistStampedAdapter(TwistAdapter):
    from geometry_msgs.msg import TwistStamped as msg_class
    type_name = 'geometry_msgs/msg/TwistStamped'
    stamped = True

    @staticmethod
    def _root(msg):
        return msg.twist


class PointStampedAdapter(_FixedAdapter):
    from geometry_msgs.msg import PointStamped as msg_class
    type_name = 'geometry_msgs/msg/PointStamped'
    fields = [('point', c) for c in 'xyz']
    stamped = True


class PoseStampedAdapter(_FixedAdapter):
    """
    A pose: position linearly, orientation as a sign-aligned quaternion.

    Position linearly; orientation normalized, sign-aligned to the previous
    input quaternion, shaped linearly, normalized on output.
    """

    from geometry_msgs.msg import PoseStamped as msg_class
    type_name = 'geometry_msgs/msg/PoseStamped'
    fields = _xyz('position') + [('orientation', c) for c in 'xyzw']
    stamped = True

    @staticmethod
    def _root(msg):
        return msg.pose

    def reset(self) -> None:
        super().reset()
        self._prev_q: Optional[np.ndarray] = None

    def decode(self, msg):
        values = _check_finite(self._read(msg))
        q = values[3:]
        norm = float(np.linalg.norm(q))
        if not norm > 1e-9:
            raise BadMessage('zero quaternion in pose.orientation')
        q /= norm
        if self._prev_q is not None and float(np.dot(q, self._prev_q)) < 0.0:
            q *= -1.0
        self._prev_q = q.copy()
        self.frame_id = msg.header.frame_id
        return None, values

    def prototype(self, channels: int = 1, joints=None):
        msg = self.msg_class()
        msg.pose.orientation.w = 1.0
        return msg

    def _write(self, out, values: np.ndarray) -> None:
        v = values.copy()
        norm = float(np.linalg.norm(v[3:]))
        if norm > 0.0:
            v[3:] /= norm
        else:  # cannot happen with nonnegative taps over same-hemisphere inputs
            v[3:] = (0.0, 0.0, 0.0, 1.0)
        super()._write(out, v)


# --------------------------------------------------------------------------
# variable layouts

class Float64MultiArrayAdapter(Adapter):
    """``data[i]`` is channel i; the first message fixes the length."""

    from std_msgs.msg import Float64MultiArray as msg_class
    type_name = 'std_msgs/msg/Float64MultiArray'

    def reset(self) -> None:
        super().reset()
        self._n: Optional[int] = None
        self._view = np.zeros(0)

    @property
    def channel_names(self) -> list[str]:  # type: ignore[override]
        return [f'data[{i}]' for i in range(self._n or 0)]

    @property
    def n_channels(self) -> int:
        return self._n or 0

    def prototype(self, channels: int = 1, joints=None):
        return self.msg_class(data=[0.0] * int(channels))

    def decode(self, msg):
        values = np.array(msg.data, dtype=np.float64)
        n = len(values)
        if n == 0:
            raise BadMessage('empty Float64MultiArray')
        if self._n is not None and n != self._n:
            raise BadMessage(f'Float64MultiArray length changed from {self._n} to {n}')
        _check_finite(values)
        if self._n is None:
            self._n = n
            self._out.layout = msg.layout
            self._view = _float_field(self._out, 'data', n)
        return None, values

    def encode(self, values: np.ndarray, stamp=None):
        np.copyto(self._view, values)
        return self._out


class JointStateAdapter(Adapter):
    """
    Joint states: one channel per joint and field, as they first appear.

    Channels ``<joint>.<field>``, allocated as (joint, field) pairs first
    appear; output joints in order of first appearance.
    """

    from sensor_msgs.msg import JointState as msg_class
    type_name = 'sensor_msgs/msg/JointState'
    stamped = True
    FIELDS = ('position', 'velocity', 'effort')

    def reset(self) -> None:
        super().reset()
        self._joints: list[str] = []
        self._joint_index: dict[str, int] = {}
        #: per field: joint index -> channel index
        self._channels: dict[str, dict[int, int]] = {f: {} for f in self.FIELDS}
        self._names: list[str] = []
        self._cache_key = None
        self._cache_index = None
        self._layout_dirty = True

    @property
    def channel_names(self) -> list[str]:  # type: ignore[override]
        return list(self._names)

    @property
    def joints(self) -> list[str]:
        """Known joints, in output order."""
        return list(self._joints)

    #: the joint of a one-channel prototype without names
    DEFAULT_JOINT = 'payload_joint'

    def prototype(self, channels: int = 1, joints=None):
        names = list(joints) if joints else (
            [self.DEFAULT_JOINT] if channels == 1 else [f'joint{i}' for i in range(channels)])
        return self.msg_class(name=names, position=[0.0] * len(names))

    def decode(self, msg):
        names = tuple(msg.name)
        n = len(names)
        if n == 0:
            raise BadMessage('JointState with no joint names')
        present = []
        parts = []
        for f in self.FIELDS:
            arr = getattr(msg, f)
            if len(arr) == 0:
                continue
            if len(arr) != n:
                raise BadMessage(f'JointState {f} has {len(arr)} values for {n} names')
            present.append(f)
            parts.append(np.frombuffer(arr, dtype=np.float64) if isinstance(arr, array.array)
                         else np.asarray(arr, dtype=np.float64))
        if not present:
            raise BadMessage('JointState with no position, velocity or effort')
        key = (names, tuple(present))
        if key != self._cache_key:
            if len(set(names)) != n:
                raise BadMessage('JointState with repeated joint names')
            if any(not name for name in names):
                raise BadMessage('JointState with an empty joint name')
        values = _check_finite(np.concatenate(parts))
        if key != self._cache_key:
            self._cache_index = self._allocate(names, present)
            self._cache_key = key
        self.frame_id = msg.header.frame_id
        return self._cache_index, values

    def _allocate(self, names, present) -> np.ndarray:
        """
        Return the channel indices of the fields ``present`` of joints ``names``.

        Channel indices for the fields ``present`` of joints ``names``
        (field-major, as decode concatenates), creating missing channels.
        """
        index = []
        for f in present:
            table = self._channels[f]
            for name in names:
                j = self._joint_index.get(name)
                if j is None:
                    j = self._joint_index[name] = len(self._joints)
                    self._joints.append(name)
                    self._layout_dirty = True
                c = table.get(j)
                if c is None:
                    c = table[j] = len(self._names)
                    self._names.append(f'{name}.{f}')
                    self._layout_dirty = True
                index.append(c)
        return np.asarray(index, dtype=np.intp)

    def _relayout(self) -> None:
        """
        Preallocate the output message for the joints and fields known.

        Names and, per complete field, a buffer and the channel indices it gathers.
        """
        out = self._out
        out.name = list(self._joints)
        nj = len(self._joints)
        self._gather = []
        for f in self.FIELDS:
            table = self._channels[f]
            if len(table) == nj:
                view = _float_field(out, f, nj)
                idx = np.asarray([table[j] for j in range(nj)], dtype=np.intp)
                self._gather.append((view, idx))
            else:
                _float_field(out, f, 0)
        self._layout_dirty = False

    def encode(self, values: np.ndarray, stamp=None):
        if self._layout_dirty:
            self._relayout()
        for view, idx in self._gather:
            np.take(values, idx, out=view)
        if stamp is not None:
            self._out.header.stamp = stamp
        self._out.header.frame_id = self.frame_id
        return self._out


#: type name -> adapter class
ADAPTERS: dict[str, type[Adapter]] = {
    cls.type_name: cls for cls in (
        Float64Adapter, Float64MultiArrayAdapter, JointStateAdapter, TwistAdapter,
        TwistStampedAdapter, PointStampedAdapter, PoseStampedAdapter)
}
assert set(ADAPTERS) == set(MESSAGE_TYPES), 'one adapter for each type the core lists'


def make_adapter(type_name: str) -> Adapter:
    """
    Make a fresh adapter for ``type_name`` (``pkg/msg/Name``).

    Raises ValueError naming the supported types for any other name.
    """
    name = normalize_type_name(type_name)
    try:
        return ADAPTERS[name]()
    except KeyError:
        raise ValueError(f"message_type must be one of {', '.join(MESSAGE_TYPES)}, "
                         f'got {type_name!r}') from None


# --------------------------------------------------------------------------
# built on the adapters

class MessageEncoder:
    """
    New messages of ``type_name`` from channel vectors.

    The layout of ``adapter.prototype(channels, joints)`` (JointState: the
    positions of ``joints``; Float64MultiArray: ``channels`` entries; the fixed
    types: every field).  Each call returns a new message.
    """

    def __init__(self, type_name: str, channels: int = 1,
                 joints: Optional[Sequence[str]] = None):
        self.adapter = make_adapter(type_name)
        _, rest = self.adapter.decode(self.adapter.prototype(channels, joints))
        #: the channel values of a message at rest at zero
        self.rest = np.array(rest, dtype=float)

    @property
    def n_channels(self) -> int:
        return self.adapter.n_channels

    def __call__(self, values, stamp_ns: Optional[int] = None):
        """
        Return a message of channel ``values``.

        A stamped type's header gets ``stamp_ns`` (integer nanoseconds).
        """
        msg = self.adapter.encode(np.asarray(values, dtype=float),
                                  None if stamp_ns is None else stamp(stamp_ns))
        return copy.deepcopy(msg)   # encode fills one preallocated message

    def position(self, x: float):
        """Return a message with the first channel at ``x``, the others at rest."""
        values = self.rest.copy()
        values[0] = x
        return self(values)


_POSITION = '.position'


class PayloadView:
    """
    The plant's view of a command type: the channels to follow, the payload message.

    Which command channels are positions to follow, and how the payload
    goes back into a message of the command's type.

    Every channel is a position, and the payload message has the command's
    layout - except for JointState, where the ``<joint>.position`` channels
    are followed and the payload carries position and velocity per joint.
    """

    def __init__(self, command_adapter: Adapter):
        self.cmd = command_adapter
        self.out = make_adapter(command_adapter.type_name)
        self.joint_state = isinstance(command_adapter, JointStateAdapter)
        self._key = None
        #: command channel indices of the positions followed
        self.positions = np.zeros(0, dtype=np.intp)

    def update(self, msg) -> None:
        """Learn the layout from an accepted command ``msg``."""
        if not self.joint_state:
            if self._key != self.cmd.n_channels:
                self.out.reset()
                self.out.decode(msg)          # same layout, frame and length
                self._key = self.cmd.n_channels
                self.positions = np.arange(self.cmd.n_channels, dtype=np.intp)
            self.out.frame_id = self.cmd.frame_id
            return
        names = self.cmd.channel_names
        if self._key != len(names):
            followed = [(i, n[:-len(_POSITION)]) for i, n in enumerate(names)
                        if n.endswith(_POSITION)]
            self.positions = np.array([i for i, _ in followed], dtype=np.intp)
            joints = [j for _, j in followed]
            proto = self.out.msg_class(name=joints, position=[0.0] * len(joints),
                                       velocity=[0.0] * len(joints))
            self.out.reset()
            self._out_index, _ = self.out.decode(proto)
            self._key = len(names)
        self.out.frame_id = self.cmd.frame_id

    def encode(self, position: np.ndarray, velocity: np.ndarray, stamp=None):
        """
        Return the payload message of the followed channels' position and velocity.

        The payload message of the followed channels' ``position`` and
        ``velocity`` (preallocated and reused, as ``Adapter.encode``).
        """
        if not self.joint_state:
            return self.out.encode(position, stamp)
        values = np.empty(self.out.n_channels)
        values[self._out_index] = np.concatenate((position, velocity))
        return self.out.encode(values, stamp)

    def applied(self, held: np.ndarray, stamp):
        """Return the command applied at a tick as a stamped JointState (``applied``)."""
        names = self.cmd.channel_names if self.joint_state else ()
        joints = [n[:-len(_POSITION)] for n in names if n.endswith(_POSITION)] or \
            [f'channel_{i}' for i in range(len(held))]
        msg = JointStateAdapter.msg_class(name=joints, position=[float(v) for v in held])
        msg.header.stamp = stamp
        return msg

    def at_rest(self):
        """
        Return a payload at rest at 0, or None where the layout needs a command.

        A robot's state topic publishes from the start; the array types can
        too, a JointState cannot before it knows the joints' names.
        """
        if self.cmd.type_name == 'std_msgs/msg/Float64MultiArray':
            return self.out.msg_class(data=[0.0])
        if self.cmd.type_name == 'std_msgs/msg/Float64':
            return self.out.msg_class(data=0.0)
        return None


# --------------------------------------------------------------------------
# joint trajectories (shaped whole, no adapter)

def time_ns(t) -> int:
    """Integer nanoseconds of a ``builtin_interfaces`` Time or Duration."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def trajectory_from_msg(msg, joints: Optional[Sequence[str]] = None,
                        allow_end_velocity: bool = False):
    """
    Read and validate a ``trajectory_msgs/msg/JointTrajectory``.

    (validated :class:`~zshaper_ros.core.trajectory.Trajectory`, stamp in ns)
    of a ``trajectory_msgs/msg/JointTrajectory``; ``joints``: the joints
    expected (any order) or None; ``allow_end_velocity``: accept a moving
    last point.  BadMessage with the reason otherwise.
    """
    from ..core.trajectory import TrajectoryError, make_trajectory
    times, P, V, A, E = [], [], [], [], []
    for p in msg.points:          # one pass: each field access is a Python call
        d = p.time_from_start
        times.append(d.sec * 1_000_000_000 + d.nanosec)
        P.append(p.positions)
        V.append(p.velocities)
        A.append(p.accelerations)
        E.append(p.effort)
    try:
        traj = make_trajectory(msg.joint_names, times, P, V, A, E, joints, allow_end_velocity)
    except TrajectoryError as exc:
        raise BadMessage(str(exc)) from None
    return traj, time_ns(msg.header.stamp)


def trajectory_to_msg(traj, stamp_ns: int = 0, frame_id: str = ''):
    """
    Make a ``trajectory_msgs/msg/JointTrajectory`` of a trajectory.

    A ``trajectory_msgs/msg/JointTrajectory`` of a
    :class:`~zshaper_ros.core.trajectory.Trajectory` (the fields each point has)
    or a :class:`~zshaper_ros.core.trajectory.ShapedTrajectory` (all three).
    """
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    msg.header.stamp = stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.joint_names = list(traj.joint_names)
    n = len(traj.times_ns)
    has_v = getattr(traj, 'has_velocities', np.ones(n, dtype=bool))
    has_a = getattr(traj, 'has_accelerations', np.ones(n, dtype=bool))
    P = np.ascontiguousarray(traj.positions, dtype=np.float64)
    V = np.ascontiguousarray(traj.velocities, dtype=np.float64)
    A = np.ascontiguousarray(traj.accelerations, dtype=np.float64)
    points = []
    Pb, Vb, Ab = P.tobytes(), V.tobytes(), A.tobytes()
    row = 8 * P.shape[1]
    for i, (t, hv, ha) in enumerate(zip(traj.times_ns.tolist(), has_v.tolist(),
                                        has_a.tolist())):
        pt = JointTrajectoryPoint()
        d = pt.time_from_start
        d.sec, d.nanosec = divmod(int(t), 1_000_000_000)
        pt.positions = array.array('d', Pb[i * row:(i + 1) * row])
        if hv:
            pt.velocities = array.array('d', Vb[i * row:(i + 1) * row])
        if ha:
            pt.accelerations = array.array('d', Ab[i * row:(i + 1) * row])
        points.append(pt)
    msg.points = points
    return msg
