# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Reference shapers solved in the time domain with scipy.optimize.

This is the independent oracle the design tests and the design benchmark
share: the classic constraint equations (the paper's eq. 2-6 and 11-12,
Singhose's EI constraints) written out term by term with cos/sin sums and
solved numerically, without any z-domain reasoning, for omega_n = 1 (times in
units of 1/omega_n).  :func:`zvd_timedomain`: n+2 impulses, V and its first n
derivatives in omega vanish at omega_n (n = 0 is ZV).  :func:`ei_timedomain`:
H+2 impulses, H+1 zero-vibration frequencies, H humps of height V with zero
slope, centred on omega_n (for odd H the middle hump is at omega_n, for even H
the middle zero).  Both return :class:`Solution` (amplitudes, times, zero and
hump frequencies, and whether the solve converged).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import least_squares


@dataclass(frozen=True)
class Solution:
    amplitudes: np.ndarray
    times: np.ndarray
    zeros: np.ndarray      # zero-vibration frequencies (omega / omega_n)
    humps: np.ndarray      # hump frequencies (omega / omega_n)
    converged: bool
    max_residual: float

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def _sums(A, t, w, zeta, k=0):
    """(C, S): sum A_i t_i^k e^{zeta w t_i} (cos, sin)(w sqrt(1-zeta^2) t_i)."""
    wd = w * math.sqrt(1.0 - zeta ** 2)
    g = A * t ** k * np.exp(np.clip(zeta * w * (t - t[-1]), -700.0, 50.0))
    return float(np.sum(g * np.cos(wd * t))), float(np.sum(g * np.sin(wd * t)))


def vibration(A, t, w, zeta):
    """Return the paper's eq. (1) at one frequency w (rad/s, omega_n = 1)."""
    c, s = _sums(A, t, w, zeta)
    return math.hypot(c, s)


def _slope(A, t, w, zeta, h=1e-6):
    """Return d V^2 / d w by central difference."""
    return (vibration(A, t, w + h, zeta) ** 2 - vibration(A, t, w - h, zeta) ** 2) / (2 * h)


# --------------------------------------------------------------------------
# ZV / ZVD^n

def zvd_timedomain(zeta: float, derivatives: int) -> Solution:
    """ZV (``derivatives`` = 0) or ZVD^n solved from eq. (2)-(6)."""
    n = derivatives
    N = n + 2
    wd = math.sqrt(1.0 - zeta ** 2)

    def unpack(x):
        return x[:N], np.concatenate(([0.0], x[N:]))

    def residuals(x):
        A, t = unpack(x)
        r = [A.sum() - 1.0]
        for k in range(n + 1):
            r.extend(_sums(A, t, 1.0, zeta, k))
        return np.array(r)

    # seed: equal amplitudes, impulses a little off the half-period grid
    x0 = np.concatenate((np.full(N, 1.0 / N), 1.1 * math.pi / wd * np.arange(1, N)))
    sol = least_squares(residuals, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15, method='lm')
    A, t = unpack(sol.x)
    res = float(np.max(np.abs(residuals(sol.x))))
    return Solution(A, t, np.array([1.0]), np.array([]), bool(res < 1e-10), res)


# --------------------------------------------------------------------------
# EI with H humps

def _free_indices(humps):
    """Which zero and hump frequencies are unknowns (the centred one is 1)."""
    zi = [k for k in range(humps + 1) if not (humps % 2 == 0 and k == humps // 2)]
    hi = [k for k in range(humps) if not (humps % 2 == 1 and k == (humps - 1) // 2)]
    return zi, hi


def _ei_unpack(x, humps):
    N = humps + 2
    zi, hi = _free_indices(humps)
    A = x[:N]
    t = np.concatenate(([0.0], x[N:2 * N - 1]))
    z = np.ones(humps + 1)
    h = np.ones(humps)
    z[zi] = x[2 * N - 1:2 * N - 1 + len(zi)]
    h[hi] = x[2 * N - 1 + len(zi):]
    return A, t, z, h


def _ei_residuals(x, zeta, vtol, humps):
    A, t, z, h = _ei_unpack(x, humps)
    r = [A.sum() - 1.0]
    for w in z:
        r.extend(_sums(A, t, w, zeta))
    for w in h:
        r.append(vibration(A, t, w, zeta) ** 2 - vtol ** 2)
        r.append(_slope(A, t, w, zeta))
    return np.array(r)


def _ei_solve(x0, zeta, vtol, humps):
    sol = least_squares(_ei_residuals, x0, args=(zeta, vtol, humps), method='lm',
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=4000)
    return sol.x, float(np.max(np.abs(_ei_residuals(sol.x, zeta, vtol, humps))))


def _generic_seed(vtol, humps, widen=1.0):
    """
    Return a crude undamped start for the time-domain EI solve.

    A crude undamped start: zeros and humps spread evenly over a guessed
    band, the half-period grid, and the amplitudes of the train whose
    undamped sum vanishes at those evenly spread zeros (not equal-ripple:
    the solve has to find the ripple).
    """
    N = humps + 2
    half = min(0.9, widen * 0.15 * humps ** 0.8 * (vtol / 0.05) ** 0.25)
    freqs = np.linspace(1.0 - half, 1.0 + half, 2 * humps + 1)
    A = np.real(np.poly(np.exp(1j * math.pi * freqs[0::2])))
    A = A / A.sum()
    t = math.pi * np.arange(1, N)
    zi, hi = _free_indices(humps)
    return np.concatenate((A, t, freqs[0::2][zi], freqs[1::2][hi]))


def _ok(x, res, humps):
    A, t, z, h = _ei_unpack(x, humps)
    inter = np.empty(2 * humps + 1)
    inter[0::2], inter[1::2] = z, h
    return (res < 1e-10 and np.all(A >= -1e-12) and np.all(np.diff(t) > 0)
            and np.all(np.diff(inter) > 0) and inter[0] > 0)


def placement_seed(zeta: float, vtol: float, humps: int) -> dict:
    """
    Return the paper's z-domain placement as a ``seed`` for :func:`ei_timedomain`.

    The paper's z-domain placement (eq. 13 for every pair: each zero
    R e^{j pi r} at the pole's radius R, on the half-period grid), built
    here from the undamped zero ratios, as a ``seed`` for
    :func:`ei_timedomain` (omega_n = 1).  The humps are started at the
    undamped Chebyshev extrema.
    """
    from zshaper_ros.core.design import ei_hump_ratios, ei_zero_ratios
    zeros = ei_zero_ratios(vtol, humps)
    R = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))
    A = np.real(np.poly(R * np.exp(1j * math.pi * zeros)))
    return {'amplitudes': A / A.sum(),
            'times': math.pi / math.sqrt(1.0 - zeta ** 2) * np.arange(len(A)),
            'zeros': zeros, 'humps': ei_hump_ratios(vtol, humps)}


def ei_timedomain(zeta: float, vtol: float, humps: int, seed: dict | None = None,
                  steps: int | None = None) -> Solution:
    """
    Singhose's EI constraints solved to convergence for (zeta, vtol, humps).

    ``seed`` (``amplitudes``, ``times``, ``zeros``, ``humps`` for omega_n = 1)
    starts one solve directly at ``zeta``.  Without it the solve starts from a
    crude undamped guess and follows zeta from 0 in ``steps`` continuation
    steps (default: one per 0.05 of damping).
    """
    zi, hi = _free_indices(humps)
    if seed is not None:
        x0 = np.concatenate((seed['amplitudes'], seed['times'][1:],
                             np.asarray(seed['zeros'])[zi], np.asarray(seed['humps'])[hi]))
        path = [zeta]
    else:
        # the undamped solve, from a few crude starts until one converges
        for widen in (1.0, 0.8, 1.25, 0.65, 1.5):
            x0, res = _ei_solve(_generic_seed(vtol, humps, widen), 0.0, vtol, humps)
            if _ok(x0, res, humps):
                break
        steps = steps if steps is not None else max(1, math.ceil(zeta / 0.05))
        path = [zeta * (k + 1) / steps for k in range(steps)] if zeta > 0 else []
    x, res = x0, (res if seed is None else math.inf)
    for z in path:
        x, res = _ei_solve(x, z, vtol, humps)
    A, t, zf, hf = _ei_unpack(x, humps)
    return Solution(A, t, zf, hf, bool(_ok(x, res, humps)), res)
