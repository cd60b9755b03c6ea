# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper demo --moveit``: MoveIt's path, a client -> the proxy -> a simulated controller.

One process, one executor, real actions.  A client behaves as MoveIt's
trajectory execution does (an empty goal template: no tolerances,
``goal_time_tolerance`` 0; it never reads feedback; it cancels, TIMED_OUT,
after the trajectory's duration x 1.1 + 0.5 s) and sends a planner-like
trajectory (:func:`zshaper_ros.cli.demo_trajectory.planner_trajectory`: six
joints, cubic) to the shaper node's FollowJointTrajectory proxy, which
forwards it to the plant node as a simulated controller (one payload on a
spring per joint, its own simulated clock).  Twice, on fresh nodes: the
shaper disabled (unshaped) and enabled.  Per joint: the residual vibration
(the mode fitted over two periods once the trajectory ended), the result and
the time shaping added; ``--plot`` draws the payloads.
"""
from __future__ import annotations

from dataclasses import dataclass
import sys
import time

import numpy as np

from .demo_trajectory import COLUMNS as TRAJECTORY_COLUMNS, planner_trajectory
from .rigs import format_rows, NodeRig, print_result, TableRow
from ..core import jtc
from ..core.analysis import residual_vibration
from ..core.params import FOLLOW_JOINT_TRAJECTORY_TYPE, SHAPER_DEFAULTS
from ..core.plan import plan_design
from ..core.plant import mode_amplitude, SpringParams

__all__ = ['run_moveit_demo', 'run', 'MoveItRow', 'format_table']

NAMESPACE = '/zshaper_moveit_demo'
ACTION = 'arm_shaped/follow_joint_trajectory'


@dataclass
class MoveItRow(TableRow):
    """One joint: its move and residual vibration, unshaped and shaped (percentages)."""

    joint: str
    move: float
    unshaped_percent: float
    shaped_of_move_percent: float
    shaped_percent: float
    promised_percent: float


def _execute(shaper: dict, plant: dict, traj, window_s: float, progress) -> dict:
    """Start fresh nodes, send ``traj`` as MoveIt would, record until the payload settled."""
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient
    from sensor_msgs.msg import JointState

    from ..ros.messages import trajectory_to_msg
    from ..ros.ros_common import reliable_qos
    from ..ros.trajectory_action import load_action_type
    FJT = load_action_type()
    params = {**plant, 'message_type': FOLLOW_JOINT_TRAJECTORY_TYPE}
    rig = NodeRig('zshaper_moveit_demo_client', NAMESPACE,
                  {**shaper, 'message_type': FOLLOW_JOINT_TRAJECTORY_TYPE}, params,
                  shaper_args=['-r', f'input:={ACTION}', '-r', 'output:=command'])
    with rig:
        ros = rig.ros
        payload = []
        ros.node.create_subscription(
            JointState, 'payload',
            lambda m: payload.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                      np.array(m.position))), reliable_qos(100000))
        client = ActionClient(ros.node, FJT, ACTION)
        ros.spin_until(client.server_is_ready, 30.0, 'the proxy')
        ros.spin_until(rig.shaper.streams[0].client.server_is_ready, 30.0, 'the controller')
        goal = FJT.Goal()                  # MoveIt's template: no tolerances
        goal.trajectory = trajectory_to_msg(traj)
        sent = client.send_goal_async(goal)
        ros.spin_until(sent.done, 30.0, 'the goal response')
        handle = sent.result()
        if not handle.accepted:
            reason = rig.shaper.streams[0].last_reason
            raise RuntimeError(f'the proxy rejected the goal: {reason}')
        ros.spin_until(lambda: payload, 30.0, 'the payload')
        accepted_s = payload[-1][0]
        duration = traj.times_ns[-1] * 1e-9
        deadline = accepted_s + duration * jtc.MOVEIT_SCALING + jtc.MOVEIT_MARGIN
        done = handle.get_result_async()
        timed_out = False
        while not done.done():
            ros.spin_once(0.01)
            if not timed_out and payload[-1][0] > deadline:
                timed_out = True        # MoveIt gives up: TIMED_OUT, and cancels
                handle.cancel_goal_async()
        response = done.result()
        controller = rig.plant.controller
        start = controller.last_start_s
        added = rig.shaper.streams[0].last_added_s
        end = start + duration + added
        progress(f'  recording until {end + window_s:.2f} s (simulated) ...')
        ros.spin_until(lambda: payload[-1][0] >= end + window_s, 120.0, 'the payload to settle')
    status = {GoalStatus.STATUS_SUCCEEDED: 'SUCCEEDED', GoalStatus.STATUS_ABORTED: 'ABORTED',
              GoalStatus.STATUS_CANCELED: 'CANCELED'}.get(response.status, str(response.status))
    code = jtc.RESULT_NAMES.get(response.result.error_code, str(response.result.error_code))
    result = f'TIMED_OUT (the client cancelled: {status})' if timed_out else f'{status} {code}'
    times = np.array([t for t, _ in payload])
    positions = np.array([p for _, p in payload])
    return {'times': times - start, 'positions': positions, 'end_s': end - start,
            'result': result, 'added_s': added, 'error_string': response.result.error_string}


def _residual(rec: dict, j: int, final: float, window_s: float, mode: SpringParams) -> float:
    t = rec['times']
    keep = t >= rec['end_s'] - 1e-9
    dt = float(np.median(np.diff(t)))
    w = rec['positions'][keep, j][: max(2, int(round(window_s / dt)))]
    return mode_amplitude(w - final, dt, mode.omega_n, mode.zeta)


def run_moveit_demo(shaper: dict, plant: dict, progress=lambda s: None):
    """Run unshaped then shaped; return (rows, info, the two records)."""
    mode = SpringParams(plant.get('mass', 1.0), plant.get('stiffness', 632.0),
                        plant.get('damping', 0.0))
    window = 2.0 / mode.frequency_hz
    traj = planner_trajectory()
    design = plan_design({**SHAPER_DEFAULTS, **shaper}).shaper
    promised = 100.0 * float(residual_vibration(design.amplitudes, design.times, mode.omega_n,
                                                mode.zeta))
    records = {}
    for name, enabled in (('unshaped', False), ('shaped', True)):
        progress(f'{name}: client -> proxy -> simulated controller ...')
        records[name] = _execute({**shaper, 'enabled': enabled}, plant, traj, window, progress)
    rows = []
    for j, joint in enumerate(traj.joint_names):
        final = traj.positions[-1, j]
        move = float(abs(final - traj.positions[0, j]))
        ru = _residual(records['unshaped'], j, final, window, mode)
        rs = _residual(records['shaped'], j, final, window, mode)
        rows.append(MoveItRow(joint, move, 100.0 * ru / move, 100.0 * rs / move,
                              100.0 * rs / ru, promised, records={'joint': j}))
    duration = traj.times_ns[-1] * 1e-9
    added = records['shaped']['added_s']
    info = {'duration_s': duration, 'added_s': added,
            'allowed_s': duration * (jtc.MOVEIT_SCALING - 1.0) + jtc.MOVEIT_MARGIN,
            'unshaped_result': records['unshaped']['result'],
            'shaped_result': records['shaped']['result'],
            'plant_frequency_hz': mode.frequency_hz, 'window_s': window,
            'points': traj.n_points, 'joints': traj.n_joints}
    return rows, info, records, traj


#: The trajectory demo's table, the promise in its own field.
COLUMNS = (*TRAJECTORY_COLUMNS[:-1], ('promised %', '10.3f', 'promised_percent'))


def format_table(rows, info: dict, title: str) -> str:
    return format_rows(title, COLUMNS, rows, footer=[
        f"result: unshaped {info['unshaped_result']}; shaped {info['shaped_result']}",
        f"added time {info['added_s']:.3f} s on a {info['duration_s']:.3f} s trajectory "
        f"(MoveIt's defaults allow {info['allowed_s']:.3f} s)"])


def plot(rows, info: dict, records: dict, traj, title: str, path) -> None:
    """Per joint: the payload's deviation from the end position, unshaped and shaped."""
    from matplotlib.figure import Figure  # the optional extra, only when drawing
    n = len(rows)
    fig = Figure(figsize=(max(9.0, 2.4 * n), 3.6))
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, r in zip(axes, rows):
        j = r.records['joint']
        final = traj.positions[-1, j]
        scale = 1000.0 / r.move
        for name, color, label in (('unshaped', '0.45', f'unshaped: {r.unshaped_percent:.2f} %'),
                                   ('shaped', 'C3', f'shaped: {r.shaped_of_move_percent:.3f} %')):
            rec = records[name]
            ax.plot(rec['times'], scale * (rec['positions'][:, j] - final), color=color,
                    lw=1.0, label=label)
            ax.axvline(rec['end_s'], color=color, lw=0.8, ls=':')
        ax.set_xlim(0.5 * info['duration_s'], records['shaped']['end_s'] + info['window_s'])
        ax.set_ylim(-60.0, 60.0)
        ax.set_title(f'{r.joint}: move {r.move:.3f}', fontsize=9)
        ax.set_xlabel('time since start (s)')
        ax.grid(True, color='0.9')
        ax.legend(fontsize=7, loc='lower right')
    axes[0].set_ylabel('payload - end (per mille of the move)')
    fig.suptitle(f"{title}\nresult unshaped {info['unshaped_result']}, shaped "
                 f"{info['shaped_result']}; added {info['added_s']:.3f} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def run(args, config, title: str, progress) -> int:
    """``zshaper demo --moveit`` (``config``: the demo's DemoConfig)."""
    shaper = dict(config.shaper_params())
    plant = config.plant_params()
    t0 = time.monotonic()
    rows, info, records, traj = run_moveit_demo(shaper, plant, progress)
    info['wall_s'] = time.monotonic() - t0
    progress(f"done in {info['wall_s']:.1f} s")
    if not args.quiet and sys.stderr.isatty():
        sys.stderr.write('\n')
    title = (f'{title} -- MoveIt path: {traj.n_joints} joints, {traj.n_points} points (cubic), '
             'client -> proxy -> simulated controller')
    if args.plot:
        plot(rows, info, records, traj, title, args.plot)
    print_result(args, {'title': title, 'rows': [r.as_dict() for r in rows], **info},
                 format_table(rows, info, title),
                 f"(plant mode {info['plant_frequency_hz']:.3f} Hz; residual: the mode fitted "
                 f"over {info['window_s']:.3g} s once the executed trajectory ended; the "
                 "controller's default goal tolerance is its stopped_velocity_tolerance on the "
                 "payload; promised: the shaper's sensitivity at the plant's mode)")
    return 0
