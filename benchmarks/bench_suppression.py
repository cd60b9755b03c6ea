# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Suppression at equal duration: shaped commands against smooth trajectories.

Pure numpy/scipy, no ROS.

    python -m benchmarks suppression [--quick] [--json FILE]

doc/design.md ("benchmarks/bench_suppression.py") describes what is measured and how.
"""
from __future__ import annotations

import itertools
import math
import os
import sys

import numpy as np

if __package__ in (None, ''):  # run as a script: benchmarks/ is next to zshaper_ros/
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from zshaper_ros.core.analysis import insensitivity_band, residual_vibration  # noqa: E402
from zshaper_ros.core.design import design  # noqa: E402
from zshaper_ros.core.plant import mode_amplitude, SpringParams, TwoMassPlant  # noqa: E402
from zshaper_ros.core.realize import realize  # noqa: E402

__all__ = ['run', 'main', 'box_profile', 'trapezoid', 'scurve', 'ruckig_profile',
           'command_residual', 'PLOT_PATH']

FREQUENCY_HZ = 4.0
OMEGA_N = 2.0 * math.pi * FREQUENCY_HZ
RATE_HZ = 1000.0
VTOL = 0.05
ERROR = 0.30                    # frequency error swept: +-30 %
BAND_MAX_RATIO = 2.0            # the band is searched within (0, 2] omega_n
RUCKIG_LIMITS = (1.0, 4.0, 40.0)  # v, a, j of the unit move before stretching
PLOT_PATH = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..',
                                          'doc', 'suppression.png'))

#: The shaped steps: label, design keyword arguments, group (periods).
SHAPERS = (
    ('ZV', {'shaper': 'zv'}, 0.5),
    ('ZVD', {'shaper': 'zvd', 'derivatives': 1}, 1.0),
    ('EI', {'shaper': 'ei', 'humps': 1}, 1.0),
    ('ZVDD', {'shaper': 'zvd', 'derivatives': 2}, 1.5),
    ('2-hump EI', {'shaper': 'ei', 'humps': 2}, 1.5),
    ('3-hump EI', {'shaper': 'ei', 'humps': 3}, 2.0),
)
#: Smooth profiles shaped, per group: (shaper label, group).
SHAPED_SMOOTH = (('EI', 1.5), ('EI', 2.0), ('2-hump EI', 2.0))


# --------------------------------------------------------------------------
# profiles (continuous position of a unit move, evaluated at times t)

def box_profile(widths, t) -> np.ndarray:
    """
    Return a unit step convolved with boxes of the given widths (s) at times ``t``.

    Position of a unit step convolved with boxes (uniform kernels) of the
    given widths (s), at times ``t``: a ramp for one box, a trapezoidal
    velocity for two, a jerk-limited S-curve for three.  It starts at t = 0
    and reaches 1 at ``sum(widths)``; exact (piecewise polynomial):
    ``sum over subsets S of (-1)^|S| (t - sum_S w)_+^m / (m! prod w)``.
    """
    w = [float(x) for x in widths]
    if not w or min(w) <= 0.0:
        raise ValueError(f'box widths must be > 0, got {widths!r}')
    t = np.asarray(t, dtype=float)
    m = len(w)
    total = np.zeros_like(t)
    for r in range(m + 1):
        for subset in itertools.combinations(w, r):
            total += (-1) ** r * np.maximum(t - sum(subset), 0.0) ** m
    out = total / (math.factorial(m) * math.prod(w))
    return np.where(t >= sum(w), 1.0, np.clip(out, 0.0, 1.0))


def trapezoid(duration: float, accel_time: float, t) -> np.ndarray:
    """
    Return the trapezoidal velocity profile of a unit move.

    Accelerate for ``accel_time``, cruise, decelerate for ``accel_time``; ends
    at ``duration``.
    """
    if not 0.0 < accel_time <= duration / 2.0 + 1e-12:
        raise ValueError('need 0 < accel_time <= duration / 2')
    cruise = duration - accel_time
    return box_profile([cruise, accel_time] if cruise > accel_time * (1 + 1e-12)
                       else [accel_time, accel_time], t)


def scurve(duration: float, accel_time: float, jerk_time: float, t) -> np.ndarray:
    """
    Return the jerk-limited (double-S) unit move.

    Velocity rises over ``accel_time`` with jerk ramps of ``jerk_time`` at both
    ends, then cruises, then falls symmetrically; ends at ``duration``.
    """
    if not (0.0 < jerk_time <= accel_time / 2.0 and accel_time <= duration / 2.0):
        raise ValueError('need 0 < jerk_time <= accel_time / 2 <= duration / 4')
    return box_profile([duration - accel_time, accel_time - jerk_time, jerk_time], t)


def ruckig_profile(duration: float, t):
    """
    Return ruckig's time-optimal unit move stretched to ``duration``.

    ruckig's time-optimal unit move for :data:`RUCKIG_LIMITS`, stretched
    to ``duration`` by scaling the limits (v/k, a/k^2, j/k^3, k = D/D0);
    None if ruckig is not installed.  Returns (positions, D0, duration ruckig
    reports after scaling).
    """
    try:
        from ruckig import InputParameter, Result, Ruckig, Trajectory
    except ImportError:
        return None

    def solve(v, a, j):
        inp = InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [1.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
        traj = Trajectory(1)
        result = Ruckig(1).calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise RuntimeError(f'ruckig failed: {result}')
        return traj

    v, a, j = RUCKIG_LIMITS
    d0 = solve(v, a, j).duration
    k = duration / d0
    traj = solve(v / k, a / k ** 2, j / k ** 3)
    pos = np.array([traj.at_time(float(x))[0][0] for x in np.minimum(t, traj.duration)])
    return pos, d0, traj.duration


# --------------------------------------------------------------------------
# residual vibration of a sampled command

def increments(u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the command's nonzero changes and the times their ramps start.

    The first-order hold moves the base from u[k-1] to u[k] over [(k-1) dt, k
    dt], the same small ramp for every increment.
    """
    du = np.diff(np.asarray(u, dtype=float))
    k = np.flatnonzero(np.abs(du) > 1e-13)
    return du[k], k * dt


def command_residual(u, dt: float, omega, zeta: float) -> np.ndarray:
    """
    Return the residual vibration of the sampled command ``u`` on a mode.

    Residual vibration (fraction of a step's) of the sampled command ``u``
    (``u[0]`` the start, ending at its last value) on the mode ``omega``
    (scalar or array, rad/s), ``zeta``: eq. (1) with the increments as
    impulses.
    """
    A, t = increments(u, dt)
    return residual_vibration(A / A.sum(), t, omega, zeta)


def duration_of(u, dt: float) -> float:
    """When the command reaches the target for good: its last change (end of the last ramp)."""
    _, t = increments(u, dt)
    return float(t[-1] + dt)


def simulated_residual(commands: list[np.ndarray], dt: float, omega: float,
                       zeta: float, window_s: float = 0.5) -> np.ndarray:
    """
    Return the residual vibration of the commands by plant simulation.

    The same quantity by simulation: every command (one plant channel each)
    through the exactly discretized two-mass plant, then the amplitude of the
    payload's free oscillation fitted from the moment the command reaches
    the target, relative to a unit step's fitted the same way.
    """
    n_end = [int(round(duration_of(u, dt) / dt)) for u in commands]
    window = int(round(window_s / dt))
    n = max(n_end) + window + 1
    step = np.ones(n)
    step[0] = 0.0
    cmd = np.column_stack([step] + [np.concatenate([u, np.full(n - len(u), u[-1])])
                                    for u in commands])
    params = SpringParams(mass=1.0, stiffness=omega ** 2,
                          damping=2.0 * zeta * omega)
    plant = TwoMassPlant(params)
    plant.reset(np.zeros(cmd.shape[1]))
    pos, _ = plant.simulate(cmd[1:], dt)          # pos[i]: time (i + 1) dt
    amps = []
    for c, end in enumerate([1] + n_end):
        dev = pos[end - 1:end - 1 + window, c] - cmd[-1, c]
        amps.append(mode_amplitude(dev, dt, omega, zeta))
    return np.array(amps[1:]) / amps[0]


# --------------------------------------------------------------------------
# the methods

def _shaped(u_base: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """
    Return the base command through the FIR, held at its last value.

    The base command (held at its last value afterwards) through the FIR:
    it ends ``len(taps) - 1`` ticks after the base does.
    """
    held = np.concatenate([u_base, np.full(len(taps) - 1, u_base[-1])])
    return np.convolve(held, taps)[:len(held)]


def methods(zeta: float) -> list[dict]:
    """Every method's command at 1 kHz, with its group (periods) and family."""
    dt = 1.0 / RATE_HZ
    period = 2.0 * math.pi / (OMEGA_N * math.sqrt(1.0 - zeta ** 2))
    taps = {label: realize(design(omega_n=OMEGA_N, zeta=zeta, vtol=VTOL, **kw), RATE_HZ).taps
            for label, kw, _ in SHAPERS}
    step = np.array([0.0, 1.0])
    out = [{'method': 'step', 'family': 'step', 'group': 0.0, 'u': step}]
    groups = sorted({g for _, _, g in SHAPERS})
    for g in groups:
        shaped = [(label, _shaped(step, taps[label])) for label, _, gg in SHAPERS if gg == g]
        n = max(int(round(duration_of(u, dt) / dt)) for _, u in shaped)
        D = n * dt
        t = np.arange(n + 1) * dt
        rows = [('trapezoid', 'smooth', trapezoid(D, D / 3.0, t))]
        if D >= 1.9 * period:
            # one period of acceleration needs D >= 2 periods; a group a
            # little shorter (damped EI) gets the triangle Ta = D / 2
            rows.append(('trapezoid tuned', 'smooth', trapezoid(D, min(period, D / 2.0), t)))
        rows.append(('S-curve', 'smooth', scurve(D, D / 3.0, D / 9.0, t)))
        rk = ruckig_profile(D, t)
        if rk is not None:
            rows.append(('ruckig', 'smooth', rk[0]))
        rows += [(f'step > {label}', 'shaped step', u) for label, u in shaped]
        for label, gg in SHAPED_SMOOTH:
            if gg != g:
                continue
            h = taps[label]
            nb = n - (len(h) - 1)
            tb = np.arange(nb + 1) * dt
            base = scurve(nb * dt, nb * dt / 3.0, nb * dt / 9.0, tb)
            rows.append((f'S-curve({nb * dt / period:.2g} T) > {label}', 'shaped smooth',
                         _shaped(base, h)))
        out += [{'method': m, 'family': f, 'group': g, 'u': u} for m, f, u in rows]
    return out


def _band(u, dt, zeta, resolution):
    A, t = increments(u, dt)
    band = insensitivity_band(A / A.sum(), t, OMEGA_N, zeta, vtol=VTOL,
                              resolution=resolution, max_ratio=BAND_MAX_RATIO)
    return None if band is None else [round(band[0], 4), round(band[1], 4)]


def evaluate(zeta: float, quick: bool) -> tuple[list[dict], dict]:
    """Rows of one damping, and the simulation cross-check."""
    dt = 1.0 / RATE_HZ
    ms = methods(zeta)
    fine = np.linspace(1.0 - ERROR, 1.0 + ERROR, 121 if quick else 601)
    curve = np.linspace(1.0 - ERROR, 1.0 + ERROR, 13 if quick else 61)
    resolution = 2e-3 if quick else 5e-4
    rows = []
    for m in ms:
        u = m['u']
        V = command_residual(u, dt, fine * OMEGA_N, zeta)
        band = _band(u, dt, zeta, resolution)
        rows.append({
            'method': m['method'], 'family': m['family'], 'zeta': zeta,
            'group_periods': m['group'],
            'duration_s': round(duration_of(u, dt), 6),
            'duration_periods': round(duration_of(u, dt) * OMEGA_N
                                      * math.sqrt(1 - zeta ** 2) / (2 * math.pi), 4),
            'band_5pct': band,
            'band_capped': bool(band is not None and band[1] >= BAND_MAX_RATIO - 1e-6),
            'worst_percent_30': round(100.0 * float(V.max()), 4),
            'at_omega_n_percent': round(100.0 * float(command_residual(u, dt, OMEGA_N, zeta)),
                                        6),
            'max_step_fraction': round(float(np.max(np.abs(np.diff(u)))), 6),
            'curve_percent': [round(100.0 * float(v), 4)
                              for v in command_residual(u, dt, curve * OMEGA_N, zeta)],
        })
    # independent check: exact simulation of the plant at a few frequencies
    worst = 0.0
    for r in ((0.7, 1.0, 1.3) if quick else (0.7, 0.85, 1.0, 1.15, 1.3)):
        sim = simulated_residual([m['u'] for m in ms], dt, r * OMEGA_N, zeta)
        formula = np.array([command_residual(m['u'], dt, r * OMEGA_N, zeta) for m in ms])
        worst = max(worst, float(np.max(np.abs(sim - formula))) * 100.0)
    check = {'zeta': zeta, 'max_abs_difference_percent': worst,
             'what': 'residual by exact plant simulation (matrix exponential, fitted free '
                     "oscillation) vs eq. (1) of the command's increments, every method"}
    return rows, check, [round(float(c), 4) for c in curve]


# --------------------------------------------------------------------------
# output

def _fmt_band(row) -> str:
    b = row['band_5pct']
    if b is None:
        return '-'
    hi = f'>{BAND_MAX_RATIO:g}' if row['band_capped'] else f'{b[1]:.3f}'
    return f'{b[0]:.3f} .. {hi}'


def print_table(rows: list[dict]) -> None:
    header = (f"{'method':<28} {'D (s)':>6} {'D (T)':>6} {'band <= 5 % (w/wn)':>19} "
              f"{'worst +-30 %':>12} {'at wn %':>8} {'max tick step':>13}")
    for zeta in sorted({r['zeta'] for r in rows}):
        print(f'\nresidual vibration, zeta = {zeta:g}, mode {FREQUENCY_HZ:g} Hz, '
              f"{RATE_HZ:g} Hz commands (% of an unshaped step's)")
        print(header)
        print('-' * len(header))
        group = None
        for r in (r for r in rows if r['zeta'] == zeta):
            if group is not None and r['group_periods'] != group:
                print()
            group = r['group_periods']
            print(f"{r['method']:<28} {r['duration_s']:>6.3f} {r['duration_periods']:>6.3f} "
                  f"{_fmt_band(r):>19} {r['worst_percent_30']:>11.2f}% "
                  f"{r['at_omega_n_percent']:>8.3f} {r['max_step_fraction']:>13.3f}")


def plot(rows: list[dict], ratios: list[float], path: str) -> str:
    """
    Plot the residual against the frequency error (matplotlib).

    Residual vs frequency error, one panel per (zeta, duration group), one
    curve per method (matplotlib, imported only here).
    """
    from matplotlib.figure import Figure

    zetas = sorted({r['zeta'] for r in rows})
    groups = sorted({r['group_periods'] for r in rows if r['group_periods'] > 0})
    fig = Figure(figsize=(4.0 * len(groups), 3.4 * len(zetas)), layout='constrained')
    axes = fig.subplots(len(zetas), len(groups), squeeze=False, sharey=True)
    err = 100.0 * (np.asarray(ratios) - 1.0)
    styles = {'smooth': '--', 'shaped step': '-', 'shaped smooth': '-.'}
    for i, zeta in enumerate(zetas):
        for j, g in enumerate(groups):
            ax = axes[i][j]
            sel = [r for r in rows if r['zeta'] == zeta and r['group_periods'] == g]
            for k, r in enumerate(sel):
                ax.plot(err, r['curve_percent'], ls=styles.get(r['family'], '-'), lw=1.5,
                        color=f'C{k % 10}', label=r['method'])
            ax.axhline(100 * VTOL, color='0.3', lw=0.8, ls=':')
            ax.set_ylim(0, 40)
            ax.set_xlim(err[0], err[-1])
            ax.grid(alpha=0.3)
            ax.set_title(f"D = {sel[0]['duration_s']:.3f} s ({g:g} T), ζ = {zeta:g}",
                         fontsize=9)
            if i == len(zetas) - 1:
                ax.set_xlabel('frequency error (%)')
            if j == 0:
                ax.set_ylabel('residual vibration (% of a step)')
            ax.legend(fontsize=7, loc='upper right')
    fig.suptitle(f'Residual vibration at equal move time, mode {FREQUENCY_HZ:g} Hz '
                 '(dashed: smooth profiles; solid: shaped step; dash-dot: shaped S-curve)',
                 fontsize=10)
    fig.savefig(path, dpi=90)
    return path


def run(quick: bool = False, plot_path: str | None = None) -> dict:
    """
    Compute and print the tables; return the results.

    Compute, print the tables; returns the results (``rows`` and more).
    ``plot_path``: also draw the picture there (matplotlib).
    """
    rows, checks, ratios = [], [], None
    for zeta in ((0.0,) if quick else (0.0, 0.05)):
        r, c, ratios = evaluate(zeta, quick)
        rows += r
        checks.append(c)
    print_table(rows)
    for c in checks:
        print(f"check (zeta = {c['zeta']:g}): exact plant simulation and eq. (1) of the "
              f"command's increments agree to {c['max_abs_difference_percent']:.2g} "
              'percentage points')
    result = {
        'rows': rows, 'check': checks, 'curve_ratios': ratios,
        'ruckig': ruckig_profile(1.0, np.zeros(1)) is not None,
        'setup': {'frequency_hz': FREQUENCY_HZ, 'omega_n': OMEGA_N, 'rate_hz': RATE_HZ,
                  'vtol': VTOL, 'error': ERROR, 'band_max_ratio': BAND_MAX_RATIO,
                  'ruckig_limits': RUCKIG_LIMITS,
                  'duration': 'every command starts at rest at t = 0 and reaches the '
                              'target for good at duration_s (its last change); shaped: '
                              'base profile + shaper; groups of equal duration'},
    }
    if not result['ruckig']:
        print('ruckig not installed: its rows are left out (pip install ruckig)')
    if plot_path:
        try:
            plot(rows, ratios, plot_path)
            print(f'picture: {os.path.relpath(plot_path)}')
        except ImportError:
            print('matplotlib not installed: no picture')
    return result


def main(argv=None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--quick', action='store_true')
    p.add_argument('--json', metavar='FILE')
    p.add_argument('--plot', metavar='FILE.png')
    a = p.parse_args(argv)
    res = run(a.quick, a.plot)
    if a.json:
        with open(a.json, 'w') as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
