# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Run ``zshaper demo --trajectory``: a planner's trajectory through the shaper node into the plant.

A driver node publishes a joint trajectory such as a planner sends one
(positions and velocities at every waypoint) on the shaper node's ``input`` and
receives the shaped trajectory on ``output``; it then plays the controller's
part, sampling each trajectory the way joint_trajectory_controller does and
commanding the plant node, first raw, then shaped.  The table gives each
joint's residual vibration, unshaped and shaped, next to what the shaper
promises at the plant's mode.  doc/design.md ("The demos") explains the rig
and the measurement.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import time
from typing import Callable

import numpy as np
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from .rigs import format_rows, NodeRig, print_result, TableRow
from ..core.analysis import residual_vibration
from ..core.plant import mode_amplitude, SpringParams
from ..core.trajectory import interpolate, make_trajectory, to_ns
from ..ros.messages import trajectory_from_msg, trajectory_to_msg, TRAJECTORY_TYPE
from ..ros.ros_common import reliable_qos

__all__ = ['planner_trajectory', 'TrajectoryRig', 'JointRow', 'run_trajectory_demo', 'run',
           'format_table']

NAMESPACE = '/zshaper_trajectory_demo'
FLOATS = 'std_msgs/msg/Float64MultiArray'


def planner_trajectory(n_joints: int = 6, duration: float = 1.1, accel_time: float = 0.2,
                       spacing: float = 0.1, scale: float = 0.1):
    """
    Make a planner-like synchronized move of ``n_joints`` joints.

    A synchronized move of ``n_joints`` joints along a curved path, as a
    planner's time parameterization gives it: the path parameter follows a
    trapezoidal velocity profile (``accel_time`` s of constant acceleration
    at each end), sampled every ``spacing`` s, positions and velocities only
    (the controller interpolates it with cubics).  Joint j moves
    ``scale * (1 + j/2)`` (alternating sign) from ``0.05 j`` and bulges off
    the straight line by ``scale * (j % 3 - 1) / 2`` on the way, so the
    joints' profiles differ.  Returns a validated
    :class:`~zshaper_ros.core.trajectory.Trajectory`.
    """
    n = max(2, int(round(duration / spacing)) + 1)
    t = np.linspace(0.0, duration, n)
    ta, T = accel_time, duration
    vmax = 1.0 / (T - ta)                       # unit path: area of the trapezoid is 1
    s = np.where(t < ta, 0.5 * vmax / ta * t ** 2,
                 np.where(t <= T - ta, vmax * (t - ta / 2),
                          1.0 - 0.5 * vmax / ta * (T - t) ** 2))
    ds = np.where(t < ta, vmax / ta * t, np.where(t <= T - ta, vmax, vmax / ta * (T - t)))
    ds[-1] = 0.0
    j = np.arange(n_joints)
    dist = scale * (1 + j / 2) * (-1.0) ** j
    bulge = scale * ((j % 3) - 1) / 2.0
    start = 0.05 * j
    q = start + s[:, None] * dist + np.sin(np.pi * s)[:, None] * bulge
    dq = (dist + np.pi * np.cos(np.pi * s)[:, None] * bulge) * ds[:, None]
    names = [f'joint_{k + 1}' for k in j]
    return make_trajectory(names, to_ns(t), q, dq)


class TrajectoryRig(NodeRig):
    """
    A shaper node, a plant node and a driver, connected by real topics.

    Shaper node (trajectory stream) + plant node (simulation clock) + a
    driver, one :class:`~zshaper_ros.ros.harness.RosHarness` (its helper node is
    the driver), real topics: ``<ns>/input`` -> shaper -> ``<ns>/output`` ->
    driver; driver -> ``<ns>/command`` -> plant -> ``<ns>/payload`` -> driver.
    """

    def __init__(self, shaper: dict, plant: dict, namespace: str = NAMESPACE):
        self.rate_hz = float(plant.get('rate_hz', 500.0))
        super().__init__('zshaper_trajectory_demo_driver', namespace,
                         {**shaper, 'message_type': TRAJECTORY_TYPE},
                         {**plant, 'message_type': FLOATS})
        d = self.ros.node
        self.input_pub = d.create_publisher(JointTrajectory, 'input', reliable_qos(10))
        self.command_pub = d.create_publisher(Float64MultiArray, 'command', reliable_qos(10))
        self.shaped: list = []
        self.payloads: list = []
        self._subs = [
            d.create_subscription(JointTrajectory, 'output', self.shaped.append,
                                  reliable_qos(10)),
            d.create_subscription(Float64MultiArray, 'payload',
                                  lambda m: self.payloads.append(np.array(m.data)),
                                  reliable_qos(100000))]
        self._reset = d.create_client(Trigger, f'{self.plant.get_name()}/reset')

    def connect(self, timeout: float = 30.0) -> None:
        """Until every writer has matched its reader."""
        self.ros.wait_for_subscribers(self.input_pub, 1, timeout)
        for stream in self.shaper.streams:
            self.ros.wait_for_subscribers(stream.pub, 1, timeout)
        self.ros.wait_for_subscribers(self.command_pub, 1, timeout)
        self.ros.wait_for_subscribers(self.plant.pub, 1, timeout)

    def shape(self, msg, timeout: float = 30.0):
        """Publish a raw trajectory; returns the shaped message the node sent."""
        n = len(self.shaped)
        self.input_pub.publish(msg)
        self.ros.spin_until(lambda: len(self.shaped) > n, timeout, 'the shaped trajectory')
        return self.shaped[n]

    def _tick(self, command: np.ndarray, timeout: float = 30.0) -> np.ndarray:
        n = len(self.payloads)
        self.command_pub.publish(Float64MultiArray(data=[float(x) for x in command]))
        self.ros.spin_until(lambda: len(self.payloads) > n, timeout, "the plant's tick")
        return self.payloads[n]

    def play(self, traj, seconds: float, settle_ticks: int = 20):
        """
        Play ``traj`` into the plant as the controller would execute it.

        Command the plant as the controller would execute ``traj`` (a
        :class:`~zshaper_ros.core.trajectory.Trajectory`), from rest at its first
        point, for ``seconds``; returns (times, commands, payloads).
        """
        start = traj.positions[0]
        for _ in range(settle_ticks):
            self._tick(start)
        if not self.ros.call(self._reset, Trigger.Request(), 30.0).success:
            raise RuntimeError('plant refused ~/reset')
        n = int(math.ceil(seconds * self.rate_hz))
        t_ns = np.round(np.arange(1, n + 1) * 1e9 / self.rate_hz).astype(np.int64)
        commands = interpolate(traj, t_ns)[0]
        payloads = np.array([self._tick(c) for c in commands])
        return t_ns * 1e-9, commands, payloads


@dataclass
class JointRow(TableRow):
    """One joint: its move and residual vibration (percentages)."""

    joint: str
    move: float
    unshaped_percent: float
    shaped_percent: float
    predicted_percent: float
    shaped_of_move_percent: float


def _residual(times, payload, end_s, final, window_s, mode: SpringParams) -> float:
    keep = times >= end_s
    w = payload[keep][: max(2, int(round(window_s / (times[1] - times[0]))))]
    return mode_amplitude(w - final, float(times[1] - times[0]), mode.omega_n, mode.zeta)


def run_trajectory_demo(shaper: dict, plant: dict, n_joints: int = 6,
                        progress: Callable[[str], None] = lambda s: None):
    """
    Shape a planner-like trajectory through the node and play it raw and shaped.

    Returns (rows, a summary of the design and the run, the raw trajectory, the
    shaped one as the node published it).
    """
    mode = SpringParams(plant.get('mass', 1.0), plant.get('stiffness', 632.0),
                        plant.get('damping', 0.0))
    window = 2.0 / mode.frequency_hz
    raw = planner_trajectory(n_joints)
    progress('starting the shaper and plant nodes ...')
    with TrajectoryRig(shaper, plant) as rig:
        rig.connect()
        progress('shaping the trajectory through the node ...')
        out_msg = rig.shape(trajectory_to_msg(raw))
        shaped, _ = trajectory_from_msg(out_msg)
        design = rig.shaper.streams[0].shaper()
        end_raw = raw.times_ns[-1] * 1e-9
        end_shaped = shaped.times_ns[-1] * 1e-9
        total = end_shaped + window + 0.1
        progress('playing the raw trajectory into the plant ...')
        rec_u = rig.play(raw, total)
        progress('playing the shaped trajectory into the plant ...')
        rec_s = rig.play(shaped, total)
    predicted = float(residual_vibration(design.amplitudes, design.times, mode.omega_n,
                                         mode.zeta))
    rows = []
    for j, name in enumerate(raw.joint_names):
        final = raw.positions[-1, j]
        move = float(abs(raw.positions[-1, j] - raw.positions[0, j]))
        ru = _residual(rec_u[0], rec_u[2][:, j], end_raw, final, window, mode)
        rs = _residual(rec_s[0], rec_s[2][:, j], end_shaped, final, window, mode)
        rows.append(JointRow(name, move, 100.0 * ru / move, 100.0 * rs / ru, 100.0 * predicted,
                             100.0 * rs / move,
                             records={'unshaped': rec_u, 'shaped': rec_s, 'joint': j}))
    info = {'shaper': design.spec, 'duration_s': design.duration,
            'amplitudes': design.amplitudes.tolist(), 'times': design.times.tolist(),
            'raw_end_s': end_raw, 'shaped_end_s': end_shaped, 'shaped_points': shaped.n_points,
            'raw_points': raw.n_points, 'plant_frequency_hz': mode.frequency_hz,
            'window_s': window}
    return rows, info, raw, shaped


#: The table: heading, format, JointRow field.
COLUMNS = (('joint', '<8', 'joint'), ('move', '7.3f', 'move'),
           ('unshaped % of move', '18.3f', 'unshaped_percent'),
           ('shaped % of move', '16.4f', 'shaped_of_move_percent'),
           ('shaped % of unshaped', '20.3f', 'shaped_percent'),
           ('promised %', '10.3f', 'predicted_percent'))


def format_table(rows, title: str) -> str:
    return format_rows(title, COLUMNS, rows)


def run(args, config, title: str, progress) -> int:
    """``zshaper demo --trajectory`` (``config``: the demo's DemoConfig)."""
    shaper = {k: v for k, v in config.shaper_params().items() if k != 'rate_hz'}
    shaper['rate_hz'] = float(config.rate_hz)
    plant = config.plant_params()
    t0 = time.monotonic()
    rows, info, raw, shaped = run_trajectory_demo(shaper, plant, progress=progress)
    info['wall_s'] = time.monotonic() - t0
    progress(f"done in {info['wall_s']:.1f} s")
    if not args.quiet and sys.stderr.isatty():
        sys.stderr.write('\n')
    title = f'{title} -- trajectory: {raw.n_joints} joints, {raw.n_points} points (cubic)'
    if args.plot:
        from .plotting import plot_trajectory_demo  # matplotlib, the optional extra
        plot_trajectory_demo(rows, info, raw, shaped, title, args.plot)
    print_result(args, {'title': title, 'rows': [r.as_dict() for r in rows], 'design': info,
                        'max_shaped_percent': max(r.shaped_percent for r in rows)},
                 format_table(rows, title),
                 f"(plant mode {info['plant_frequency_hz']:.3f} Hz; residual: the mode fitted "
                 f"over {info['window_s']:.3g} s once the command stopped; the shaped "
                 f"trajectory has {info['shaped_points']} points and ends "
                 f"{info['duration_s']:.3f} s later; promised: the shaper's sensitivity at the "
                 "plant's mode)")
    return 0
