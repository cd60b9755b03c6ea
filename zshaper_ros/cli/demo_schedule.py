# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Run ``zshaper demo --schedule``: a fixed design against modes published on the fly.

The payload's natural frequency ramps up (default 4 -> 6 Hz in nine points) and
the demo's lockstep rig moves it three times at every point: unshaped, shaped
by a fixed design tuned for the ramp's start, and shaped by the matching mode
published on the shaper node's ``modes`` topic (the node retunes bumplessly).
The residual vibration is measured as ``zshaper demo`` measures it, in % of the
unshaped move's, next to what the taps in force predict.  doc/design.md ("The
demos") describes the three moves.  :func:`run_schedule` returns the rows;
:func:`format_table` and :func:`plot_schedule` show them.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import math
import time
from typing import Callable, Optional

import numpy as np
from std_msgs.msg import Float64MultiArray

from .rigs import format_rows, LockstepRig, print_result, progress_lines
from ..core.analysis import taps_vibration
from ..core.design import check_positive_finite
from ..core.params import SHAPER_DEFAULTS as SHAPER
from ..core.plant import SpringParams
from ..ros.loopback import ensure_loopback_env
from ..ros.ros_common import reliable_qos

__all__ = ['ScheduleConfig', 'run_schedule', 'ramp', 'format_table', 'plot_schedule', 'run']


@dataclass
class ScheduleConfig:
    """The ramp and the shaper family (type, V, humps) the modes are shaped with."""

    start_hz: float = 4.0
    end_hz: float = 6.0
    points: int = 9
    shaper: str = 'ei'
    humps: int = 2
    vtol: float = 0.05
    derivatives: int = 1
    zeta: float = 0.0
    rate_hz: float = 500.0
    mass: float = 1.0
    distance: float = 0.1
    window_s: Optional[float] = None
    message_type: str = 'sensor_msgs/msg/JointState'

    def frequencies(self) -> np.ndarray:
        return np.linspace(self.start_hz, self.end_hz, int(self.points))

    def stiffness(self, f_hz: float) -> float:
        return self.mass * (2.0 * math.pi * f_hz) ** 2

    def window(self) -> float:
        """Two periods of the slowest mode of the ramp, unless given."""
        if self.window_s is not None:
            return float(self.window_s)
        return 2.0 / min(self.start_hz, self.end_hz)

    def shaper_params(self) -> dict:
        """Return the shaper's parameters: the fixed design, for the ramp's start."""
        return {'shaper': self.shaper, 'omega_n': 2.0 * math.pi * self.start_hz,
                'zeta': float(self.zeta), 'vtol': float(self.vtol), 'humps': int(self.humps),
                'derivatives': int(self.derivatives), 'rate_hz': float(self.rate_hz),
                'enabled': True}

    def validate(self) -> None:
        if int(self.points) < 1:
            raise ValueError(f'points must be >= 1, got {self.points!r}')
        for name in ('start_hz', 'end_hz'):
            check_positive_finite(name, getattr(self, name))
        if not (math.isfinite(self.distance) and self.distance != 0.0):
            raise ValueError(f'distance must be a finite nonzero number, got {self.distance!r}')


def _publish_modes(rig: LockstepRig, pub, modes, timeout: float = 30.0) -> dict:
    """Publish ``modes`` and wait until the shaper reports them in force."""
    msg = Float64MultiArray(data=[float(v) for m in modes for v in m])
    end = time.monotonic() + timeout
    while True:
        pub.publish(msg)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            rig.wait_ticks(2)
            d = rig.describe()
            got = [(m['omega_n'], m['zeta']) for m in d['modes_in_force']]
            if d['design_source'] == 'scheduled' and np.allclose(got, modes, rtol=1e-12):
                return d
        if time.monotonic() > end:
            raise RuntimeError(f'demo: the shaper did not take the modes {modes} '
                               f"({d['modes_topic']})")


def ramp(rig: LockstepRig, config: ScheduleConfig,
         progress: Callable[[str], None] = lambda s: None) -> list[dict]:
    """Make the three moves at every point of the ramp and return one row per point."""
    window = config.window()
    pub = rig.driver.create_publisher(Float64MultiArray, 'modes', reliable_qos())
    rig.ros.wait_for_subscribers(pub, 1, 30.0)
    rows = []
    freqs = config.frequencies()
    for i, f in enumerate(freqs):
        plant = SpringParams(config.mass, config.stiffness(f), 0.0)
        rig.set_parameters('plant', stiffness=plant.stiffness)
        recs, taps = {}, {}
        for label in ('unshaped', 'fixed', 'scheduled'):
            progress(f'[{i + 1}/{len(freqs)}] {f:.3f} Hz: {label} move')
            if label == 'scheduled':
                design = _publish_modes(rig, pub, [(plant.omega_n, plant.zeta)])
            else:   # the parameters are the design again (omega_n is a mode parameter)
                rig.set_parameters('shaper', **{**config.shaper_params(),
                                                'enabled': label != 'unshaped'})
                design = rig.describe()
                assert design['design_source'] == 'parameters'
            taps[label] = np.asarray(design['taps'], float)
            rig.reset_plant()
            rig.wait_ticks(2)
            target = config.distance if rig.position == 0.0 else 0.0
            recs[label] = rig.move(target, window)
        amp = recs['unshaped'].residual(window, plant)
        row = {'frequency_hz': float(f), 'stiffness': plant.stiffness,
               'unshaped_percent': 100.0 * amp / recs['unshaped'].distance}
        for label in ('fixed', 'scheduled'):
            row[f'{label}_percent'] = 100.0 * recs[label].residual(window, plant) / amp
            row[f'{label}_predicted_percent'] = 100.0 * float(
                taps_vibration(taps[label], rig.rate_hz, plant.omega_n, plant.zeta))
            row[f'{label}_delay_s'] = recs[label].transition_s - recs['unshaped'].transition_s
        row['records'] = recs
        rows.append(row)
    return rows


def run_schedule(config: ScheduleConfig, progress: Callable[[str], None] = lambda s: None
                 ) -> list[dict]:
    """Validate, start the rig, run the ramp, stop."""
    config.validate()
    ensure_loopback_env()
    plant = {'mass': float(config.mass), 'stiffness': config.stiffness(config.start_hz),
             'damping': 0.0, 'rate_hz': float(config.rate_hz)}
    progress('starting the shaper and plant nodes ...')
    with LockstepRig({**SHAPER, **config.shaper_params()}, plant, config.message_type) as rig:
        rig.start(0.0)
        return ramp(rig, config, progress)


#: The table: heading, format, row key.
COLUMNS = (('mode (Hz)', '9.3f', 'frequency_hz'), ('k (N/m)', '8.1f', 'stiffness'),
           ('unshaped %', '10.2f', 'unshaped_percent'), ('fixed %', '8.3f', 'fixed_percent'),
           ('(taps)', '7.3f', 'fixed_predicted_percent'),
           ('scheduled %', '11.3f', 'scheduled_percent'),
           ('(taps)', '7.3f', 'scheduled_predicted_percent'))


def format_table(rows: list[dict], config: ScheduleConfig) -> str:
    title = (f'zshaper demo --schedule: {config.shaper} (humps {config.humps}, V '
             f'{100 * config.vtol:g} %), {config.rate_hz:g} Hz; fixed design at '
             f'{config.start_hz:g} Hz against the modes topic following the plant')
    worst_fixed = max(r['fixed_percent'] for r in rows)
    worst_sched = max(r['scheduled_percent'] for r in rows)
    return format_rows(title, COLUMNS, rows, [
        f'worst over the ramp: fixed {worst_fixed:.3f} %, scheduled {worst_sched:.3f} % '
        f'(V = {100 * config.vtol:g} %)'])


def plot_schedule(rows: list[dict], config: ScheduleConfig, path: str) -> None:
    """
    Plot the residual vibration along the ramp and the last point's payload.

    Residual vibration along the ramp (fixed, scheduled, V) and the
    payload of the last point's three moves.
    """
    from matplotlib.figure import Figure   # the optional extra
    fig = Figure(figsize=(10, 4.2))
    ax, ax2 = fig.subplots(1, 2)
    f = [r['frequency_hz'] for r in rows]
    ax.plot(f, [r['fixed_percent'] for r in rows], 'o-', label=f'fixed ({config.start_hz:g} Hz)')
    ax.plot(f, [r['scheduled_percent'] for r in rows], 's-', label='scheduled (modes topic)')
    ax.axhline(100 * config.vtol, color='k', ls='--', lw=1, label=f'V = {100 * config.vtol:g} %')
    ax.set_xlabel('plant mode (Hz)')
    ax.set_ylabel('residual vibration (% of unshaped)')
    ax.set_title('residual along the ramp')
    ax.grid(True, alpha=0.3)
    ax.legend()
    last = rows[-1]['records']
    for label, rec in last.items():
        ax2.plot(rec.times(), rec.progress(), label=label)
    ax2.set_xlabel('time from the command (s)')
    ax2.set_ylabel('payload (m)')
    ax2.set_title(f"moves at {rows[-1]['frequency_hz']:.2f} Hz")
    ax2.grid(True, alpha=0.3)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def run(args) -> int:
    """``zshaper demo --schedule``: the table (or JSON, or a picture)."""
    omega = args.omega_n if args.omega_n is not None else None
    start = (omega / (2 * math.pi) if omega is not None
             else args.frequency if args.frequency is not None else 4.0)
    config = ScheduleConfig(start_hz=start, end_hz=args.schedule_end_hz,
                            points=args.schedule_points, shaper=args.shaper, humps=args.humps,
                            vtol=args.vtol, derivatives=args.derivatives, zeta=args.zeta,
                            rate_hz=args.rate_hz, mass=args.mass, distance=args.distance,
                            window_s=args.window, message_type=args.message_type)
    progress = progress_lines(args.quiet)

    t0 = time.monotonic()
    rows = run_schedule(config, progress)
    wall = time.monotonic() - t0
    if args.plot:
        plot_schedule(rows, config, args.plot)
    print_result(args, {'config': asdict(config), 'wall_s': wall,
                        'rows': [{k: v for k, v in r.items() if k != 'records'} for r in rows]},
                 format_table(rows, config),
                 "(residual: amplitude of the payload's oscillation when the command reached "
                 f'the target, the mode fitted over {config.window():.3g} s, in % of the '
                 "unshaped move's; (taps): what the taps in force predict at the plant's mode)")
    return 0
