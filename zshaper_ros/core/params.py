# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The nodes' parameters as data (pure, no ROS).

One table per node, :data:`SHAPER` and :data:`PLANT` (and :data:`STREAM`, the
read-only parameters of each named stream of the shaper node): name, type,
default, unit, range, read-only flag and description of every parameter.
The nodes declare their ROS parameter descriptors from them, the planner
validates with :meth:`Param.check`, the command line and the demo take their
defaults from them, and the tests compare the README's tables with them.  The
ranges come from :mod:`zshaper_ros.core.limits` (shared with the design core's
argument checks) and :data:`zshaper_ros.core.plant.PARAMETER_RANGES`.

Types are ROS's (``string``, ``double``, ``integer``, ``bool``, ``double_array``,
``string_array``).  Ranges are inclusive; an array's applies to each entry.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Optional, Sequence, Union

from . import limits
from .design import SHAPER_NAMES
from .plant import PARAMETER_RANGES as PLANT_RANGES

__all__ = ['Param', 'SHAPER', 'PLANT', 'STREAM', 'DEFAULT_MESSAGE_TYPE', 'defaults',
           'FOLLOW_JOINT_TRAJECTORY_TYPE', 'PLANT_TYPES',
           'table_by_name', 'SHAPER_DEFAULTS', 'PLANT_DEFAULTS', 'DESIGN_PARAMETERS',
           'NUMBER_TYPES']

#: the default message type of both nodes (ros2_control's forward command
#: controllers take it)
DEFAULT_MESSAGE_TYPE = 'std_msgs/msg/Float64MultiArray'
#: parameter types whose values are numbers
NUMBER_TYPES = ('double', 'integer', 'double_array')


#: the message types a channel stream takes (the ROS shell has one adapter each)
MESSAGE_TYPES = ('std_msgs/msg/Float64', 'std_msgs/msg/Float64MultiArray',
                 'sensor_msgs/msg/JointState', 'geometry_msgs/msg/Twist',
                 'geometry_msgs/msg/TwistStamped', 'geometry_msgs/msg/PointStamped',
                 'geometry_msgs/msg/PoseStamped')
#: joint trajectories are shaped whole (:mod:`zshaper_ros.core.trajectory`), not
#: channel by channel
TRAJECTORY_TYPE = 'trajectory_msgs/msg/JointTrajectory'
#: MoveIt's path: the action joint_trajectory_controller serves
#: (:mod:`zshaper_ros.core.jtc`); needs control_msgs
FOLLOW_JOINT_TRAJECTORY_TYPE = 'control_msgs/action/FollowJointTrajectory'
#: every type a shaper node's stream takes
STREAM_TYPES = MESSAGE_TYPES + (TRAJECTORY_TYPE, FOLLOW_JOINT_TRAJECTORY_TYPE)
#: every type the plant node takes (the action: a simulated controller)
PLANT_TYPES = MESSAGE_TYPES + (FOLLOW_JOINT_TRAJECTORY_TYPE,)


def _message_types() -> tuple[str, ...]:
    return MESSAGE_TYPES


def _plant_types() -> tuple[str, ...]:
    return PLANT_TYPES


def _stream_types() -> tuple[str, ...]:
    return STREAM_TYPES


@dataclass(frozen=True)
class Param:
    """One parameter of a node."""

    name: str
    kind: str
    default: Any
    description: str
    unit: str = ''
    limits: Optional[tuple] = None
    #: allowed strings: a sequence, or a function returning one (loaded lazily)
    choices: Union[Sequence[str], Callable[[], Sequence[str]], None] = None
    read_only: bool = False
    #: a constraint the range cannot express, in words (e.g. "high enough for
    #: the design"), for the descriptor and the README
    constraints: str = ''

    @property
    def allowed(self) -> Optional[tuple[str, ...]]:
        """Return the allowed strings (None: any)."""
        c = self.choices() if callable(self.choices) else self.choices
        return tuple(c) if c is not None else None

    @property
    def is_array(self) -> bool:
        return self.kind.endswith('_array')

    def text(self) -> str:
        """Return the descriptor's description: meaning, then unit."""
        return f'{self.description}, {self.unit}' if self.unit else self.description

    def constraint_text(self) -> str:
        """Return what a descriptor's ``additional_constraints`` says."""
        parts = []
        if self.allowed is not None:
            parts.append('one of: ' + ', '.join(self.allowed))
        if self.is_array and self.limits is not None:
            parts.append(f'each in [{self.limits[0]:g}, {self.limits[1]:g}]')
        if self.constraints:
            parts.append(self.constraints)
        return '; '.join(parts)

    def check(self, value) -> Any:
        """
        Return ``value`` in this parameter's type.

        An integer for a double is the double it means; ValueError names the
        parameter and the reason otherwise.
        """
        t = self.kind
        if t == 'double':
            if self.limits is not None:
                return limits.check_float(self.name, value, self.limits)
            v = float(value)
            if isinstance(value, bool) or not math.isfinite(v):
                raise ValueError(f'{self.name} must be a finite number, got {value!r}')
            return v
        if t == 'integer':
            bounds = self.limits if self.limits is not None else (-2 ** 62, 2 ** 62)
            return limits.check_int(self.name, value, bounds)
        if t == 'bool':
            if not isinstance(value, bool):
                raise ValueError(f'{self.name} must be true or false, got {value!r}')
            return value
        if t == 'string':
            if not isinstance(value, str):
                raise ValueError(f'{self.name} must be a string, got {value!r}')
            if self.allowed is not None and value not in self.allowed:
                raise ValueError(f"{self.name} must be one of {', '.join(self.allowed)}, "
                                 f'got {value!r}')
            return value
        values = list(value or [])
        if t == 'double_array':
            if self.limits is None:
                return [float(v) for v in values]
            return [limits.check_float(f'{self.name} entries', v, self.limits) for v in values]
        if t == 'string_array':
            if not all(isinstance(v, str) for v in values):
                raise ValueError(f'{self.name} must be a list of strings, got {value!r}')
            return values
        raise ValueError(f'{self.name}: unknown parameter type {t!r}')  # pragma: no cover


def defaults(table: Sequence[Param]) -> dict:
    """Return name -> default of every parameter of ``table``."""
    return {p.name: (list(p.default) if p.is_array else p.default) for p in table}


def table_by_name(table: Sequence[Param]) -> dict[str, Param]:
    return {p.name: p for p in table}


# --------------------------------------------------------------------------
# the shaper node (default name ``zshaper``)

#: The shaper node's parameters.  Defaults: the paper's setup, a 2-hump EI
#: shaper (V = 5 %) for an undamped 4 Hz mode at a 500 Hz controller rate.
SHAPER: tuple[Param, ...] = (
    Param('shaper', 'string', 'ei', 'shaper type', choices=SHAPER_NAMES),
    Param('omega_n', 'double', 2.0 * math.pi * 4.0, 'natural frequency of the primary mode',
          'rad/s', limits.OMEGA_N),
    Param('zeta', 'double', 0.0, 'damping ratio of the primary mode', '', limits.ZETA),
    Param('vtol', 'double', 0.05, 'vibration tolerance V of EI shapers: the height of every '
          'hump, a fraction of the unshaped residual vibration (0.05 = 5 %)', 'fraction',
          limits.VTOL),
    Param('humps', 'integer', 2, 'EI hump count', '', limits.HUMPS),
    Param('derivatives', 'integer', 1, 'ZVD order: 1 ZVD, 2 ZVDD, ...', '',
          limits.DERIVATIVES),
    Param('extra_omega_n', 'double_array', (), 'natural frequencies of further modes',
          'rad/s', limits.OMEGA_N),
    Param('extra_zeta', 'double_array', (), 'damping ratios of the further modes: empty '
          '(all undamped) or one per extra_omega_n entry', '', limits.ZETA),
    Param('rate_hz', 'double', 500.0, 'controller (output) rate: the output is published '
          'at this rate', 'Hz', limits.RATE_HZ, constraints='high enough for the design'),
    Param('enabled', 'bool', True, 'shape (true) or pass the input through (false); '
          'switching is bumpless'),
    Param('message_type', 'string', DEFAULT_MESSAGE_TYPE, 'message type of the default '
          'stream', choices=_stream_types, read_only=True),
    Param('streams', 'string_array', (), 'names of the streams; empty: one stream '
          'input -> output of message_type', read_only=True),
    Param('qos_depth', 'integer', 10, 'depth of the reliable keep-last QoS of every topic '
          'but modes (which keeps the newest only)',
          'messages', (1, 10000), read_only=True),
    Param('catch_up', 'double', 0.25, 'how far back a late timer callback still publishes '
          'the ticks it missed, oldest first (0: only the latest)', 's', (0.0, 10.0),
          read_only=True),
    Param('diagnostics_period', 'double', 1.0, 'period of /diagnostics (steady clock, also '
          'under sim time)', 's', (0.01, 3600.0), read_only=True),
    Param('input_timeout', 'double', 1.0, "a stream's /diagnostics status warns (input "
          'stale) once its latest input is older than this on the node clock; the output '
          'holds that input meanwhile (0: never warn)', 's', (0.0, 3600.0), read_only=True),
    Param('executor', 'string', 'single_threaded', 'executor that spins the node when it '
          "runs as its executable: single_threaded (rclpy.spin) or events (rclpy's "
          'EventsExecutor, experimental in Jazzy; the tick thread takes the inputs under '
          'either)',
          choices=('single_threaded', 'events'), read_only=True),
    Param('tick_thread', 'bool', True, "tick from a thread of the node's own, sleeping to "
          'deadlines on the steady clock (precise periods, no executor wake-up per tick); '
          'false, or under use_sim_time: an rclpy timer on the node clock', read_only=True),
    Param('trajectory_dt', 'double', 0.01, 'spacing of the points of a shaped joint '
          'trajectory (streams of trajectory_msgs/msg/JointTrajectory); applies from the next '
          'trajectory', 's', (1e-4, 10.0)),
    Param('trajectory_joints', 'string_array', (), 'joints a trajectory must name (any '
          "order), as the controller's joints; empty: any"),
    Param('allow_nonzero_velocity_at_trajectory_end', 'bool', False, 'accept a trajectory '
          "whose last point still moves, as the controller's parameter of that name does "
          '(streaming senders such as MoveIt Servo need it)'),
    Param('action_timeout', 'double', 3.0, 'streams of control_msgs/action/'
          'FollowJointTrajectory: how long a goal waits for the controller (its action '
          'server, then its answer) before it is aborted', 's', (0.01, 3600.0)),
)

#: The read-only parameters of every stream named in ``streams``: the name
#: is ``<stream>.<suffix>``; a default of None is the node's
#: ``message_type``, a string default is formatted with ``stream``.
STREAM: tuple[Param, ...] = (
    Param('message_type', 'string', None, 'message type of the stream',
          choices=_stream_types, read_only=True),
    Param('input', 'string', '{stream}/input', 'input topic of the stream', read_only=True),
    Param('output', 'string', '{stream}/output', 'output topic of the stream',
          read_only=True),
)

SHAPER_DEFAULTS = defaults(SHAPER)
#: the shaper parameters whose change re-designs
DESIGN_PARAMETERS = ('shaper', 'omega_n', 'zeta', 'vtol', 'humps', 'derivatives',
                     'extra_omega_n', 'extra_zeta', 'rate_hz', 'enabled')


# --------------------------------------------------------------------------
# the plant node (default name ``plant``)

PLANT: tuple[Param, ...] = (
    Param('mass', 'double', 1.0, 'payload mass', 'kg', PLANT_RANGES['mass']),
    Param('stiffness', 'double', 632.0, 'spring stiffness (632 N/m with 1 kg: 4.00 Hz)',
          'N/m', PLANT_RANGES['stiffness']),
    Param('damping', 'double', 0.0, 'damper between base and payload', 'N s/m',
          PLANT_RANGES['damping']),
    Param('rate_hz', 'double', 500.0, 'integration rate; in simulation mode the clock '
          'advances 1/rate_hz per command', 'Hz', PLANT_RANGES['rate_hz']),
    Param('simulate_clock', 'bool', False, 'publish /clock and advance one period per '
          'command (lockstep)', read_only=True),
    Param('idle_period', 'double', 0.05, 'simulation mode: wall time between clock '
          'advances before the first command, and before re-publishing the time while '
          'waiting for one', 's', (1e-4, 10.0)),
    Param('lockstep_timeout', 'double', 1.0, 'simulation mode: wall time without a command '
          'before the clock advances with the held command', 's', (1e-3, 3600.0)),
    Param('message_type', 'string', DEFAULT_MESSAGE_TYPE, 'ROS type of command and payload; '
          'control_msgs/action/FollowJointTrajectory: a simulated trajectory controller '
          'serving the action under command, publishing sensor_msgs/msg/JointState on payload',
          choices=_plant_types, read_only=True),
    Param('joints', 'string_array', (), 'simulated controller: the joints a goal must name '
          '(any order); empty: those of the first goal', read_only=True),
    Param('stopped_velocity_tolerance', 'double', 0.01, 'simulated controller: the default '
          'goal tolerance of every joint velocity (0: not checked)', 'payload units/s',
          (0.0, 1e6)),
    Param('goal_time', 'double', 0.0, 'simulated controller: the default goal_time_tolerance '
          '(0: wait for the goal tolerance however long)', 's', (0.0, 3600.0)),
    Param('action_monitor_rate', 'double', 20.0, 'simulated controller: rate of the action '
          'feedback', 'Hz', (0.1, 10000.0)),
    Param('extra_frequency_hz', 'double_array', (), 'natural frequencies of further payload '
          "modes (the payload is the base plus every mode's deviation)", 'Hz',
          PLANT_RANGES['extra_frequency_hz']),
    Param('extra_zeta', 'double_array', (), 'damping ratios of the further modes: empty '
          '(all undamped) or one per extra_frequency_hz entry', '',
          PLANT_RANGES['extra_zeta']),
    Param('extra_gain', 'double_array', (), 'gains of the further modes (their response to '
          "the base acceleration; the primary mode's is 1): empty (all 1) or one per "
          'extra_frequency_hz entry', '', PLANT_RANGES['extra_gain']),
    Param('noise_std', 'double', 0.0, 'standard deviation of the Gaussian measurement noise '
          'added to the published payload position', 'payload units',
          PLANT_RANGES['noise_std']),
    Param('noise_seed', 'integer', 0, 'seed of the measurement noise (a change restarts '
          'the noise from it)', '', (0, 2 ** 31 - 1)),
    Param('stiffness_slope', 'double', 0.0, 'the change of the spring with the commanded '
          'position x of a channel: its stiffness is stiffness + stiffness_slope * x (at least '
          '1 % of stiffness), so the primary mode moves with the pose',
          'N/m per position unit', PLANT_RANGES['stiffness_slope']),
)

PLANT_DEFAULTS = defaults(PLANT)
