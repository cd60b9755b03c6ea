# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Input shaper design by z-domain zero placement (pure numpy, no ROS).

Every shaper is an impulse train: amplitudes ``A_i`` at times ``t_i`` (first at
t = 0, sum of amplitudes 1).  On the grid of half a damped period the train is
the polynomial ``H(z) = sum A_i z^-i``, and placing its zeros designs the shaper:
ZV and ZVD^n (exact for any damping), EI (equal-ripple, exact undamped; damped,
refined by :mod:`zshaper_ros.core.damped_ei` with the placement as fallback).

Each shaper is a small function returning a :class:`Shaper`; :data:`SHAPERS`
is the one table of them, :func:`design` validates and dispatches.  Analysis
(residual vibration, sensitivity, insensitivity) lives in
:mod:`zshaper_ros.core.analysis`; realization at a controller rate in
:mod:`zshaper_ros.core.realize`.  doc/design.md explains the mathematics.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
import math
from typing import Callable, Sequence

import numpy as np

from . import damped_ei

from . import limits

__all__ = [
    'Mode', 'Zero', 'Shaper', 'SHAPERS', 'SHAPER_NAMES',
    'zv', 'zvd', 'ei', 'identity', 'convolve', 'design', 'design_modes',
    'half_period', 'ei_zero_ratios', 'ei_hump_ratios',
]


@dataclass(frozen=True)
class Mode:
    """A vibration mode: natural frequency ``omega_n`` (rad/s) and damping ratio."""

    omega_n: float
    zeta: float = 0.0

    @property
    def frequency_hz(self) -> float:
        return self.omega_n / (2.0 * math.pi)


@dataclass(frozen=True)
class Zero:
    """
    A zero the shaper places: V is nil for the mode (``omega`` rad/s, ``zeta``).

    ``multiplicity`` > 1 also flattens V there.
    """

    omega: float
    zeta: float = 0.0
    multiplicity: int = 1

    @property
    def frequency_hz(self) -> float:
        return self.omega / (2.0 * math.pi)

    def pole(self) -> complex:
        """Return the continuous-time pole ``s`` whose response the zero cancels."""
        return complex(-self.zeta * self.omega, self.omega * math.sqrt(1.0 - self.zeta ** 2))


@dataclass(frozen=True)
class Shaper:
    """
    An impulse train and what it was designed for.

    ``amplitudes`` and ``times`` (s) are float arrays of equal length,
    ``times[0] == 0``, increasing, amplitudes nonnegative and summing to 1.
    ``zeros`` are modes for which the train's residual vibration is exactly
    nil (used by realization to keep them exact); ``modes`` the modes
    designed for; ``spec`` the request (shaper name and parameters), for
    reports; ``method`` how the train was obtained: "closed form",
    "refined" (damped EI, Newton-refined), "placement" (damped EI, the
    z-domain placement alone), "product" (several modes), "identity".
    """

    amplitudes: np.ndarray
    times: np.ndarray
    zeros: tuple[Zero, ...]
    modes: tuple[Mode, ...]
    spec: dict = field(default_factory=dict)
    method: str = 'closed form'

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def zero_frequencies_hz(self) -> list[float]:
        """Zero frequencies in Hz, each listed once per multiplicity, sorted."""
        out = []
        for z in self.zeros:
            out.extend([z.frequency_hz] * z.multiplicity)
        return sorted(out)

    def __len__(self) -> int:
        return len(self.amplitudes)

    @cached_property
    def poles(self) -> np.ndarray:
        """Return the continuous-time poles of :attr:`zeros` (:meth:`Zero.pole`), one each."""
        return np.array([z.pole() for z in self.zeros], dtype=complex)


# --------------------------------------------------------------------------
# validation

def check_positive_finite(name: str, value: float) -> float:
    """``value`` as a float, or ValueError naming ``name`` if not finite and > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a finite number > 0, got {value!r}') from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
    return v


def _check_omega(omega_n: float) -> float:
    return limits.check_float('omega_n', omega_n, limits.OMEGA_N)


def _check_zeta(zeta: float) -> float:
    return limits.check_float('zeta', zeta, limits.ZETA)


def _check_vtol(vtol: float) -> float:
    return limits.check_float('vtol', vtol, limits.VTOL)


def _check_count(name: str, value: int) -> int:
    return limits.check_int(name, value, getattr(limits, name.upper()))


# --------------------------------------------------------------------------
# the z-domain building blocks

def half_period(omega_n: float, zeta: float) -> float:
    """Impulse spacing T: half a damped period of the mode (eq. 8)."""
    return math.pi / (omega_n * math.sqrt(1.0 - zeta ** 2))


def _pole_radius(zeta: float) -> float:
    """|p| on the half-period grid: exp(-zeta pi / sqrt(1 - zeta^2))."""
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))


def _symmetric_train(ratios: np.ndarray, R: float) -> np.ndarray:
    """
    Return the amplitudes of a train whose zeros lie at ``ratios`` symmetric about 1.

    Impulse amplitudes (unity DC gain) of H(z) with zeros R e^{j pi r}
    for ``ratios`` r symmetric about 1 (r and 2 - r form a conjugate pair;
    a lone r = 1 is the real zero -R).

    Each pair is the real quadratic 1 - 2 R cos(pi r) z^-1 + R^2 z^-2 of the
    paper's eq. (13); multiplying them out needs no root finding.
    """
    coeffs = np.ones(1)
    m = len(ratios)
    for r in ratios[: m // 2]:
        coeffs = np.convolve(coeffs, (1.0, -2.0 * R * math.cos(math.pi * r), R * R))
    if m % 2:
        coeffs = np.convolve(coeffs, (1.0, R))
    return coeffs / coeffs.sum()


def _shaper(amps, times, zeros, mode, spec, method) -> Shaper:
    amps = np.asarray(amps, dtype=float)
    amps = np.where(np.abs(amps) < 1e-15, 0.0, amps)
    return Shaper(amps, np.asarray(times, dtype=float), tuple(zeros), (mode,), dict(spec),
                  method)


def _grid_zero(ratio: float, omega_n: float, zeta: float) -> Zero:
    """
    Return the zero R e^{j pi ratio} of the half-period grid as a mode.

    Its continuous pole is s = -zeta omega_n + j ratio omega_n sqrt(1-zeta^2),
    so it cancels the mode of frequency |s| and damping zeta omega_n / |s|
    (the design mode itself for ratio = 1, exactly ratio * omega_n undamped).
    """
    w = omega_n * math.sqrt(zeta ** 2 + ratio ** 2 * (1.0 - zeta ** 2))
    return Zero(w, zeta * omega_n / w)


# --------------------------------------------------------------------------
# the shapers

def identity() -> Shaper:
    """No shaping: one impulse of 1 at t = 0."""
    return Shaper(np.ones(1), np.zeros(1), (), (), {'shaper': 'none'}, 'identity')


def _zero_repeated(omega_n: float, zeta: float, n: int) -> Shaper:
    """
    Place n + 1 zeros on the mode's pole -R (the ZVD^n amplitudes).

    n + 1 zeros on the mode's pole -R: A_i = C(n+1, i) K^i / (1 + K)^(n+1).
    """
    K = _pole_radius(zeta)
    m = n + 1
    scale = (1.0 + K) ** -m
    amps = np.array([math.comb(m, i) * K ** i * scale for i in range(m + 1)])
    spec = {'shaper': 'zvd' if n else 'zv', 'omega_n': omega_n, 'zeta': zeta}
    if n:
        spec['derivatives'] = n
    return Shaper(amps, half_period(omega_n, zeta) * np.arange(m + 1.0),
                  (Zero(omega_n, zeta, m),), (Mode(omega_n, zeta),), spec, 'closed form')


def zv(omega_n: float, zeta: float = 0.0) -> Shaper:
    """Zero Vibration: one zero on the mode's pole (eq. 9-10)."""
    return _zero_repeated(_check_omega(omega_n), _check_zeta(zeta), 0)


def zvd(omega_n: float, zeta: float = 0.0, derivatives: int = 1) -> Shaper:
    """
    ZV with the zero repeated: ``derivatives`` = 1 is ZVD, 2 ZVDD, ...

    The zero of multiplicity n + 1 makes V and its first n derivatives in
    omega vanish at omega_n, for any damping; duration (n + 1) T.
    """
    return _zero_repeated(_check_omega(omega_n), _check_zeta(zeta),
                          _check_count('derivatives', derivatives))


def _chebyshev_x0(vtol: float, humps: int) -> float:
    return math.cosh(math.acosh(1.0 / vtol) / (humps + 1))


def ei_zero_ratios(vtol: float, humps: int) -> np.ndarray:
    """
    Zero frequencies of the undamped equal-hump EI shaper, as omega/omega_n.

    The EI shaper with H humps is the Dolph-Chebyshev window of length H + 2
    with side-lobe level ``vtol``: with N = H + 1 and
    x0 = cosh(arccosh(1/vtol)/N), its zeros lie where
    cos(theta/2) = cos((2k-1) pi / (2N)) / x0, theta = pi omega / omega_n.
    """
    N = humps + 1
    k = np.arange(1, N + 1)
    r = 2.0 / math.pi * np.arccos(np.cos((2 * k - 1) * (math.pi / (2 * N)))
                                  / _chebyshev_x0(vtol, humps))
    if N % 2:
        r[N // 2] = 1.0  # even hump count: the zero on the pole, exactly
    return r


def ei_hump_ratios(vtol: float, humps: int) -> np.ndarray:
    """
    Return where the undamped EI shaper's humps peak, as omega / omega_n.

    Where the undamped EI shaper's humps peak (at exactly ``vtol``), as
    omega/omega_n: the Chebyshev extrema cos(theta/2) = cos(k pi / N) / x0.
    """
    N = humps + 1
    k = np.arange(1, N)
    r = 2.0 / math.pi * np.arccos(np.cos(k * (math.pi / N)) / _chebyshev_x0(vtol, humps))
    if N % 2 == 0:
        r[N // 2 - 1] = 1.0  # odd hump count: the middle hump at omega_n, exactly
    return r


def ei(omega_n: float, zeta: float = 0.0, vtol: float = 0.05, humps: int = 1) -> Shaper:
    """
    Make the Extra-Insensitive shaper with ``humps`` humps of height ``vtol``.

    Extra-Insensitive shaper: ``humps`` + 2 impulses, ``humps`` + 1 zeros
    around omega_n, ``humps`` humps of height ``vtol`` between them.

    Undamped: the closed form of :func:`ei_zero_ratios` on the half-period
    grid, exact (``method`` "closed form").

    Damped: the z-domain placement (every zero at the pole's radius R, the
    paper's eq. 13) is the seed of a Newton solve of the time-domain EI
    constraints (:func:`zshaper_ros.core.damped_ei.refine`): zero vibration of
    the mode's damping at each zero frequency, every hump equal to ``vtol`` with zero slope, the
    middle hump (odd ``humps``) or the middle zero (even) at omega_n.  The
    refined shaper (``method`` "refined") is accepted only if it is valid:
    nonnegative amplitudes, increasing times, zeros and humps interleaved and
    no point between the outer zeros above ``vtol``
    (:func:`zshaper_ros.core.damped_ei.is_valid`).  Otherwise the
    placement is returned (``method`` "placement"), whose zeros are reported
    as the modes they truly cancel (:func:`_grid_zero`).

    Why the centring: every other constraint is invariant under scaling the
    times, which moves the band along omega and widens it as the shaper
    shortens.  A "wider" band at the same hump count is the same shaper
    moved off-centre; the centred solution is the one whose band is around
    omega_n.  The placement alone is longer and, normalized to unity DC
    gain, leaves its humps below ``vtol`` (V(omega_n) = 4.2 % for a 5 %
    one-hump EI at zeta = 0.05, 2.4 % at 0.2), so its band is narrower.
    """
    omega_n = _check_omega(omega_n)
    zeta = _check_zeta(zeta)
    vtol = _check_vtol(vtol)
    humps = _check_count('humps', humps)
    spec = {'shaper': 'ei', 'omega_n': omega_n, 'zeta': zeta, 'vtol': vtol, 'humps': humps}
    mode = Mode(omega_n, zeta)
    ratios = ei_zero_ratios(vtol, humps)
    T = half_period(omega_n, zeta)
    times = T * np.arange(humps + 2, dtype=float)
    if zeta == 0.0:
        zeros = [Zero(r * omega_n) for r in ratios]
        return _shaper(_symmetric_train(ratios, 1.0), times, zeros, mode, spec, 'closed form')
    refined = damped_ei.refine(_symmetric_train(ratios, 1.0), ratios,
                               ei_hump_ratios(vtol, humps), zeta, vtol)
    if refined is not None:
        A, t, zero_ratios = refined
        zeros = [Zero(r * omega_n, zeta) for r in zero_ratios]
        return _shaper(A, t / omega_n, zeros, mode, spec, 'refined')
    zeros = [_grid_zero(r, omega_n, zeta) for r in ratios]
    return _shaper(_symmetric_train(ratios, _pole_radius(zeta)), times, zeros, mode, spec,
                   'placement')


# --------------------------------------------------------------------------
# the table

#: The one table of shapers: name -> (function, the keyword arguments it takes).
SHAPERS: dict[str, tuple[Callable[..., Shaper], tuple[str, ...]]] = {
    'zv': (zv, ('omega_n', 'zeta')),
    'zvd': (zvd, ('omega_n', 'zeta', 'derivatives')),
    'ei': (ei, ('omega_n', 'zeta', 'vtol', 'humps')),
}
SHAPER_NAMES = ('none',) + tuple(SHAPERS)


# --------------------------------------------------------------------------
# combining

def convolve(a: Shaper, b: Shaper) -> Shaper:
    """
    Return the shaper that applies ``a`` then ``b``: the convolution of the trains.

    Its zeros are the union of both; its duration the sum.
    """
    t = (a.times[:, None] + b.times[None, :]).ravel()
    A = (a.amplitudes[:, None] * b.amplitudes[None, :]).ravel()
    order = np.argsort(t, kind='stable')
    t, A = t[order], A[order]
    # merge impulses that coincide in time
    tol = 1e-12 * max(1.0, float(t[-1]))
    keep = np.concatenate(([True], np.diff(t) > tol))
    groups = np.cumsum(keep) - 1
    A = np.bincount(groups, weights=A)
    t = t[keep]
    spec = {'shaper': 'product', 'parts': [a.spec, b.spec]}
    return Shaper(A, t, a.zeros + b.zeros, a.modes + b.modes, spec, 'product')


def design(shaper: str = 'ei', omega_n: float = 2 * math.pi * 4.0, zeta: float = 0.0,
           vtol: float = 0.05, humps: int = 1, derivatives: int = 1) -> Shaper:
    """
    Design one shaper by name, validating every parameter.

    Parameters
    ----------
    shaper : str
        ``"none"``, ``"zv"``, ``"zvd"`` or ``"ei"`` (:data:`SHAPER_NAMES`).
    omega_n : float
        Natural frequency of the mode, rad/s, in ``limits.OMEGA_N``.
    zeta : float
        Damping ratio of the mode, in ``limits.ZETA``.
    vtol : float
        Vibration tolerance V, a fraction in ``limits.VTOL``: the height of
        every EI hump.  For every type it is recorded in ``spec`` as the tolerance at
        which the insensitivity I(V) is reported.
    humps : int
        EI hump count, in ``limits.HUMPS``.
    derivatives : int
        ZVD order, in ``limits.DERIVATIVES``: 1 ZVD, 2 ZVDD, ...

    Returns
    -------
    Shaper
        The impulse train, the zeros it places, the mode, the request
        (``spec``) and how it was obtained (``method``).

    Raises
    ------
    ValueError
        Naming the parameter that is out of range, and its range.

    Examples
    --------
    A ZV shaper for an undamped 4 Hz mode: two halves, half a period apart.

    >>> s = design("zv", omega_n=2 * math.pi * 4.0)
    >>> s.amplitudes.tolist(), s.times.tolist()
    ([0.5, 0.5], [0.0, 0.125])

    The two-hump EI shaper places three zeros around omega_n, one on it;
    the residual vibration vanishes at each.

    >>> from zshaper_ros.core.analysis import residual_vibration
    >>> s = design("ei", omega_n=2 * math.pi * 4.0, humps=2)
    >>> len(s), s.method, [round(float(f), 3) for f in s.zero_frequencies_hz]
    (4, 'closed form', [2.764, 4.0, 5.236])
    >>> [round(float(residual_vibration(s.amplitudes, s.times, z.omega)), 12) for z in s.zeros]
    [0.0, 0.0, 0.0]
    >>> design("ei", humps=0)
    Traceback (most recent call last):
    ...
    ValueError: humps must be an integer in [1, 16], got 0

    """
    if shaper not in SHAPER_NAMES:
        raise ValueError(f"shaper must be one of {', '.join(SHAPER_NAMES)}, got {shaper!r}")
    omega_n = _check_omega(omega_n)
    zeta = _check_zeta(zeta)
    vtol = _check_vtol(vtol)
    humps = _check_count('humps', humps)
    derivatives = _check_count('derivatives', derivatives)
    if shaper == 'none':
        return identity()
    fn, keys = SHAPERS[shaper]
    given = {'omega_n': omega_n, 'zeta': zeta, 'vtol': vtol, 'humps': humps,
             'derivatives': derivatives}
    result = fn(**{k: given[k] for k in keys})
    if 'vtol' not in result.spec:
        # ZV/ZVD take no tolerance; record the one asked for, at which I(V)
        # is reported and a realization's promise is judged
        result = replace(result, spec={**result.spec, 'vtol': vtol})
    return result


def design_modes(shaper: str, omegas: Sequence[float], zetas: Sequence[float] | None = None,
                 **kwargs) -> Shaper:
    """
    One shaper for several modes: the convolution of per-mode designs.

    Parameters
    ----------
    shaper : str
        The shaper type of every mode, as in :func:`design`.
    omegas : sequence of float
        Natural frequency of each mode, rad/s (at least one).
    zetas : sequence of float or float, optional
        Damping ratio of each mode, parallel to ``omegas``; a single number
        applies to every mode; default: all 0.
    **kwargs
        ``vtol``, ``humps``, ``derivatives`` as in :func:`design`.

    Returns
    -------
    Shaper
        Its zeros are those of every part, its duration the sum of theirs;
        for one mode it is ``design(shaper, omegas[0], zetas[0], **kwargs)``.

    Examples
    --------
    ZV for 2 Hz and 5 Hz: four impulses, 0.25 s + 0.1 s long.

    >>> s = design_modes("zv", [2 * math.pi * 2.0, 2 * math.pi * 5.0])
    >>> len(s), round(s.duration, 12), s.zero_frequencies_hz
    (4, 0.35, [2.0, 5.0])
    >>> s.amplitudes.tolist()
    [0.25, 0.25, 0.25, 0.25]

    """
    omegas = np.atleast_1d(np.asarray(omegas, dtype=object)).tolist()
    if zetas is None:
        zetas = [0.0] * len(omegas)
    elif np.ndim(zetas) == 0:
        zetas = [zetas] * len(omegas)
    else:
        zetas = list(zetas)
    if not omegas:
        raise ValueError('omegas must list at least one mode (omega_n > 0, rad/s)')
    if len(zetas) != len(omegas):
        raise ValueError(f'zetas must have one entry per mode in omegas '
                         f'(got {len(zetas)} for {len(omegas)} modes)')
    result = None
    for w, z in zip(omegas, zetas):
        s = design(shaper, w, z, **kwargs)
        result = s if result is None else convolve(result, s)
    if len(omegas) > 1:
        result = Shaper(result.amplitudes, result.times, result.zeros, result.modes,
                        {'shaper': shaper, 'modes': [{'omega_n': float(w), 'zeta': float(z)}
                                                     for w, z in zip(omegas, zetas)], **kwargs},
                        'product')
    return result
