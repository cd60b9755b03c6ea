# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Drive ROS nodes from Python without launch (the demo rig's and the integration tests' harness).

* :class:`RosHarness` - a private rclpy context with one executor and a helper
  node; add nodes made with its context, spin until a condition holds, call
  services (resent while no answer comes), wait for the other side of a topic,
  tear everything down.
* :class:`ParamClient` - what ``ros2 param`` does, through a node's parameter
  services (``set``, ``set_atomically``, ``get``, ``describe``, ``list``).

Keep DDS on loopback before creating one
(:func:`zshaper_ros.ros.loopback.ensure_loopback_env`).  Waiting that runs out
raises :class:`TimeoutError` naming what was awaited.  doc/design.md ("Where
things live") has an example.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Iterable, Optional

from rcl_interfaces.srv import (DescribeParameters, GetParameters, ListParameters,
                                SetParameters, SetParametersAtomically)
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python

from .ros_common import call_service, shutdown_context

__all__ = ['RosHarness', 'ParamClient', 'param_msg']


class RosHarness:
    """
    A private rclpy context, one executor and a helper node that spins every node added.

    The helper node is ``node``, named ``name`` in ``namespace``.

    Use it as a context manager, or call :meth:`shutdown`.
    """

    def __init__(self, name: str = 'harness', namespace: Optional[str] = None) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes: list[Node] = []
        try:
            kwargs = {} if namespace is None else {'namespace': namespace}
            self.node = self.add(Node(name, context=self.context, **kwargs))
        except Exception:
            self.shutdown()
            raise

    # -- nodes ----------------------------------------------------------------
    def add(self, node: Node) -> Node:
        """
        Spin ``node`` in this executor until :meth:`shutdown`.

        Spin ``node`` (made with :attr:`context`) in this executor; destroyed
        at :meth:`shutdown`.
        """
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def remove(self, node: Node) -> None:
        """Stop spinning ``node`` and destroy it."""
        self.executor.remove_node(node)
        if node in self._nodes:
            self._nodes.remove(node)
        node.destroy_node()

    def shutdown(self) -> None:
        """Destroy every node added, then the executor and the context."""
        shutdown_context(self.executor, self._nodes, self.context)
        self._nodes.clear()

    def __enter__(self) -> 'RosHarness':
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    # -- spinning -------------------------------------------------------------
    def spin_once(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], Any], timeout: float = 10.0,
                   what: str = 'condition') -> Any:
        """
        Spin until ``predicate()`` is truthy and return its value.

        Raises TimeoutError naming ``what`` after ``timeout`` seconds.
        """
        end = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > end:
                raise TimeoutError(f'timed out after {timeout:g} s waiting for {what}')
            self.spin_once(0.01)

    def call(self, client, request, timeout: float = 20.0):
        """
        Call a service and return the answer, resending the request while none comes.

        Resending is :func:`~zshaper_ros.ros.ros_common.call_service`'s:
        idempotent calls only.  TimeoutError after ``timeout`` seconds.
        """
        return call_service(client, request, self.spin_once, timeout)

    # -- the graph ------------------------------------------------------------
    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 10.0) -> None:
        """Until ``topic`` has ``count`` publishers in the graph."""
        self.spin_until(lambda: self.node.count_publishers(topic) >= count, timeout,
                        f'{count} publisher(s) on {topic}')

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 10.0) -> None:
        """
        Wait until ``publisher`` has matched ``count`` subscriptions.

        Until ``publisher`` has matched ``count`` subscriptions (on the
        writer's side, so that what it publishes next reaches them).
        """
        self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout,
                        f'{count} subscriber(s) on {publisher.topic_name}')


def param_msg(name: str, value: Any, type_: Optional[Parameter.Type] = None):
    """Make an rcl_interfaces Parameter message; ``type_`` for empty arrays."""
    if type_ is not None and isinstance(value, (list, tuple)) and not value:
        p = Parameter(name, type_, list(value))
    else:
        p = Parameter(name, value=value)
    return p.to_parameter_msg()


class ParamClient:
    """
    What ``ros2 param`` does, through a node's parameter services.

    The node is ``node_name`` (fully qualified); the calls go from the
    harness's helper node.
    """

    def __init__(self, harness: RosHarness, node_name: str) -> None:
        self.h = harness
        n = harness.node
        base = self.node_name = node_name.rstrip('/')
        self._set = n.create_client(SetParameters, f'{base}/set_parameters')
        self._atomic = n.create_client(SetParametersAtomically,
                                       f'{base}/set_parameters_atomically')
        self._get = n.create_client(GetParameters, f'{base}/get_parameters')
        self._describe = n.create_client(DescribeParameters, f'{base}/describe_parameters')
        self._list = n.create_client(ListParameters, f'{base}/list_parameters')

    @staticmethod
    def _msgs(values: dict, types: Optional[dict] = None):
        types = types or {}
        return [param_msg(k, v, types.get(k)) for k, v in values.items()]

    def set_parameters(self, values: dict, types: Optional[dict] = None,
                       timeout: float = 20.0) -> list:
        """SetParameters: one SetParametersResult per value, in order."""
        req = SetParameters.Request(parameters=self._msgs(values, types))
        return list(self.h.call(self._set, req, timeout).results)

    def set_or_raise(self, values: dict, timeout: float = 20.0) -> None:
        """SetParameters; ValueError with the node's reasons if it refuses any."""
        results = self.set_parameters(values, timeout=timeout)
        bad = [f'{k}: {r.reason}' for k, r in zip(values, results) if not r.successful]
        if bad:
            raise ValueError(f'{self.node_name} refused ' + '; '.join(bad))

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

    def list_parameters(self) -> list[str]:
        return list(self.h.call(self._list, ListParameters.Request()).result.names)
