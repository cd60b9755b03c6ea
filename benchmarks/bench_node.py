"""CPU cost of the shaper node against a bare republisher, in one run.

    bash scripts/loopback.sh .venv/bin/python benchmarks/bench_node.py \
        [--seconds 5] [--rate 1000] [--channels 64] [--input-hz 100] [--repeat 1] \
        [--catch-up S] [--executor single|events]

A driver (this process) publishes a ramp of ``--channels`` values on
``input`` (std_msgs/Float64MultiArray) at ``--input-hz``.  Each node runs for
``--seconds`` in its own process, one after the other:

* ``bare``: subscribes ``input`` and republishes its latest message on
  ``output`` from a timer at ``--rate`` (the least a rate-keeping node does);
* ``shaper``: the ShaperNode (paper defaults: 2-hump EI for 4 Hz) at ``--rate``;
* ``machine``: no ROS, a loop sleeping to each period boundary: the share of
  periods in which this machine wakes a process at all, the ceiling for a
  node that does not publish the ticks it missed (shared virtual machines
  stall for tens of milliseconds now and then).

Each node process measures its own CPU time (``time.process_time``) and the
outputs it published over the window after a warm-up second, and reports
them as JSON.  Printed: CPU per node, the rate each achieved (outputs per
second / rate), and the ratio shaper CPU / bare CPU (target <= 1.5 with the
shaper keeping >= 99 % of its rate).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

WARMUP_S = 1.0
ROLES = ("machine", "bare", "shaper")


def _executor(kind: str):
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def _measure(node, count, seconds: float, executor: str) -> dict:
    """Spin ``node`` for a warm-up, then ``seconds``; CPU and outputs."""
    import rclpy

    ex = _executor(executor)
    ex.add_node(node)
    end = time.monotonic() + WARMUP_S
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    n0, c0, w0 = count(), time.process_time(), time.monotonic()
    end = w0 + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    n1, c1, w1 = count(), time.process_time(), time.monotonic()
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return {"cpu_s": c1 - c0, "wall_s": w1 - w0, "outputs": n1 - n0}


def _bare_node(rate: float):
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from zshaper_ros.ros_common import reliable_qos

    class Bare(Node):
        def __init__(self):
            super().__init__("bare")
            self.latest = None
            self.published = 0
            self.pub = self.create_publisher(Float64MultiArray, "output", reliable_qos())
            self.create_subscription(Float64MultiArray, "input", self._on_input, reliable_qos())
            self.create_timer(1.0 / rate, self._on_tick)

        def _on_input(self, msg):
            self.latest = msg

        def _on_tick(self):
            if self.latest is not None:
                self.pub.publish(self.latest)
                self.published += 1

    node = Bare()
    return node, lambda: node.published


def _shaper_node(rate: float, catch_up: float):
    from rclpy.parameter import Parameter
    from zshaper_ros.shaper_node import ShaperNode

    overrides = [Parameter("rate_hz", value=float(rate))]
    if catch_up >= 0:
        overrides.append(Parameter("catch_up", value=float(catch_up)))
    node = ShaperNode(parameter_overrides=overrides)
    return node, lambda: sum(s.published for s in node.streams)


def _machine(rate: float, seconds: float) -> dict:
    """No ROS at all: sleep to every period boundary for ``seconds`` and count
    the periods in which the process woke up -- the most any timer-driven
    node can publish on this machine without catching up on missed ticks."""
    period = 1.0 / rate
    start = time.monotonic()
    hit, c0 = set(), time.process_time()
    while (now := time.monotonic()) < start + seconds:
        hit.add(int((now - start) / period))
        time.sleep(max(0.0, period - (now - start) % period))
    return {"cpu_s": time.process_time() - c0, "wall_s": time.monotonic() - start,
            "outputs": len(hit)}


def run_role(role: str, rate: float, seconds: float, executor: str, catch_up: float) -> None:
    """Child process: build one node, measure it, print a JSON line."""
    if role == "machine":
        print(json.dumps(_machine(rate, seconds)), flush=True)
        return
    import rclpy

    rclpy.init()
    node, count = (_bare_node(rate) if role == "bare" else _shaper_node(rate, catch_up))
    print(json.dumps(_measure(node, count, seconds, executor)), flush=True)


def _driver(channels: int, input_hz: float, stop: threading.Event) -> None:
    """Publish a ramp on ``input`` until ``stop`` is set."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from zshaper_ros.ros_common import reliable_qos

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bench_driver", context=ctx)
    pub = node.create_publisher(Float64MultiArray, "input", reliable_qos())
    state = {"k": 0}

    def publish():
        k = state["k"] = state["k"] + 1
        pub.publish(Float64MultiArray(data=[0.001 * k + i for i in range(channels)]))

    node.create_timer(1.0 / input_hz, publish)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _child(role: str, args) -> dict:
    cmd = [sys.executable, __file__, "--role", role, "--rate", str(args.rate),
           "--seconds", str(args.seconds), "--executor", args.executor,
           "--catch-up", str(args.catch_up)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True,
                         timeout=args.seconds + 60).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--channels", type=int, default=64)
    p.add_argument("--input-hz", type=float, default=100.0)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--executor", choices=("single", "events"), default="single",
                   help="rclpy executor of both nodes (default: single, as rclpy.spin)")
    p.add_argument("--catch-up", type=float, default=-1.0, metavar="S",
                   help="the shaper's catch_up parameter, s (default: the node's default)")
    p.add_argument("--role", choices=ROLES, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role:
        run_role(args.role, args.rate, args.seconds, args.executor, args.catch_up)
        return 0

    stop = threading.Event()
    driver = threading.Thread(target=_driver, args=(args.channels, args.input_hz, stop),
                              daemon=True)
    driver.start()
    time.sleep(1.0)
    results = {role: [] for role in ROLES}
    try:
        for _ in range(args.repeat):
            for role in ROLES:
                results[role].append(_child(role, args))
    finally:
        stop.set()
        driver.join(timeout=5)

    def total(role, key):
        return sum(r[key] for r in results[role])

    print(f"{args.channels} channels at {args.rate:g} Hz, input at {args.input_hz:g} Hz, "
          f"{args.repeat} x {args.seconds:g} s per node, {args.executor} executor")
    achieved = {}
    for role in ROLES:
        cpu, wall, outs = total(role, "cpu_s"), total(role, "wall_s"), total(role, "outputs")
        achieved[role] = outs / (wall * args.rate)
        print(f"  {role:6s}: CPU {cpu:.3f} s over {wall:.2f} s ({100 * cpu / wall:.1f} % of a "
              f"core), {outs} outputs, rate achieved {100 * achieved[role]:.2f} %")
    ratio = total("shaper", "cpu_s") / total("bare", "cpu_s")
    print(f"CPU ratio shaper / bare: {ratio:.3f} (target <= 1.5)")
    print(f"shaper rate kept: {100 * achieved['shaper']:.2f} % (target >= 99 %); "
          f"relative to the bare node's: {100 * achieved['shaper'] / achieved['bare']:.1f} %; "
          f"the machine itself woke up in {100 * achieved['machine']:.2f} % of the periods "
          "(a bare loop sleeping to each period boundary)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
