# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Small helpers shared by the ROS nodes (the thin shell around the pure core).

* :func:`declare_table`: declare the parameters of a node's table (:mod:`zshaper_ros.core.params`)
  with their descriptors (units, ranges, read-only), every one with a value, and take a value
  written in another type for the same number (:func:`coerce`: ``30`` for ``30.0``);
* :func:`reliable_qos`: the nodes' QoS (reliable, keep-last, volatile);
* :func:`stamp`: a ``builtin_interfaces/Time`` from integer nanoseconds (from ``messages``);
* :func:`status`: a ``diagnostic_msgs/DiagnosticStatus`` from a dict;
* :func:`steady_clock`: a clock for timers that must run under sim time too (diagnostics);
* :func:`call_service`: a service call that survives the first answer being lost right after
  discovery;
* :func:`shutdown_context`: tear down an executor's nodes and its context;
* :func:`run`: the ``main()`` body of a node: init, spin, clean stop on SIGINT and SIGTERM.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Iterable, Optional

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .messages import stamp
from ..core.params import Param

__all__ = ['descriptor', 'coerce', 'declare', 'declare_table', 'count_rejection', 'reliable_qos',
           'stamp', 'status', 'steady_clock', 'call_service', 'shutdown_context', 'run', 'LEVELS']


_ROS_TYPES = {
    'string': Parameter.Type.STRING, 'double': Parameter.Type.DOUBLE,
    'integer': Parameter.Type.INTEGER, 'bool': Parameter.Type.BOOL,
    'double_array': Parameter.Type.DOUBLE_ARRAY, 'string_array': Parameter.Type.STRING_ARRAY,
}
_ARRAYS = (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY,
           Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY)


def descriptor(spec: Param, read_only: Optional[bool] = None) -> ParameterDescriptor:
    """
    Return the ROS descriptor of a parameter of the table.

    It holds the type, the description with unit, the inclusive range, the
    allowed values and the read-only flag.
    """
    d = ParameterDescriptor(description=spec.text(), type=_ROS_TYPES[spec.kind].value,
                            read_only=spec.read_only if read_only is None else read_only,
                            additional_constraints=spec.constraint_text())
    if spec.limits is not None and spec.kind == 'double':
        d.floating_point_range = [FloatingPointRange(
            from_value=float(spec.limits[0]), to_value=float(spec.limits[1]), step=0.0)]
    elif spec.limits is not None and spec.kind == 'integer':
        d.integer_range = [IntegerRange(from_value=int(spec.limits[0]),
                                        to_value=int(spec.limits[1]), step=1)]
    return d


def coerce(param: Parameter, spec: Optional[Param]) -> Parameter:
    """
    Return ``param`` in the type of ``spec`` when it is the same value in another type.

    Converted are an integer for a double (``30`` for ``30.0``), integers for
    a double array, an empty array of any type (or, from a parameters file,
    no value) for an empty array.  Anything else is returned unchanged, so
    that rclpy refuses a wrong type (a string or a bool for a number) with
    its reason.
    """
    if spec is None:
        return param
    want = _ROS_TYPES[spec.kind]
    have = param.type_
    if have == want:
        return param
    if want == Parameter.Type.DOUBLE and have == Parameter.Type.INTEGER:
        return Parameter(param.name, want, float(param.value))
    if spec.is_array and have in _ARRAYS + (Parameter.Type.NOT_SET,) and not param.value:
        return Parameter(param.name, want, [])
    if want == Parameter.Type.DOUBLE_ARRAY and have == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, want, [float(v) for v in param.value])
    return param


def declare(node, spec: Param, name: Optional[str] = None, default: Any = None):
    """
    Declare one parameter of the table on ``node`` and return its value.

    ``name`` and ``default`` replace the table's (for the per-stream
    parameters).  The value always exists from the declaration on, also for an empty array
    (declared as an empty array of its type), so GetParameters and
    ``ros2 param dump`` see every parameter.  An override (parameters file,
    ``parameter_overrides``) written in another type for the same value is
    taken as :func:`coerce` says.
    """
    name = name or spec.name
    value = spec.default if default is None else default
    # the one private attribute: rclpy has no public API to retype an override
    overrides = node._parameter_overrides
    if name in overrides:
        overrides[name] = coerce(overrides[name], spec)
    if not spec.is_array:
        return node.declare_parameter(name, value, descriptor(spec)).value
    if name in overrides and overrides[name].type_ == _ROS_TYPES[spec.kind]:
        value = overrides[name].value
    value = list(value or [])
    if value:
        return list(node.declare_parameter(name, value, descriptor(spec),
                                           ignore_override=True).value)
    # rclpy infers a type from a value and cannot type [] (it takes a byte
    # array): declare the type, set the typed empty array, then make it
    # read-only if it is
    node.declare_parameter(name, _ROS_TYPES[spec.kind], descriptor(spec, read_only=False),
                           ignore_override=True)
    result = node.set_parameters([Parameter(name, _ROS_TYPES[spec.kind], [])])[0]
    if not result.successful:  # pragma: no cover - an empty array is always valid here
        raise ValueError(f'{name}: {result.reason}')
    if spec.read_only:
        node.set_descriptor(name, descriptor(spec))
    return []


def declare_table(node, table: Iterable[Param]) -> dict:
    """
    Declare every parameter of ``table`` and return name -> value.

    Each is declared by :func:`declare`, and ``node`` takes every later value
    of such a parameter in its type as :func:`coerce` says (SetParameters,
    SetParametersAtomically, ``ros2 param set/load``).  Call it once per node
    (rclpy joins the lists its pre-set callbacks return).
    """
    specs = {p.name: p for p in table}
    values = {name: declare(node, p) for name, p in specs.items()}
    node.add_pre_set_parameters_callback(
        lambda params: [coerce(p, specs.get(p.name)) for p in params])
    return values


def count_rejection(stream, what: str, exc: Exception) -> None:
    """Count a stream's refused input, keep the reason and warn (throttled)."""
    stream.rejected += 1
    stream.last_reason = str(exc)
    stream.node.get_logger().warning(
        f'stream {stream.name}: rejected {what} ({exc}); {stream.rejected} so far',
        throttle_duration_sec=1.0)


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Return the QoS of the nodes' topics: reliable, keep-last ``depth``, volatile."""
    return QoSProfile(depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


def create_publisher(node, msg_type, topic: str, qos):
    """
    Create a publisher without rclpy's default QoS-event handlers.

    Each handler is a waitable the executor visits at every wake-up (doc/design.md, "The ROS
    shell"); a subscriber with incompatible QoS or type reports it on its side.
    """
    return node.create_publisher(msg_type, topic, qos,
                                 event_callbacks=PublisherEventCallbacks(
                                     use_default_callbacks=False))


def status(name: str, hardware_id: str, level: str, message: str,
           values: dict[str, Any]) -> DiagnosticStatus:
    """
    Make a DiagnosticStatus.

    ``level`` is one of ok/warn/error/stale; the values are str()'d (floats
    with 6 significant digits).
    """
    def fmt(v):
        return f'{v:.6g}' if isinstance(v, float) else str(v)
    return DiagnosticStatus(level=LEVELS[level], name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=fmt(v)) for k, v in values.items()])


def steady_clock() -> Clock:
    """Return a steady (monotonic wall) clock, for timers independent of sim time."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def call_service(client, request, spin_once: Callable[[float], None],
                 timeout: float = 20.0, attempt_s: float = 2.0):
    """
    Call a service with ``client`` and return the answer.

    The node is spun with ``spin_once`` (``spin_once(timeout_sec)``).  Right
    after discovery a server may take a request before its answer can reach
    the client, so the request is sent again every ``attempt_s`` seconds
    while no answer comes: use it for idempotent calls only.  TimeoutError
    after ``timeout`` seconds.
    """
    end = time.monotonic() + timeout
    while not client.service_is_ready():
        if time.monotonic() > end:
            raise TimeoutError(f'timed out after {timeout:g} s waiting for service '
                               f'{client.srv_name}')
        spin_once(0.01)
    while True:
        future = client.call_async(request)
        resend = min(end, time.monotonic() + attempt_s)
        while not future.done() and time.monotonic() < resend:
            spin_once(0.01)
        if future.done():
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= end:
            raise TimeoutError(f'timed out after {timeout:g} s waiting for the answer of '
                               f'{client.srv_name}')


def shutdown_context(executor, nodes, context) -> None:
    """
    Tear down the nodes spun by ``executor`` in ``context``, then the context.

    Best effort: the teardown must not mask the error that led to it.
    """
    for node in list(nodes):
        try:
            executor.remove_node(node)
            node.destroy_node()
        except Exception:  # noqa: BLE001 - best effort at teardown
            pass
    executor.shutdown()
    rclpy.try_shutdown(context=context)


EXECUTORS = ('single_threaded', 'events')


def make_executor(kind: str = 'single_threaded', context=None):
    """
    Make the executor a node's ``executor`` parameter names.

    ``single_threaded`` is rclpy's SingleThreadedExecutor (what ``rclpy.spin``
    uses); ``events`` is rclpy's EventsExecutor (experimental in Jazzy:
    callbacks dispatched from C++, less CPU per message).
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind != 'single_threaded':
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def run(make_node: Callable[[], Any], args=None) -> int:
    """
    Run a node until Ctrl-C (SIGINT) or SIGTERM and return the exit code.

    Init rclpy, spin the node ``make_node()`` builds (with the executor its
    read-only ``executor`` parameter names, if it has one) and shut down
    cleanly on SIGINT or SIGTERM.  The exit code is 0 on a clean stop, 1 if
    the node could not be created.
    """
    from rclpy.exceptions import (InvalidParameterTypeException,
                                  InvalidParameterValueException)
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        kind = (node.get_parameter('executor').value if node.has_parameter('executor')
                else 'single_threaded')
        executor = make_executor(kind)
        executor.add_node(node)
        if kind == 'events':
            # the EventsExecutor's spin() does not return when a signal shuts
            # the context down; a spin with a timeout does, checked in a loop
            from rclpy.task import Future
            never = Future()
            while rclpy.ok():
                executor.spin_until_future_complete(never, timeout_sec=0.2)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # (rclpy's RCLError is one) a signal shut the context down while the
        # executor was building its wait set (or, for the EventsExecutor, while
        # pybind11 was converting a call's arguments): the same clean stop.
        # The shutdown may still be under way when the error surfaces.
        deadline = time.monotonic() + 1.0
        while rclpy.ok() and time.monotonic() < deadline:
            time.sleep(0.01)
        if rclpy.ok():
            raise
    except (ValueError, InvalidParameterValueException,
            InvalidParameterTypeException) as exc:  # bad configuration: say why, exit 1
        if node is None:
            rclpy.logging.get_logger('zshaper_ros').fatal(str(exc))
            code = 1
        else:
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
