# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Pictures of a design, drawn with matplotlib.

matplotlib is an optional extra: it is imported only here, and this module only when a
picture is asked for.

:func:`plot_sensitivity` draws the sensitivity curve as the paper's
Fig. 4, 7 and 9-11 do: residual vibration V in % against frequency in Hz,
with the tolerance, the design frequencies and the zeros marked, and the
controller-rate taps' own curve when there are taps.  :func:`plot_demo`
draws ``zshaper demo``'s sweep as the paper's Fig. 13 does.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.analysis import residual_vibration, taps_vibration
from ..core.design import Shaper
from ..core.plant import SpringParams
from ..core.realize import design_tolerance, Taps
from ..core.report import design_report, sensitivity_curve

__all__ = ['plot_sensitivity', 'plot_demo', 'title_of']


def title_of(shaper: Shaper) -> str:
    """Return a short human title: "2-hump EI, 4.00 Hz, V = 5 %"."""
    spec = shaper.spec
    name = spec.get('shaper', 'none')
    if name == 'ei':
        h = spec.get('humps', 1)
        label = f'{h}-hump EI'
    elif name == 'zvd':
        label = 'Z' + 'V' + 'D' * int(spec.get('derivatives', 1))
    elif name == 'zv':
        label = 'ZV'
    elif name == 'none':
        return 'no shaping'
    else:
        label = name
    modes = ', '.join(f'{m.frequency_hz:.2f} Hz' + (f' (ζ {m.zeta:g})' if m.zeta else '')
                      for m in shaper.modes)
    tail = f', V = {100 * design_tolerance(shaper):g} %' if name == 'ei' else ''
    return f'{label}, {modes}{tail}'


def _draw(ax, shaper: Shaper, curve: dict, taps: Taps | None, vtol: float) -> None:
    """One panel: the curves, the tolerance, the design frequencies, the zeros."""
    f = curve['frequency_hz']
    ax.fill_between(f, 0.0, 100 * vtol, where=curve['V'] <= vtol * (1 + 1e-9), color='C0',
                    alpha=0.12, lw=0, label='V within tolerance')
    ax.plot(f, 100 * curve['V'], color='C0', lw=2.0, label='shaper (impulses)')
    if taps is not None:
        ax.plot(f, 100 * curve['V_taps'], color='C3', lw=1.2, ls='--',
                label=f'taps at {taps.rate_hz:g} Hz ({len(taps.indices)} nonzero)')
    ax.axhline(100 * vtol, color='0.3', lw=1.0, ls=':', label=f'tolerance {100 * vtol:g} %')
    for i, m in enumerate(shaper.modes):
        ax.axvline(m.frequency_hz, color='C2', lw=1.0,
                   label='design frequency' if i == 0 else None)
    zeros = [z for z in shaper.zeros if f[0] <= z.frequency_hz <= f[-1]]
    if zeros:
        ax.plot([z.frequency_hz for z in zeros], [0.0] * len(zeros), 'o', ms=6, mfc='white',
                mec='k', mew=1.2, zorder=5, clip_on=False, label='zeros')
    for z in zeros:
        if z.multiplicity > 1:
            ax.annotate(f'×{z.multiplicity}', (z.frequency_hz, 0.0), xytext=(6, 5),
                        textcoords='offset points', fontsize='small')
    ax.set_xlim(f[0], f[-1])
    ax.grid(True, color='0.9')


def plot_sensitivity(shaper: Shaper, path, taps: Taps | None = None,
                     f_min: float = 0.0, f_max: float | None = None, points: int = 1201) -> None:
    """
    Write the sensitivity curve of ``shaper`` (and ``taps``) to ``path``.

    PNG, or any format matplotlib infers from the suffix: the whole curve
    above, a close-up of the band within a few times the tolerance below.
    """
    from matplotlib.figure import Figure  # the optional extra, only when drawing

    curve = sensitivity_curve(shaper, taps, f_min, f_max, points)
    vtol = design_tolerance(shaper)
    fig = Figure(figsize=(8.0, 6.4), dpi=130, layout='constrained')
    full, near = fig.subplots(2, 1, height_ratios=(3, 2))
    _draw(full, shaper, curve, taps, vtol)
    full.set_ylim(0.0, 105.0)
    full.set_ylabel('residual vibration V (%)')
    full.set_title(f'Sensitivity: {title_of(shaper)}')
    full.legend(loc='upper center', fontsize='small', framealpha=0.95, ncols=2)
    _draw(near, shaper, curve, taps, vtol)
    near.set_ylim(0.0, 300 * vtol)
    if shaper.modes:  # the close-up spans the modes' bands
        f = curve['frequency_hz']
        lo = 0.4 * min(m.frequency_hz for m in shaper.modes)
        hi = 1.6 * max(m.frequency_hz for m in shaper.modes)
        near.set_xlim(max(f[0], lo), min(f[-1], hi))
    near.set_ylabel('V (%), close-up')
    near.set_xlabel('frequency (Hz)')
    if shaper.modes:
        ins = design_report(shaper)['modes']
        text = ', '.join(f"{m['insensitivity']:.3f}" for m in ins)
        near.text(0.01, 0.95, f'I({100 * vtol:g} %) = {text}', transform=near.transAxes,
                  va='top', fontsize='small', bbox={'fc': 'white', 'ec': '0.8'})
    fig.savefig(path)


def plot_demo(rows, design: dict, config, title: str, path) -> None:
    """
    Draw the demo's payload responses, residuals and sensitivity curve.

    Three panels: payload position against time for every stiffness (as
    the paper's Fig. 13), the residual after the command's arrival in % of
    the move, and the taps' sensitivity curve with the measured points.

    ``rows`` are :class:`zshaper_ros.cli.demo.Row`, ``design`` the shaper node's
    ``~/describe`` report, ``config`` the :class:`zshaper_ros.cli.demo.DemoConfig`.
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure  # the optional extra, only when drawing

    fig = Figure(figsize=(15.5, 4.9))
    ax, rx, bx = fig.subplots(1, 3, gridspec_kw={'width_ratios': [1.35, 1.0, 1.0]})
    cmap = colormaps['viridis']
    colors = [cmap(0.88 * i / max(1, len(rows) - 1)) for i in range(len(rows))]
    D = abs(config.distance)
    window = config.window()
    vt = float(design.get('vtol') or config.vtol)

    # (a) the moves
    first = rows[0].records
    u, s = first['unshaped'], first['shaped']
    ax.plot(u.times(), 1000 * u.progress(), color='0.6', lw=1.0, zorder=1,
            label=f'unshaped, k = {rows[0].stiffness:g} N/m (swings off scale)')
    t_end = 0.0
    for r, c in zip(rows, colors):
        rec = r.records['shaped']
        t_end = max(t_end, rec.transition_s)
        ax.plot(rec.times(), 1000 * rec.progress(), color=c, lw=1.6, zorder=3,
                label=f'k = {r.stiffness:g} N/m ({r.frequency_hz:.2f} Hz)')
    base = (s.command - s.origin) * math.copysign(1.0, s.target - s.origin)
    ax.step(s.times() - 1.0 / s.rate_hz, 1000 * base, where='post', color='k', lw=0.9,
            ls='--', zorder=2, label='shaped command (the base follows it linearly)')
    ax.axhspan(1000 * D * (1 - vt), 1000 * D * (1 + vt), color='C2', alpha=0.13, lw=0,
               label=f'target ± {100 * vt:g} % of the move')
    ax.axvline(rows[0].delay_s, color='0.35', lw=0.9, ls=':',
               label=f'shaped command arrives: delay {rows[0].delay_s:.3f} s')
    ax.set_xlim(-0.05, t_end + window)
    ax.set_ylim(-0.12 * 1000 * D, 1.4 * 1000 * D)
    ax.set_xlabel('time from the start of the move (s)')
    ax.set_ylabel('payload position x2 (mm)')
    ax.set_title('(a) point-to-point move, shaped, across the stiffness sweep', fontsize=10)
    ax.grid(True, color='0.9')
    ax.legend(fontsize=7.2, loc='lower right', framealpha=0.92)

    # (b) the residual vibration, from the command's arrival
    for r, c in zip(rows, colors):
        rec = r.records['shaped']
        t = (np.arange(len(rec.payload)) - rec.end + 1) / rec.rate_hz
        keep = t >= -0.02
        rx.plot(t[keep], 100 * (rec.progress()[keep] - rec.distance) / rec.distance, color=c,
                lw=1.4, label=f'k = {r.stiffness:g}: {r.shaped_percent:.2f} % '
                              f'(taps predict {r.predicted_percent:.2f} %)')
    rx.axhspan(-100 * vt, 100 * vt, color='C2', alpha=0.13, lw=0)
    for y in (-100 * vt, 100 * vt):
        rx.axhline(y, color='0.3', lw=0.9, ls=':')
    rx.set_xlim(-0.02, window)
    lim = max(2.2 * 100 * vt, 1.15 * max(r.shaped_peak_percent for r in rows))
    rx.set_ylim(-lim, lim)
    rx.set_xlabel('time after the shaped command reached the target (s)')
    rx.set_ylabel('payload residual (% of the move)')
    rx.set_title('(b) residual vibration, measured', fontsize=10)
    rx.grid(True, color='0.9')
    rx.legend(fontsize=7.2, loc='upper right', framealpha=0.92, ncol=1)

    # (c) the sensitivity of the taps the node applies
    taps = np.asarray(design['taps'], dtype=float)
    modes = design.get('modes') or []
    f_design = modes[0]['frequency_hz'] if modes else rows[0].frequency_hz
    f_hi = max(2.0 * f_design, 1.15 * max(r.frequency_hz for r in rows))
    f = np.linspace(0.0, f_hi, 1200)
    zeta = SpringParams(config.mass, min(config.stiffness), config.damping).zeta
    bx.plot(f, 100 * taps_vibration(taps, config.rate_hz, 2 * math.pi * f, zeta), color='C0',
            lw=1.8, label=f'taps at {config.rate_hz:g} Hz')
    bx.plot(f, 100 * residual_vibration(design['amplitudes'], design['times'],
                                        2 * math.pi * f, zeta),
            color='C3', lw=0.9, ls='--', label='impulses')
    bx.axhline(100 * vt, color='0.3', lw=0.9, ls=':', label=f'V = {100 * vt:g} %')
    for i, m in enumerate(modes):
        bx.axvline(m['frequency_hz'], color='C2', lw=1.0,
                   label='designed at ' + ', '.join(f"{x['frequency_hz']:.2f}" for x in modes)
                   + ' Hz' if i == 0 else None)
    lo, hi = min(r.frequency_hz for r in rows), max(r.frequency_hz for r in rows)
    bx.axvspan(lo, hi, color='C2', alpha=0.10, lw=0, label='swept band')
    for r, c in zip(rows, colors):
        bx.plot([r.frequency_hz], [r.shaped_percent], 'o', color=c, mec='k', mew=0.6, ms=7,
                zorder=5)
    bx.plot([], [], 'o', color='0.6', mec='k', mew=0.6, label='measured on the plant')
    bx.set_xlim(0, f_hi)
    bx.set_ylim(0, max(20.0, 3 * 100 * vt, 1.15 * max(r.shaped_percent for r in rows)))
    bx.set_xlabel('mode frequency (Hz)')
    bx.set_ylabel('residual vibration (% of unshaped)')
    bx.set_title('(c) sensitivity of the shaper', fontsize=10)
    bx.grid(True, color='0.9')
    bx.legend(fontsize=7.2, loc='upper right', framealpha=0.92)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_trajectory_demo(rows, info: dict, raw, shaped, title: str, path) -> None:
    """
    Draw the trajectory demo's payload deviations per joint.

    ``zshaper demo --trajectory``: for every joint, the payload's
    deviation from the end position against time, unshaped and shaped
    (upper row: the commands; lower row: the residual once they stopped).

    ``rows`` are :class:`zshaper_ros.cli.demo_trajectory.JointRow` (their
    ``records`` hold times, commands and payloads), ``info`` the demo's
    design summary, ``raw``/``shaped`` the trajectories.
    """
    from matplotlib.figure import Figure  # the optional extra, only when drawing

    n = len(rows)
    fig = Figure(figsize=(max(9.0, 2.6 * n), 6.2))
    axes = fig.subplots(2, n, sharex='row', squeeze=False)
    for j, r in enumerate(rows):
        tu, cu, pu = r.records['unshaped']
        ts, cs, ps = r.records['shaped']
        k = r.records['joint']
        final = raw.positions[-1, k]
        top, bottom = axes[0, j], axes[1, j]
        top.plot(tu, cu[:, k], color='0.55', lw=1.0, ls='--', label='raw command')
        top.plot(ts, cs[:, k], color='C0', lw=1.2, ls='--', label='shaped command')
        top.plot(tu, pu[:, k], color='0.4', lw=1.0, label='payload, raw')
        top.plot(ts, ps[:, k], color='C3', lw=1.2, label='payload, shaped')
        top.set_title(f'{r.joint}: move {r.move:.3f}', fontsize=9)
        top.grid(True, color='0.9')
        scale = 1000.0 / r.move
        bottom.plot(tu, scale * (pu[:, k] - final), color='0.4', lw=1.0,
                    label=f'raw: {r.unshaped_percent:.2f} % of the move')
        bottom.plot(ts, scale * (ps[:, k] - final), color='C3', lw=1.2,
                    label=f'shaped: {r.shaped_percent:.2f} % of raw')
        bottom.axvline(info['raw_end_s'], color='0.4', lw=0.8, ls=':')
        bottom.axvline(info['shaped_end_s'], color='C3', lw=0.8, ls=':')
        bottom.set_xlim(0.5 * info['raw_end_s'], info['shaped_end_s'] + info['window_s'])
        lim = 1.2 * scale * max(np.max(np.abs(pu[tu >= info['raw_end_s'], k] - final)), 1e-12)
        bottom.set_ylim(-lim, lim)
        bottom.set_xlabel('time (s)')
        bottom.grid(True, color='0.9')
        bottom.legend(fontsize=7, loc='upper right')
        if j == 0:
            top.set_ylabel('position')
            bottom.set_ylabel('payload - end (per mille of the move)')
            top.legend(fontsize=7, loc='lower right')
    fig.suptitle(f"{title}\nshaper duration {info['duration_s']:.3f} s; "
                 f"plant {info['plant_frequency_hz']:.2f} Hz; promised "
                 f'{rows[0].predicted_percent:.2f} % of raw', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
