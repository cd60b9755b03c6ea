# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Admissible values of the design and rate arguments (pure, no imports).

The one source of these ranges: the design core's argument checks
(:mod:`zshaper_ros.core.design`), the plant's rate check (:mod:`zshaper_ros.core.plant`)
and the nodes' parameter tables (:mod:`zshaper_ros.core.params`) all read them
here, so a range cannot be written twice.  Every range is inclusive.
"""
from __future__ import annotations

import math

__all__ = ['OMEGA_N', 'ZETA', 'VTOL', 'HUMPS', 'DERIVATIVES', 'RATE_HZ', 'check_float',
           'check_int']

#: natural frequency of a mode, rad/s
OMEGA_N = (0.1, 1.0e5)
#: damping ratio of a mode
ZETA = (0.0, 0.99)
#: EI vibration tolerance V (fraction of the unshaped residual vibration)
VTOL = (1.0e-4, 0.99)
#: EI hump count
HUMPS = (1, 16)
#: ZVD order (1 ZVD, 2 ZVDD, ...)
DERIVATIVES = (1, 16)
#: controller (output) rate and plant integration rate, Hz
RATE_HZ = (1.0, 1.0e5)


def check_float(name: str, value, bounds: tuple[float, float]) -> float:
    """
    Return ``value`` as a float checked to be finite and within ``bounds``.

    ``value`` as a float if it is a finite number in ``bounds``, else
    ValueError naming ``name`` and the range.
    """
    lo, hi = bounds
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f'{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}')
    return v


def check_int(name: str, value, bounds: tuple[int, int]) -> int:
    """
    Return ``value`` as an int checked to be whole and within ``bounds``.

    ``value`` as an int if it is a whole number in ``bounds``, else
    ValueError naming ``name`` and the range.
    """
    lo, hi = bounds
    try:
        ok = (not isinstance(value, bool) and float(value).is_integer()
              and lo <= int(value) <= hi)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f'{name} must be an integer in [{lo}, {hi}], got {value!r}')
    return int(value)
