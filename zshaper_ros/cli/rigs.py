# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The rigs the demos drive: the nodes in one process, a move recorded, the tables printed.

The nodes run in lockstep on a simulated clock or on the wall clock.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
import json
import math
import sys
import time
from typing import Optional

import numpy as np
from rclpy.logging import LoggingSeverity, set_logger_level
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ..core.plant import mode_amplitude, residual_amplitude, SpringParams
from ..ros.harness import ParamClient, RosHarness
from ..ros.messages import make_adapter, MessageEncoder
from ..ros.plant_node import PlantNode
from ..ros.ros_common import reliable_qos
from ..ros.shaper_node import ShaperNode


NAMESPACE = '/zshaper_demo'


@dataclass
class MoveRecord:
    """
    The shaped command and the payload position of one move.

    One sample per controller tick: ``payload[i]`` is the payload one period
    after ``command[i]`` was applied.  ``start``: the first tick the command
    left ``origin``; ``end``: the first tick from which it stays at ``target``.
    """

    command: np.ndarray
    payload: np.ndarray
    origin: float
    target: float
    rate_hz: float
    start: int
    end: int

    @property
    def distance(self) -> float:
        return abs(self.target - self.origin)

    @property
    def transition_s(self) -> float:
        """Time the command takes from leaving the origin to the target."""
        return (self.end - self.start) / self.rate_hz

    def window(self, window_s: float) -> np.ndarray:
        """Return the payload over ``window_s`` s from the tick the command reached the target."""
        n = max(2, int(round(window_s * self.rate_hz)))
        return self.payload[self.end:self.end + n]

    def residual(self, window_s: float, mode: SpringParams) -> float:
        """
        Return the amplitude of the payload's residual oscillation.

        Amplitude of the payload's residual oscillation when the command
        reached the target: the plant's mode fitted over the window.
        """
        return mode_amplitude(self.window(window_s) - self.target, 1.0 / self.rate_hz,
                              mode.omega_n, mode.zeta)

    def peak(self, window_s: float) -> float:
        """Largest payload deviation from the target over the window."""
        return residual_amplitude(self.window(window_s), self.target)

    def times(self) -> np.ndarray:
        """Time of every payload sample, from the command's start (s)."""
        return (np.arange(len(self.payload)) - self.start + 1) / self.rate_hz

    def progress(self) -> np.ndarray:
        """
        Return the payload position along the move, from 0 to ``distance``.

        Payload position along the move: 0 at the origin, ``distance`` at
        the target (moves in either direction look alike).
        """
        return (self.payload - self.origin) * math.copysign(1.0, self.target - self.origin)


def segment(command, payload, origin: float, target: float, rate_hz: float
            ) -> Optional[MoveRecord]:
    """
    Return the :class:`MoveRecord` in the recorded samples, or None.

    The :class:`MoveRecord` in recorded samples, or None while the
    command has not yet reached the target.
    """
    c = np.asarray(command, dtype=float)
    tol = 1e-9 * max(1.0, abs(origin), abs(target))
    moved = np.flatnonzero(np.abs(c - origin) > tol)
    if len(moved) == 0:
        return None
    off = np.flatnonzero(np.abs(c - target) > tol)
    end = int(off[-1]) + 1 if len(off) else 0
    if end >= len(c):
        return None
    n = min(len(c), len(payload))
    return MoveRecord(c[:n], np.asarray(payload[:n], dtype=float), origin, target,
                      rate_hz, int(moved[0]), end)


def _overrides(values: dict) -> list:
    return [Parameter(k, value=v) for k, v in values.items()]


class NodeRig:
    """
    A plant node, a shaper node and a driver in ``namespace``.

    A plant node on its own simulation clock, a shaper node and a driver
    (the helper node of one :class:`~zshaper_ros.ros.harness.RosHarness` that
    spins them all), in ``namespace``.  A context manager: leaving it shuts
    the nodes and their context down.  The demos' rigs build on it.
    """

    def __init__(self, driver_name: str, namespace: str, shaper: dict, plant: dict,
                 shaper_args=()):
        for name in ('plant', 'zshaper'):   # their info lines would drown the table
            set_logger_level(f"{namespace.strip('/').replace('/', '.')}.{name}",
                             LoggingSeverity.WARN)
        self.ros = RosHarness(driver_name, namespace=namespace)
        self.driver = self.ros.node
        try:
            self.plant = self.ros.add(PlantNode(
                namespace=namespace, context=self.ros.context,
                parameter_overrides=_overrides({**plant, 'simulate_clock': True})))
            self.shaper = self.ros.add(ShaperNode(
                namespace=namespace, context=self.ros.context,
                cli_args=['--ros-args', *shaper_args] if shaper_args else None,
                parameter_overrides=_overrides(shaper)))
        except Exception:
            self.ros.shutdown()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self.ros.shutdown()


class LockstepRig(NodeRig):
    """
    The two nodes and a driver in lockstep in one executor.

    Real topics connect them: ``<ns>/input`` -> shaper -> ``<ns>/command`` ->
    plant -> ``<ns>/payload``.

    Use as a context manager.  ``shaper``/``plant`` are parameter dicts for
    the nodes' overrides.  All parameter changes afterwards go through the
    nodes' SetParameters services.  ``ros`` is the
    :class:`~zshaper_ros.ros.harness.RosHarness` that spins them; its helper
    node is the driver.
    """

    def __init__(self, shaper: dict, plant: dict, message_type: str,
                 namespace: str = NAMESPACE, qos_depth: int = 10):
        self.rate_hz = float(plant.get('rate_hz', shaper.get('rate_hz', 500.0)))
        self.message_type = message_type
        super().__init__('zshaper_demo_driver', namespace,
                         {**shaper, 'use_sim_time': True, 'message_type': message_type,
                          'qos_depth': qos_depth},
                         {**plant, 'message_type': message_type}, ['-r', 'output:=command'])
        cls = make_adapter(message_type).msg_class
        self._cmd_adapter = make_adapter(message_type)
        self._pay_adapter = make_adapter(message_type)
        self.commands: list[float] = []
        self.payloads: list[float] = []
        self.encode = MessageEncoder(message_type).position
        d = self.driver
        self.input_pub = d.create_publisher(cls, 'input', reliable_qos(qos_depth))
        deep = reliable_qos(100000)
        self._subs = [d.create_subscription(cls, 'command', self._on_command, deep),
                      d.create_subscription(cls, 'payload', self._on_payload, deep)]
        self._params = {'plant': ParamClient(self.ros, self.plant.get_fully_qualified_name()),
                        'shaper': ParamClient(self.ros, self.shaper.get_fully_qualified_name())}
        self._reset = d.create_client(Trigger, f'{self.plant.get_name()}/reset')
        self._describe = d.create_client(Trigger, f'{self.shaper.get_name()}/describe')
        self.position: Optional[float] = None

    # -- plumbing -------------------------------------------------------------
    def _on_command(self, msg) -> None:
        self.commands.append(float(self._cmd_adapter.decode(msg)[1][0]))

    def _on_payload(self, msg) -> None:
        self.payloads.append(float(self._pay_adapter.decode(msg)[1][0]))

    # -- what the driver does -------------------------------------------------
    def start(self, position: float = 0.0, timeout: float = 30.0) -> None:
        """
        Wait for the topics, then hold ``position`` until the loop runs.

        The loop runs once payload samples flow.
        """
        # matched on the writers' side (not just seen in the graph), so that
        # every command and payload from the first on reaches the recorders
        self.ros.wait_for_subscribers(self.input_pub, 1, timeout)
        for stream in self.shaper.streams:      # the plant and the recorder
            self.ros.wait_for_subscribers(stream.pub, 2, timeout)
        self.ros.wait_for_subscribers(self.plant.pub, 1, timeout)
        self.input_pub.publish(self.encode(position))
        self.position = float(position)
        self.ros.spin_until(lambda: len(self.payloads) >= 3, timeout, 'the lockstep loop')

    def set_parameters(self, node: str, **values) -> None:
        """
        Set parameters on ``node`` (``plant`` or ``shaper``).

        SetParameters on ``node`` (``plant`` or ``shaper``); ValueError
        with the node's reason if it refuses.
        """
        self._params[node].set_or_raise(values, timeout=30.0)

    def reset_plant(self) -> None:
        """Every payload at rest at its base (``~/reset``)."""
        if not self.ros.call(self._reset, Trigger.Request(), 30.0).success:
            raise RuntimeError('plant refused ~/reset')

    def describe(self) -> dict:
        """Return the shaper's design as its ``~/describe`` answers it."""
        return json.loads(self.ros.call(self._describe, Trigger.Request(), 30.0).message)

    def wait_ticks(self, n: int, timeout: float = 60.0) -> None:
        goal = len(self.payloads) + int(n)
        self.ros.spin_until(lambda: len(self.payloads) >= goal, timeout, f'{n} ticks')

    def command(self, target: float) -> tuple[int, float]:
        """
        Publish the raw ``target`` and return where :meth:`collect` starts.

        Returns the payload sample count at that moment and the origin, for
        :meth:`collect`.
        """
        origin, n0 = self.position, len(self.payloads)
        self.input_pub.publish(self.encode(target))
        self.position = float(target)
        return n0, origin

    def collect(self, n0: int, origin: float, target: float, window_s: float,
                timeout: float = 120.0) -> MoveRecord:
        """
        Record from sample ``n0`` until the move and its window are done.

        Recording stops once the shaped command has reached ``target`` and
        ``window_s`` more seconds have been simulated.
        """
        window = int(round(window_s * self.rate_hz))
        deadline = time.monotonic() + timeout
        rec = None
        while rec is None or len(self.payloads) < n0 + rec.end + window:
            self.wait_ticks(max(window // 4, 16), max(1.0, deadline - time.monotonic()))
            if rec is None:
                rec = segment(self.commands[n0:], self.payloads[n0:], origin, target,
                              self.rate_hz)
        n = n0 + rec.end + window
        return segment(self.commands[n0:n], self.payloads[n0:n], origin, target, self.rate_hz)

    def move(self, target: float, window_s: float, timeout: float = 120.0) -> MoveRecord:
        """Command ``target`` and :meth:`collect` the move."""
        n0, origin = self.command(target)
        return self.collect(n0, origin, target, window_s, timeout)


@dataclass
class TableRow:
    """
    A row of a demo's table.

    ``records``, the samples behind it, stay out of :meth:`as_dict` (the row's
    JSON).
    """

    records: dict = field(default_factory=dict, repr=False, kw_only=True)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != 'records'}


def format_rows(title: str, columns, rows, footer=()) -> str:
    """
    Format a table of ``rows``: title, column heads, a rule, rows, ``footer``.

    A table: the title, the column heads, a rule, one line per row, then
    the ``footer`` lines.  ``columns`` are ``(heading, format spec, field)``:
    the spec's width (and ``<`` for left alignment) places the heading too;
    ``field`` is the row's attribute, or its key for a dict row.
    """
    def cell(row, key):
        return row[key] if isinstance(row, dict) else getattr(row, key)

    def align(spec):
        return '<' if spec.startswith('<') else '>'

    head = '  '.join(f"{h:{align(spec)}{int(spec.lstrip('<>').split('.')[0])}}"
                     for h, spec, _ in columns)
    lines = ['  '.join(f'{cell(r, key):{spec}}' for _, spec, key in columns) for r in rows]
    return '\n'.join([title, head, '-' * len(head), *lines, *footer])


def print_result(args, payload: dict, table: str, note: str) -> None:
    """
    Print a demo's result: ``payload`` as JSON with ``--json``, else the table.

    Without ``--json``: ``table``, then ``note`` (what the columns mean),
    then the picture's path when ``--plot`` drew one.
    """
    if args.json:
        print(json.dumps(payload))
        return
    print(table)
    print(note)
    if args.plot:
        print(f'picture: {args.plot}')


def progress_lines(quiet: bool):
    """Return a function printing each progress line to stderr (a no-op when ``quiet``)."""
    if quiet:
        return lambda text: None

    def show(text: str) -> None:
        sys.stderr.write(text + '\n')
        sys.stderr.flush()
    return show
