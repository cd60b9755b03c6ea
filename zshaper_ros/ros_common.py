"""Small helpers shared by the ROS nodes (the thin shell around the pure core).

* parameter descriptors with units and ranges: :func:`float_param`,
  :func:`int_param`, :func:`string_param`, :func:`bool_param`,
  :func:`array_param` (each returns ``(default, ParameterDescriptor)`` for
  ``node.declare_parameter(name, *spec)``);
* :func:`reliable_qos`: the nodes' QoS (reliable, keep-last, volatile);
* :func:`stamp`: a ``builtin_interfaces/Time`` from integer nanoseconds;
* :func:`status`: a ``diagnostic_msgs/DiagnosticStatus`` from a dict;
* :func:`steady_clock`: a clock for timers that must run under sim time too
  (diagnostics);
* :func:`call_service`: a service call that survives the first answer being
  lost right after discovery;
* :func:`shutdown_context`: tear down an executor's nodes and its context;
* :func:`run`: the ``main()`` body of a node: init, spin, clean shutdown on
  Ctrl-C (SIGINT) and SIGTERM.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Iterable, Optional, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["float_param", "int_param", "string_param", "bool_param", "array_param",
           "reliable_qos", "stamp", "status", "steady_clock", "call_service",
           "shutdown_context", "run",
           "LEVELS"]


def float_param(default: float, description: str, lo: Optional[float] = None,
                hi: Optional[float] = None, read_only: bool = False):
    """A double parameter; ``lo``/``hi`` give a FloatingPointRange (inclusive)."""
    d = ParameterDescriptor(description=description, type=ParameterType.PARAMETER_DOUBLE,
                            read_only=read_only)
    if lo is not None or hi is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=float(-1e308 if lo is None else lo),
            to_value=float(1e308 if hi is None else hi), step=0.0)]
    return float(default), d


def int_param(default: int, description: str, lo: Optional[int] = None,
              hi: Optional[int] = None, read_only: bool = False):
    """An integer parameter; ``lo``/``hi`` give an IntegerRange (step 1)."""
    d = ParameterDescriptor(description=description, type=ParameterType.PARAMETER_INTEGER,
                            read_only=read_only)
    if lo is not None or hi is not None:
        d.integer_range = [IntegerRange(from_value=int(-2 ** 62 if lo is None else lo),
                                        to_value=int(2 ** 62 if hi is None else hi), step=1)]
    return int(default), d


def string_param(default: str, description: str, choices: Optional[Sequence[str]] = None,
                 read_only: bool = False):
    """A string parameter; ``choices`` go into ``additional_constraints``."""
    d = ParameterDescriptor(description=description, type=ParameterType.PARAMETER_STRING,
                            read_only=read_only)
    if choices:
        d.additional_constraints = "one of: " + ", ".join(choices)
    return str(default), d


def bool_param(default: bool, description: str, read_only: bool = False):
    d = ParameterDescriptor(description=description, type=ParameterType.PARAMETER_BOOL,
                            read_only=read_only)
    return bool(default), d


_ARRAY_TYPES = {
    "double": (Parameter.Type.DOUBLE_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY),
    "string": (Parameter.Type.STRING_ARRAY, ParameterType.PARAMETER_STRING_ARRAY),
    "integer": (Parameter.Type.INTEGER_ARRAY, ParameterType.PARAMETER_INTEGER_ARRAY),
}


def array_param(kind: str, default: Optional[Iterable] = None, description: str = "",
                constraints: str = "", read_only: bool = False):
    """An array parameter (``kind``: double, string, integer).  An empty
    default declares the type only (ROS cannot infer it from ``[]``); read
    such a parameter with ``node.get_parameter(name).value or []``."""
    ptype, msg_type = _ARRAY_TYPES[kind]
    d = ParameterDescriptor(description=description, type=msg_type, read_only=read_only,
                            additional_constraints=constraints)
    default = list(default or [])
    return (default if default else ptype), d


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Reliable, keep-last ``depth``, volatile: the topics of the nodes."""
    return QoSProfile(depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


def stamp(nanoseconds: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds."""
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


def status(name: str, hardware_id: str, level: str, message: str,
           values: dict[str, Any]) -> DiagnosticStatus:
    """A DiagnosticStatus; ``level`` one of ok/warn/error/stale; values str()'d
    (floats with 6 significant digits)."""
    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else str(v)
    return DiagnosticStatus(level=LEVELS[level], name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=fmt(v)) for k, v in values.items()])


def steady_clock() -> Clock:
    """A steady (monotonic wall) clock, for timers independent of sim time."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def call_service(client, request, spin_once: Callable[[float], None],
                 timeout: float = 20.0, attempt_s: float = 2.0):
    """Call a service with ``client``, spinning its node with ``spin_once``
    (``spin_once(timeout_sec)``), and return the answer.

    Right after discovery a server may take a request before its answer can
    reach the client, so the request is sent again every ``attempt_s``
    seconds while no answer comes: use it for idempotent calls only.
    TimeoutError after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while not client.service_is_ready():
        if time.monotonic() > end:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for service "
                               f"{client.srv_name}")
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
            raise TimeoutError(f"timed out after {timeout:g} s waiting for the answer of "
                               f"{client.srv_name}")


def shutdown_context(executor, nodes, context) -> None:
    """Tear down nodes spun by ``executor`` in ``context`` (best effort:
    teardown must not mask the error that led to it), then the context."""
    for node in list(nodes):
        try:
            executor.remove_node(node)
            node.destroy_node()
        except Exception:  # noqa: BLE001 - best effort at teardown
            pass
    executor.shutdown()
    rclpy.try_shutdown(context=context)


def run(make_node: Callable[[], Any], args=None) -> int:
    """Init rclpy, spin the node ``make_node()`` builds, shut down cleanly on
    Ctrl-C (SIGINT) or SIGTERM; returns the exit code (0 on a clean stop,
    1 if the node could not be created)."""
    from rclpy.exceptions import (InvalidParameterTypeException,
                                  InvalidParameterValueException)
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        # a signal shut the context down while the executor was building its
        # wait set: the same clean stop, reported less politely by rclpy
        if rclpy.ok():
            raise
    except (ValueError, InvalidParameterValueException,
            InvalidParameterTypeException) as exc:  # bad configuration: say why, exit 1
        if node is None:
            rclpy.logging.get_logger("zshaper_ros").fatal(str(exc))
            code = 1
        else:
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
