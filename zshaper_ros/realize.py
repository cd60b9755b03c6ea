"""Realization of a shaper at the controller rate (pure numpy/scipy, no ROS).

Impulses rarely fall on a controller tick.  Rounding them to the nearest
tick leaves real residual vibration (a 4 Hz ZV shaper at 100 Hz keeps about
6 %); splitting each impulse linearly between its two neighbouring ticks
leaves a fraction of a percent.  The residual vibration of taps ``h_k`` on a
mode with continuous pole ``s`` is ``|sum h_k exp(-s k dt)|`` whatever hold
the downstream controller uses, so a small equality-constrained projection of
the split taps makes them cancel every designed zero exactly
(doc/design.md, "Realization at the controller rate"):

* unknowns: the taps on a *support* of ticks, first the two neighbours of
  each impulse, widened by one tick on each side when needed;
* constraints: ``sum h_k = 1`` and, for every :class:`~.design.Zero` of
  multiplicity ``m``, ``sum h_k t_k^j exp(-s t_k) = 0`` for ``j < m``
  (real and imaginary parts), so ZVD-type zeros stay flat;
* objective: the taps' complex response follows the continuous shaper's
  over 0.25-1.75 omega_n of every mode (least squares), with a light pull
  toward the split taps measured relative to their size; nonnegativity is
  kept by a small bounded least-squares solve (scipy nnls) when the plain
  solution would make a tap negative.

**When a rate is refused.**  A rate *works* for a shaper when its Nyquist
frequency lies above every mode and designed zero (below it the taps would
cancel only an alias), and the projection yields nonnegative taps summing to
1 whose residual vibration at every designed zero is at most
:data:`RESIDUAL_BOUND`, and whose own sensitivity keeps the design's
promise: for each mode, V stays under
:data:`PROMISE_FACTOR` times the design's tolerance over at least
:data:`PROMISE_FRACTION` of the band where the continuous design has V at or
under the tolerance.  :func:`realize` refuses a rate that does not work with a
:class:`RateTooLowError` naming :func:`lowest_rate`: the lowest whole-Hz rate
from which every whole-Hz rate up to 8 times the highest mode frequency works
(rates from 8 times up work for the shapers of :mod:`.design`; the tests check
it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from .analysis import residual_vibration
from .design import Mode, Shaper, check_positive_finite

__all__ = [
    "Taps", "realize", "lowest_rate", "RateTooLowError", "split_taps", "rounded_taps",
    "shortfall", "design_tolerance",
    "RESIDUAL_BOUND", "PROMISE_FACTOR", "PROMISE_FRACTION", "SAFE_RATIO",
]

#: Largest residual vibration the taps may leave at a designed zero.
RESIDUAL_BOUND = 1e-9
#: The taps' V may exceed the tolerance by this factor ...
PROMISE_FACTOR = 1.02
#: ... over at most 1 - this fraction of the continuous design's band.
PROMISE_FRACTION = 0.98
#: Rates from this multiple of the highest mode frequency up are expected to work.
SAFE_RATIO = 8.0
#: Tolerance used for shapers whose request names none (ZV, ZVD).
DEFAULT_VTOL = 0.05

_BAND_STEP = 2e-3   # grid step of the band check, as a fraction of omega_n
_BAND_SPAN = 4.0    # the band check looks at (0, 4] omega_n
_SUM_TOL = 1e-12
_FIT_RATIOS = np.linspace(0.25, 1.75, 41)  # where the taps follow the design
_PRIOR_WEIGHT = 0.1  # pull toward the split taps, relative to the fit


@dataclass(frozen=True)
class Taps:
    """A controller-rate FIR: ``taps[k]`` applies to the input k ticks ago
    (first tap at t = 0).  Nonnegative, sums to 1.  ``indices``/``values``
    are its nonzero taps (the sparse form the streaming filter combines)."""

    taps: np.ndarray
    rate_hz: float
    shaper: Shaper

    @property
    def indices(self) -> np.ndarray:
        return np.flatnonzero(self.taps)

    @property
    def values(self) -> np.ndarray:
        return self.taps[self.indices]

    @property
    def times(self) -> np.ndarray:
        """Times (s) of the nonzero taps."""
        return self.indices / self.rate_hz

    @property
    def duration(self) -> float:
        return (len(self.taps) - 1) / self.rate_hz

    def vibration(self, omega, zeta: float = 0.0) -> np.ndarray:
        """The taps' own residual vibration V(omega, zeta) (eq. 1 with tap k
        at k / rate_hz); ``omega`` scalar or array (rad/s)."""
        return residual_vibration(self.values, self.times, omega, zeta)


class RateTooLowError(ValueError):
    """A controller rate at which the shaper cannot be realized; the message
    names :attr:`lowest_rate_hz`, the lowest rate that works."""

    def __init__(self, message: str, rate_hz: float, lowest_rate_hz: float | None):
        super().__init__(message)
        self.rate_hz = rate_hz
        self.lowest_rate_hz = lowest_rate_hz


# --------------------------------------------------------------------------
# the pieces of a realization

def _positions(shaper: Shaper, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Tick index below each impulse and the fraction of a tick past it."""
    pos = shaper.times * rate_hz
    k = np.floor(pos + 1e-9).astype(int)  # an impulse on a tick (up to rounding) is on it
    return k, np.clip(pos - k, 0.0, 1.0)


def _dense(indices: np.ndarray, values: np.ndarray) -> np.ndarray:
    h = np.zeros(int(indices.max()) + 1 if len(indices) else 1)
    np.add.at(h, indices, values)
    return np.trim_zeros(h, "b")


def rounded_taps(shaper: Shaper, rate_hz: float) -> np.ndarray:
    """Each impulse on its nearest tick: the naive realization (a baseline)."""
    rate = check_positive_finite("rate_hz", rate_hz)
    return _dense(np.rint(shaper.times * rate).astype(int), shaper.amplitudes)


def split_taps(shaper: Shaper, rate_hz: float) -> np.ndarray:
    """Each impulse split linearly between its two neighbouring ticks
    (the starting point of the projection)."""
    k, f = _positions(shaper, check_positive_finite("rate_hz", rate_hz))
    A = shaper.amplitudes
    return _dense(np.concatenate((k, k + 1)), np.concatenate((A * (1 - f), A * f)))


def _mode_rows(s: np.ndarray, t: np.ndarray, t_ref: float) -> np.ndarray:
    """exp(-s t + Re(s) t_ref), one row per pole in ``s``: the terms of
    eq. (1) observed at ``t_ref`` (of order one for t <= t_ref, damped or not)."""
    return np.exp(-np.outer(s, t) + (s.real * t_ref)[:, None])


def _constraints(shaper: Shaper, t: np.ndarray, t_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows C and right side b of C h = b for taps at times ``t``:
    unit sum, and for every zero of multiplicity m the real and imaginary
    parts of sum h_k p_j(t_k) exp(-s t_k) for j < m, with p_j a polynomial of
    degree j (centred and scaled, for conditioning; any basis of degree < m
    spans the same conditions)."""
    rows = [np.ones_like(t)]
    half = max(0.5 * t_ref, 1e-12)
    u = (t - half) / half
    for z in shaper.zeros:
        base = _mode_rows(np.array([z.pole()]), t, t_ref)[0]
        for j in range(z.multiplicity):
            r = base * u ** j
            rows.append(r.real)
            rows.append(r.imag)
    C = np.vstack(rows)
    b = np.zeros(len(C))
    b[0] = 1.0
    return C, b


def _fit_rows(shaper: Shaper, t: np.ndarray, t_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows F and targets y of F h ~ y: the taps' complex response equal to
    the continuous shaper's at every mode over 0.25-1.75 omega_n (both at the
    reference time ``t_ref``), real and imaginary parts."""
    F, y = [], []
    for mode in shaper.modes:
        w = mode.omega_n * _FIT_RATIOS
        s = -mode.zeta * w + 1j * w * math.sqrt(1.0 - mode.zeta ** 2)
        Ft = _mode_rows(s, t, t_ref)
        yt = _mode_rows(s, shaper.times, t_ref) @ shaper.amplitudes
        F += [Ft.real, Ft.imag]
        y += [yt.real, yt.imag]
    return np.vstack(F), np.concatenate(y)


def _lsq_equality(G, y, C, b):
    """x minimizing ||G x - y|| subject to C x = b (least-norm where the
    equalities are inconsistent), by the null space of C."""
    U, sv, Vt = np.linalg.svd(C)
    rank = int(np.sum(sv > sv[0] * 1e-12)) if len(sv) else 0
    xp = Vt[:rank].T @ ((U[:, :rank].T @ b) / sv[:rank])
    N = Vt[rank:].T
    if N.shape[1] == 0:
        return xp
    z = np.linalg.lstsq(G @ N, y - G @ xp, rcond=None)[0]
    return xp + N @ z


def _lsq_equality_nonneg(G, y, C, b):
    """The same with x >= 0: bounded least squares with the equalities
    weighted heavily (scipy nnls) picks the taps to keep, then an exact
    solve on those (dropping any that turn negative); None if that fails."""
    M = 1e6 * max(1.0, float(np.abs(G).max()))
    try:
        x, _ = nnls(np.vstack((M * C, G)), np.concatenate((M * b, y)), maxiter=50 * G.shape[1])
    except RuntimeError:
        return None
    keep = x > 0
    while keep.any():
        xk = _lsq_equality(G[:, keep], y, C[:, keep], b)
        if xk.min() >= 0.0:
            out = np.zeros(G.shape[1])
            out[keep] = xk
            return out
        idx = np.flatnonzero(keep)
        keep[idx[xk < 0.0]] = False
    return None


def _support(k: np.ndarray, widen: int) -> np.ndarray:
    ticks = [k + d for d in range(-widen, 2 + widen)]
    s = np.unique(np.concatenate(ticks))
    return s[s >= 0]


def _project(shaper: Shaper, rate_hz: float) -> np.ndarray:
    """Split taps projected so that they cancel every designed zero (see the
    module docstring).  The result is dense; its quality is judged by
    :func:`shortfall`."""
    h0 = split_taps(shaper, rate_hz)
    if not shaper.zeros:
        return h0
    k, _ = _positions(shaper, rate_hz)
    dt = 1.0 / rate_hz
    floor = 1e-2 * float(h0.max())
    best = h0
    for widen in range(3):
        S = _support(k, widen)
        x0 = np.zeros(len(S))
        inside = S < len(h0)
        x0[inside] = h0[S[inside]]
        t = S * dt
        t_ref = float(t[-1])
        C, b = _constraints(shaper, t, t_ref)
        F, y = _fit_rows(shaper, t, t_ref)
        d = _PRIOR_WEIGHT / np.sqrt(np.maximum(x0, floor))
        G = np.vstack((F, np.diag(d)))
        y = np.concatenate((y, d * x0))
        x = _lsq_equality(G, y, C, b)
        if x.min() < 0.0:
            x = _lsq_equality_nonneg(G, y, C, b)
            if x is None:
                continue
        x[x < 1e-14 * x.max()] = 0.0  # rounding dust would only lengthen the taps
        h = _dense(S, x)
        h = h / h.sum()
        best = h
        if np.abs(C @ x - b).max() <= 1e-3 * RESIDUAL_BOUND:
            return h
    return best


# --------------------------------------------------------------------------
# judging a realization

def design_tolerance(shaper: Shaper) -> float:
    """The vibration tolerance the design promises (``vtol`` of its request,
    or of any of its parts; :data:`DEFAULT_VTOL` if it names none)."""
    spec = shaper.spec
    stack = [spec]
    while stack:
        d = stack.pop()
        if "vtol" in d:
            return float(d["vtol"])
        stack.extend(p for p in d.get("parts", ()) if isinstance(p, dict))
    return DEFAULT_VTOL


@dataclass(frozen=True)
class _Promise:
    """What the continuous design promises, precomputed once per shaper:
    for each mode, the grid of its band (rad/s) where V <= vtol."""

    vtol: float
    bands: tuple[tuple[np.ndarray, Mode], ...]  # (omega grid inside the band, mode)

    @classmethod
    def of(cls, shaper: Shaper) -> "_Promise":
        vtol = design_tolerance(shaper)
        bands = []
        r = np.arange(_BAND_STEP, _BAND_SPAN + _BAND_STEP / 2, _BAND_STEP)
        for mode in shaper.modes:
            V = residual_vibration(shaper.amplitudes, shaper.times, r * mode.omega_n, mode.zeta)
            inside = V <= vtol * (1.0 + 1e-9)
            i = int(np.argmin(np.abs(r - 1.0)))
            if not inside[i]:
                continue  # nothing promised at this mode
            lo = i
            while lo > 0 and inside[lo - 1]:
                lo -= 1
            hi = i
            while hi + 1 < len(r) and inside[hi + 1]:
                hi += 1
            bands.append((r[lo:hi + 1] * mode.omega_n, mode))
        return cls(vtol, tuple(bands))


def shortfall(taps: Taps, promise: _Promise | None = None) -> str | None:
    """Why ``taps`` do not meet the bounds of a realization, or None if they
    do: nonnegative, unit sum, residual vibration at every designed zero at
    most :data:`RESIDUAL_BOUND`, and the design's promise kept (V under
    :data:`PROMISE_FACTOR` x tolerance over at least :data:`PROMISE_FRACTION`
    of each mode's band)."""
    h = taps.taps
    nyquist = 0.5 * taps.rate_hz
    top = max([z.frequency_hz for z in taps.shaper.zeros] + [_highest_mode_hz(taps.shaper)])
    if top >= nyquist:
        return (f"{top:.4g} Hz is at or above the Nyquist frequency {nyquist:.4g} Hz, "
                f"where only its alias would be cancelled")
    if h.min() < 0.0:
        return f"a tap is negative ({h.min():.3g})"
    if abs(h.sum() - 1.0) > _SUM_TOL:
        return f"taps sum to {h.sum():.15g}, not 1"
    for z in taps.shaper.zeros:
        v = float(taps.vibration(z.omega, z.zeta))
        if not v <= RESIDUAL_BOUND:
            return (f"residual vibration {v:.2g} at the zero {z.frequency_hz:.4g} Hz "
                    f"exceeds {RESIDUAL_BOUND:g}")
    promise = promise or _Promise.of(taps.shaper)
    limit = PROMISE_FACTOR * promise.vtol
    for omegas, mode in promise.bands:
        kept = float(np.mean(taps.vibration(omegas, mode.zeta) <= limit))
        if kept < PROMISE_FRACTION:
            return (f"V stays under {100 * limit:.3g} % over only {100 * kept:.1f} % "
                    f"of the design's band around {mode.frequency_hz:.4g} Hz")
    return None


def _attempt(shaper: Shaper, rate_hz: float, promise: _Promise) -> tuple[Taps, str | None]:
    taps = Taps(_project(shaper, rate_hz), float(rate_hz), shaper)
    return taps, shortfall(taps, promise)


def _highest_mode_hz(shaper: Shaper) -> float:
    return max((m.frequency_hz for m in shaper.modes), default=0.0)


def lowest_rate(shaper: Shaper, above: float = 0.0,
                _promise: _Promise | None = None) -> float | None:
    """The lowest whole-Hz rate above ``above`` from which every whole-Hz rate
    up to :data:`SAFE_RATIO` x the highest mode frequency works.

    Searches down from that ceiling, one Hz at a time, to the first rate that
    fails (or to ``above``); if the ceiling itself fails, searches up from it
    (in steps of 1 %) to 8 times the ceiling.  None if no rate there works."""
    promise = _promise or _Promise.of(shaper)
    top = max(math.ceil(SAFE_RATIO * _highest_mode_hz(shaper)), math.floor(above) + 1, 1)
    limit = 8 * top
    while _attempt(shaper, top, promise)[1] is not None:
        top += max(1, top // 100)
        if top > limit:
            return None
    rate = top
    while rate - 1 > above and rate - 1 >= 1 and _attempt(shaper, rate - 1, promise)[1] is None:
        rate -= 1
    return float(rate)


def _describe(shaper: Shaper) -> str:
    name = shaper.spec.get("shaper", "shaper")
    modes = ", ".join(f"{m.frequency_hz:.2f} Hz" for m in shaper.modes)
    return f"{name}, {modes}" if modes else name


def realize(shaper: Shaper, rate_hz: float) -> Taps:
    """Taps at ``rate_hz`` for ``shaper`` (see the module docstring).

    Parameters
    ----------
    shaper : Shaper
        What to realize (one mode or several; its ``zeros`` are kept exact).
    rate_hz : float
        The controller rate, Hz (> 0).

    Returns
    -------
    Taps
        Nonnegative taps summing to 1, first tap at t = 0, whose residual
        vibration at every designed zero is at most :data:`RESIDUAL_BOUND`.

    Raises
    ------
    RateTooLowError
        (a ValueError) naming the lowest rate that works, when ``rate_hz``
        does not.
    ValueError
        For a rate that is not a finite positive number.

    Examples
    --------
    A 4 Hz ZV shaper at 100 Hz: rounding its second impulse (at 0.125 s) to
    a tick would leave 6 %; the realized taps cancel the mode exactly.

    >>> import math
    >>> from zshaper_ros.design import design
    >>> from zshaper_ros.analysis import taps_vibration
    >>> w = 2 * math.pi * 4.0
    >>> taps = realize(design("zv", omega_n=w), 100.0)
    >>> round(float(taps.taps.sum()), 12), bool(taps.taps.min() >= 0.0)
    (1.0, True)
    >>> round(float(taps_vibration(rounded_taps(design("zv", omega_n=w), 100.0), 100.0, w)), 3)
    0.063
    >>> float(taps.vibration(w)) < RESIDUAL_BOUND
    True
    >>> realize(design("zv", omega_n=w), 5.0)
    Traceback (most recent call last):
    ...
    zshaper_ros.realize.RateTooLowError: rate_hz 5 is too low ...
    """
    rate = check_positive_finite("rate_hz", rate_hz)
    promise = _Promise.of(shaper)
    taps, problem = _attempt(shaper, rate, promise)
    if problem is None:
        return taps
    low = lowest_rate(shaper, above=rate, _promise=promise)
    where = (f"the lowest rate that works is {low:g} Hz" if low is not None
             else "no rate up to 64 times its highest mode frequency works")
    raise RateTooLowError(f"rate_hz {rate:g} is too low for this design ({_describe(shaper)}): "
                          f"{where} ({problem})", rate, low)
