# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""Identification accuracy: ``zshaper identify``'s modal fit against a
Klipper-style baseline, on the simulated plant, measured in the same run.

Run:  .venv/bin/python benchmarks/bench_identify.py [--quick] [--json FILE]

For every noise level and excitation length, seeded random plants (one mode,
2-20 Hz, zeta 0-0.2) are driven by the same logarithmic chirp (1-30 Hz,
amplitude 0.01, 500 Hz, exact plant model, Gaussian noise on the payload):

* ours: :func:`zshaper_ros.core.identify.identify` (FRF, then an output-error
  modal fit), frequency and damping with their uncertainty, and the shaper
  :func:`zshaper_ros.core.identify.recommend` picks;
* baseline, reimplemented here after Klipper's resonance calibration: the
  Welch PSD (Kaiser window, beta 6, 0.5 s segments, half overlapping) of the
  vibration (payload relative to the command); its highest bin in the band is
  the frequency, zeta is fixed at 0.1 (Klipper does not estimate damping).

Both estimates design the same shaper type (one-hump EI, V = 5 %) and the
residual vibration it leaves at the true mode (eq. 1) is reported, as is that
of our recommended shaper with its duration.  Figures are medians (and
maxima) over the plants of each cell.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys

import numpy as np
from scipy import signal

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from zshaper_ros.core import identify as ident  # noqa: E402
from zshaper_ros.core.analysis import residual_vibration  # noqa: E402
from zshaper_ros.core.design import design, design_modes  # noqa: E402
from zshaper_ros.core.plant import MeasurementNoise, SpringParams, TwoMassPlant  # noqa: E402

RATE = 500.0
F_MIN, F_MAX = 1.0, 30.0
AMPLITUDE = 0.01


def simulate(f: float, zeta: float, duration: float, noise: float, seed: int):
    w = 2 * math.pi * f
    plant = TwoMassPlant(SpringParams(1.0, w * w, 2 * zeta * w))
    plant.reset([0.0])
    u = np.concatenate((np.zeros(int(0.5 * RATE)),
                        ident.chirp(duration, RATE, F_MIN, F_MAX, AMPLITUDE),
                        np.zeros(int(2 * RATE))))
    y, _ = plant.simulate(u, 1 / RATE)
    y = MeasurementNoise(noise, seed)(y)
    t = np.arange(len(u)) / RATE
    return t, u, t + 1 / RATE, y


def klipper_style(u: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(frequency Hz, zeta): the highest bin of the Welch PSD (Kaiser beta 6,
    0.5 s segments, 50 % overlap) in the band of the payload's motion
    relative to the command, ``y - u`` (the vibration itself, peaked at the
    resonance, as an accelerometer's signal is; not a derivative of the
    noisy position, which would favour noise); zeta 0.1."""
    n = int(0.5 * RATE)
    f, p = signal.welch(y - u, RATE, window=('kaiser', 6.0), nperseg=n, noverlap=n // 2)
    band = (f >= F_MIN) & (f <= F_MAX)
    return float(f[band][np.argmax(p[band])]), 0.1


def residual_at(shaper, f: float, zeta: float) -> float:
    return float(residual_vibration(shaper.amplitudes, shaper.times, 2 * math.pi * f, zeta))


def one(f: float, zeta: float, duration: float, noise: float, seed: int) -> dict:
    t, u, tr, y = simulate(f, zeta, duration, noise, seed)
    found = ident.identify(t, u, tr, y, rate_hz=RATE, f_min=F_MIN, f_max=F_MAX)
    row = {'f': f, 'zeta': zeta}
    if found.modes:
        m = min(found.modes, key=lambda m: abs(m.frequency_hz - f))
        row.update(ours_f_err=abs(m.frequency_hz / f - 1), ours_z_err=abs(m.zeta - zeta),
                   ours_f_std=m.frequency_std_hz / f, found=1,
                   ours_zv=residual_at(design('zv', m.omega_n, m.zeta), f, zeta),
                   ours_ei=residual_at(design('ei', m.omega_n, m.zeta, vtol=0.05, humps=1),
                                       f, zeta))
        rec = ident.recommend(found.modes).recommended
        if rec:
            s = design_modes(rec['shaper'], [rec['omega_n']] + rec['extra_omega_n'],
                             [rec['zeta']] + rec['extra_zeta'], vtol=rec['vtol'],
                             humps=rec['humps'], derivatives=rec['derivatives'])
            row.update(ours_rec=residual_at(s, f, zeta), ours_rec_s=s.duration,
                       ours_rec_type=rec['shaper'])
    else:
        row.update(found=0)
    fk, zk = klipper_style(np.interp(tr - 1 / RATE, t, u), y)
    row.update(base_f_err=abs(fk / f - 1), base_z_err=abs(zk - zeta),
               base_zv=residual_at(design('zv', 2 * math.pi * fk, zk), f, zeta),
               base_ei=residual_at(design('ei', 2 * math.pi * fk, zk, vtol=0.05, humps=1),
                                   f, zeta))
    return row


def _stats(rows, key):
    v = [r[key] for r in rows if key in r]
    return (statistics.median(v), max(v)) if v else (math.nan, math.nan)


def run(quick: bool = False) -> dict:
    """Every cell of noise level x excitation length, printed as a table; returns
    ``{"rows": [...], "cells": [...]}`` (the cells' medians and maxima)."""
    noises = (1e-3, 3e-3) if quick else (1e-4, 1e-3, 3e-3)
    lengths = (10.0,) if quick else (5.0, 10.0, 20.0, 30.0)
    plants = 2 if quick else 4
    rng = np.random.default_rng(12)
    modes = [(float(rng.uniform(2, 20)), float(rng.uniform(0, 0.2))) for _ in range(plants)]
    rows, cells = [], []
    for noise in noises:
        for length in lengths:
            cell_rows = [dict(one(f, z, length, noise, seed), noise=noise, length_s=length)
                         for seed, (f, z) in enumerate(modes)]
            rows.extend(cell_rows)
            cell = {'noise': noise, 'length_s': length, 'plants': plants}
            cell['found'] = sum(r['found'] for r in cell_rows)
            for key in ('ours_f_err', 'base_f_err', 'ours_z_err', 'base_z_err', 'ours_zv',
                        'base_zv', 'ours_ei', 'base_ei', 'ours_rec', 'ours_rec_s'):
                cell[key + '_median'], cell[key + '_max'] = _stats(cell_rows, key)
            cells.append(cell)
    result = {'rows': rows, 'cells': cells}
    print(_table(result))
    return result


def _table(result: dict) -> str:
    """One line per cell: medians / maxima over its plants (ours over the
    plants where a mode was identified: ``found``)."""
    def mm(c, key, scale=100.0, fmt='6.3f'):
        return (f"{scale * c[key + '_median']:{fmt}}/{scale * c[key + '_max']:{fmt}}")
    head = (f"{'noise':>6} {'length':>6} {'found':>5} | {'freq err %':^27} | "
            f"{'zeta err':^27} | {'V at true mode, ZV %':^27} | {'V, EI1 %':^27} | "
            f"{'ours recommended':^18}")
    sub = (f"{'':20}| {'ours':^13} {'baseline':^13} | {'ours':^13} {'baseline':^13} | "
           f"{'ours':^13} {'baseline':^13} | {'ours':^13} {'baseline':^13} | "
           f"{'V % max':>8} {'ms med':>8}")
    lines = [head, sub, '-' * len(head)]
    for c in result['cells']:
        lines.append(
            f"{c['noise']:6.0e} {c['length_s']:5.0f}s {c['found']:2d}/{c['plants']:<2d} | "
            f"{mm(c, 'ours_f_err')} {mm(c, 'base_f_err', fmt='6.2f')} | "
            f"{mm(c, 'ours_z_err', 1.0, '6.4f')} {mm(c, 'base_z_err', 1.0, '6.3f')} | "
            f"{mm(c, 'ours_zv', fmt='6.2f')} {mm(c, 'base_zv', fmt='6.1f')} | "
            f"{mm(c, 'ours_ei', fmt='6.2f')} {mm(c, 'base_ei', fmt='6.1f')} | "
            f"{100 * c['ours_rec_max']:8.2f} {1e3 * c['ours_rec_s_median']:8.1f}")
    lines.append('median/max over the plants; V: residual vibration at the true mode of '
                 'the shaper designed from each estimate')
    return '\n'.join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true', help='a small grid')
    p.add_argument('--json', metavar='FILE', help='also write the result as JSON')
    args = p.parse_args(argv)
    result = run(args.quick)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, default=lambda x: None if x != x else x)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
