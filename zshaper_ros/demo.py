"""``zshaper demo``: the shaper node and the simulated plant, end to end.

One process, one executor, real topics: a :class:`~zshaper_ros.shaper_node.ShaperNode`
with ``use_sim_time``, a :class:`~zshaper_ros.plant_node.PlantNode` that is the
clock (``simulate_clock``: one controller period per shaped command, so the
two run in lockstep, deterministically and faster than real time) and a
driver node that publishes the raw point-to-point move, changes parameters
through the SetParameters services (as ``ros2 param set`` does) and records
the shaped command and the payload.

For every stiffness of the sweep (the paper's Fig. 13: k from 632 to
1068 N/m, the mode from 4.0 to 5.2 Hz) the same nodes move the payload twice:
unshaped (the shaper's ``enabled`` false) and shaped.  The residual vibration
is the amplitude of the payload's oscillation about the target when the
command has reached it: the plant's mode fitted (least squares) to the
payload over a window from that tick (:func:`~zshaper_ros.plant.mode_amplitude`;
the largest deviation in the window is reported too, as ``shaped_peak_percent``).
The table gives the unshaped one in % of the move and the shaped one in % of
the unshaped one, next to what the taps predict (``taps_vibration`` at the
mode), and the shaper's delay (how much later the shaped command arrives).

:func:`add_arguments` and :func:`run` are what ``zshaper demo`` calls;
:class:`LockstepRig` is the rig itself (also used by the tests).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Callable, Optional

import numpy as np
from rclpy.logging import LoggingSeverity, set_logger_level
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from .analysis import taps_vibration
from .design import SHAPER_NAMES
from .harness import ParamClient, RosHarness
from .loopback import ensure_loopback_env
from .messages import MESSAGE_TYPES, MessageEncoder, make_adapter
from .params import PLANT_DEFAULTS as PLANT, SHAPER_DEFAULTS as SHAPER
from .plan import plan_design
from .plant import SpringParams, mode_amplitude, residual_amplitude
from .plant_node import PlantNode
from .ros_common import reliable_qos
from .shaper_node import ShaperNode

__all__ = ["add_arguments", "run", "DemoConfig", "LockstepRig", "MoveRecord", "Row",
           "sweep", "ensure_loopback_env", "MessageEncoder", "PAPER_STIFFNESS"]

#: The paper's sweep, 632 ... 1068 N/m (4.0 ... 5.2 Hz with m = 1 kg).
PAPER_STIFFNESS = tuple(float(k) for k in np.linspace(632.0, 1068.0, 5))
NAMESPACE = "/zshaper_demo"


# --------------------------------------------------------------------------
# configuration

@dataclass
class DemoConfig:
    """What the demo runs: the shaper's parameters, the plant and the moves."""

    shaper: str = SHAPER["shaper"]
    omega_n: float = SHAPER["omega_n"]
    zeta: float = SHAPER["zeta"]
    vtol: float = SHAPER["vtol"]
    humps: int = SHAPER["humps"]
    derivatives: int = SHAPER["derivatives"]
    rate_hz: float = SHAPER["rate_hz"]
    stiffness: tuple = PAPER_STIFFNESS
    mass: float = PLANT["mass"]
    damping: float = PLANT["damping"]
    distance: float = 0.1
    window_s: Optional[float] = None
    message_type: str = "sensor_msgs/msg/JointState"

    def shaper_params(self, enabled: bool = True) -> dict:
        """The shaper node's parameters for this configuration."""
        return {"shaper": self.shaper, "omega_n": float(self.omega_n),
                "zeta": float(self.zeta), "vtol": float(self.vtol), "humps": int(self.humps),
                "derivatives": int(self.derivatives), "rate_hz": float(self.rate_hz),
                "enabled": bool(enabled)}

    def window(self) -> float:
        """Residual window: the given one, else two periods of the slowest
        mode of the sweep (one period holds the amplitude of a sinusoid)."""
        if self.window_s is not None:
            return float(self.window_s)
        slowest = min(SpringParams(self.mass, k, self.damping).frequency_hz
                      for k in self.stiffness)
        return 2.0 / slowest

    def validate(self) -> None:
        """ValueError naming what is wrong, before anything starts."""
        plan_design({**SHAPER, **self.shaper_params()})
        if not self.stiffness:
            raise ValueError("stiffness: give at least one value")
        for k in self.stiffness:
            SpringParams(self.mass, k, self.damping)
        if not (math.isfinite(self.distance) and self.distance != 0.0):
            raise ValueError(f"distance must be a finite nonzero number, got {self.distance!r}")
        if self.window_s is not None and not (0.0 < self.window_s <= 600.0):
            raise ValueError(f"window must be in (0, 600] s, got {self.window_s!r}")
        make_adapter(self.message_type)


# --------------------------------------------------------------------------
# one move and what it shows

@dataclass
class MoveRecord:
    """The shaped command and the payload position of one move, one sample
    per controller tick: ``payload[i]`` is the payload one period after
    ``command[i]`` was applied.  ``start``: the first tick the command left
    ``origin``; ``end``: the first tick from which it stays at ``target``."""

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
        """Payload samples over ``window_s`` seconds from the tick the
        command reached the target."""
        n = max(2, int(round(window_s * self.rate_hz)))
        return self.payload[self.end:self.end + n]

    def residual(self, window_s: float, mode: SpringParams) -> float:
        """Amplitude of the payload's residual oscillation when the command
        reached the target: the plant's mode fitted over the window."""
        return mode_amplitude(self.window(window_s) - self.target, 1.0 / self.rate_hz,
                              mode.omega_n, mode.zeta)

    def peak(self, window_s: float) -> float:
        """Largest payload deviation from the target over the window."""
        return residual_amplitude(self.window(window_s), self.target)

    def times(self) -> np.ndarray:
        """Time of every payload sample, from the command's start (s)."""
        return (np.arange(len(self.payload)) - self.start + 1) / self.rate_hz

    def progress(self) -> np.ndarray:
        """Payload position along the move: 0 at the origin, ``distance`` at
        the target (moves in either direction look alike)."""
        return (self.payload - self.origin) * math.copysign(1.0, self.target - self.origin)


def segment(command, payload, origin: float, target: float, rate_hz: float
            ) -> Optional[MoveRecord]:
    """The :class:`MoveRecord` in recorded samples, or None while the
    command has not yet reached the target."""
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


# --------------------------------------------------------------------------
# the rig: shaper node + plant node + driver, lockstep on the plant's clock

def _overrides(values: dict) -> list:
    return [Parameter(k, value=v) for k, v in values.items()]


class NodeRig:
    """A plant node on its own simulation clock, a shaper node and a driver
    (the helper node of one :class:`~zshaper_ros.harness.RosHarness` that
    spins them all), in ``namespace``.  A context manager: leaving it shuts
    the nodes and their context down.  The demos' rigs build on it."""

    def __init__(self, driver_name: str, namespace: str, shaper: dict, plant: dict,
                 shaper_args=()):
        for name in ("plant", "zshaper"):   # their info lines would drown the table
            set_logger_level(f"{namespace.strip('/').replace('/', '.')}.{name}",
                             LoggingSeverity.WARN)
        self.ros = RosHarness(driver_name, namespace=namespace)
        self.driver = self.ros.node
        try:
            self.plant = self.ros.add(PlantNode(
                namespace=namespace, context=self.ros.context,
                parameter_overrides=_overrides({**plant, "simulate_clock": True})))
            self.shaper = self.ros.add(ShaperNode(
                namespace=namespace, context=self.ros.context,
                cli_args=["--ros-args", *shaper_args] if shaper_args else None,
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
    """The two nodes and a driver in one executor, connected by real topics
    (``<ns>/input`` -> shaper -> ``<ns>/command`` -> plant -> ``<ns>/payload``).

    Use as a context manager.  ``shaper``/``plant`` are parameter dicts for
    the nodes' overrides.  All parameter changes afterwards go through the
    nodes' SetParameters services.  ``ros`` is the
    :class:`~zshaper_ros.harness.RosHarness` that spins them; its helper
    node is the driver.
    """

    def __init__(self, shaper: dict, plant: dict, message_type: str,
                 namespace: str = NAMESPACE, qos_depth: int = 10):
        self.rate_hz = float(plant.get("rate_hz", shaper.get("rate_hz", 500.0)))
        self.message_type = message_type
        super().__init__("zshaper_demo_driver", namespace,
                         {**shaper, "use_sim_time": True, "message_type": message_type,
                          "qos_depth": qos_depth},
                         {**plant, "message_type": message_type}, ["-r", "output:=command"])
        cls = make_adapter(message_type).msg_class
        self._cmd_adapter = make_adapter(message_type)
        self._pay_adapter = make_adapter(message_type)
        self.commands: list[float] = []
        self.payloads: list[float] = []
        self.encode = MessageEncoder(message_type).position
        d = self.driver
        self.input_pub = d.create_publisher(cls, "input", reliable_qos(qos_depth))
        deep = reliable_qos(100000)
        self._subs = [d.create_subscription(cls, "command", self._on_command, deep),
                      d.create_subscription(cls, "payload", self._on_payload, deep)]
        self._params = {"plant": ParamClient(self.ros, self.plant.get_fully_qualified_name()),
                        "shaper": ParamClient(self.ros, self.shaper.get_fully_qualified_name())}
        self._reset = d.create_client(Trigger, f"{self.plant.get_name()}/reset")
        self._describe = d.create_client(Trigger, f"{self.shaper.get_name()}/describe")
        self.position: Optional[float] = None

    # -- plumbing -------------------------------------------------------------
    def _on_command(self, msg) -> None:
        self.commands.append(float(self._cmd_adapter.decode(msg)[1][0]))

    def _on_payload(self, msg) -> None:
        self.payloads.append(float(self._pay_adapter.decode(msg)[1][0]))

    # -- what the driver does -------------------------------------------------
    def start(self, position: float = 0.0, timeout: float = 30.0) -> None:
        """Wait for the topics to connect, then hold ``position`` until the
        loop runs (payload samples flow)."""
        # matched on the writers' side (not just seen in the graph), so that
        # every command and payload from the first on reaches the recorders
        self.ros.wait_for_subscribers(self.input_pub, 1, timeout)
        for stream in self.shaper.streams:      # the plant and the recorder
            self.ros.wait_for_subscribers(stream.pub, 2, timeout)
        self.ros.wait_for_subscribers(self.plant.pub, 1, timeout)
        self.input_pub.publish(self.encode(position))
        self.position = float(position)
        self.ros.spin_until(lambda: len(self.payloads) >= 3, timeout, "the lockstep loop")

    def set_parameters(self, node: str, **values) -> None:
        """SetParameters on ``node`` (``plant`` or ``shaper``); ValueError
        with the node's reason if it refuses."""
        self._params[node].set_or_raise(values, timeout=30.0)

    def reset_plant(self) -> None:
        """Every payload at rest at its base (``~/reset``)."""
        if not self.ros.call(self._reset, Trigger.Request(), 30.0).success:
            raise RuntimeError("plant refused ~/reset")

    def describe(self) -> dict:
        """The shaper's design as its ``~/describe`` answers it."""
        return json.loads(self.ros.call(self._describe, Trigger.Request(), 30.0).message)

    def wait_ticks(self, n: int, timeout: float = 60.0) -> None:
        goal = len(self.payloads) + int(n)
        self.ros.spin_until(lambda: len(self.payloads) >= goal, timeout, f"{n} ticks")

    def command(self, target: float) -> tuple[int, float]:
        """Publish the raw ``target``; returns the payload sample count at
        that moment and the origin, for :meth:`collect`."""
        origin, n0 = self.position, len(self.payloads)
        self.input_pub.publish(self.encode(target))
        self.position = float(target)
        return n0, origin

    def collect(self, n0: int, origin: float, target: float, window_s: float,
                timeout: float = 120.0) -> MoveRecord:
        """Record from sample ``n0`` until the shaped command has reached
        ``target`` and ``window_s`` more seconds have been simulated."""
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


# --------------------------------------------------------------------------
# the sweep

@dataclass
class TableRow:
    """A row of a demo's table.  ``records``, the samples behind it, stay out
    of :meth:`as_dict` (the row's JSON)."""

    records: dict = field(default_factory=dict, repr=False, kw_only=True)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "records"}


@dataclass
class Row(TableRow):
    """One stiffness of the sweep (percentages of residual vibration)."""

    stiffness: float
    frequency_hz: float
    unshaped_percent: float
    shaped_percent: float
    predicted_percent: float
    delay_s: float
    shaped_peak_percent: float


def sweep(rig: LockstepRig, config: DemoConfig,
          progress: Callable[[str], None] = lambda s: None) -> tuple[list[Row], dict]:
    """Unshaped and shaped move at every stiffness of ``config``; returns
    the rows and the shaper's ``~/describe`` answer."""
    window = config.window()
    if config.rate_hz != rig.rate_hz:           # one controller period per command
        rig.set_parameters("plant", rate_hz=float(config.rate_hz))
        rig.rate_hz = float(config.rate_hz)
    rig.set_parameters("plant", mass=float(config.mass), damping=float(config.damping))
    rig.set_parameters("shaper", **config.shaper_params(enabled=True))
    design = rig.describe()
    taps = np.asarray(design["taps"], dtype=float)
    rows = []
    n = len(config.stiffness)
    for i, k in enumerate(config.stiffness):
        p = SpringParams(config.mass, k, config.damping)
        rig.set_parameters("plant", stiffness=float(k))
        recs = {}
        for enabled in (False, True):
            label = "shaped" if enabled else "unshaped"
            progress(f"[{i + 1}/{n}] k = {k:g} N/m ({p.frequency_hz:.2f} Hz): {label} move")
            rig.set_parameters("shaper", enabled=enabled)
            rig.reset_plant()
            rig.wait_ticks(2)
            target = config.distance if rig.position == 0.0 else 0.0
            recs[label] = rig.move(target, window)
        u, s = recs["unshaped"], recs["shaped"]
        amp_u = u.residual(window, p)
        rows.append(Row(
            stiffness=float(k), frequency_hz=p.frequency_hz,
            unshaped_percent=100.0 * amp_u / u.distance,
            shaped_percent=100.0 * s.residual(window, p) / amp_u,
            predicted_percent=100.0 * float(taps_vibration(taps, rig.rate_hz, p.omega_n,
                                                           p.zeta)),
            delay_s=s.transition_s - u.transition_s,
            shaped_peak_percent=100.0 * s.peak(window) / u.peak(window), records=recs))
    return rows, design


# --------------------------------------------------------------------------
# output

def format_rows(title: str, columns, rows, footer=()) -> str:
    """A table: the title, the column heads, a rule, one line per row, then
    the ``footer`` lines.  ``columns`` are ``(heading, format spec, field)``:
    the spec's width (and ``<`` for left alignment) places the heading too;
    ``field`` is the row's attribute, or its key for a dict row."""
    def cell(row, key):
        return row[key] if isinstance(row, dict) else getattr(row, key)

    def align(spec):
        return "<" if spec.startswith("<") else ">"

    head = "  ".join(f"{h:{align(spec)}{int(spec.lstrip('<>').split('.')[0])}}"
                     for h, spec, _ in columns)
    lines = ["  ".join(f"{cell(r, key):{spec}}" for _, spec, key in columns) for r in rows]
    return "\n".join([title, head, "-" * len(head), *lines, *footer])


#: The sweep's table: heading, format, Row field.
SWEEP_COLUMNS = (("k (N/m)", "8.1f", "stiffness"), ("mode (Hz)", "9.3f", "frequency_hz"),
                 ("unshaped %", "10.2f", "unshaped_percent"),
                 ("shaped %", "8.3f", "shaped_percent"),
                 ("taps predict %", "14.3f", "predicted_percent"),
                 ("delay (s)", "9.4f", "delay_s"))


def format_table(rows: list[Row], title: str) -> str:
    return format_rows(title, SWEEP_COLUMNS, rows)


# --------------------------------------------------------------------------
# the command line

def _positive(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``zshaper demo``."""
    d = DemoConfig()   # the defaults: the shaper node's and the plant node's
    g = parser.add_argument_group("shaper (the shaper node's parameters)")
    g.add_argument("--shaper", choices=SHAPER_NAMES, default=d.shaper,
                   help="default: %(default)s")
    g.add_argument("--humps", type=int, default=d.humps,
                   help="EI hump count (default %(default)s)")
    g.add_argument("--vtol", type=float, default=d.vtol,
                   help="EI vibration tolerance V, a fraction (default %(default)s)")
    g.add_argument("--zeta", type=float, default=d.zeta,
                   help="design damping ratio (default %(default)s)")
    g.add_argument("--derivatives", type=int, default=d.derivatives,
                   help="ZVD order (default %(default)s)")
    f = g.add_mutually_exclusive_group()
    f.add_argument("--frequency", type=_positive, metavar="HZ",
                   help=f"design frequency in Hz (default {d.omega_n / (2 * math.pi):g})")
    f.add_argument("--omega-n", type=_positive, metavar="RAD_S",
                   help="design frequency in rad/s")
    g.add_argument("--rate-hz", type=_positive, default=d.rate_hz,
                   help="controller rate of the shaper and the plant (default %(default)g)")
    p = parser.add_argument_group("plant and moves")
    p.add_argument("--stiffness", type=_positive, nargs="+", metavar="K",
                   default=list(PAPER_STIFFNESS),
                   help="spring stiffness values, N/m (default: 632 ... 1068, five values)")
    p.add_argument("--mass", type=_positive, default=d.mass,
                   help="payload mass, kg (default %(default)g)")
    p.add_argument("--damping", type=float, default=d.damping,
                   help="damper, N s/m (default %(default)g)")
    p.add_argument("--distance", type=float, default=0.1, help="move, m (default 0.1)")
    p.add_argument("--window", type=_positive, metavar="S",
                   help="residual window after the command arrives, s "
                        "(default: two periods of the slowest mode)")
    p.add_argument("--message-type", choices=MESSAGE_TYPES, default="sensor_msgs/msg/JointState",
                   help="message type of the topics (default sensor_msgs/msg/JointState)")
    p.add_argument("--trajectory", action="store_true",
                   help="instead of the sweep: a planner-like joint trajectory (cubic, six "
                        "joints) through the node's trajectory stream into the plant at the "
                        "first stiffness, unshaped vs shaped residual per joint")
    s = parser.add_argument_group("schedule (a payload whose mode ramps up; the modes topic)")
    s.add_argument("--schedule", action="store_true",
                   help="ramp the plant's mode from the design frequency to --schedule-end-hz "
                        "and shape it with a fixed design and with the modes topic")
    s.add_argument("--schedule-end-hz", type=_positive, default=6.0, metavar="HZ",
                   help="the ramp's end (default %(default)g)")
    s.add_argument("--schedule-points", type=int, default=9, metavar="N",
                   help="points of the ramp (default %(default)s)")
    o = parser.add_argument_group("output")
    o.add_argument("--json", action="store_true",
                   help="print one JSON object (rows, design) instead of the table")
    o.add_argument("--plot", metavar="FILE.png",
                   help="draw the payload responses and the sensitivity curve")
    o.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def config_from_args(args) -> DemoConfig:
    omega = (args.omega_n if args.omega_n is not None
             else 2.0 * math.pi * args.frequency if args.frequency is not None
             else DemoConfig.omega_n)
    return DemoConfig(shaper=args.shaper, omega_n=omega, zeta=args.zeta, vtol=args.vtol,
                      humps=args.humps, derivatives=args.derivatives, rate_hz=args.rate_hz,
                      stiffness=tuple(args.stiffness), mass=args.mass, damping=args.damping,
                      distance=args.distance, window_s=args.window,
                      message_type=args.message_type)


def _title(config: DemoConfig) -> str:
    from .plotting import title_of
    plan = plan_design({**SHAPER, **config.shaper_params()})
    return (f"zshaper demo: {title_of(plan.shaper)}, {config.rate_hz:g} Hz, "
            f"m = {config.mass:g} kg, c = {config.damping:g} N s/m")


def _progress(quiet: bool) -> Callable[[str], None]:
    if quiet:
        return lambda s: None
    tty = sys.stderr.isatty()

    def show(text: str) -> None:
        if tty:
            sys.stderr.write("\r\033[K" + text)
        else:
            sys.stderr.write(text + "\n")
        sys.stderr.flush()
    return show


def run_demo(config: DemoConfig, progress: Callable[[str], None] = lambda s: None
             ) -> tuple[list[Row], dict]:
    """Validate, start the rig, sweep, stop; returns rows and the design."""
    config.validate()
    ensure_loopback_env()
    plant = {"mass": float(config.mass), "stiffness": float(config.stiffness[0]),
             "damping": float(config.damping), "rate_hz": float(config.rate_hz)}
    progress("starting the shaper and plant nodes ...")
    with LockstepRig(config.shaper_params(), plant, config.message_type) as rig:
        rig.start(0.0)
        return sweep(rig, config, progress)


def run(args) -> int:
    """``zshaper demo``: print the sweep's table (or JSON); 0 on success."""
    if getattr(args, "schedule", False):
        from .demo_schedule import run as run_schedule
        return run_schedule(args)
    config = config_from_args(args)
    title = _title(config)
    progress = _progress(args.quiet)
    if args.trajectory:
        config.validate()
        ensure_loopback_env()
        from .demo_trajectory import run as run_trajectory
        return run_trajectory(args, config, title, progress)
    t0 = time.monotonic()
    rows, design = run_demo(config, progress)
    wall = time.monotonic() - t0
    simulated = sum(len(r.records[k].payload) for r in rows for k in r.records) / config.rate_hz
    progress(f"done: {simulated:.1f} s simulated in {wall:.1f} s")
    if not args.quiet and sys.stderr.isatty():
        sys.stderr.write("\n")
    if args.plot:
        from .plotting import plot_demo  # matplotlib, the optional extra
        plot_demo(rows, design, config, title, args.plot)
    if args.json:
        out = {"title": title, "config": {**asdict(config), "stiffness": list(config.stiffness),
                                          "window_s": config.window()},
               "rows": [r.as_dict() for r in rows],
               "max_shaped_percent": max(r.shaped_percent for r in rows),
               "design": {**{k: design.get(k) for k in ("shaper", "spec", "duration",
                                                        "taps_duration", "zero_frequencies_hz",
                                                        "insensitivity")},
                          "mean_delay_s": design.get("delay_s")},
               "simulated_s": simulated, "wall_s": wall}
        print(json.dumps(out))
    else:
        print(format_table(rows, title))
        print(f"(residual: amplitude of the payload's oscillation when the command reached "
              f"the target, the mode fitted over {config.window():.3g} s; unshaped in % of "
              f"the move, shaped in % of the unshaped; delay: how much later the shaped "
              f"command arrives)")
        if args.plot:
            print(f"picture: {args.plot}")
    return 0
