# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
What a design is, as plain data (pure numpy, no ROS).

:func:`design_report` is the one description of a shaper (and its
controller-rate taps): the ``zshaper design --json`` output and the shaper
node's ``~/describe`` answer are both exactly this dictionary.
:func:`sensitivity_curve` is the one sampled sensitivity curve, used by
``zshaper sensitivity`` and by the pictures.
"""
from __future__ import annotations

import math

import numpy as np

from .analysis import insensitivity, residual_vibration
from .design import Shaper
from .realize import design_tolerance, Taps

__all__ = ['design_report', 'sensitivity_curve', 'mean_delay']


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays to Python floats and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


def mean_delay(amplitudes, times) -> float:
    """Return the delay a slow command sees through the shaper: sum A_i t_i (s)."""
    return float(np.dot(np.asarray(amplitudes, float), np.asarray(times, float)))


def design_report(shaper: Shaper, taps: Taps | None = None) -> dict:
    """
    Describe ``shaper`` (and its ``taps``) as a JSON-ready dict.

    Keys: ``shaper`` (name), ``method``, ``spec`` (the request), ``modes``
    (``omega_n`` rad/s, ``frequency_hz``, ``zeta``, ``insensitivity``),
    ``vtol``, ``amplitudes``, ``times`` (s), ``duration`` (s), ``delay_s``
    (mean delay, sum A_i t_i), ``zeros`` (``frequency_hz``, ``omega``,
    ``zeta``, ``multiplicity``), ``zero_frequencies_hz`` (one entry per
    multiplicity), ``insensitivity`` (I(vtol) of the least insensitive mode,
    a fraction of its omega_n; None without modes).  With ``taps`` also
    ``rate_hz``, ``taps`` (the dense FIR, first tap at t = 0),
    ``tap_indices`` and ``tap_values`` (its nonzero taps), ``taps_duration``
    (s), ``taps_delay_s`` and ``taps_residual`` (the largest residual
    vibration of the taps at a designed zero).
    """
    vtol = design_tolerance(shaper)
    modes = []
    for m in shaper.modes:
        modes.append({
            'omega_n': m.omega_n, 'frequency_hz': m.frequency_hz, 'zeta': m.zeta,
            'insensitivity': insensitivity(shaper.amplitudes, shaper.times, m.omega_n, m.zeta,
                                           vtol=vtol),
        })
    out = {
        'shaper': shaper.spec.get('shaper', 'none'),
        'method': shaper.method,
        'spec': shaper.spec,
        'modes': modes,
        'vtol': vtol,
        'amplitudes': shaper.amplitudes,
        'times': shaper.times,
        'duration': shaper.duration,
        'delay_s': mean_delay(shaper.amplitudes, shaper.times),
        'zeros': [{'frequency_hz': z.frequency_hz, 'omega': z.omega, 'zeta': z.zeta,
                   'multiplicity': z.multiplicity} for z in shaper.zeros],
        'zero_frequencies_hz': shaper.zero_frequencies_hz,
        'insensitivity': min((m['insensitivity'] for m in modes), default=None),
    }
    if taps is not None:
        out.update({
            'rate_hz': taps.rate_hz,
            'taps': taps.taps,
            'tap_indices': taps.indices,
            'tap_values': taps.values,
            'taps_duration': taps.duration,
            'taps_delay_s': mean_delay(taps.values, taps.times),
            'taps_residual': max((float(taps.vibration(z.omega, z.zeta)) for z in shaper.zeros),
                                 default=0.0),
        })
    return _plain(out)


def _nearest_zeta(shaper: Shaper, omega: np.ndarray) -> np.ndarray:
    """Damping ratio of the mode nearest (in log frequency) to each omega."""
    if not shaper.modes:
        return np.zeros_like(omega)
    w = np.array([m.omega_n for m in shaper.modes])
    z = np.array([m.zeta for m in shaper.modes])
    with np.errstate(divide='ignore'):
        d = np.abs(np.log(np.maximum(omega, 1e-300))[:, None] - np.log(w)[None, :])
    return z[np.argmin(d, axis=1)]


def sensitivity_curve(shaper: Shaper, taps: Taps | None = None, f_min: float = 0.0,
                      f_max: float | None = None, points: int = 401) -> dict:
    """
    Sample the sensitivity curve of the design over a frequency range.

    The sensitivity curve sampled at ``points`` frequencies from ``f_min``
    to ``f_max`` Hz (default twice the highest mode, or 10 Hz without one).

    Returns ``frequency_hz``, ``zeta`` (each point is evaluated with the
    damping of the nearest mode), ``V`` (the continuous design) and, with
    ``taps``, ``V_taps`` (the taps' own curve), as numpy arrays.
    """
    top = max((m.frequency_hz for m in shaper.modes), default=5.0)
    f_max = 2.0 * top if f_max is None else float(f_max)
    f_min = float(f_min)
    points = int(points)
    if not (math.isfinite(f_min) and f_min >= 0.0):
        raise ValueError(f'the lowest frequency must be a finite number >= 0, got {f_min!r}')
    if not (math.isfinite(f_max) and f_max > f_min):
        raise ValueError(f'the highest frequency must be finite and above {f_min:g} Hz, '
                         f'got {f_max!r}')
    if points < 2:
        raise ValueError(f'points must be an integer >= 2, got {points!r}')
    f = np.linspace(f_min, f_max, points)
    omega = 2.0 * math.pi * f
    zeta = _nearest_zeta(shaper, omega)
    out = {'frequency_hz': f, 'zeta': zeta, 'V': np.empty(points)}
    if taps is not None:
        out['V_taps'] = np.empty(points)
    for z in np.unique(zeta):
        sel = zeta == z
        out['V'][sel] = residual_vibration(shaper.amplitudes, shaper.times, omega[sel], z)
        if taps is not None:
            out['V_taps'][sel] = taps.vibration(omega[sel], z)
    return out
