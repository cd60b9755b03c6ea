# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Test helpers for launch-free ROS integration tests.

Helpers for launch-free ROS integration tests, on top of the package's
own harness (:mod:`zshaper_ros.ros.harness`, which the demo rig uses too).

Tests drive real nodes over real topics and the parameter services the
command line uses.  DDS stays on loopback (``scripts/loopback.sh``;
test/conftest.py also calls :func:`zshaper_ros.ros.loopback.ensure_loopback_env`).

* :class:`~zshaper_ros.ros.harness.RosHarness` and
  :class:`~zshaper_ros.ros.harness.ParamClient` (re-exported here): one rclpy
  context and executor per test module (create it in a module-scoped
  fixture), ``ros2 param`` over the parameter services.
* :class:`ClockPublisher` - publishes ``/clock`` so nodes with
  ``use_sim_time`` tick exactly when the test says.
* :class:`Collector` - a subscription that keeps every message.
* :func:`run_zshaper_demo` - ``zshaper demo`` as the command line runs it;
  :func:`check_demo_rows` and :func:`check_picture` check what it printed and drew.
* :func:`start_executable` / :func:`stop_process` - run an installed entry
  point (``shaper_node``, ``plant_node``) as ``ros2 run`` does, stop it with
  SIGINT (falling back to SIGTERM, then kill) and return its exit code.

Topics use the nodes' own QoS, :func:`zshaper_ros.ros.ros_common.reliable_qos`;
test publishers and recorders ask for a deeper history
(:data:`TEST_DEPTH`), so that a burst published before the other side
spins is kept.

Example (``ros`` is the module-scoped harness fixture of test/conftest.py)::

    def test_x(ros):
        node = ros.add(ShaperNode(context=ros.context, parameter_overrides=[...]))
        params = ParamClient(ros, '/zshaper')
        assert params.set_parameters({'omega_n': 20.0})[0].successful
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Iterable, Optional

import pytest
from rosgraph_msgs.msg import Clock

from zshaper_ros.ros.harness import param_msg, ParamClient, RosHarness
from zshaper_ros.ros.ros_common import reliable_qos

__all__ = ['RosHarness', 'ParamClient', 'ClockPublisher', 'Collector', 'TEST_DEPTH',
           'param_msg', 'start_executable', 'stop_process', 'executable_path']

#: keep-last depth of the tests' own publishers and recorders
TEST_DEPTH = 100


class ClockPublisher:
    """Publishes /clock for nodes with ``use_sim_time``; time in integer ns."""

    def __init__(self, harness: RosHarness, start_ns: int = 1_000_000_000) -> None:
        self.h = harness
        self.now_ns = int(start_ns)
        self.pub = harness.node.create_publisher(Clock, '/clock', reliable_qos(10))

    def publish(self) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.now_ns, 1_000_000_000)
        self.pub.publish(msg)

    def advance(self, ns: int) -> None:
        self.now_ns += int(ns)
        self.publish()

    def advance_until(self, ns: int, predicate: Callable[[], Any], timeout: float = 10.0,
                      what: str = 'condition', republish: float = 0.2) -> Any:
        """
        Advance the test clock by ``ns``, then spin until ``predicate()``.

        Advance by ``ns``, then spin until ``predicate()``; the same time is
        republished every ``republish`` s meanwhile (idempotent for the nodes),
        so a /clock message lost before discovery completed cannot stall a test.
        """
        self.advance(ns)
        end = time.monotonic() + timeout
        while True:
            try:
                wait = min(republish, max(0.0, end - time.monotonic()))
                return self.h.spin_until(predicate, wait, what)
            except TimeoutError:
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


def publisher_event_handlers(node) -> int:
    """Count the QoS-event handlers of ``node``'s publishers among its waitables."""
    return sum(str(getattr(w, 'event_type', '')).startswith('rcl_publisher_event_type')
               for w in node.waitables)


def executable_path(name: str) -> str:
    """Return an installed entry point's path: next to this interpreter (a venv) or on PATH."""
    here = os.path.dirname(os.path.abspath(sys.executable))
    found = shutil.which(name, path=here + os.pathsep + os.environ.get('PATH', ''))
    if not found:
        raise FileNotFoundError(f'executable {name!r} not found next to {sys.executable} '
                                'or on PATH (is the package installed?)')
    return found


def run_zshaper_demo(option: str, png) -> tuple[dict, Any]:
    """
    Run ``zshaper demo OPTION --stiffness 800 --json --quiet`` as the command line does.

    With matplotlib installed the picture is drawn to ``png``; return the
    demo's JSON and ``png`` (None without matplotlib).
    """
    cmd = [executable_path('zshaper'), 'demo', option, '--stiffness', '800', '--json',
           '--quiet']
    try:
        import matplotlib  # noqa: F401  (the optional extra)
        cmd += ['--plot', str(png)]
    except ImportError:
        png = None
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=os.environ)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), png


def check_demo_rows(rows: list, promised: str, rel: float) -> None:
    """
    Check a shaping demo's six joint rows against the sensitivity curve.

    Every move excites the mode (unshaped residual above 0.05 % of the move)
    and the shaped residual, in % of the unshaped one, is the ``promised``
    column (the shaper's sensitivity at the plant's mode) within ``rel``.
    """
    assert len(rows) == 6
    for r in rows:
        assert r['unshaped_percent'] > 0.05                  # the move excites the mode
        assert r['shaped_percent'] == pytest.approx(r[promised], rel=rel), r


def check_picture(png) -> None:
    """Check that the demo drew its picture at ``png`` (skip without matplotlib: None)."""
    if png is None:
        pytest.skip('matplotlib is not installed')
    assert png.stat().st_size > 10_000


def start_executable(name: str, ros_args: Iterable[str] = (), args: Iterable[str] = (),
                     env: Optional[dict] = None) -> subprocess.Popen:
    """
    Start an installed executable the way ``ros2 run`` does.

    Start ``name [args] --ros-args ros_args`` like ``ros2 run`` does;
    stdout/stderr go to temporary files (read them with :func:`stop_process`):
    a pipe that nobody reads while the process runs fills up and blocks a
    chatty node's logger.
    """
    cmd = [executable_path(name), *args]
    ros_args = list(ros_args)
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    full_env = dict(os.environ)
    full_env.update(env or {})
    full_env.setdefault('PYTHONUNBUFFERED', '1')
    out, err = tempfile.TemporaryFile('w+'), tempfile.TemporaryFile('w+')
    proc = subprocess.Popen(cmd, env=full_env, stdout=out, stderr=err, text=True)
    proc.captured = (out, err)
    return proc


def _collect(proc: subprocess.Popen) -> tuple[int, str, str]:
    proc.wait()
    texts = []
    for f in getattr(proc, 'captured', ()):
        f.seek(0)
        texts.append(f.read())
        f.close()
    if not texts:
        texts = list(proc.communicate())
    return proc.returncode, texts[0] or '', texts[1] or ''


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> tuple[int, str, str]:
    """
    Stop a process and return ``(returncode, out, err)``.

    SIGINT (as Ctrl-C), then SIGTERM, then kill; ``(returncode, out, err)``.
    A process that already ended is just collected.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
    if proc.poll() is None:
        proc.kill()
    return _collect(proc)
