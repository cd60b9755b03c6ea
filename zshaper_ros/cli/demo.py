# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Run ``zshaper demo``: the shaper node and the simulated plant, end to end.

One process, one executor, real topics: a shaper node on simulated time, a
plant node that is the clock (one controller period per shaped command, so the
two run in lockstep, deterministically and faster than real time) and a driver
node that publishes the raw move, changes parameters through the SetParameters
services and records the shaped command and the payload.  For every stiffness
of the sweep (the paper's Fig. 13: the mode from 4.0 to 5.2 Hz) the payload
moves unshaped and shaped; the table gives the residual vibration next to what
the taps predict, and the shaper's delay.  doc/design.md ("The demos") explains
the measurement.

:func:`add_arguments` and :func:`run` are what ``zshaper demo`` calls;
:class:`~zshaper_ros.cli.rigs.LockstepRig` is the rig itself (also used by the tests).
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
import math
import sys
import time
from typing import Callable, Optional

import numpy as np

from .rigs import format_rows, LockstepRig, MoveRecord, print_result, TableRow
from ..core.analysis import taps_vibration
from ..core.design import SHAPER_NAMES
from ..core.params import PLANT_DEFAULTS as PLANT, SHAPER_DEFAULTS as SHAPER
from ..core.plan import plan_design
from ..core.plant import SpringParams
from ..ros.loopback import ensure_loopback_env
from ..ros.messages import make_adapter, MESSAGE_TYPES, MessageEncoder

__all__ = ['add_arguments', 'run', 'DemoConfig', 'LockstepRig', 'MoveRecord', 'Row',
           'sweep', 'ensure_loopback_env', 'MessageEncoder', 'PAPER_STIFFNESS']

#: The paper's sweep, 632 ... 1068 N/m (4.0 ... 5.2 Hz with m = 1 kg).
PAPER_STIFFNESS = tuple(float(k) for k in np.linspace(632.0, 1068.0, 5))


# --------------------------------------------------------------------------
# configuration

@dataclass
class DemoConfig:
    """What the demo runs: the shaper's parameters, the plant and the moves."""

    shaper: str = SHAPER['shaper']
    omega_n: float = SHAPER['omega_n']
    zeta: float = SHAPER['zeta']
    vtol: float = SHAPER['vtol']
    humps: int = SHAPER['humps']
    derivatives: int = SHAPER['derivatives']
    rate_hz: float = SHAPER['rate_hz']
    stiffness: tuple = PAPER_STIFFNESS
    mass: float = PLANT['mass']
    damping: float = PLANT['damping']
    distance: float = 0.1
    window_s: Optional[float] = None
    message_type: str = 'sensor_msgs/msg/JointState'

    def shaper_params(self, enabled: bool = True) -> dict:
        """Return the shaper node's parameters for this configuration."""
        return {'shaper': self.shaper, 'omega_n': float(self.omega_n),
                'zeta': float(self.zeta), 'vtol': float(self.vtol), 'humps': int(self.humps),
                'derivatives': int(self.derivatives), 'rate_hz': float(self.rate_hz),
                'enabled': bool(enabled)}

    def plant_params(self) -> dict:
        """Return the plant node's parameters: the first stiffness of the sweep."""
        return {'mass': float(self.mass), 'stiffness': float(self.stiffness[0]),
                'damping': float(self.damping), 'rate_hz': float(self.rate_hz)}

    def window(self) -> float:
        """
        Return the residual window in seconds.

        Residual window: the given one, else two periods of the slowest
        mode of the sweep (one period holds the amplitude of a sinusoid).
        """
        if self.window_s is not None:
            return float(self.window_s)
        slowest = min(SpringParams(self.mass, k, self.damping).frequency_hz
                      for k in self.stiffness)
        return 2.0 / slowest

    def validate(self) -> None:
        """Raise ValueError naming what is wrong, before anything starts."""
        plan_design({**SHAPER, **self.shaper_params()})
        if not self.stiffness:
            raise ValueError('stiffness: give at least one value')
        for k in self.stiffness:
            SpringParams(self.mass, k, self.damping)
        if not (math.isfinite(self.distance) and self.distance != 0.0):
            raise ValueError(f'distance must be a finite nonzero number, got {self.distance!r}')
        if self.window_s is not None and not (0.0 < self.window_s <= 600.0):
            raise ValueError(f'window must be in (0, 600] s, got {self.window_s!r}')
        make_adapter(self.message_type)


# --------------------------------------------------------------------------
# the sweep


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
    """
    Move unshaped and shaped at every stiffness of ``config``.

    Unshaped and shaped move at every stiffness of ``config``; returns
    the rows and the shaper's ``~/describe`` answer.
    """
    window = config.window()
    if config.rate_hz != rig.rate_hz:           # one controller period per command
        rig.set_parameters('plant', rate_hz=float(config.rate_hz))
        rig.rate_hz = float(config.rate_hz)
    rig.set_parameters('plant', mass=float(config.mass), damping=float(config.damping))
    rig.set_parameters('shaper', **config.shaper_params(enabled=True))
    design = rig.describe()
    taps = np.asarray(design['taps'], dtype=float)
    rows = []
    n = len(config.stiffness)
    for i, k in enumerate(config.stiffness):
        p = SpringParams(config.mass, k, config.damping)
        rig.set_parameters('plant', stiffness=float(k))
        recs = {}
        for enabled in (False, True):
            label = 'shaped' if enabled else 'unshaped'
            progress(f'[{i + 1}/{n}] k = {k:g} N/m ({p.frequency_hz:.2f} Hz): {label} move')
            rig.set_parameters('shaper', enabled=enabled)
            rig.reset_plant()
            rig.wait_ticks(2)
            target = config.distance if rig.position == 0.0 else 0.0
            recs[label] = rig.move(target, window)
        u, s = recs['unshaped'], recs['shaped']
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


#: The sweep's table: heading, format, Row field.
SWEEP_COLUMNS = (('k (N/m)', '8.1f', 'stiffness'), ('mode (Hz)', '9.3f', 'frequency_hz'),
                 ('unshaped %', '10.2f', 'unshaped_percent'),
                 ('shaped %', '8.3f', 'shaped_percent'),
                 ('taps predict %', '14.3f', 'predicted_percent'),
                 ('delay (s)', '9.4f', 'delay_s'))


def format_table(rows: list[Row], title: str) -> str:
    return format_rows(title, SWEEP_COLUMNS, rows)


# --------------------------------------------------------------------------
# the command line

def _positive(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text!r}')
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``zshaper demo`` to ``parser``."""
    d = DemoConfig()   # the defaults: the shaper node's and the plant node's
    g = parser.add_argument_group("shaper (the shaper node's parameters)")
    g.add_argument('--shaper', choices=SHAPER_NAMES, default=d.shaper,
                   help='default: %(default)s')
    g.add_argument('--humps', type=int, default=d.humps,
                   help='EI hump count (default %(default)s)')
    g.add_argument('--vtol', type=float, default=d.vtol,
                   help='EI vibration tolerance V, a fraction (default %(default)s)')
    g.add_argument('--zeta', type=float, default=d.zeta,
                   help='design damping ratio (default %(default)s)')
    g.add_argument('--derivatives', type=int, default=d.derivatives,
                   help='ZVD order (default %(default)s)')
    f = g.add_mutually_exclusive_group()
    f.add_argument('--frequency', type=_positive, metavar='HZ',
                   help=f'design frequency in Hz (default {d.omega_n / (2 * math.pi):g})')
    f.add_argument('--omega-n', type=_positive, metavar='RAD_S',
                   help='design frequency in rad/s')
    g.add_argument('--rate-hz', type=_positive, default=d.rate_hz,
                   help='controller rate of the shaper and the plant (default %(default)g)')
    p = parser.add_argument_group('plant and moves')
    p.add_argument('--stiffness', type=_positive, nargs='+', metavar='K',
                   default=list(PAPER_STIFFNESS),
                   help='spring stiffness values, N/m (default: 632 ... 1068, five values)')
    p.add_argument('--mass', type=_positive, default=d.mass,
                   help='payload mass, kg (default %(default)g)')
    p.add_argument('--damping', type=float, default=d.damping,
                   help='damper, N s/m (default %(default)g)')
    p.add_argument('--distance', type=float, default=0.1, help='move, m (default 0.1)')
    p.add_argument('--window', type=_positive, metavar='S',
                   help='residual window after the command arrives, s '
                        '(default: two periods of the slowest mode)')
    p.add_argument('--message-type', choices=MESSAGE_TYPES, default='sensor_msgs/msg/JointState',
                   help='message type of the topics (default sensor_msgs/msg/JointState)')
    p.add_argument('--trajectory', action='store_true',
                   help='instead of the sweep: a planner-like joint trajectory (cubic, six '
                        "joints) through the node's trajectory stream into the plant at the "
                        'first stiffness, unshaped vs shaped residual per joint')
    p.add_argument('--moveit', action='store_true',
                   help="instead of the sweep: MoveIt's path, a MoveIt-like client sending a "
                        "planner-like trajectory through the shaper node's FollowJointTrajectory "
                        'proxy into the plant node as a simulated controller (needs '
                        'control_msgs), unshaped vs shaped residual per joint')
    s = parser.add_argument_group('schedule (a payload whose mode ramps up; the modes topic)')
    s.add_argument('--schedule', action='store_true',
                   help="ramp the plant's mode from the design frequency to --schedule-end-hz "
                        'and shape it with a fixed design and with the modes topic')
    s.add_argument('--schedule-end-hz', type=_positive, default=6.0, metavar='HZ',
                   help="the ramp's end (default %(default)g)")
    s.add_argument('--schedule-points', type=int, default=9, metavar='N',
                   help='points of the ramp (default %(default)s)')
    from .demo_map import add_arguments as add_map_arguments
    add_map_arguments(parser)
    o = parser.add_argument_group('output')
    o.add_argument('--json', action='store_true',
                   help='print one JSON object (rows, design) instead of the table')
    o.add_argument('--plot', metavar='FILE.png',
                   help='draw the payload responses and the sensitivity curve')
    o.add_argument('--quiet', action='store_true', help='no progress lines on stderr')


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
    return (f'zshaper demo: {title_of(plan.shaper)}, {config.rate_hz:g} Hz, '
            f'm = {config.mass:g} kg, c = {config.damping:g} N s/m')


def _progress(quiet: bool) -> Callable[[str], None]:
    if quiet:
        return lambda s: None
    tty = sys.stderr.isatty()

    def show(text: str) -> None:
        if tty:
            sys.stderr.write('\r\033[K' + text)
        else:
            sys.stderr.write(text + '\n')
        sys.stderr.flush()
    return show


def run_demo(config: DemoConfig, progress: Callable[[str], None] = lambda s: None
             ) -> tuple[list[Row], dict]:
    """Validate, start the rig, sweep, stop; returns rows and the design."""
    config.validate()
    ensure_loopback_env()
    plant = config.plant_params()
    progress('starting the shaper and plant nodes ...')
    with LockstepRig(config.shaper_params(), plant, config.message_type) as rig:
        rig.start(0.0)
        return sweep(rig, config, progress)


def run(args) -> int:
    """``zshaper demo``: print the sweep's table (or JSON); 0 on success."""
    if getattr(args, 'map', False):
        from .demo_map import run as run_map
        return run_map(args)
    if getattr(args, 'schedule', False):
        from .demo_schedule import run as run_schedule
        return run_schedule(args)
    config = config_from_args(args)
    title = _title(config)
    progress = _progress(args.quiet)
    if getattr(args, 'moveit', False):
        config.validate()
        ensure_loopback_env()
        from .demo_moveit import run as run_moveit
        return run_moveit(args, config, title, progress)
    if args.trajectory:
        config.validate()
        ensure_loopback_env()
        from .demo_trajectory import run as run_trajectory
        return run_trajectory(args, config, title, progress)
    t0 = time.monotonic()
    rows, design = run_demo(config, progress)
    wall = time.monotonic() - t0
    simulated = sum(len(r.records[k].payload) for r in rows for k in r.records) / config.rate_hz
    progress(f'done: {simulated:.1f} s simulated in {wall:.1f} s')
    if not args.quiet and sys.stderr.isatty():
        sys.stderr.write('\n')
    if args.plot:
        from .plotting import plot_demo  # matplotlib, the optional extra
        plot_demo(rows, design, config, title, args.plot)
    print_result(args, {'title': title,
                        'config': {**asdict(config), 'stiffness': list(config.stiffness),
                                   'window_s': config.window()},
                        'rows': [r.as_dict() for r in rows],
                        'max_shaped_percent': max(r.shaped_percent for r in rows),
                        'design': {**{k: design.get(k) for k in (
                            'shaper', 'spec', 'duration', 'taps_duration', 'zero_frequencies_hz',
                            'insensitivity')}, 'mean_delay_s': design.get('delay_s')},
                        'simulated_s': simulated, 'wall_s': wall},
                 format_table(rows, title),
                 "(residual: amplitude of the payload's oscillation when the command reached "
                 f'the target, the mode fitted over {config.window():.3g} s; unshaped in % of '
                 'the move, shaped in % of the unshaped; delay: how much later the shaped '
                 'command arrives)')
    return 0
