# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
``zshaper demo --map``: identify at three poses, keep a mode map, let mode_map_node schedule.

The lockstep rig (:class:`zshaper_ros.cli.rigs.LockstepRig`, JointState
topics) runs a plant whose spring stiffens with the commanded position
(``stiffness_slope``: 4 Hz at 0, 6 Hz at 1 by default).  ``zshaper identify
--map`` (its own process) identifies the mode at each of three poses and adds
it to the map file; then the joint moves between poses (ramps streamed at the
controller rate, some ending between map points) three times: unshaped,
shaped by a fixed design (the first map point's mode), and shaped by the
modes ``mode_map_node`` publishes from the pose of the shaper's input
(``joint_states`` remapped to it; ``--map-pose command``: the shaped
command).  The residual of each move is the plant's mode at the target
fitted after the command arrived, in % of the move (what an unshaped step
of that distance leaves).  See
doc/mode_map.md.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Callable, Optional

from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from .rigs import format_rows, LockstepRig, print_result, progress_lines
from ..core.design import check_positive_finite
from ..core.mode_map import Interpolator, load_map
from ..core.params import SHAPER_DEFAULTS as SHAPER
from ..core.plant import pose_stiffness, SpringParams
from ..ros.loopback import ensure_loopback_env
from ..ros.messages import JointStateAdapter
from ..ros.mode_map_node import ModeMapNode
from ..ros.ros_common import reliable_qos

__all__ = ['MapDemoConfig', 'run_map_demo', 'format_table', 'plot_map_demo', 'run']

JS = 'sensor_msgs/msg/JointState'
JOINT = JointStateAdapter.DEFAULT_JOINT
NAMESPACE = '/zshaper_demo_map'


@dataclass
class MapDemoConfig:
    """The plant, the poses identified, the moves and the shaper family."""

    identify_poses: tuple = (0.0, 0.5, 1.0)
    #: the targets, from 0.0 on (some between the map's points)
    moves: tuple = (1.0, 0.25, 0.75, 0.5, 0.0)
    mass: float = 1.0
    stiffness: float = 632.0
    stiffness_slope: float = 790.0
    damping: float = 0.0
    rate_hz: float = 500.0
    shaper: str = 'ei'
    humps: int = 2
    vtol: float = 0.05
    move_s: float = 1.0
    #: the topic mode_map_node reads the pose from: the shaper's ``input`` or its ``command``
    pose_topic: str = 'input'
    identify_duration_s: float = 8.0
    identify_tail_s: float = 1.0
    #: rest before each move
    rest_s: float = 0.1
    window_s: Optional[float] = None
    map_file: Optional[str] = None

    def spring(self, pose: float) -> SpringParams:
        """Return the plant's spring at ``pose``."""
        k = float(pose_stiffness(SpringParams(self.mass, self.stiffness, self.damping),
                                 self.stiffness_slope, [pose])[0])
        return SpringParams(self.mass, k, self.damping)

    def window(self) -> float:
        """Return the residual window: two periods of the slowest mode, unless given."""
        if self.window_s is not None:
            return float(self.window_s)
        return 2.0 / min(self.spring(x).frequency_hz for x in (0.0, *self.moves))

    def validate(self) -> None:
        if len(self.identify_poses) < 2 or len(set(self.identify_poses)) != len(
                self.identify_poses):
            raise ValueError('identify at two or more different poses')
        if not self.moves:
            raise ValueError('give at least one move')
        for name in ('move_s', 'identify_duration_s'):
            check_positive_finite(name, getattr(self, name))


def _zshaper(*args) -> list[str]:
    exe = os.path.join(os.path.dirname(os.path.abspath(sys.executable)), 'zshaper')
    if os.path.exists(exe):
        return [exe, *args]
    return [sys.executable, '-m', 'zshaper_ros.cli.main', *args]


def identify_at(rig: LockstepRig, config: MapDemoConfig, pose: float, map_file: str,
                progress: Callable[[str], None]) -> dict:
    """Hold ``pose`` at rest, run ``zshaper identify --map`` there; return its JSON."""
    ns = rig.driver.get_namespace()
    cmd = rig.driver.create_publisher(JointState, 'command', reliable_qos(10))
    try:
        rig.ros.wait_for_subscribers(cmd, 1, 30.0)
        cmd.publish(JointState(name=[JOINT], position=[float(pose)]))
        rig.ros.spin_until(lambda: rig.plant.have_command and abs(
            rig.plant.held[0] - pose) < 1e-12, 30.0, 'the plant at the pose')
        rig.reset_plant()
    finally:
        rig.driver.destroy_publisher(cmd)
    args = ['identify', '--command-topic', f'{ns}/command', '--response-topic',
            f'{ns}/payload', '--command-type', JS, '--joint', JOINT, '--hold', f'{pose!r}',
            '--use-sim-time', '--duration', f'{config.identify_duration_s:g}',
            '--tail', f'{config.identify_tail_s:g}', '--settle', '0.2',
            '--rate-hz', f'{config.rate_hz:g}', '--max-modes', '1', '--f-min', '1',
            '--f-max', '20', '--json', '--quiet',
            '--map', map_file, '--pose-topic', f'{ns}/joint_states', '--pose-joints', JOINT]
    progress(f'zshaper identify --map at pose {pose:g} ...')
    proc = subprocess.Popen(_zshaper(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, PYTHONUNBUFFERED='1'))
    rig.ros.spin_until(lambda: proc.poll() is not None, 300.0, 'zshaper identify')
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f'demo: zshaper identify at pose {pose:g} failed: '
                           f"{' '.join(err.split())}")
    result = json.loads(out)
    result['map_line'] = err.strip().splitlines()[-1] if err.strip() else ''
    progress(f"  {result['modes'][0]['frequency_hz']:.4f} Hz, zeta "
             f"{result['modes'][0]['zeta']:.4f}; {result['map_line']}")
    return result


def stream_move(rig: LockstepRig, target: float, move_s: float, window_s: float):
    """Stream a ramp from the rig's position to ``target`` over ``move_s``; the MoveRecord."""
    origin = rig.position
    n = max(1, int(round(move_s * rig.rate_hz)))
    n0 = len(rig.payloads)
    for k in range(1, n + 1):
        rig.input_pub.publish(rig.encode(origin + (target - origin) * k / n))
        rig.wait_ticks(1)
    rig.position = float(target)
    return rig.collect(n0, origin, target, window_s)


def moves(rig: LockstepRig, config: MapDemoConfig, label: str,
          progress: Callable[[str], None]) -> list:
    rig.input_pub.publish(rig.encode(0.0))
    rig.position = 0.0
    rig.wait_ticks(max(2, int(rig.rate_hz * config.rest_s)))
    while abs(rig.commands[-1]) > 1e-12:     # the shaped command back at 0
        rig.wait_ticks(10)
    if label == 'scheduled':     # the first modes from the map in force (their first design)
        end = time.monotonic() + 120.0
        while rig.describe()['design_source'] != 'scheduled':
            if time.monotonic() > end:
                raise RuntimeError('demo: the shaper did not take the modes of mode_map_node')
            rig.wait_ticks(10)
    recs = []
    for i, target in enumerate(config.moves):
        progress(f'{label}: move {i + 1}/{len(config.moves)} to {target:g}')
        rig.reset_plant()
        rig.wait_ticks(2)
        recs.append(stream_move(rig, float(target), config.move_s, config.window()))
    return recs


def run_map_demo(config: MapDemoConfig, progress: Callable[[str], None] = lambda s: None
                 ) -> dict:
    """Identify, map, move unshaped, fixed and scheduled; return the rows and the map."""
    config.validate()
    ensure_loopback_env()
    map_file = config.map_file
    if map_file is None:
        map_file = os.path.join(tempfile.mkdtemp(prefix='zshaper_demo_map.'), 'modes.yaml')
    elif os.path.exists(map_file):
        os.unlink(map_file)           # the demo's map starts empty
    plant = {'mass': config.mass, 'stiffness': config.stiffness, 'damping': config.damping,
             'rate_hz': config.rate_hz, 'stiffness_slope': config.stiffness_slope}
    shaper = {'shaper': config.shaper, 'humps': config.humps, 'vtol': config.vtol,
              'rate_hz': config.rate_hz, 'enabled': False}
    progress('starting the shaper and plant nodes ...')
    with LockstepRig({**SHAPER, **shaper}, plant, JS, namespace=NAMESPACE) as rig:
        # the joint's encoder: the base, which follows the command exactly
        encoder = rig.driver.create_publisher(JointState, 'joint_states', reliable_qos(10))

        def read_joint():
            base = rig.plant.plant.base
            if len(base):
                encoder.publish(JointState(name=[JOINT], position=[float(base[0])]))
        timer = rig.driver.create_timer(0.02, read_joint)
        identified = [identify_at(rig, config, p, map_file, progress)
                      for p in config.identify_poses]
        rig.driver.destroy_timer(timer)
        mode_map = load_map(map_file)
        interp = Interpolator(mode_map)
        rig.start(0.0)
        runs = {'unshaped': moves(rig, config, 'unshaped', progress)}
        first = mode_map.points[0].modes[0]
        rig.set_parameters('shaper', enabled=True, omega_n=first.omega_n, zeta=first.zeta)
        runs['fixed'] = moves(rig, config, 'fixed', progress)
        progress('starting mode_map_node ...')
        node = rig.ros.add(ModeMapNode(
            namespace=NAMESPACE, context=rig.ros.context,
            cli_args=['--ros-args', '-r', f'joint_states:={config.pose_topic}'],
            parameter_overrides=[Parameter('map_file', value=map_file),
                                 Parameter('use_sim_time', value=True)]))
        try:
            runs['scheduled'] = moves(rig, config, 'scheduled', progress)
            published = node.published
        finally:
            rig.ros.remove(node)
    window = config.window()
    rows = []
    origin = 0.0
    for i, target in enumerate(config.moves):
        mode = config.spring(target)
        at = interp([target])
        row = {'move': i + 1, 'origin': origin, 'target': float(target),
               'plant_hz': mode.frequency_hz,
               'map_hz': float(at.omega_n[0] / (2 * math.pi))}
        for label, recs in runs.items():   # in % of the move: an unshaped step's residual
            row[f'{label}_percent'] = 100.0 * recs[i].residual(window, mode) / recs[i].distance
        row['records'] = {k: v[i] for k, v in runs.items()}
        rows.append(row)
        origin = float(target)
    return {'rows': rows, 'map': mode_map.as_dict(), 'map_file': map_file,
            'identified': identified, 'modes_published': published}


COLUMNS = (('move', '4.0f', 'move'), ('from', '5.2f', 'origin'), ('to', '5.2f', 'target'),
           ('plant (Hz)', '10.3f', 'plant_hz'), ('map (Hz)', '8.3f', 'map_hz'),
           ('unshaped %', '10.2f', 'unshaped_percent'), ('fixed %', '8.3f', 'fixed_percent'),
           ('scheduled %', '11.3f', 'scheduled_percent'))


def format_table(result: dict, config: MapDemoConfig) -> str:
    rows = result['rows']
    pts = ', '.join(f"{p['pose'][0]:.4g} -> {p['modes'][0]['frequency_hz']:.3f} Hz"
                    for p in result['map']['points'])
    title = (f'zshaper demo --map: {config.shaper} (humps {config.humps}, V '
             f'{100 * config.vtol:g} %), {config.rate_hz:g} Hz; ramps of {config.move_s:g} s; '
             f'map points {pts}')
    worst_f = max(r['fixed_percent'] for r in rows)
    worst_s = max(r['scheduled_percent'] for r in rows)
    return format_rows(title, COLUMNS, rows, [
        f'worst: fixed {worst_f:.3f} %, scheduled {worst_s:.3f} % (fixed: the first map '
        f"point's mode; scheduled: mode_map_node, {result['modes_published']} modes "
        f'messages)'])


def plot_map_demo(result: dict, config: MapDemoConfig, path: str) -> None:
    """Residual per move (fixed, scheduled) and the payload in the worst fixed move."""
    from matplotlib.figure import Figure   # the optional extra
    rows = result['rows']
    fig = Figure(figsize=(10, 4.2))
    ax, ax2 = fig.subplots(1, 2)
    idx = [r['move'] for r in rows]
    w = 0.27
    ax.bar([i - w for i in idx], [r['unshaped_percent'] for r in rows], w, label='unshaped ramp')
    ax.bar(idx, [r['fixed_percent'] for r in rows], w,
           label='fixed (first map point)')
    ax.bar([i + w for i in idx], [r['scheduled_percent'] for r in rows], w,
           label='scheduled (mode_map_node)')
    ax.axhline(100 * config.vtol, color='k', ls='--', lw=1,
               label=f'V = {100 * config.vtol:g} % (of a step)')
    ax.set_xticks(idx, [f"{r['origin']:g}->{r['target']:g}" for r in rows])
    ax.set_xlabel('move (pose)')
    ax.set_ylabel('residual vibration (% of the move)')
    ax.set_title('residual per move')
    ax.grid(True, axis='y', alpha=0.3)
    ax.legend()
    worst = max(rows, key=lambda r: r['fixed_percent'])
    for label, rec in worst['records'].items():
        ax2.plot(rec.times(), rec.payload, label=label)
    ax2.set_xlabel('time from the move start (s)')
    ax2.set_ylabel('payload position')
    ax2.set_title(f"move {worst['move']}: {worst['origin']:g} -> {worst['target']:g}")
    ax2.grid(True, alpha=0.3)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def add_arguments(parser) -> None:
    """Add the ``--map`` demo's options to ``zshaper demo``'s parser."""
    g = parser.add_argument_group('mode map (identify at three poses; mode_map_node '
                                  'schedules)')
    g.add_argument('--map', action='store_true', help='identify at three poses with zshaper '
                   'identify --map, then move between poses with a fixed shaper and one '
                   'scheduled by mode_map_node')
    g.add_argument('--map-file', metavar='FILE.yaml', help='keep the map there (default: a '
                   'temporary file)')
    g.add_argument('--map-pose', choices=('input', 'command'), default='input',
                   help="the pose mode_map_node schedules by: the shaper's input (the "
                   "reference, default) or its shaped command (the joint's position)")
    g.add_argument('--map-fast', action='store_true', help='shorter identification and '
                   'moves (a quick check)')


def run(args) -> int:
    """``zshaper demo --map``: the table (or JSON, or a picture)."""
    config = MapDemoConfig(shaper=args.shaper, humps=args.humps, vtol=args.vtol,
                           rate_hz=args.rate_hz, mass=args.mass, window_s=args.window,
                           map_file=args.map_file, pose_topic=args.map_pose)
    if args.map_fast:
        config.identify_duration_s, config.identify_tail_s = 3.0, 0.5
        config.identify_poses, config.moves = (0.0, 1.0), (1.0, 0.5)
    progress = progress_lines(args.quiet)

    t0 = time.monotonic()
    result = run_map_demo(config, progress)
    wall = time.monotonic() - t0
    if args.plot:
        plot_map_demo(result, config, args.plot)
    print_result(args, {'config': asdict(config), 'wall_s': wall, 'map': result['map'],
                        'modes_published': result['modes_published'],
                        'rows': [{k: v for k, v in r.items() if k != 'records'}
                                 for r in result['rows']]},
                 format_table(result, config),
                 '(residual: amplitude of the payload oscillation at the plant mode at the '
                 f'target, fitted over {config.window():.3g} s from when the command arrived, '
                 'in % of the move, which is what an unshaped step leaves; unshaped: the ramp '
                 'alone; map: the mode the map interpolates at the target)')
    return 0
