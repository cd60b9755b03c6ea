# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The ROS side of the node benchmarks.

The nodes measured (a bare republisher, a relay, the shaper node), a child process that
spins one of them and measures its own CPU, and the driver that feeds them and times what
they publish.

One node runs per child process (``python -m benchmarks._ros --role ...``),
one after the other, under the driver's ROS_DOMAIN_ID.  A child spins its
node with the executor asked for (``single``: rclpy's
SingleThreadedExecutor, what ``rclpy.spin`` uses; ``events``: the
EventsExecutor, experimental in Jazzy) in ``spin_until_future_complete``;
a thread of its own marks the end of the warm-up (it prints ``START``) and of
the measured window (it prints one JSON line: CPU seconds from
``time.process_time``, wall seconds, messages published).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

from . import _common

FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
JOINT_STATE = 'sensor_msgs/msg/JointState'
TYPES = {'Float64MultiArray': FLOAT64_MULTI_ARRAY, 'JointState': JOINT_STATE}


def msg_class(type_name: str):
    if type_name == JOINT_STATE:
        from sensor_msgs.msg import JointState
        return JointState
    from std_msgs.msg import Float64MultiArray
    return Float64MultiArray


def make_message(type_name: str, channels: int, k: int):
    """Return the k-th input: a ramp of ``channels`` values."""
    values = [0.001 * k + i for i in range(channels)]
    if type_name == JOINT_STATE:
        from sensor_msgs.msg import JointState
        return JointState(name=[f'j{i}' for i in range(channels)], position=values)
    from std_msgs.msg import Float64MultiArray
    return Float64MultiArray(data=values)


def executor_parameter(kind: str) -> str:
    """Return the nodes' ``executor`` parameter for the benchmarks' ``single`` or ``events``."""
    return 'single_threaded' if kind == 'single' else kind


def make_executor(kind: str, context=None):
    """
    Make the executor named ``single`` or ``events``.

    ``single`` (SingleThreadedExecutor) or ``events`` (EventsExecutor), as
    the nodes' own ``executor`` parameter selects them.
    """
    from zshaper_ros.ros.ros_common import make_executor as make
    return make(executor_parameter(kind), context=context)


# --------------------------------------------------------------------------
# the nodes measured

def bare_node(type_name: str, rate: float, relay: bool = False):
    """
    Make the least a rate-keeping node does: a bare republisher (or relay).

    The least a rate-keeping node does: keep the latest input, republish it
    from a timer at ``rate`` (``relay``: republish each input at once, no
    timer: transport alone).
    """
    from rclpy.node import Node
    from zshaper_ros.ros.ros_common import reliable_qos

    cls = msg_class(type_name)

    class Bare(Node):

        def __init__(self):
            super().__init__('relay' if relay else 'bare')
            self.latest = None
            self.published = 0
            self.pub = self.create_publisher(cls, 'output', reliable_qos())
            self.create_subscription(cls, 'input', self._on_input, reliable_qos())
            if not relay:
                self.create_timer(1.0 / rate, self._on_tick)

        def _on_input(self, msg):
            self.latest = msg
            if relay:
                self.pub.publish(msg)
                self.published += 1

        def _on_tick(self):
            if self.latest is not None:
                self.pub.publish(self.latest)
                self.published += 1

    node = Bare()
    return node, lambda: node.published


def shaper_node(type_name: str, rate: float, params: dict):
    from rclpy.parameter import Parameter
    from zshaper_ros.ros.shaper_node import ShaperNode

    overrides = [Parameter('rate_hz', value=float(rate)),
                 Parameter('message_type', value=type_name)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    node = ShaperNode(parameter_overrides=overrides)

    def count():
        return sum(s.published for s in getattr(node, 'streams', ()))
    return node, count


class Window:
    """
    A measured window of a child, timed by a thread of its own.

    It waits out the warm-up of ``warmup`` s and until ``ready()`` (the node
    publishes: discovery of the driver can take longer than the warm-up), keeps
    ``snapshot()`` in :attr:`marks` as "start", runs ``on_start``, sleeps
    ``seconds`` and keeps ``snapshot()`` as "end".  The thread sleeps through
    the window, so measuring wakes the node's executor never (a timer would,
    and compete with the ticks).  :meth:`spin` spins an executor until
    :attr:`started` or :attr:`done`.
    """

    def __init__(self, snapshot, ready, warmup: float, seconds: float, on_start=None) -> None:
        from rclpy.task import Future
        self.started, self.done = Future(), Future()
        self.marks: dict = {}
        self.limit = time.monotonic() + warmup + seconds + 60.0

        def run():
            t_begin = time.monotonic()
            while time.monotonic() - t_begin < warmup or not ready():
                time.sleep(0.02)
                if time.monotonic() - t_begin > warmup + 60.0:
                    self.started.set_result(False)   # no marks: the child reports it
                    self.done.set_result(False)
                    return
            self.marks['start'] = snapshot()
            if on_start is not None:
                on_start()
            self.started.set_result(True)
            time.sleep(seconds)
            self.marks['end'] = snapshot()
            self.done.set_result(True)

        threading.Thread(target=run, daemon=True).start()

    def spin(self, ex, future) -> None:
        # the SingleThreadedExecutor spins without a timeout, as rclpy.spin does
        # (a timeout adds a timer to every wait); the EventsExecutor of Jazzy's
        # wheels needs one to return
        from rclpy.executors import SingleThreadedExecutor
        if isinstance(ex, SingleThreadedExecutor):
            ex.spin_until_future_complete(future)
            return
        while not future.done() and time.monotonic() < self.limit:
            ex.spin_until_future_complete(future, timeout_sec=1.0)


def child(argv=None) -> int:
    """One node in this process: warm up, measure, print START and the JSON."""
    p = argparse.ArgumentParser()
    p.add_argument('--role', choices=('bare', 'relay', 'shaper'), required=True)
    p.add_argument('--type', default=FLOAT64_MULTI_ARRAY)
    p.add_argument('--rate', type=float, default=500.0)
    p.add_argument('--seconds', type=float, default=3.0)
    p.add_argument('--warmup', type=float, default=1.0)
    p.add_argument('--executor', choices=('single', 'events'), default='single')
    p.add_argument('--params', default='{}', help='shaper parameters, JSON')
    p.add_argument('--profile', metavar='FILE', help='cProfile the measured window')
    a = p.parse_args(argv)

    import rclpy
    rclpy.init()
    if a.role == 'shaper':
        # the shaper node's own read-only parameter selects its executor
        params = {**json.loads(a.params),
                  'executor': executor_parameter(a.executor)}
        node, count = shaper_node(a.type, a.rate, params)
        ex = make_executor(node.get_parameter('executor').value)
    else:
        node, count = bare_node(a.type, a.rate, relay=a.role == 'relay')
        ex = make_executor(a.executor)
    ex.add_node(node)

    def on_start():
        if hasattr(node, 'tick_lateness_us'):     # the shaper's tick thread, if it ticks
            node.tick_lateness_us(clear=True)
        print('START', flush=True)

    window = Window(lambda: (count(), time.process_time(), time.monotonic()), count,
                    a.warmup, a.seconds, on_start)
    marks = window.marks
    window.spin(ex, window.started)
    prof = None
    if a.profile:
        import cProfile
        prof = cProfile.Profile()   # the executor's thread (the tick thread is not seen)
        prof.enable()
    window.spin(ex, window.done)
    if prof is not None:
        prof.disable()
        prof.dump_stats(a.profile)
    if 'end' not in marks:
        raise SystemExit('the executor did not reach the end of the window')
    (n0, c0, w0), (n1, c1, w1) = marks['start'], marks['end']
    res = {'cpu_s': c1 - c0, 'wall_s': w1 - w0, 'published': n1 - n0}
    if hasattr(node, 'tick_lateness_us'):
        # how late the tick thread woke after its deadlines over the window
        res['tick_late_us'] = node.tick_lateness_us()
    print(json.dumps(res),
          flush=True)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# --------------------------------------------------------------------------
# the driver

class Driver:
    """
    The driver: publishes ``input`` at ``input_hz``, timestamps every ``output``.

    Publishes ``input`` at ``input_hz`` and timestamps every ``output``
    message received while recording (raw: no deserialization cost), in its
    own context on ``domain_id``; spun in a thread.
    """

    def __init__(self, type_name: str, channels: int, input_hz: float, domain_id: int,
                 raw: bool = True, on_output=None):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from zshaper_ros.ros.ros_common import reliable_qos

        self.type_name, self.channels = type_name, channels
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node('bench_driver', context=self.ctx)
        cls = msg_class(type_name)
        self.pub = self.node.create_publisher(cls, 'input', reliable_qos())
        self.received: list[int] = []
        self.recording = False
        self.on_output = on_output
        self.node.create_subscription(cls, 'output', self._on_output, reliable_qos(),
                                      raw=raw)
        self.k = 0
        self.paused = False
        if input_hz > 0:
            self.node.create_timer(1.0 / input_hz, self.publish_next)
        self.ex = make_executor('single', context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def publish_next(self):
        if not self.paused:
            self.k += 1
            self.pub.publish(make_message(self.type_name, self.channels, self.k))

    def _on_output(self, msg):
        now = time.monotonic_ns()
        if self.recording:
            self.received.append(now)
        if self.on_output is not None:
            self.on_output(msg, now)

    def _spin(self):
        while not self._stop.is_set():
            self.ex.spin_once(timeout_sec=0.02)

    def close(self):
        import rclpy
        self._stop.set()
        self.thread.join(timeout=5)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def run_child(driver: Driver, domain_id: int, args: list[str], timeout: float,
              during=None) -> tuple[dict, list[int]]:
    """
    Run a child on ``domain_id`` and record the driver's receptions.

    Start a child (``args`` for :func:`child`) on ``domain_id``, record the
    driver's receptions from its START to its result; ``during()`` (if given)
    runs in this thread once START is seen.  Returns (child JSON, receive
    times in ns).
    """
    env = _common.domain_env()
    env['ROS_DOMAIN_ID'] = str(domain_id)
    proc = subprocess.Popen([sys.executable, '-m', 'benchmarks._ros', *args],
                            cwd=_common.REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout
    result = None
    try:
        for line in proc.stdout:
            line = line.strip()
            if line == 'START':
                driver.received.clear()
                driver.recording = True
                if during is not None:
                    during()
            elif line.startswith('{'):
                driver.recording = False
                result = json.loads(line)
                break
            if time.monotonic() > deadline:
                break
        proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        driver.recording = False
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if result is None:
        raise RuntimeError(f"benchmark child {' '.join(args)} gave no result:\n"
                           f'{proc.stderr.read()[-3000:]}')
    return result, list(driver.received)


def fresh_domain() -> int:
    return int(_common.domain_env()['ROS_DOMAIN_ID'])


if __name__ == '__main__':
    raise SystemExit(child())
