"""Shared helpers for launch-free ROS integration tests.

There is no ``ros2`` command line and no launch here: tests drive real nodes
over real topics and the parameter services the command line uses.  Run the
tests with DDS on loopback (``scripts/loopback.sh``; test/conftest.py also
restricts discovery to localhost and picks a ROS_DOMAIN_ID of the run).

* :class:`RosHarness` - one rclpy context and executor per test module
  (create it in a module-scoped fixture), nodes made in it, ``spin_until``.
* :class:`ParamClient` - ``ros2 param`` over rcl_interfaces services:
  ``set``, ``set_atomically``, ``get``, ``describe``, ``list``.
* :class:`SimClock` - publishes ``/clock`` so nodes with ``use_sim_time``
  tick exactly when the test says.
* :class:`Collector` - a subscription that keeps every message.
* :func:`start_executable` / :func:`stop_process` - run an installed entry
  point (``shaper_node``, ``plant_node``) as ``ros2 run`` does, stop it with
  SIGINT (falling back to SIGTERM, then kill) and return its exit code.

Example::

    @pytest.fixture(scope="module")
    def ros():
        h = RosHarness()
        yield h
        h.shutdown()

    def test_x(ros):
        node = ros.add(ShaperNode(context=ros.context, parameter_overrides=[...]))
        params = ParamClient(ros, "/zshaper")
        assert params.set({"omega_n": 20.0})[0].successful
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Iterable, Optional

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy

from rcl_interfaces.srv import (DescribeParameters, GetParameters, ListParameters,
                                SetParameters, SetParametersAtomically)
from rosgraph_msgs.msg import Clock

from zshaper_ros.ros_common import call_service, shutdown_context

__all__ = ["RosHarness", "ParamClient", "SimClock", "Collector", "reliable_qos",
           "param_msg", "start_executable", "stop_process", "executable_path"]


def reliable_qos(depth: int = 100) -> QoSProfile:
    """Reliable, keep-last ``depth``: what the nodes use (depth >= 10)."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)


class RosHarness:
    """A private rclpy context with one executor and a helper node."""

    def __init__(self, name: str = "test_harness") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.node = self.add(Node(name, context=self.context))
        self._nodes: list[Node] = [self.node]

    def add(self, node: Node) -> Node:
        """Spin ``node`` in this harness's executor (made with its context)."""
        self.executor.add_node(node)
        if hasattr(self, "_nodes"):
            self._nodes.append(node)
        return node

    def remove(self, node: Node) -> None:
        """Stop spinning ``node`` and destroy it."""
        self.executor.remove_node(node)
        if node in self._nodes:
            self._nodes.remove(node)
        node.destroy_node()

    def spin_once(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], Any], timeout: float = 10.0,
                   what: str = "condition") -> Any:
        """Spin until ``predicate()`` is truthy; return it.  AssertionError
        after ``timeout`` seconds (a test failure, not a timing assertion)."""
        end = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, client, request, timeout: float = 20.0):
        """Call a service and spin until the answer arrives (resent while
        none comes: :func:`zshaper_ros.ros_common.call_service`; every
        service the tests call is idempotent, the nodes do not re-design for
        a value they already have)."""
        try:
            return call_service(client, request, lambda t: self.executor.spin_once(timeout_sec=t),
                                timeout)
        except TimeoutError as exc:
            raise AssertionError(str(exc)) from None

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 10.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) >= count, timeout,
                        f"{count} publisher(s) on {topic}")

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 10.0) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout,
                        f"{count} subscriber(s) on {publisher.topic_name}")

    def shutdown(self) -> None:
        shutdown_context(self.executor, self._nodes, self.context)
        self._nodes.clear()


def param_msg(name: str, value: Any, type_: Optional[Parameter.Type] = None):
    """An rcl_interfaces Parameter message; ``type_`` for empty arrays."""
    if type_ is not None and isinstance(value, (list, tuple)) and not value:
        p = Parameter(name, type_, list(value))
    else:
        p = Parameter(name, value=value)
    return p.to_parameter_msg()


class ParamClient:
    """What ``ros2 param`` does, through the node's parameter services."""

    def __init__(self, harness: RosHarness, node_name: str) -> None:
        self.h = harness
        n = harness.node
        base = node_name.rstrip("/")
        self._set = n.create_client(SetParameters, f"{base}/set_parameters")
        self._atomic = n.create_client(SetParametersAtomically,
                                       f"{base}/set_parameters_atomically")
        self._get = n.create_client(GetParameters, f"{base}/get_parameters")
        self._describe = n.create_client(DescribeParameters, f"{base}/describe_parameters")
        self._list = n.create_client(ListParameters, f"{base}/list_parameters")

    @staticmethod
    def _msgs(values: dict, types: Optional[dict] = None):
        types = types or {}
        return [param_msg(k, v, types.get(k)) for k, v in values.items()]

    def set(self, values: dict, types: Optional[dict] = None) -> list:
        """SetParameters: one SetParametersResult per value, in order."""
        req = SetParameters.Request(parameters=self._msgs(values, types))
        return list(self.h.call(self._set, req).results)

    def set_atomically(self, values: dict, types: Optional[dict] = None):
        """SetParametersAtomically: one SetParametersResult."""
        req = SetParametersAtomically.Request(parameters=self._msgs(values, types))
        return self.h.call(self._atomic, req).result

    def get(self, names: Iterable[str]) -> dict:
        """GetParameters: name -> Python value."""
        names = list(names)
        res = self.h.call(self._get, GetParameters.Request(names=names))
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def describe(self, names: Iterable[str]) -> dict:
        """DescribeParameters: name -> ParameterDescriptor."""
        names = list(names)
        res = self.h.call(self._describe, DescribeParameters.Request(names=names))
        return dict(zip(names, res.descriptors))

    def list(self) -> list[str]:
        return list(self.h.call(self._list, ListParameters.Request()).result.names)


class SimClock:
    """Publishes /clock for nodes with ``use_sim_time``; time in integer ns."""

    def __init__(self, harness: RosHarness, start_ns: int = 1_000_000_000) -> None:
        self.h = harness
        self.now_ns = int(start_ns)
        self.pub = harness.node.create_publisher(Clock, "/clock", reliable_qos(10))

    def publish(self) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.now_ns, 1_000_000_000)
        self.pub.publish(msg)

    def advance(self, ns: int) -> None:
        self.now_ns += int(ns)
        self.publish()

    def advance_until(self, ns: int, predicate: Callable[[], Any], timeout: float = 10.0,
                      what: str = "condition", republish: float = 0.2) -> Any:
        """Advance by ``ns``, then spin until ``predicate()``; the same time is
        republished every ``republish`` s meanwhile (idempotent for the nodes),
        so a /clock message lost before discovery completed cannot stall a test."""
        self.advance(ns)
        end = time.monotonic() + timeout
        while True:
            try:
                return self.h.spin_until(predicate, min(republish, max(0.0, end - time.monotonic())),
                                         what)
            except AssertionError:
                if time.monotonic() > end:
                    raise
                self.publish()


class Collector:
    """Subscribes ``topic`` and keeps every message in ``messages``."""

    def __init__(self, harness: RosHarness, msg_type, topic: str, depth: int = 1000) -> None:
        self.messages: list = []
        self.sub = harness.node.create_subscription(msg_type, topic, self.messages.append,
                                                    reliable_qos(depth))

    def __len__(self) -> int:
        return len(self.messages)

    def clear(self) -> None:
        self.messages.clear()


def executable_path(name: str) -> str:
    """An installed entry point: next to this interpreter (a venv) or on PATH."""
    here = os.path.dirname(os.path.abspath(sys.executable))
    found = shutil.which(name, path=here + os.pathsep + os.environ.get("PATH", ""))
    if not found:
        raise FileNotFoundError(f"executable {name!r} not found next to {sys.executable} "
                                "or on PATH (is the package installed?)")
    return found


def start_executable(name: str, ros_args: Iterable[str] = (), args: Iterable[str] = (),
                     env: Optional[dict] = None) -> subprocess.Popen:
    """Start ``name [args] --ros-args ros_args`` like ``ros2 run`` does;
    stdout/stderr are captured (read them after :func:`stop_process`)."""
    cmd = [executable_path(name), *args]
    ros_args = list(ros_args)
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    full_env = dict(os.environ)
    full_env.update(env or {})
    full_env.setdefault("PYTHONUNBUFFERED", "1")
    return subprocess.Popen(cmd, env=full_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> tuple[int, str, str]:
    """SIGINT (as Ctrl-C), then SIGTERM, then kill; ``(returncode, out, err)``.
    A process that already ended is just collected."""
    if proc.poll() is not None:
        out, err = proc.communicate()
        return proc.returncode, out, err
    for sig in (signal.SIGINT, signal.SIGTERM):
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                out, err = proc.communicate(timeout=timeout)
                return proc.returncode, out, err
            except subprocess.TimeoutExpired:
                continue
    proc.kill()
    out, err = proc.communicate()
    return proc.returncode, out, err
