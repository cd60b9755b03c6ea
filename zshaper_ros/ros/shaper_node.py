# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""The shaper node: subscribes raw setpoints, publishes shaped setpoints at
the controller rate.

Run it as ``ros2 run zshaper_ros shaper_node --ros-args --params-file
config/shaper.yaml`` (node name ``zshaper``).

Parameters: the table :data:`zshaper_ros.core.params.SHAPER` (name, type,
default, unit, range, read-only, description), declared from it with ROS
descriptors, each with a value from its declaration on (an empty array is an
empty array of its type), so GetParameters and ``ros2 param dump`` list them
all and the dumped file given back (``--params-file`` or ``ros2 param load``)
reproduces the design.  An integer for a double parameter (``ros2 param set
/zshaper omega_n 30``, ``rate_hz: 1000`` in a parameters file) is taken as
the double it means; a string or a bool for a number is refused with the
reason.  ``streams`` (read-only) replaces the default stream ``input`` ->
``output`` of ``message_type`` by one stream per name, configured by the
read-only parameters of :data:`zshaper_ros.core.params.STREAM`:
``<name>.message_type`` (default ``message_type``), ``<name>.input``
(default ``<name>/input``) and ``<name>.output`` (default
``<name>/output``).

Several modes: the shaper is the product (convolution) of one shaper of
type ``shaper`` per mode, ``(omega_n, zeta)`` followed by the pairs of
``extra_omega_n``/``extra_zeta``; its duration is the sum.

Setting any design parameter plans the new design
(:func:`zshaper_ros.core.plan.plan_design`) in the on-set callback and, once the
set succeeded, switches every stream to it bumplessly
(:meth:`zshaper_ros.core.stream.ShaperStream.retune`), also while the input
moves; ``set_parameters_atomically`` with several values is one re-design.
A change of ``rate_hz`` restarts the ticks at the new rate and retunes to
the taps at that rate the same way (the superposition holds tick by tick).
An invalid value or combination (out of range, extra arrays of different
lengths, a rate too low for the design as :func:`zshaper_ros.core.realize.realize`
decides it, a shaper too long for the rate) is refused with the reason in
the SetParameters result and changes nothing.

Scheduled modes: the node subscribes ``modes`` (std_msgs/msg/Float64MultiArray,
relative, remappable), ``data = [omega_n_1, zeta_1, omega_n_2, zeta_2, ...]``
(rad/s).  Each message retunes every stream bumplessly to those modes (the
same ``shaper``, ``vtol``, ``humps``, ``derivatives``, ``rate_hz``): every
input change from the next tick on is shaped with them, cheaply for modes
that change a little (:class:`zshaper_ros.core.retune.BackgroundRetuner`).  The
subscription keeps the newest message (reliable, keep-last 1).  On the tick
thread the messages are taken at the ticks (no executor wake-up), and since
the taps in force matter only at a tick whose input changed, the newest
modes wait in the subscription for the input that needs them: while inputs
come tick after tick they are taken right after each tick's outputs (ready
for the next input at no cost to its latency), else the tick that takes an
input takes them and switches them in before its outputs; while no input
comes, every :data:`_WAIT_FOR_INPUT_S`; and a
trajectory arriving switches them in before it is shaped.  A retune whose
kind (mode count, designs already made) last cost at most what is left of
three quarters of a period since the tick's deadline is made on the tick
thread before the outputs; one that does not fit there is made right after
them (that input is shaped with the modes in force, the new ones apply from
the next tick), if it fits in what is left of the next period; the others,
and every retune under a timer, on the retuner's thread, newest message
first, switched in at the first tick after it is ready, so a message never
stalls the ticks.  A
message naming the newest modes again is counted (``repeated``) and does
nothing.  Until the first message, and
after a change of ``omega_n``, ``zeta``, ``extra_omega_n`` or ``extra_zeta``,
the parameters are the design; a change of the other design parameters while
modes are scheduled re-designs the scheduled modes with them (refused, with
the reason, if they cannot be realized).  ``~/describe`` (``design_source``:
"parameters" or "scheduled", ``modes_in_force``, ``modes_topic`` counts) and
``/diagnostics`` say which is in force.  A bad message (NaN, odd length, out
of range, a rate too low for the design) is rejected with the reason
(logged, throttled; in ``/diagnostics``), counted, and changes nothing.

Timing: ticks at ``rate_hz`` come from a thread of the node's own
(:class:`zshaper_ros.core.schedule.TickThread`, read-only ``tick_thread``, the
default), which sleeps to absolute deadlines on the steady clock, so a tick
costs no wake-up of the executor and keeps its period whatever else the
node does (services, a re-design); it also takes the inputs waiting, at
each tick before the outputs, and the ``modes`` messages when an input
needs them (above; their subscriptions stay out of the executor's wait sets
meanwhile, and a
one-second timer handles their QoS events); the streams, the design in force
and the schedule are shared with the executor's callbacks under one lock.
With ``tick_thread`` false, or under ``use_sim_time`` (also when it is set
later), a timer at ``rate_hz`` on the node clock ticks instead, on the
executor.  :class:`zshaper_ros.core.schedule.TickSchedule` turns either's calls
into ticks of
the output sequence: indexed by time, a late callback advances the filter by
every elapsed tick (counted as tick overruns) and publishes the ticks it
missed too, oldest first, each with its own stamp, those of the last
``catch_up`` seconds.  A clock that goes back (a simulator reset under
``use_sim_time``) starts a new timeline: the filter goes on without a jump,
one tick per period, stamped on the new timeline.  A stream publishes
nothing before its first input; the first input initializes its history;
inputs are held between messages, however long none comes: the stream's
diagnostics report the input's age (node clock) and warn "input stale" once
it exceeds ``input_timeout``.
Topics are reliable, keep-last ``qos_depth``, volatile.

Joint trajectories: a stream whose type is
``trajectory_msgs/msg/JointTrajectory`` does not tick.  Each trajectory is
validated, shaped as a whole with the impulses in force
(:class:`zshaper_ros.core.trajectory.TrajectoryShaper`: the controller's
interpolation convolved exactly, a point every ``trajectory_dt``) and
published once, with the input's stamp and frame.  A zero stamp starts at
the node clock at receipt; a trajectory starting while the previous shaped
one still executes continues it (the replacement starts where the previous
output is then).  A retune applies from the next trajectory.  Refusals
(:func:`zshaper_ros.ros.messages.trajectory_from_msg`, joints other than
``trajectory_joints`` when it is set or than those of the trajectory still
executing, a stamped trajectory that ends in the past, a moving last point
unless ``allow_nonzero_velocity_at_trajectory_end``) are counted, logged
(throttled) and reported in ``/diagnostics``.

Services: ``~/describe`` (std_srvs/Trigger) answers the design as JSON in
``message`` (:func:`zshaper_ros.core.plan.design_json`: the keys of ``zshaper
design --json``, ``taps`` at the node's rate, plus ``enabled``); ``~/reset``
forgets every stream's state.  Diagnostics on ``/diagnostics`` every
``diagnostics_period`` (steady clock).  Bad input (see
:mod:`zshaper_ros.ros.messages`) is rejected, counted and logged (throttled); it
never reaches the output.
"""
from __future__ import annotations

import contextlib
import sys
import threading
import time
from typing import Optional

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from . import ros_common as rc
from ..core.design import identity
from .messages import (TRAJECTORY_TYPE, BadMessage, make_adapter, normalize_type_name,
                       trajectory_from_msg, trajectory_to_msg)
from ..core.limits import OMEGA_N, ZETA
from ..core.params import (DESIGN_PARAMETERS, FOLLOW_JOINT_TRAJECTORY_TYPE, SHAPER, STREAM,
                           table_by_name)
from ..core.plan import Plan, design_json, plan_design, with_design
from ..core.retune import BackgroundRetuner, Family, Retuner, parse_modes
from ..core.schedule import InputWatch, TickSchedule, TickThread, lateness_us
from ..core.stream import ShaperStream, SparseTaps
from ..core.trajectory import TrajectoryError, TrajectoryShaper

__all__ = ['ShaperNode', 'MODE_PARAMETERS', 'main']


def _quarter_tick_switching(rate_hz: float) -> None:
    """A thread waiting for the interpreter (the one that ticks) gets it
    within a quarter tick (at least 0.1 ms; the default is 5 ms) whatever
    another is doing (decoding an input, designing); it only matters while
    two threads want to run."""
    sys.setswitchinterval(min(sys.getswitchinterval(), max(1e-4, 0.25 / float(rate_hz))))


#: A retune is made on the tick thread when one of its kind took at most
#: this share of a period less the time since the tick's deadline: before
#: the tick's outputs, so that they are not late; after them (a retune that
#: did not fit before them, or one for the next tick's input), one period
#: more, so that the next tick is late by less than a period (never caught
#: up).  Else it is made on the retuner's thread.
_INLINE_SHARE = 0.75

#: On the tick thread the ``modes`` messages wait in their subscription
#: (keep-last 1: the newest) for the input that needs them; while no input
#: comes they are taken this often (s) anyway, so that ``~/describe`` and
#: ``/diagnostics`` follow a schedule while nothing moves.
_WAIT_FOR_INPUT_S = 0.1

#: Parameters whose change makes the parameters the design again.
MODE_PARAMETERS = ('omega_n', 'zeta', 'extra_omega_n', 'extra_zeta')


def _family(config: dict) -> Family:
    return Family(config['shaper'], float(config['vtol']), int(config['humps']),
                  int(config['derivatives']), float(config['rate_hz']))


def _parameter_modes(config: dict) -> list[tuple[float, float]]:
    extra_w, extra_z = list(config['extra_omega_n']), list(config['extra_zeta'])
    return [(float(config['omega_n']), float(config['zeta']))] + [
        (float(w), float(z)) for w, z in zip(extra_w, extra_z or [0.0] * len(extra_w))]


_TABLE = table_by_name(SHAPER)


class _TakenAtTicks(CallbackGroup):
    """The group of the subscriptions read at the ticks (the setpoint
    streams' inputs and ``modes``): while :attr:`by_ticks`, the executors
    leave these subscriptions out of their wait sets and the tick thread
    takes their messages at each tick instead, so an input costs no
    executor wake-up and no tick waits for the interpreter while the
    executor's thread decodes one; otherwise their callbacks run on the
    executor like any other (a reentrant group).

    Their QoS event handlers (an incompatible publisher) are left out too:
    while a subscription holds a message not yet taken, the middleware
    reports its events' wait as done at once, so the executor would spin
    through empty waits until the next tick.  :func:`_poll_events` runs them
    instead, from a one-second timer of the executor.
    rclpy's EventsExecutor does not ask callback groups: for it (and for
    the others alike) :attr:`ShaperNode.subscriptions` and
    :attr:`ShaperNode.waitables` leave this group's entities out while
    :attr:`by_ticks`, and a change of it wakes the executor, which reads
    them again."""

    def __init__(self) -> None:
        super().__init__()
        self.by_ticks = False

    def can_execute(self, entity) -> bool:
        return not self.by_ticks

    def beginning_execution(self, entity) -> bool:
        return self.can_execute(entity)

    def ending_execution(self, entity) -> None:
        pass


def _waiting(sub):
    """The messages waiting on subscription ``sub``, oldest first, each
    taken as it is yielded (what an executor would hand its callback)."""
    with sub.handle:
        while True:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            yield taken[0]


def _poll_events(handlers, context) -> None:
    """Run the callbacks of the QoS event handlers in ``handlers`` that have
    an event (a wait set of their own, no waiting): what an executor does
    for them while their group keeps them out of its wait sets."""
    if not handlers:
        return
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    with context.handle, contextlib.ExitStack() as held:
        for h in handlers:
            held.enter_context(h)
        wait_set = _rclpy.WaitSet(0, 0, 0, 0, 0, len(handlers), context.handle)
        wait_set.clear_entities()
        for h in handlers:
            h.add_to_wait_set(wait_set)
        wait_set.wait(0)
        ready = [h for h in handlers if h.is_ready(wait_set)]
        taken = [(h, h.take_data()) for h in ready]
    for h, data in taken:
        if data:
            h.callback(data)


class _StreamBase:
    """What every stream counts for /diagnostics, and how it refuses a
    message: counted, the reason kept, a throttled warning."""

    def __init__(self, node: "ShaperNode", name: str, input_timeout: float) -> None:
        self.node = node
        self.name = name
        self.received = 0
        self.rejected = 0
        self.rejected_reported = 0  # rejections already counted in a diagnostics report
        self.published = 0
        self.last_reason = ''
        self.input = InputWatch(input_timeout)

    def reject(self, what: str, exc: Exception) -> None:
        self.rejected += 1
        self.last_reason = str(exc)
        self.node.get_logger().warning(
            f'stream {self.name}: rejected {what} ({exc}); {self.rejected} so far',
            throttle_duration_sec=1.0)


class _Stream(_StreamBase):
    """One input topic -> one output topic, with its adapter and core."""

    def __init__(self, node: "ShaperNode", name: str, type_name: str, input_topic: str,
                 output_topic: str, qos, taps: SparseTaps) -> None:
        super().__init__(node, name, node._params['input_timeout'])
        self.adapter = make_adapter(type_name)
        self.type_name = self.adapter.type_name
        self.core = ShaperStream(taps)
        cls = self.adapter.msg_class
        self.pub = node.create_publisher(cls, output_topic, qos)
        self.sub = node.create_subscription(cls, input_topic, self.on_input, qos,
                                            callback_group=node._ticks_group)

    def _decode(self, msg):
        """``(index, values)`` of a valid input, else None (refused)."""
        try:
            return self.adapter.decode(msg)
        except BadMessage as exc:
            self.reject('input', exc)
            return None

    def _accept(self, decoded, now_ns: int) -> None:
        """Hold a decoded input from now on (lock held)."""
        self.core.set_input(decoded[1], decoded[0])
        self.received += 1
        self.input.seen(now_ns)

    def on_input(self, msg) -> None:
        """An executor's callback (when a timer ticks)."""
        decoded = self._decode(msg)
        if decoded is not None:
            with self.node.lock:
                self._accept(decoded, self.node.get_clock().now().nanoseconds)

    def take_inputs(self, now_ns: int) -> int:
        """Every input waiting, oldest first (the tick thread, lock held);
        how many were accepted."""
        accepted = 0
        for msg in _waiting(self.sub):
            decoded = self._decode(msg)
            if decoded is not None:
                self._accept(decoded, now_ns)
                accepted += 1
        return accepted

    @property
    def stamped(self) -> bool:
        return self.adapter.stamped

    def tick(self, k: int, stamp) -> None:
        """Advance ``k`` ticks; publish the output of the last one."""
        if self.core.initialized:
            self.pub.publish(self.adapter.encode(self.core.tick(k), stamp))
            self.published += 1

    def retune(self, plan: Plan) -> None:
        self.core.retune(plan.effective)

    def reset(self) -> None:
        self.core.reset()
        self.adapter.reset()

    def status_values(self) -> dict:
        return {'channels': self.core.n_channels}


class _TrajectoryStream(_StreamBase):
    """One input topic -> one output topic of joint trajectories: each
    trajectory is shaped whole on arrival (:class:`zshaper_ros.core.trajectory.TrajectoryShaper`,
    with the node's design in force, its impulses, and ``trajectory_dt``)
    and published once; nothing happens at the ticks.  The stamp is kept; a
    zero stamp starts at the node's clock at receipt, which is when a
    replacement of a trajectory still executing takes over."""

    stamped = False

    def __init__(self, node: "ShaperNode", name: str, type_name: str, input_topic: str,
                 output_topic: str, qos) -> None:
        from trajectory_msgs.msg import JointTrajectory
        # trajectories come one at a time, when there is a move: never stale
        super().__init__(node, name, 0.0)
        self.type_name = TRAJECTORY_TYPE
        self.msg_class = JointTrajectory
        self.core = TrajectoryShaper(node.get_parameter('trajectory_dt').value)
        self.replaced = 0
        self.pub = node.create_publisher(JointTrajectory, output_topic, qos)
        self.sub = node.create_subscription(JointTrajectory, input_topic, self.on_input, qos)

    def shaper(self):
        """The impulses in force (none: a single one, the input unchanged)."""
        plan = self.node.plan
        active = plan.config['enabled'] and plan.config['shaper'] != 'none'
        return plan.shaper if active else identity()

    def on_input(self, msg) -> None:
        with self.node.lock:      # modes waiting for an input: this one needs them
            self.node._retune_for_input()
        now = self.node.get_clock().now().nanoseconds
        try:
            get = self.node.get_parameter
            traj, stamp_ns = trajectory_from_msg(
                msg, get('trajectory_joints').value or None,
                get('allow_nonzero_velocity_at_trajectory_end').value)
            if stamp_ns and stamp_ns + int(traj.times_ns[-1]) < now:
                raise BadMessage(f'stamped {stamp_ns * 1e-9:.9f} s, it ends '
                                 f'{(now - stamp_ns - traj.times_ns[-1]) * 1e-9:.3f} s in '
                                 'the past')
            self.core.dt = self.node.get_parameter('trajectory_dt').value
            shaped = self.core.shape(traj, self.shaper(), stamp_ns or now)
        except (BadMessage, TrajectoryError) as exc:
            self.reject('trajectory', exc)
            return
        self.received += 1
        self.replaced += int(shaped.replaced)
        self.input.seen(now)
        self.pub.publish(trajectory_to_msg(shaped, stamp_ns, msg.header.frame_id))
        self.published += 1

    def tick(self, k: int, stamp) -> None:
        pass

    def retune(self, plan: Plan) -> None:
        pass    # the next trajectory is shaped with the design in force then

    def reset(self) -> None:
        self.core.reset()

    def status_values(self) -> dict:
        names = self.core.joint_names or ()
        until = self.core.executing_until_ns
        return {'joints': len(names), 'replacements': self.replaced,
                'executing_until_s': float('nan') if until is None else until * 1e-9,
                'trajectory_dt_s': self.core.dt}


def _make_stream(node, name, type_name, input_topic, output_topic, qos, taps):
    if normalize_type_name(type_name) == FOLLOW_JOINT_TRAJECTORY_TYPE:
        from .trajectory_action import TrajectoryActionProxy

        def shaper():
            with node.lock:      # modes waiting for an input: this goal needs them
                node._retune_for_input()
            plan = node.plan
            active = plan.config['enabled'] and plan.config['shaper'] != 'none'
            return plan.shaper if active else identity()
        return TrajectoryActionProxy(node, name, input_topic, output_topic, shaper)
    if normalize_type_name(type_name) == TRAJECTORY_TYPE:
        return _TrajectoryStream(node, name, type_name, input_topic, output_topic, qos)
    return _Stream(node, name, type_name, input_topic, output_topic, qos, taps)


class ShaperNode(Node):
    """The shaper node (default name ``zshaper``); see the module docstring."""

    def __init__(self, node_name: str = 'zshaper', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        #: what the ticks share with the executor's callbacks: the streams'
        #: state, the design in force and the schedule
        self.lock = threading.Lock()
        self._params = rc.declare_table(self, SHAPER)
        self._plan = plan_design(self._params)
        self._pending: Optional[Plan] = None
        qos = rc.reliable_qos(self._params['qos_depth'])
        self._ticks_group = _TakenAtTicks()
        self.streams = [_make_stream(self, *spec, qos, self._plan.effective)
                        for spec in self._stream_specs()]
        self._any_stamped = any(s.stamped for s in self.streams)
        #: the streams whose inputs the tick thread takes at each tick
        self._tick_streams = [s for s in self.streams if isinstance(s, _Stream)]
        self._init_modes(qos)
        self.schedule = TickSchedule(self._plan.config['rate_hz'], self._params['catch_up'])
        self._timer = None
        self._thread: Optional[TickThread] = None
        self._start_timer()
        # a clock going back (a simulator reset): its tick 0 is published at
        # once, whenever rcl's timer fires next
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False),
            post_callback=lambda jump: self._locked_tick())
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = self.create_timer(self._params['diagnostics_period'],
                                             self.publish_diagnostics,
                                             clock=rc.steady_clock())
        # the QoS events of the subscriptions taken at the ticks (see _TakenAtTicks)
        self._events_timer = self.create_timer(1.0, self._on_events_timer,
                                               clock=rc.steady_clock())
        self.create_service(Trigger, '~/describe', self._on_describe)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.add_post_set_parameters_callback(self._on_sim_time)
        self.get_logger().info(
            f'shaping {len(self.streams)} stream(s) with {self._summary(self._plan)}')

    def _on_events_timer(self) -> None:
        """The QoS events (an incompatible publisher: a warning) of the
        subscriptions the tick thread takes, which no executor sees meanwhile."""
        if not self._ticks_group.by_ticks:
            return
        subs = [s.sub for s in self._tick_streams] + [self.modes_sub]
        _poll_events([h for sub in subs for h in sub.event_handlers], self.context)

    def _by_ticks(self, entity) -> bool:
        group = getattr(self, '_ticks_group', None)   # None while Node.__init__ runs
        return group is not None and group.by_ticks and entity.callback_group is group

    @property
    def subscriptions(self):
        """The node's subscriptions an executor is to serve: while the tick
        thread takes them, those of the inputs and ``modes`` are left out
        (see :class:`_TakenAtTicks`; rclpy's EventsExecutor reads this)."""
        return (sub for sub in super().subscriptions if not self._by_ticks(sub))

    @property
    def waitables(self):
        """The node's waitables an executor is to serve: while the tick
        thread takes the inputs and ``modes``, their QoS event handlers are
        left out (polled by the node)."""
        return (w for w in super().waitables if not self._by_ticks(w))

    def _set_by_ticks(self, by_ticks: bool) -> None:
        """Whether the tick thread takes the inputs and ``modes``; the
        executor (if any) is woken to read the node's entities again."""
        if self._ticks_group.by_ticks == by_ticks:
            return
        self._ticks_group.by_ticks = by_ticks
        executor = self.executor
        if executor is not None:
            executor.wake()

    @property
    def overruns(self) -> int:
        """Ticks skipped by late timer callbacks (see :class:`TickSchedule`)."""
        return self.schedule.overruns

    @property
    def ticks(self) -> int:
        return self.schedule.ticks

    # -- parameters ------------------------------------------------------------
    def _stream_specs(self) -> list[tuple[str, str, str, str]]:
        """(name, message type, input topic, output topic) of every stream."""
        default_type = self._params['message_type']
        names = self._params['streams']
        if not names:
            return [('default', default_type, 'input', 'output')]
        if len(set(names)) != len(names):
            raise ValueError(f'streams must be distinct names, got {names!r}')
        specs = []
        for name in names:
            values = [rc.declare(self, p, f'{name}.{p.name}',
                                 default_type if p.default is None
                                 else p.default.format(stream=name))
                      for p in STREAM]
            specs.append((name, *values))
        return specs

    def _validate(self, params) -> SetParametersResult:
        """Plan the design the change stands for (applied by :meth:`_apply`
        once the set succeeded); values the design already has plan nothing
        (loading a saved file into a node that has it is cheap), except that
        a mode parameter given while modes are scheduled makes the
        parameters the design again."""
        self._pending = None
        changed = {p.name: p.value for p in params if p.name in DESIGN_PARAMETERS}
        if not changed:
            return SetParametersResult(successful=True)
        config = dict(self._param_plan.config)
        try:
            config.update({n: _TABLE[n].check(v) for n, v in changed.items()})
            back = self._source == 'scheduled' and bool(set(changed) & set(MODE_PARAMETERS))
            if config == self._param_plan.config:
                if not back:
                    return SetParametersResult(successful=True)
                # the mode parameters given again: they are the design again
                self._pending = (self._param_plan, self._param_plan, 'parameters', None)
                return SetParametersResult(successful=True)
            param_plan = plan_design(config)
            in_force, source = param_plan, 'parameters'
            modes = None
            if self._source == 'scheduled' and not back:
                # the scheduled modes stay in force (the newest taken),
                # designed with the new family
                modes = self._modes_newest
                in_force = self._scheduled_plan(param_plan, modes)
                source = 'scheduled'
        except (ValueError, TypeError) as exc:
            self._pending = None
            self.get_logger().warning(f'refused parameters {sorted(changed)}: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (param_plan, in_force, source, modes)
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        self._param_plan, plan, source, modes = pending
        with self.lock:
            old = self._plan
            self._switch(plan)
            self._source = source
            if source == 'parameters':
                self._modes_in_force = _parameter_modes(plan.config)
                self._modes_newest = None
            elif modes is not None:
                self._modes_in_force = list(modes)
                self._modes_newest = tuple(modes)
            if source == 'parameters' or _family(plan.config) != self._retuner.family:
                self._retuner.reset(_family(plan.config))
                self._modes_waiting = self._ready_here = None
            if old.config['rate_hz'] != plan.config['rate_hz']:
                self._start_timer()
        self.get_logger().info(f're-designed: {self._summary(plan)}')

    def _on_sim_time(self, params) -> None:
        """``use_sim_time`` set: the ticks follow the clock it selects."""
        if any(p.name == 'use_sim_time' for p in params):
            with self.lock:
                self._start_timer()

    def _switch(self, plan: Plan) -> None:
        """Make ``plan`` the design in force; streams retune from the next tick."""
        old, self._plan = self._plan, plan
        a, b = old.effective, plan.effective
        if not (a.length == b.length and np.array_equal(a.indices, b.indices)
                and np.array_equal(a.values, b.values)):
            for s in self.streams:
                s.retune(plan)

    # -- scheduled modes ---------------------------------------------------------
    def _init_modes(self, qos) -> None:
        self._param_plan = self._plan
        self._source = 'parameters'
        self._modes_in_force = _parameter_modes(self._plan.config)
        self.modes_received = 0
        self.modes_rejected = 0
        self.modes_applied = 0
        self._modes_rejected_reported = 0
        self._modes_reason = ''
        self._retuner = BackgroundRetuner(_family(self._plan.config))
        #: the newest valid modes taken at a tick and not retuned yet
        self._modes_waiting = None
        self._modes_taken_at = 0         # the tick the tick thread last took modes at
        #: the newest modes taken (waiting, being retuned or in force); None
        #: while the parameters are the design
        self._modes_newest = None
        #: messages naming the newest modes again (nothing to do)
        self.modes_repeated = 0
        self._took_input = False         # the last tick took an input
        self._modes_taken_after = False  # and took modes after its outputs
        self._ready_here = None          # a retune made on the tick thread
        self._superseded_here = 0
        #: retunes made on the tick thread (the others on the retuner's)
        self.modes_retuned_on_tick = 0
        # keep-last 1: the newest modes are what counts (older ones waiting
        # are replaced by the middleware, unseen)
        self.modes_sub = self.create_subscription(Float64MultiArray, 'modes',
                                                  self._on_modes_callback,
                                                  rc.reliable_qos(1),
                                                  callback_group=self._ticks_group)

    def _scheduled_plan(self, param_plan: Plan, modes) -> Plan:
        shaper, taps = Retuner(_family(param_plan.config)).retune(modes)
        return with_design(param_plan, shaper, taps)

    def _reject_modes(self, reason: str) -> None:
        self.modes_rejected += 1
        self._modes_reason = reason
        self.get_logger().warning(f'rejected modes ({reason}); {self.modes_rejected} so far',
                                  throttle_duration_sec=1.0)

    def _on_modes_callback(self, msg) -> None:
        # an executor's callback (when a timer ticks)
        with self.lock:
            self._on_modes(msg)

    def _on_modes(self, msg) -> None:
        try:
            modes = parse_modes(msg.data, OMEGA_N, ZETA)
            nyquist = 0.5 * self._plan.config['rate_hz']
            top = max(w for w, _ in modes) / (2 * np.pi)
            if top >= nyquist:
                raise ValueError(f'rate_hz {2 * nyquist:g} is too low for these modes: '
                                 f'{top:.4g} Hz is at or above the Nyquist frequency '
                                 f'{nyquist:g} Hz')
        except (ValueError, TypeError) as exc:
            self._reject_modes(str(exc))
            return
        self.modes_received += 1
        modes = tuple(modes)
        if modes == self._modes_newest:     # already waiting, being retuned or in force
            self.modes_repeated += 1
            return
        self._modes_newest = modes
        if self._ticks_group.by_ticks:
            # taken at a tick: retuned then (see _modes_at_tick)
            self._superseded_here += self._modes_waiting is not None
            self._modes_waiting = modes
            return
        # ticks from the executor: the preparing thread must not hold it
        _quarter_tick_switching(self._plan.config['rate_hz'])
        self._retuner.submit(modes)

    def _take_modes(self) -> None:
        """Every ``modes`` message waiting (the tick thread takes them)."""
        for msg in _waiting(self.modes_sub):
            self._on_modes(msg)

    def _retune_for_input(self) -> None:
        """An input is about to be shaped off the ticks (a trajectory; lock
        held): the modes waiting for it are taken, retuned and switched in
        first."""
        if self._ticks_group.by_ticks:
            self._modes_at_tick()
            self._take_scheduled()

    def _modes_at_tick(self, deadline_ns: Optional[int] = None,
                       before_outputs: bool = False) -> None:
        """Take the newest ``modes`` message waiting (tick thread) and retune
        to it (:meth:`_retune_waiting`)."""
        self._take_modes()
        self._modes_taken_at = self.schedule.ticks
        if self._modes_waiting is not None:
            self._retune_waiting(deadline_ns, before_outputs)

    def _retune_waiting(self, deadline_ns: Optional[int] = None,
                        before_outputs: bool = False) -> None:
        """Retune to the newest modes taken: on the tick thread, before a
        tick's outputs when its input needs them, else after them; here if
        one of its kind last took at most the time left (:data:`_INLINE_SHARE`)
        and the retuner's thread is not running one (what waits for it is
        older: dropped), so cheap retunes do not compete with the ticks for
        the interpreter; at a tick (``deadline_ns``, monotonic) the time left
        is counted from its deadline.  One that does not fit before the
        outputs waits for the end of the tick (the input is shaped with the
        modes in force, as when the retune is made on the retuner's thread);
        one that does not fit after them is made on the retuner's thread.  Made here, it is
        switched in at the next :meth:`_take_scheduled`; on the thread, at
        the first tick after it is ready."""
        modes = self._modes_waiting
        if modes is None:
            return
        outcome = None
        period = 1.0 / self.schedule.rate_hz
        budget = _INLINE_SHARE * period
        if deadline_ns is not None:          # at a tick: what is left of it
            budget += (0.0 if before_outputs else period) \
                - (time.monotonic_ns() - deadline_ns) * 1e-9
        if budget > 0.0 and self._retuner.fits(modes, budget):
            outcome = self._retuner.retune_here(modes)
        elif before_outputs:
            return                           # after the outputs (see _on_tick)
        self._modes_waiting = None
        if outcome is None:
            self._retuner.submit(modes)
        else:
            self.modes_retuned_on_tick += 1
            self._superseded_here += self._ready_here is not None
            self._ready_here = outcome

    def _take_scheduled(self) -> None:
        """Switch in the newest scheduled design that is ready (at a tick)."""
        latest = None
        here, self._ready_here = self._ready_here, None
        # one made here is newer than any from the thread (made only while it idles)
        for outcome in self._retuner.poll() + ([here] if here is not None else []):
            if outcome.error is not None:
                self._reject_modes(outcome.error)
                if outcome.modes == self._modes_newest:   # nothing newer taken since
                    self._modes_newest = (tuple(self._modes_in_force)
                                          if self._source == 'scheduled' else None)
            else:
                latest = outcome
        if latest is None:
            return
        self._switch(with_design(self._param_plan, latest.shaper, latest.taps))
        self._source = 'scheduled'
        self._modes_in_force = [tuple(m) for m in latest.modes]
        self.modes_applied += 1

    @property
    def modes_superseded(self) -> int:
        """Valid modes messages replaced by a newer one before their retune."""
        return self._retuner.superseded + self._superseded_here

    def _modes_report(self) -> dict:
        """``~/describe``'s keys beyond the design's: which design is in force
        (``design_source``), its modes, and the ``modes`` topic's counts."""
        return {'design_source': self._source,
                'modes_in_force': [{'omega_n': w, 'frequency_hz': w / (2 * np.pi), 'zeta': z}
                                   for w, z in self._modes_in_force],
                'modes_topic': {'received': self.modes_received,
                                'rejected': self.modes_rejected,
                                'applied': self.modes_applied,
                                'superseded': self.modes_superseded,
                                'repeated': self.modes_repeated,
                                'retuned_on_tick_thread': self.modes_retuned_on_tick,
                                'last_rejection': self._modes_reason}}

    def destroy_node(self):
        if self._thread is not None:
            self._thread.stop()
        self._retuner.close()
        return super().destroy_node()

    @staticmethod
    def _summary(plan: Plan) -> str:
        c = plan.config
        state = '' if c['enabled'] else ' (disabled: pass-through)'
        return (f"{c['shaper']} shaper, {len(plan.shaper.modes) or 1} mode(s), duration "
                f"{plan.taps.duration:.4g} s, {len(plan.effective.indices)} nonzero taps at "
                f"{c['rate_hz']:g} Hz{state}")

    @property
    def plan(self) -> Plan:
        """The design in force."""
        return self._plan

    # -- time ------------------------------------------------------------------
    @property
    def tick_source(self) -> str:
        """What calls the ticks: "thread" (:class:`TickThread`) or "timer"."""
        return 'thread' if self._timer is None else 'timer'

    def _start_timer(self) -> None:
        """Ticks at the planned rate, on a new timeline of the schedule: from
        the tick thread on the system clock, else from a timer on the node
        clock (``tick_thread`` false, or ``use_sim_time``).  Called with
        :attr:`lock` held once the node is running."""
        self.schedule.start(self._plan.config['rate_hz'])
        rate = self.schedule.rate_hz
        thread = (self._params['tick_thread']
                  and not self.get_parameter('use_sim_time').value)
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        self._set_by_ticks(bool(thread))
        if not thread:
            if self._modes_waiting is not None:   # taken by the thread, not yet retuned
                self._retuner.submit(self._modes_waiting)
                self._modes_waiting = None
            if self._thread is not None:
                self._thread.stop()
                self._thread = None
            self._timer = self.create_timer(1.0 / rate, self._locked_tick)
            return
        _quarter_tick_switching(rate)
        if self._thread is not None:
            self._thread.set_rate(rate)
            return
        self._thread = TickThread(self._thread_tick, rate, name=f'{self.get_name()}-tick',
                                  on_error=self._tick_failed)
        self._thread.start()

    def _thread_tick(self, late_ns: int) -> None:
        if not self.context.ok():
            self._thread.stop()
            return
        # indexed by its deadline: a wake-up a little late is still its tick
        self._locked_tick(late_ns)

    def _tick_failed(self, exc: BaseException) -> None:
        if self.context.ok():
            self.get_logger().error(f'tick failed: {exc!r}', throttle_duration_sec=1.0)

    def _locked_tick(self, late_ns: int = 0) -> None:
        deadline_ns = time.monotonic_ns() - late_ns     # before waiting for the lock
        with self.lock:
            self._on_tick(late_ns, deadline_ns)

    def _on_tick(self, late_ns: int = 0, deadline_ns: Optional[int] = None) -> None:
        if deadline_ns is None:
            deadline_ns = time.monotonic_ns() - late_ns
        now_ns = self.get_clock().now().nanoseconds
        took = 0
        by_ticks = self._ticks_group.by_ticks
        if by_ticks:
            for s in self._tick_streams:
                took += s.take_inputs(now_ns)
            if took and not self._modes_taken_after:
                # an input, modes not taken after the last tick's outputs: the
                # modes sent since shape it (switched in below, before the
                # outputs), if their retune fits before them
                self._modes_at_tick(deadline_ns, before_outputs=True)
        self._take_scheduled()
        resets = self.schedule.clock_resets
        now_ns -= late_ns
        ticks = self.schedule.on_time(now_ns)
        if self.schedule.clock_resets != resets:
            for s in self.streams:
                s.input.clock_went_back(now_ns)
            self.get_logger().warning('the clock went back (a simulator reset?): ticks go on '
                                      'on the new timeline', throttle_duration_sec=1.0)
        for advance, t_ns in ticks:
            stamp = rc.stamp(t_ns) if self._any_stamped else None
            for s in self.streams:
                s.tick(advance, stamp)
        # inputs tick after tick: the modes the next tick's input needs are
        # taken and retuned now, after the outputs (no latency added to the
        # next tick); also modes whose retune did not fit before the outputs;
        # while no input comes, every _WAIT_FOR_INPUT_S
        after = by_ticks and ((took and self._took_input) or self._modes_waiting is not None
                              or self.schedule.ticks - self._modes_taken_at
                              >= _WAIT_FOR_INPUT_S * self.schedule.rate_hz)
        if after:
            self._modes_at_tick(deadline_ns)
        self._modes_taken_after = after
        self._took_input = took > 0

    def tick_lateness_us(self) -> dict:
        """p50 / p99 / max µs the tick thread's latest calls (up to
        :data:`zshaper_ros.core.schedule.LATENESS_KEPT`) came after their
        deadlines; NaN under a timer."""
        return lateness_us(self._thread.lateness if self._thread is not None else ())

    def _lateness_values(self) -> dict:
        late = self.tick_lateness_us()
        return {'tick_late_p50_us': late['p50'], 'tick_late_p99_us': late['p99'],
                'tick_late_max_us': late['max']}

    # -- services ----------------------------------------------------------------
    def _on_describe(self, request, response):
        response.success = True
        response.message = design_json(self._plan, **self._modes_report())
        return response

    def _on_reset(self, request, response):
        with self.lock:
            for s in self.streams:
                s.reset()
        response.success = True
        response.message = f'reset {len(self.streams)} stream(s)'
        self.get_logger().info('reset: every stream waits for its first input')
        return response

    # -- diagnostics -------------------------------------------------------------
    def diagnostics(self) -> DiagnosticArray:
        """The /diagnostics message: the design, then one status per stream
        (a query: it changes nothing)."""
        late = self._lateness_values()      # outside the lock: it sorts 10^4 samples
        with self.lock:
            return self._diagnostics(late)

    def _diagnostics(self, late: dict) -> DiagnosticArray:
        now = self.get_clock().now()
        plan, c = self._plan, self._plan.config
        hw = self.get_fully_qualified_name()
        frozen = max((s.core.frozen_segments for s in self.streams
                      if isinstance(s, _Stream)), default=0)
        report = plan.report_if_made or {}
        level, message = 'ok', self._summary(plan)
        recent = self.modes_rejected - self._modes_rejected_reported
        if recent:  # warn while rejections go on
            level, message = 'warn', (f'{recent} rejected modes message(s) since the last '
                                      f'report ({self.modes_rejected} in all): '
                                      f'{self._modes_reason}')
        modes = ', '.join(f'{w / (2 * np.pi):.4g} Hz zeta {z:.4g}'
                          for w, z in self._modes_in_force)
        statuses = [rc.status(
            f'{self.get_name()}: design', hw, level, message,
            {'type': c['shaper'], 'enabled': c['enabled'],
             'design_source': self._source, 'modes': modes,
             'duration_s': float(plan.taps.duration),
             'delay_s': float(np.dot(plan.taps.values, plan.taps.times)),
             'insensitivity': report.get('insensitivity'), 'vtol': float(c['vtol']),
             'rate_hz': float(c['rate_hz']), 'nonzero_taps': len(plan.effective.indices),
             'tick_source': self.tick_source,
             **late,
             'tick_overruns': self.overruns, 'ticks': self.ticks,
             'ticks_skipped': self.schedule.skipped,
             'clock_resets': self.schedule.clock_resets,
             'retuning_segments': frozen, 'modes_received': self.modes_received,
             'modes_rejected': self.modes_rejected, 'modes_applied': self.modes_applied,
             'modes_superseded': self.modes_superseded,
             'modes_repeated': self.modes_repeated})]
        for s in self.streams:
            age = s.input.age_s(now.nanoseconds)
            level, message = 'ok', 'shaping'
            if not (s.core.initialized if isinstance(s, _Stream) else s.received):
                level, message = 'warn', 'no input yet'
            elif s.input.stale(now.nanoseconds):
                level, message = 'warn', (f'input stale: none for {age:.3g} s (input_timeout '
                                          f'{s.input.timeout_s:g} s); holding the last input')
            recent = s.rejected - s.rejected_reported
            if recent:  # warn while rejections go on, not forever after one
                level, message = 'warn', (f'{recent} rejected input(s) since the last report '
                                          f'({s.rejected} in all): {s.last_reason}')
            statuses.append(rc.status(
                f'{self.get_name()}: stream {s.name}', hw, level, message,
                {'message_type': s.type_name, 'input': s.sub.topic_name,
                 'output': s.pub.topic_name, 'messages': s.received, 'rejected': s.rejected,
                 'published': s.published, 'input_age_s': age,
                 'input_timeout_s': s.input.timeout_s, **s.status_values()}))
        return DiagnosticArray(header=Header(stamp=now.to_msg()), status=statuses)

    def publish_diagnostics(self) -> None:
        """Publish :meth:`diagnostics`; the rejections it reported count as
        reported from now on (a stream warns while rejections go on)."""
        counts = [s.rejected for s in self.streams]
        modes_rejected = self.modes_rejected
        self._diag_pub.publish(self.diagnostics())
        for s, n in zip(self.streams, counts):
            s.rejected_reported = n
        self._modes_rejected_reported = modes_rejected


def main(args=None) -> int:
    """Entry point ``shaper_node``."""
    return rc.run(ShaperNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
