# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Analysis of impulse trains and tap sequences (pure numpy, no ROS).

The residual vibration of an impulse train on a mode (omega, zeta) is the
paper's eq. (1): the amplitude of the oscillation left after the last impulse,
relative to an unshaped step.  A controller-rate tap sequence h_k is the same
thing with impulses at t_k = k / rate.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['residual_vibration', 'uniform_vibration', 'product_vibration', 'taps_vibration',
           'sensitivity', 'insensitivity', 'insensitivity_band', 'geometric_rows']

_DOUBLING = 2048   # tables from this many entries up are filled by doubling


def geometric_rows(first, ratio, count: int) -> np.ndarray:
    """
    Return the complex table whose row m is ``first * ratio**m``, m < ``count``.

    ``ratio`` is an array, ``first`` an array of its length or a scalar.
    Large tables are filled by doubling (rows n..2n-1 are rows 0..n-1 times
    ratio^n): a few vectorized products instead of numpy's scalar running
    product, with log2(count) roundings per entry instead of count.
    """
    rows = np.empty((count, len(ratio)), complex)
    rows[0] = first
    if count * len(ratio) < _DOUBLING:
        if count > 1:
            rows[1:] = ratio
            rows.cumprod(axis=0, out=rows)
        return rows
    n, p = 1, ratio
    while n < count:
        m = min(n, count - n)
        np.multiply(rows[:m], p, out=rows[n:n + m])
        n += m
        if n < count:
            p = p * p
    return rows


def residual_vibration(amplitudes, times, omega, zeta: float = 0.0) -> np.ndarray:
    """
    V(omega, zeta) of an impulse train, the paper's eq. (1).

        V = |sum_i A_i exp(-zeta omega (t_n - t_i)) exp(j omega sqrt(1-zeta^2) t_i)|

    Parameters
    ----------
    amplitudes, times : array_like
        The impulses: amplitudes (summing to 1 for a shaper) at times (s),
        1-D, of equal nonzero length, the last the latest.
    omega : float or array_like
        Frequency of the mode, rad/s.
    zeta : float
        Damping ratio of the mode, in [0, 1).

    Returns
    -------
    numpy.ndarray
        V, of the shape of ``omega``: the amplitude of the residual
        oscillation relative to that of an unshaped step (1: no reduction).

    Examples
    --------
    Two halves half a period apart (ZV) cancel the mode; at twice its
    frequency they add up.

    >>> import math
    >>> w = 2 * math.pi * 4.0
    >>> V = residual_vibration([0.5, 0.5], [0.0, 0.125], [w, 2 * w])
    >>> [round(float(v), 12) for v in V]
    [0.0, 1.0]

    """
    A = np.asarray(amplitudes, dtype=float)
    t = np.asarray(times, dtype=float)
    if A.ndim != 1 or A.shape != t.shape or A.size == 0:
        raise ValueError(f'amplitudes and times must be 1-D of equal nonzero length, '
                         f'got {A.shape} and {t.shape}')
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f'zeta must be in [0, 1), got {zeta!r}')
    w = np.asarray(omega, dtype=float)
    wd = w * np.sqrt(1.0 - zeta ** 2)
    # e^{-zeta w (tn - ti)} keeps the exponent bounded
    decay = np.exp(-zeta * w[..., None] * (t[-1] - t))
    phase = np.exp(1j * wd[..., None] * t)
    return np.abs(np.sum(A * decay * phase, axis=-1))


def uniform_vibration(amplitudes, times, omega0: float, step: float, count: int,
                      zeta: float = 0.0) -> np.ndarray:
    """
    Evaluate :func:`residual_vibration` on a uniform frequency grid, cheaply.

    :func:`residual_vibration` on the uniform grid ``omega0 + m step``,
    m < ``count`` (the same numbers, to rounding), at a fraction of the cost.

    exp(c w t) with c = zeta + j sqrt(1 - zeta^2) is exp(c w_b t) times
    exp(c step t)^m inside a block of the grid, so the whole grid is one
    complex matrix product of a (block x impulses) table of powers with the
    amplitudes weighted at each block's start; both tables are running
    products of one row of exponentials (one exponential per impulse and
    table, instead of one per impulse and grid point).
    """
    return product_vibration([(amplitudes, times)], omega0, step, count, zeta)


def product_vibration(trains, omega0: float, step: float, count: int,
                      zeta: float = 0.0) -> np.ndarray:
    """
    Return V of the convolution of several impulse trains on one uniform grid.

    The product of :func:`uniform_vibration` of several impulse trains
    ``[(amplitudes, times), ...]`` on the same grid: V of their convolution
    (V of a product is the product of the parts' V), with the tables of all
    trains made at once.
    """
    if count <= 0:
        return np.zeros(0)
    if len(trains) == 1:
        A, t = (np.asarray(x, dtype=float) for x in trains[0])
        trains = ((A, t),)
    else:
        trains = [(np.asarray(A, dtype=float), np.asarray(t, dtype=float)) for A, t in trains]
        A = np.concatenate([a for a, _ in trains])
        t = np.concatenate([tt for _, tt in trains])
    c = complex(zeta, math.sqrt(1.0 - zeta * zeta))
    block = min(int(count), 64)
    n_blocks = -(-int(count) // block)
    powers = geometric_rows(1.0, np.exp((c * step) * t), block)       # exp(c m step t)
    weights = geometric_rows(A * np.exp((c * omega0) * t),              # A exp(c w_b t)
                             np.exp((c * (block * step)) * t), n_blocks)
    decay = zeta != 0.0
    zw = -zeta * (omega0 + np.arange(count) * step) if decay else None
    out = None
    lo = 0
    for _, tt in trains:
        hi = lo + len(tt)
        if len(trains) == 1:
            S = (powers @ weights.T).T.ravel()[:count]
        else:
            S = (powers[:, lo:hi] @ weights[:, lo:hi].T).T.ravel()[:count]
        V = np.abs(S)
        if decay:
            V *= np.exp(zw * tt[-1])
        out = V if out is None else out * V
        lo = hi
    return out


def taps_vibration(taps, rate_hz: float, omega, zeta: float = 0.0) -> np.ndarray:
    """
    V(omega, zeta) of a controller-rate FIR (tap k at t = k / rate_hz).

    Parameters
    ----------
    taps : array_like
        The FIR taps, first at t = 0.
    rate_hz : float
        The controller rate, Hz.
    omega, zeta
        The mode, as in :func:`residual_vibration`.

    Returns
    -------
    numpy.ndarray
        V, of the shape of ``omega``.

    Examples
    --------
    >>> import math
    >>> round(float(taps_vibration([0.5, 0.0, 0.5], 8.0, 2 * math.pi * 2.0)), 12)
    0.0

    """
    h = np.asarray(taps, dtype=float)
    return residual_vibration(h, np.arange(len(h)) / float(rate_hz), omega, zeta)


def sensitivity(amplitudes, times, omega_n: float, zeta: float = 0.0,
                lo: float = 0.0, hi: float = 2.0, n: int = 801):
    """
    Sensitivity curve: V over a range of frequencies around omega_n.

    Parameters
    ----------
    amplitudes, times : array_like
        The impulses, as in :func:`residual_vibration`.
    omega_n : float
        The design frequency, rad/s: the curve's unit of frequency.
    zeta : float
        Damping ratio of the modes evaluated.
    lo, hi : float
        The range, as omega / omega_n (0 <= lo < hi).
    n : int
        Number of points (>= 2).

    Returns
    -------
    ratios : numpy.ndarray
        omega / omega_n, ``n`` evenly spaced points over [lo, hi].
    V : numpy.ndarray
        The residual vibration at each.

    Examples
    --------
    >>> import math
    >>> r, V = sensitivity([0.5, 0.5], [0.0, 0.125], 2 * math.pi * 4.0, n=5)
    >>> r.tolist(), [round(float(v), 6) for v in V]
    ([0.0, 0.5, 1.0, 1.5, 2.0], [1.0, 0.707107, 0.0, 0.707107, 1.0])

    """
    if not (0.0 <= lo < hi) or int(n) < 2:
        raise ValueError(f'need 0 <= lo < hi and n >= 2, got lo={lo!r}, hi={hi!r}, n={n!r}')
    r = np.linspace(lo, hi, int(n))
    return r, residual_vibration(amplitudes, times, r * omega_n, zeta)


def _bisect(V, a: float, b: float, level: float) -> float:
    """Return the crossing of ``level`` between a (V <= level) and b (V > level), to 1e-12."""
    while abs(b - a) > 1e-12:
        m = 0.5 * (a + b)
        if V(m) > level:
            b = m
        else:
            a = m
    return float(a)


def _band_edge(V, start: float, stop: float, level: float, resolution: float,
               grid=None) -> float:
    """
    Return the end of the stretch from ``start`` towards ``stop`` where V <= level.

    Scanning from ``start`` (inside: V <= level) towards ``stop``, the last
    point of the contiguous stretch where V <= level, or ``stop`` if V never
    exceeds ``level`` on the way.  ``grid(first, step, n)``, if given, is V
    on a uniform run of ratios (faster than ``V`` on the same points).
    """
    span = abs(stop - start)
    r = start + np.sign(stop - start) * np.arange(0.0, span + resolution, resolution)
    r = r[(r > 0) & (np.abs(r - start) <= span)]
    # scanned outward in growing chunks: the first point above the level is
    # the same, without evaluating the far side of a narrow band
    step = float(np.sign(stop - start) * resolution)
    i, chunk = 0, 1024
    while i < len(r):
        n = min(chunk, len(r) - i)
        values = V(r[i:i + n]) if grid is None else grid(float(r[i]), step, n)
        above = np.flatnonzero(values > level)
        if len(above):
            j = i + int(above[0])
            return _bisect(V, r[j - 1], r[j], level)
        i, chunk = i + chunk, 2 * chunk
    return float(r[-1])


def insensitivity_band(amplitudes, times, omega_n: float, zeta: float = 0.0,
                       vtol: float = 0.05, strict: bool = True, resolution: float = 1e-4,
                       max_ratio: float = 5.0) -> tuple[float, float] | None:
    """
    Return the band (lo, hi), as omega / omega_n, whose width is :func:`insensitivity`.

    Parameters
    ----------
    amplitudes, times, omega_n, zeta, vtol, strict, resolution, max_ratio
        As in :func:`insensitivity`.

    Returns
    -------
    tuple of float or None
        ``(lo, hi)``; None if there is no band (V(omega_n) above the
        tolerance).

    Examples
    --------
    ZV keeps V under 5 % within about +-3.2 % of omega_n (undamped, V at
    ratio r is |cos(pi r / 2)|).

    >>> import math
    >>> lo, hi = insensitivity_band([0.5, 0.5], [0.0, 0.125], 2 * math.pi * 4.0)
    >>> round(lo, 6), round(hi, 6)
    (0.968156, 1.031844)
    >>> round(math.cos(math.pi * lo / 2), 9)
    0.05

    """
    A, t = np.asarray(amplitudes, float), np.asarray(times, float)
    vtol = vtol * (1.0 + 1e-9)  # a hump designed to equal vtol counts as inside

    def V(r):
        return residual_vibration(A, t, np.asarray(r) * omega_n, zeta)

    def grid(r0, dr, n):
        return uniform_vibration(A, t, r0 * omega_n, dr * omega_n, n, zeta)

    if strict:
        if V(1.0) > vtol:
            return None
        return (_band_edge(V, 1.0, 0.0, vtol, resolution, grid),
                _band_edge(V, 1.0, max_ratio, vtol, resolution, grid))
    # not strict: the outermost points with V <= vtol inside the contiguous
    # band around omega_n where V <= 2 vtol
    ceiling = 2.0 * vtol
    if V(1.0) > ceiling:
        return None
    outer = (_band_edge(V, 1.0, 0.0, ceiling, resolution, grid),
             _band_edge(V, 1.0, max_ratio, ceiling, resolution, grid))
    r = np.arange(outer[0], outer[1], resolution)
    inside = r[V(r) <= vtol]
    if len(inside) == 0:
        return None
    lo, hi = float(inside[0]), float(inside[-1])
    if lo - resolution > outer[0]:
        lo = _bisect(V, lo, lo - resolution, vtol)
    if hi + resolution < outer[1]:
        hi = _bisect(V, hi, hi + resolution, vtol)
    return lo, hi


def insensitivity(amplitudes, times, omega_n: float, zeta: float = 0.0,
                  vtol: float = 0.05, strict: bool = True, resolution: float = 1e-4,
                  max_ratio: float = 5.0) -> float:
    """
    Return the insensitivity I(V), the relative width of the band where V <= ``vtol``.

    I(V): width, as a fraction of omega_n, of the band around omega_n
    where the residual vibration stays at or below ``vtol``.

    Parameters
    ----------
    amplitudes, times : array_like
        The impulses, as in :func:`residual_vibration`.
    omega_n : float
        The design frequency, rad/s.
    zeta : float
        Damping ratio of the modes evaluated.
    vtol : float
        The tolerance V.
    strict : bool
        True (the default): the contiguous band around omega_n where no
        point has V above ``vtol`` (a relative 1e-9 allows for rounding of
        humps designed to equal ``vtol``); 0 if V(omega_n) > vtol.  False:
        the span between the outermost frequencies with V <= vtol inside the
        contiguous band where V <= 2 vtol, i.e. in-band humps that overshoot
        the tolerance by less than a factor 2 are not counted against it.
    resolution : float
        Grid step of the edge search, as a fraction of omega_n; edges are
        then bisected.
    max_ratio : float
        The band is searched within (0, ``max_ratio``] * omega_n (a heavily
        damped mode can keep V below the tolerance at every higher
        frequency: the upper edge is then ``max_ratio``).

    Returns
    -------
    float
        hi - lo of :func:`insensitivity_band`, 0 if there is no band.

    Examples
    --------
    ZVD's curve is cos(pi r / 2)^2, flat at omega_n: a wider band than ZV's.

    >>> import math
    >>> w = 2 * math.pi * 4.0
    >>> round(insensitivity([0.5, 0.5], [0.0, 0.125], w), 4)
    0.0637
    >>> round(insensitivity([0.25, 0.5, 0.25], [0.0, 0.125, 0.25], w), 4)
    0.2871

    """
    band = insensitivity_band(amplitudes, times, omega_n, zeta, vtol, strict, resolution,
                              max_ratio)
    return 0.0 if band is None else float(band[1] - band[0])
