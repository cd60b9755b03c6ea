# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper identify --map FILE.yaml``: the identified modes as a point of a mode map.

After identifying, :func:`add_to_map` reads the pose (``--pose V ...``, or
the first ``sensor_msgs/msg/JointState`` on ``--pose-topic`` naming the pose
joints) and adds the point to the map, or replaces the point within
``--pose-tolerance`` of it, creating the file if needed
(:mod:`zshaper_ros.core.mode_map`).  A point whose mode count or joints
differ from the map's is refused with one line.  See doc/mode_map.md.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Optional, Sequence

from ..core.mode_map import load_map, MapError, Mode, ModeMap, save_map

__all__ = ['add_arguments', 'add_to_map', 'read_pose', 'map_point']


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the mode map options to ``zshaper identify``'s parser."""
    g = p.add_argument_group('mode map (modes that follow the pose)')
    g.add_argument('--map', metavar='FILE.yaml', help='add the identified modes to this '
                   'mode map at the pose (created if missing; the point at the same pose is '
                   'replaced)')
    g.add_argument('--pose-topic', metavar='T', help='sensor_msgs/msg/JointState topic the '
                   'pose is read from after identifying, e.g. /joint_states')
    g.add_argument('--pose-joints', nargs='+', metavar='NAME', help="the pose's joints, in "
                   "the map's order (default: the map's; for a new map, --joint)")
    g.add_argument('--pose', type=float, nargs='+', metavar='V',
                   help='the pose by hand, one value per pose joint (instead of --pose-topic)')
    g.add_argument('--pose-tolerance', type=float, default=1e-3, metavar='D',
                   help='a map point within D of the pose in every joint is the same pose '
                   '(replaced) (default: %(default)s)')
    g.add_argument('--pose-timeout', type=float, default=10.0, metavar='S',
                   help='the longest wait for the pose topic (default: %(default)s)')


def map_point(modes: Sequence[dict]) -> list[Mode]:
    """Return the map's modes from identify's report (``modes`` of its JSON)."""
    return [Mode(float(m['frequency_hz']), float(m['zeta']),
                 _finite(m.get('frequency_std_hz')), _finite(m.get('zeta_std')))
            for m in modes]


def _finite(v) -> Optional[float]:
    return float(v) if v is not None and math.isfinite(float(v)) else None


def read_pose(topic: str, joints: Sequence[str], timeout: float) -> list[float]:
    """
    Return the positions of ``joints`` in the first JointState on ``topic`` naming them all.

    MapError after ``timeout`` seconds without one.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from ..ros.ros_common import reliable_qos, shutdown_context
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('zshaper_identify_pose', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got: dict = {}
    seen = {'names': None}

    def on_msg(msg):
        where = {n: i for i, n in enumerate(msg.name)}
        seen['names'] = list(msg.name)
        if 'pose' not in got and all(j in where for j in joints) and \
                len(msg.position) == len(msg.name):
            got['pose'] = [float(msg.position[where[j]]) for j in joints]
    node.create_subscription(JointState, topic, on_msg, reliable_qos(10))
    try:
        end = time.monotonic() + timeout
        while 'pose' not in got and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        shutdown_context(ex, [node], ctx)
    if 'pose' not in got:
        if seen['names'] is not None:
            raise MapError(f"{topic} names the joints {seen['names']}, not all of the pose "
                           f'joints {list(joints)}')
        raise MapError(f'no sensor_msgs/msg/JointState on {topic} within {timeout:g} s '
                       '(the pose)')
    return got['pose']


def add_to_map(args, modes: Sequence[dict], fail=MapError) -> dict:
    """
    Add (or replace) the identified ``modes`` in ``args.map`` at the pose; return what was done.

    Says so in one line (stdout; stderr with ``--json``).  A pose or modes
    the map refuses raise ``fail`` (one line, nothing written).
    """
    try:
        done = _add_to_map(args, modes)
    except MapError as e:
        raise fail(str(e)) from None
    out = sys.stderr if getattr(args, 'json', False) else sys.stdout
    out.write(f"map {done['file']}: point {done['point']} {done['action']} at pose "
              f"{[float(f'{v:.6g}') for v in done['pose']]} ({done['points']} point(s))\n")
    out.flush()
    return done


def _add_to_map(args, modes: Sequence[dict]) -> dict:
    path = args.map
    existing = load_map(path) if os.path.exists(path) else None
    joints = args.pose_joints or (list(existing.joints) if existing else None) or (
        [args.joint] if getattr(args, 'joint', None) else None)
    if not joints:
        raise MapError(f'map {path}: a new map needs its joints: give --pose-joints')
    mode_map = existing or ModeMap(joints)
    if tuple(joints) != mode_map.joints:
        raise MapError(f'map {path}: the pose joints {list(joints)} differ from the '
                       f"map's {list(mode_map.joints)}")
    point = map_point(modes)
    if mode_map.n_modes is not None and len(point) != mode_map.n_modes:
        raise MapError(f'map {path}: {len(point)} mode(s) identified, the map has '
                       f'{mode_map.n_modes} at every point')
    if args.pose is not None:
        pose = list(args.pose)
        if len(pose) != len(joints):
            raise MapError(f'--pose has {len(pose)} value(s) for {len(joints)} joint(s) '
                           f'{list(joints)}')
    elif args.pose_topic:
        pose = read_pose(args.pose_topic, joints, args.pose_timeout)
    else:
        raise MapError('--map needs the pose: give --pose-topic T or --pose V ...')
    try:
        action, index = mode_map.add_point(pose, point, args.pose_tolerance, joints)
        save_map(mode_map, path)
    except MapError as e:
        raise MapError(f'map {path}: {e}') from None
    except OSError as e:
        raise MapError(f'map {path}: cannot write it: {e}') from None
    return {'file': path, 'action': action, 'point': index + 1, 'pose': pose,
            'points': len(mode_map.points)}
