# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Realization of a shaper at the controller rate (pure numpy/scipy, no ROS).

Impulses rarely fall on a controller tick: rounding them leaves real residual vibration, splitting
each linearly between its two neighbouring ticks a fraction of a percent.  :func:`realize`
projects the split taps (a small equality-constrained least-squares problem on a support of ticks
around the impulses, kept nonnegative by a bounded solve) so that they cancel every designed zero
exactly and follow the continuous shaper's response around every mode.

A rate *works* when its Nyquist frequency lies above every mode and designed zero and the taps
are nonnegative, sum to 1, leave at most :data:`RESIDUAL_BOUND` at every designed zero and keep
the design's promise (:data:`PROMISE_FACTOR`, :data:`PROMISE_FRACTION`); :func:`realize` refuses
any other with a :class:`RateTooLowError` naming :func:`lowest_rate`.  The constraints, the
objective and the rules are in doc/design.md, "Realization at the controller rate".
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.blas import dsyrk as _syrk
from scipy.linalg.lapack import dgesv as _gesv, dpotrf as _potrf, dpotrs as _potrs
from scipy.optimize import nnls

from .analysis import geometric_rows, product_vibration, residual_vibration, uniform_vibration
from .design import check_positive_finite, Mode, Shaper

__all__ = [
    'Taps', 'realize', 'lowest_rate', 'RateTooLowError', 'split_taps', 'rounded_taps',
    'shortfall', 'design_tolerance', 'realize_from', 'Warm', 'Promise', 'check_length',
    'MAX_TAPS',
    'RESIDUAL_BOUND', 'PROMISE_FACTOR', 'PROMISE_FRACTION', 'SAFE_RATIO',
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
_FIT_GRID = (float(_FIT_RATIOS[0]), float(_FIT_RATIOS[1] - _FIT_RATIOS[0]), len(_FIT_RATIOS))
_PRIOR_WEIGHT = 0.1  # pull toward the split taps, relative to the fit
_SCAN_CHUNK = 256    # grid points of the first step of the outward band scan (doubling)
_DIRECT_KKT = 64     # projections up to this many unknowns solve the KKT system directly
_SYRK_TAPS = 32    # fits of at least this many taps form F'F by syrk
_SHORT_TRAIN = 16    # trains up to this many impulses are split in Python floats
#: Longest tap sequence a realization may have (the streams' ring buffer rows).
MAX_TAPS = 1 << 20


@dataclass(frozen=True)
class Taps:
    """
    A controller-rate FIR: ``taps[k]`` applies to the input k ticks ago.

    The first tap is at t = 0.  Nonnegative, sums to 1.  ``indices``/``values``
    are its nonzero taps (the sparse form the streaming filter combines).
    """

    taps: np.ndarray
    rate_hz: float
    shaper: Shaper

    @cached_property
    def indices(self) -> np.ndarray:
        return self.taps.nonzero()[0]

    @cached_property
    def values(self) -> np.ndarray:
        return self.taps[self.indices]

    @cached_property
    def times(self) -> np.ndarray:
        """Return the nonzero taps' times in seconds."""
        return self.indices / self.rate_hz

    @property
    def duration(self) -> float:
        return (len(self.taps) - 1) / self.rate_hz

    def vibration(self, omega, zeta: float = 0.0) -> np.ndarray:
        """
        Return the taps' own residual vibration V(omega, zeta).

        That is eq. 1 with tap k at k / rate_hz; ``omega`` is a scalar or
        an array (rad/s).
        """
        return residual_vibration(self.values, self.times, omega, zeta)


class RateTooLowError(ValueError):
    """
    A controller rate at which the shaper cannot be realized.

    The message names :attr:`lowest_rate_hz`, the lowest rate that works.
    """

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
    return k, np.minimum(np.maximum(pos - k, 0.0), 1.0)


def _dense(indices: np.ndarray, values: np.ndarray) -> np.ndarray:
    if len(indices) == 0:
        return np.zeros(1)
    h = np.bincount(indices, weights=values)
    nz = h.nonzero()[0]
    return h[:nz[-1] + 1] if len(nz) else h[:0]


def rounded_taps(shaper: Shaper, rate_hz: float) -> np.ndarray:
    """Each impulse on its nearest tick: the naive realization (a baseline)."""
    rate = check_positive_finite('rate_hz', rate_hz)
    return _dense(np.rint(shaper.times * rate).astype(int), shaper.amplitudes)


def split_taps(shaper: Shaper, rate_hz: float) -> np.ndarray:
    """
    Split each impulse linearly between its two neighbouring ticks.

    These taps are the starting point of the projection.
    """
    return _split(shaper, check_positive_finite('rate_hz', rate_hz))[0]


def _split(shaper: Shaper, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`split_taps` and the tick below each impulse."""
    k, f = _positions(shaper, rate_hz)
    A = shaper.amplitudes
    return _dense(np.concatenate((k, k + 1)), np.concatenate((A * (1 - f), A * f))), k


def _split_parts(shaper: Shaper, rate_hz: float) -> tuple[dict, list]:
    """
    Return :func:`_split` of a short train as {tick: tap} and the ticks below the impulses.

    The same numbers (each tick's parts added in the same order), in
    Python floats: numpy's overhead is most of the cost of a few impulses.
    """
    pos = (shaper.times * rate_hz).tolist()
    ks = [math.floor(p + 1e-9) for p in pos]   # as in _positions
    fs = [min(max(p - k, 0.0), 1.0) for p, k in zip(pos, ks)]
    amps = shaper.amplitudes.tolist()
    parts: dict[int, float] = {}
    for a, f, k in zip(amps, fs, ks):
        parts[k] = parts.get(k, 0.0) + a * (1 - f)
    for a, f, k in zip(amps, fs, ks):
        parts[k + 1] = parts.get(k + 1, 0.0) + a * f
    return parts, ks


def _support_ticks(ks: list, widen: int) -> list:
    """Return :func:`_support` of the ticks ``ks`` as a list."""
    offsets = range(-widen, 2 + widen)
    span = 2 + 2 * widen
    if ks[0] >= widen and all(b - a >= span for a, b in zip(ks, ks[1:])):
        return [k + d for k in ks for d in offsets]
    return sorted({k + d for k in ks for d in offsets if k + d >= 0})


def _mode_rows(s: np.ndarray, t: np.ndarray, t_ref: float) -> np.ndarray:
    """
    Return exp(-s t + Re(s) t_ref), one row per pole in ``s``.

    These are the terms of eq. (1) observed at ``t_ref`` (of order one for
    t <= t_ref, damped or not).
    """
    return np.exp((s.real * t_ref)[:, None] - s[:, None] * t)


def _constraints(shaper: Shaper, t: np.ndarray, t_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the rows C and right side b of C h = b for taps at times ``t``.

    The conditions are the unit sum, and for every zero of multiplicity m
    the real and imaginary parts of sum h_k p_j(t_k) exp(-s t_k) for j < m,
    with p_j a polynomial of degree j (centred and scaled, for
    conditioning; any basis of degree < m spans the same conditions).
    """
    zeros = shaper.zeros
    poles = shaper.poles
    mult = [z.multiplicity for z in zeros]
    base = _mode_rows(poles, t, t_ref)                     # one row per zero
    if max(mult, default=1) > 1:
        half = max(0.5 * t_ref, 1e-12)
        u = (t - half) / half
        rows = [base[i] * u ** j for i, m in enumerate(mult) for j in range(m)]
        base = np.vstack(rows)
    C = np.empty((1 + 2 * len(base), len(t)))
    C[0] = 1.0
    C[1::2] = base.real
    C[2::2] = base.imag
    b = np.zeros(len(C))
    b[0] = 1.0
    return C, b


def _uniform_rows(s0: complex, ds: complex, count: int, t: np.ndarray,
                  t_ref: float) -> np.ndarray:
    """
    Return :func:`_mode_rows` for the poles ``s0 + m ds``, m < ``count``.

    Row m is row 0 times (row 1 / row 0)^m: one running product instead of
    an exponential per pole and time.
    """
    return geometric_rows(np.exp(-s0 * t + s0.real * t_ref), np.exp(-ds * t + ds.real * t_ref),
                          count)


def _complex_fit(shaper: Shaper, t: np.ndarray, t_ref: float):
    """
    Return, per mode, the complex rows Fc (ratio x tap) and targets yc of the fit.

    The fit makes the taps' response at 0.25-1.75 omega_n equal to the
    continuous shaper's (both at the reference time ``t_ref``).
    """
    # the ratios are a uniform grid: row m is row 0 times (row 1 / row 0)^m, a running
    # product instead of an exponential per entry; for a short train one table holds the
    # taps and the impulses (fewer calls), a long one's taps are a table of their own
    r0, dr, count = _FIT_GRID
    n, A = len(t), shaper.amplitudes
    short = len(A) <= _SHORT_TRAIN
    T = np.concatenate((t, shaper.times)) if short else t
    for mode in shaper.modes:
        s = mode.omega_n * complex(-mode.zeta, math.sqrt(1.0 - mode.zeta ** 2))
        G = _uniform_rows(s * r0, s * dr, count, T, t_ref)
        if short:
            yield G[:, :n], G[:, n:] @ A
        else:
            yield G, _uniform_rows(s * r0, s * dr, count, shaper.times, t_ref) @ A


def _fit_rows(shaper: Shaper, t: np.ndarray, t_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the rows F and targets y of F h ~ y (:func:`_complex_fit`).

    The real and imaginary parts are stacked.
    """
    parts = list(_complex_fit(shaper, t, t_ref))
    F = np.vstack([Ft.real for Ft, _ in parts] + [Ft.imag for Ft, _ in parts])
    y = np.concatenate([yt.real for _, yt in parts] + [yt.imag for _, yt in parts])
    return F, y                          # the order of the rows does not matter


def _normal_equations(shaper: Shaper, t: np.ndarray,
                      t_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return F'F and F'y of :func:`_fit_rows` (the same sums), from the complex rows.

    F'F = Re(Fc^H Fc) and F'y = Re(Fc^H yc), where F stacks the real
    and imaginary parts of Fc.  For many taps F'F is one symmetric rank-k
    update of those stacked rows (BLAS syrk: a quarter of the complex
    product's multiplications).
    """
    parts = list(_complex_fit(shaper, t, t_ref))
    if len(t) < _SYRK_TAPS:
        FF = yF = None
        for Ft, yt in parts:
            Fh = Ft.conj().T
            a, c = (Fh @ Ft).real, (Fh @ yt).real
            FF, yF = (a, c) if FF is None else (FF + a, yF + c)
        return FF, yF
    X = np.concatenate([p for Ft, _ in parts for p in (Ft.real, Ft.imag)])
    y = np.concatenate([p for _, yt in parts for p in (yt.real, yt.imag)])
    FF = _syrk(1.0, X, trans=1)            # its upper triangle (the lower is zero)
    FF += FF.T
    FF.flat[::len(FF) + 1] *= 0.5          # the diagonal was doubled (exactly)
    return FF, X.T @ y


def _lsq_equality(G, y, C, b):
    """
    Return x minimizing ||G x - y|| subject to C x = b, by the null space of C.

    Least-norm where the equalities are inconsistent.
    """
    U, sv, Vt = np.linalg.svd(C)
    rank = int(np.sum(sv > sv[0] * 1e-12)) if len(sv) else 0
    xp = Vt[:rank].T @ ((U[:, :rank].T @ b) / sv[:rank])
    N = Vt[rank:].T
    if N.shape[1] == 0:
        return xp
    z = np.linalg.lstsq(G @ N, y - G @ xp, rcond=None)[0]
    return xp + N @ z


def _lsq_equality_nonneg(G, y, C, b):
    """
    Return :func:`_lsq_equality`'s x with x >= 0, or None if that fails.

    Bounded least squares with the equalities weighted heavily (scipy nnls)
    picks the taps to keep, then an exact solve on those (dropping any that
    turn negative).
    """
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
    """
    Return the ticks from ``widen`` before to ``widen + 1`` after each tick ``k``.

    ``k`` are the impulses' ticks; each tick comes once, ascending, none
    negative.
    """
    span = 2 + 2 * widen
    if len(k) and k[0] >= widen and (len(k) == 1 or (k[1:] - k[:-1]).min() >= span):
        # ``k`` ascending and the impulses' ticks far enough apart: no overlap
        return (k[:, None] + np.arange(-widen, 2 + widen)).ravel()
    ticks = [k + d for d in range(-widen, 2 + widen)]
    s = np.unique(np.concatenate(ticks))
    return s[s >= 0]


def _solve(A, y):
    """
    Solve A x = y for a small square A.

    LAPACK's gesv without numpy's checks (a third of the overhead);
    LinAlgError if A is singular.
    """
    _, _, x, info = _gesv(A, y)
    if info != 0:
        raise LinAlgError(f'singular matrix (gesv info {info})')
    return x


def _equality_solve(M, r, C, b):
    """
    Return x, lam minimizing x'Mx/2 - r'x subject to C x = b (M positive definite).

    The solve is the KKT system directly when small, else a Cholesky factor
    of M and the small Schur complement of the equalities; the equalities
    are then met to rounding by a minimum-norm correction.  None where M or
    the equalities are degenerate.
    """
    n, p = len(r), len(b)
    try:
        if n <= _DIRECT_KKT:
            K = np.zeros((n + p, n + p))
            K[:n, :n] = M
            K[:n, n:] = C.T
            K[n:, :n] = C
            sol = _solve(K, np.concatenate((r, b)))
            x, lam = sol[:n], sol[n:]
        else:
            U, info = _potrf(M, lower=0, clean=0)    # LAPACK, without scipy's checks
            if info != 0:
                raise LinAlgError(f'not positive definite (potrf info {info})')
            YZ, info = _potrs(U, np.column_stack((C.T, r)), lower=0)
            Y, z = YZ[:, :-1], YZ[:, -1]
            lam = _solve(C @ Y, C @ z - b)
            x = z - Y @ lam
        miss = b - C @ x
        if abs(miss).max() > 1e-15:   # meet the equalities to rounding
            x = x + C.T @ _solve(C @ C.T, miss)
    except (LinAlgError, np.linalg.LinAlgError):
        return None
    if not math.isfinite(x.sum()):    # a NaN or an infinity (the taps are at most 1)
        return None
    return x, lam


def _nonneg_qp(M, r, C, b, free=None):
    """
    Return the unique minimizer of x'Mx/2 - r'x subject to C x = b, x >= 0.

    M is positive definite.  An active set: solve on the free taps, drop the
    ones that turn negative, free the bound tap whose multiplier is most
    negative, until the optimality conditions hold.  ``free`` (a boolean
    mask) is where to start: any start ends at the same optimum, a good one
    (the previous realization's) in one solve.  Returns (x, free) or None
    (degenerate, or no convergence: the caller falls back).
    """
    n = len(r)
    if free is None or len(free) != n or np.count_nonzero(free) < len(b):
        free = np.ones(n, bool)          # (fewer free taps than equalities: no start)
    else:
        free = free.copy()
    tol = 1e-9 * max(1.0, float(abs(r).max()))
    for _ in range(2 * n + 4):
        idx = free.nonzero()[0]
        if len(idx) < len(b):            # the equalities cannot hold on so few taps
            return None
        if len(idx) == n:
            sol = _equality_solve(M, r, C, b)
        else:
            # (take: a third of fancy indexing's cost on these small arrays)
            sol = _equality_solve(M.take(idx, 0).take(idx, 1), r.take(idx), C.take(idx, 1), b)
        if sol is None:
            return None
        xf, lam = sol
        low = -1e-13 * max(1.0, float(xf.max()))   # beyond rounding
        if xf.min() < low:
            free[idx[xf < low]] = False
            continue
        xf = np.maximum(xf, 0.0)
        if len(idx) == n:          # nothing bound: optimal
            return xf, free
        x = np.zeros(n)
        x[idx] = xf
        bound = (~free).nonzero()[0]
        mu = M.take(bound, 0) @ x - r.take(bound) + C.take(bound, 1).T @ lam
        j = int(mu.argmin())
        if mu[j] >= -tol:
            return x, free
        free[bound[j]] = True
    return None


def _free_but(S: np.ndarray, warm: 'Warm') -> np.ndarray | None:
    """
    Return where the active set on the support ``S`` starts, from ``warm``.

    A support of the same size keeps the same positions bound (the
    impulses moved a little along it); another, the same ticks.  None: all free.
    """
    if len(S) == len(warm.free):
        return warm.free
    if warm.free.all():
        return None
    bound = warm.ticks[~warm.free]
    i = np.searchsorted(S, bound)
    i = i[i < len(S)]
    free = np.ones(len(S), bool)
    free[i[S[i] == bound[:len(i)]]] = False
    return free


@dataclass(frozen=True)
class Warm:
    """
    Where the last realization's projection ended: the next one's start.

    It holds the support widening, its ticks and which were free (not
    bound at zero): where the next active set starts (:func:`_free_but`).
    """

    widen: int
    ticks: np.ndarray
    free: np.ndarray


def _project(shaper: Shaper, rate_hz: float, warm: Warm | None = None):
    """
    Project the split taps so that they cancel every designed zero.

    Returns the taps and the :class:`Warm` start for the next projection
    (see the module docstring).  The result is dense; its quality is
    judged by :func:`shortfall`.

    The projection minimizes the fit and the pull toward the split taps
    subject to the equalities and x >= 0: a strictly convex problem with one
    solution, found by :func:`_nonneg_qp` (from ``warm``'s active set where
    the support has the same size); where that fails, by the null space of
    the equalities and bounded least squares (scipy nnls).
    """
    if not shaper.zeros:
        return _split(shaper, rate_hz)[0], None
    short = len(shaper.times) <= _SHORT_TRAIN
    if short:
        parts, ks = _split_parts(shaper, rate_hz)
        h0 = None                 # made only if no projection succeeds
        floor = 1e-2 * max(parts.values())
    else:
        h0, k = _split(shaper, rate_hz)
        floor = 1e-2 * float(h0.max())
    dt = 1.0 / rate_hz
    best, best_warm = h0, None
    for widen in range(3):
        if short:
            ticks = _support_ticks(ks, widen)
            S = np.array(ticks)
            x0 = np.array([parts.get(j, 0.0) for j in ticks])
        else:
            S = _support(k, widen)
            x0 = np.zeros(len(S))
            inside = S < len(h0)
            x0[inside] = h0[S[inside]]
        t = S * dt
        t_ref = float(t[-1])
        C, b = _constraints(shaper, t, t_ref)
        d = _PRIOR_WEIGHT / np.sqrt(np.maximum(x0, floor))
        M, r = _normal_equations(shaper, t, t_ref)
        M.flat[::len(M) + 1] += d * d
        r += d * (d * x0)
        start = None
        if warm is not None and warm.widen == widen:
            start = _free_but(S, warm)
        sol = _nonneg_qp(M, r, C, b, start)
        if sol is not None:
            x, free = sol
        else:
            F, y = _fit_rows(shaper, t, t_ref)
            G = np.vstack((F, np.diag(d)))
            yy = np.concatenate((y, d * x0))
            x = _lsq_equality(G, yy, C, b)
            if x.min() < 0.0:
                x = _lsq_equality_nonneg(G, yy, C, b)
                if x is None:
                    continue
            free = x > 0.0
        x[x < 1e-14 * x.max()] = 0.0  # rounding dust would only lengthen the taps
        h = _dense(S, x)
        h = h / h.sum()
        best, best_warm = h, Warm(widen, S, free)
        if np.abs(C @ x - b).max() <= 1e-3 * RESIDUAL_BOUND:
            return h, best_warm
    return (best if best is not None else _split(shaper, rate_hz)[0]), best_warm


# --------------------------------------------------------------------------
# judging a realization

def design_tolerance(shaper: Shaper) -> float:
    """
    Return the vibration tolerance the design promises.

    That is ``vtol`` of its request, or of any of its parts;
    :data:`DEFAULT_VTOL` if it names none.
    """
    spec = shaper.spec
    stack = [spec]
    while stack:
        d = stack.pop()
        if 'vtol' in d:
            return float(d['vtol'])
        stack.extend(p for p in d.get('parts', ()) if isinstance(p, dict))
    return DEFAULT_VTOL


def _band_index(V, count: int, centre: int, level: float,
                chunk: int = _SCAN_CHUNK) -> tuple[int, int] | None:
    """
    Return (lo, hi), the run of grid indices around ``centre`` where V <= ``level``.

    ``V(first, n)`` is V at indices first..first+n-1; the run is
    contiguous, scanned outward in chunks; None if V(centre) is above
    ``level``.
    """
    if V(centre, 1)[0] > level:
        return None
    first = chunk
    hi = centre
    while hi + 1 < count:
        n = min(chunk, count - hi - 1)
        out = np.flatnonzero(V(hi + 1, n) > level)
        if len(out):
            hi += int(out[0])
            break
        hi, chunk = hi + n, 2 * chunk
    lo, chunk = centre, first
    while lo > 0:
        n = min(chunk, lo)
        out = np.flatnonzero(V(lo - n, n)[::-1] > level)
        if len(out):
            lo -= int(out[0])
            break
        lo, chunk = lo - n, 2 * chunk
    return lo, hi


def _band_around(V: np.ndarray, centre: int, level: float) -> tuple[int, int] | None:
    """:func:`_band_index` on values ``V`` of the whole grid."""
    if V[centre] > level:
        return None
    out = np.flatnonzero(V > level)
    above = out[out > centre]
    below = out[out < centre]
    return (int(below[-1]) + 1 if len(below) else 0,
            int(above[0]) - 1 if len(above) else len(V) - 1)


@dataclass(frozen=True)
class Promise:
    """
    What the continuous design promises, precomputed once per shaper.

    For each mode, the grid of its band where V <= vtol, as
    (first omega, step, points, mode): omega_n times the ratios
    k * :data:`_BAND_STEP` of the grid (0, :data:`_BAND_SPAN`].
    """

    vtol: float
    bands: tuple[tuple[float, float, int, Mode], ...]

    @classmethod
    def of(cls, shaper: Shaper, parts: 'tuple[Shaper, ...] | None' = None) -> 'Promise':
        """
        Return the promise of ``shaper``.

        ``parts`` (shapers whose convolution it is) give the same V as the
        product of theirs, at less cost.
        """
        vtol = design_tolerance(shaper)
        trains = [(p.amplitudes, p.times) for p in (parts or (shaper,))]
        # short trains are cheap per point: scan in long chunks (fewer calls)
        chunk = max(_SCAN_CHUNK, 8192 // max(len(A) for A, _ in trains))
        count = int(round(_BAND_SPAN / _BAND_STEP))
        centre = int(round(1.0 / _BAND_STEP)) - 1            # the ratio 1
        bands = []
        for mode in shaper.modes:
            step = _BAND_STEP * mode.omega_n

            def V(first, n, mode=mode, step=step):
                return product_vibration(trains, (first + 1) * step, step, n, mode.zeta)

            level = vtol * (1.0 + 1e-9)
            if chunk >= count:   # short trains: the whole grid in one evaluation
                idx = _band_around(V(0, count), centre, level)
            else:
                idx = _band_index(V, count, centre, level, chunk)
            if idx is None:
                continue  # nothing promised at this mode
            lo, hi = idx
            bands.append(((lo + 1) * step, step, hi - lo + 1, mode))
        return cls(vtol, tuple(bands))

    def rescaled(self, shaper: Shaper) -> 'Promise':
        """
        Return this promise for ``shaper``, the same one-mode design at another omega_n.

        Every band scales with omega_n.
        """
        (mode,) = shaper.modes
        out = []
        for w0, step, n, old in self.bands:
            f = mode.omega_n / old.omega_n
            out.append((w0 * f, step * f, n, mode))
        return Promise(self.vtol, tuple(out))


def shortfall(taps: Taps, promise: Promise | None = None) -> str | None:
    """
    Return why ``taps`` do not meet the bounds of a realization, or None if they do.

    The bounds: nonnegative, unit sum, residual vibration at every designed
    zero at most :data:`RESIDUAL_BOUND`, and the design's promise kept (V
    under :data:`PROMISE_FACTOR` x tolerance over at least
    :data:`PROMISE_FRACTION` of each mode's band).
    """
    h = taps.taps
    nyquist = 0.5 * taps.rate_hz
    # the highest frequency_hz of the zeros and modes (the division keeps the order)
    top = max([z.omega for z in taps.shaper.zeros] + [m.omega_n for m in taps.shaper.modes]
              + [0.0]) / (2.0 * math.pi)
    if top >= nyquist:
        return (f'{top:.4g} Hz is at or above the Nyquist frequency {nyquist:.4g} Hz, '
                f'where only its alias would be cancelled')
    if h.min() < 0.0:
        return f'a tap is negative ({h.min():.3g})'
    if abs(h.sum() - 1.0) > _SUM_TOL:
        return f'taps sum to {h.sum():.15g}, not 1'
    zeros = taps.shaper.zeros
    if zeros:
        t = taps.times
        poles = taps.shaper.poles
        # eq. (1) at every zero at once: |sum h_k exp(-s t_k)| exp(Re(s) t_last)
        vib = np.abs(_mode_rows(poles, t, float(t[-1])) @ taps.values)
        for z, v in zip(zeros, vib):
            if not v <= RESIDUAL_BOUND:
                return (f'residual vibration {v:.2g} at the zero {z.frequency_hz:.4g} Hz '
                        f'exceeds {RESIDUAL_BOUND:g}')
    promise = promise or Promise.of(taps.shaper)
    limit = PROMISE_FACTOR * promise.vtol
    for w0, step, n, mode in promise.bands:
        V = uniform_vibration(taps.values, taps.times, w0, step, n, mode.zeta)
        kept = np.count_nonzero(V <= limit) / len(V)
        if kept < PROMISE_FRACTION:
            return (f'V stays under {100 * limit:.3g} % over only {100 * kept:.1f} % '
                    f"of the design's band around {mode.frequency_hz:.4g} Hz")
    return None


def _attempt(shaper: Shaper, rate_hz: float, promise: Promise,
             warm: Warm | None = None) -> tuple[Taps, str | None, Warm | None]:
    h, warm = _project(shaper, rate_hz, warm)
    taps = Taps(h, float(rate_hz), shaper)
    return taps, shortfall(taps, promise), warm


def _highest_mode_hz(shaper: Shaper) -> float:
    return max((m.frequency_hz for m in shaper.modes), default=0.0)


def lowest_rate(shaper: Shaper, above: float = 0.0,
                _promise: Promise | None = None) -> float | None:
    """
    Return the lowest whole-Hz rate above ``above`` from which every rate works.

    Every whole-Hz rate from it up to :data:`SAFE_RATIO` x the highest mode
    frequency works.

    Searches down from that ceiling, one Hz at a time, to the first rate that
    fails (or to ``above``); if the ceiling itself fails, searches up from it
    (in steps of 1 %) to 8 times the ceiling.  None if no rate there works.
    """
    promise = _promise or Promise.of(shaper)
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


def check_length(shaper: Shaper, rate_hz: float, max_taps: int = MAX_TAPS) -> int:
    """
    Return how many taps ``shaper`` spans at ``rate_hz``.

    ValueError with the reason when that is more than ``max_taps``.
    """
    rate = float(rate_hz)
    n_taps = int(math.floor(shaper.duration * rate)) + 2
    if n_taps > max_taps:
        raise ValueError(f'the shaper lasts {shaper.duration:.4g} s, {n_taps} taps at rate_hz '
                         f'{rate:g} Hz (at most {max_taps}): raise omega_n or lower rate_hz')
    return n_taps


def _describe(shaper: Shaper) -> str:
    name = shaper.spec.get('shaper', 'shaper')
    modes = ', '.join(f'{m.frequency_hz:.2f} Hz' for m in shaper.modes)
    return f'{name}, {modes}' if modes else name


def realize(shaper: Shaper, rate_hz: float) -> Taps:
    """
    Return taps at ``rate_hz`` for ``shaper`` (see the module docstring).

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
    >>> from zshaper_ros.core.design import design
    >>> from zshaper_ros.core.analysis import taps_vibration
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
    zshaper_ros.core.realize.RateTooLowError: rate_hz 5 is too low ...

    """
    return realize_from(shaper, rate_hz)[0]


def realize_from(shaper: Shaper, rate_hz: float, warm: Warm | None = None,
                 promise: Promise | None = None,
                 search_limit: int | None = None) -> tuple[Taps, Warm | None]:
    """
    Realize as :func:`realize` does, from a warm start; return the taps and the next start.

    The start is ``warm`` (the :class:`Warm` a previous realization
    returned) and the taps are judged against ``promise`` (precomputed by
    the caller, e.g. rescaled from a design of the same family); returns
    the taps and the warm start for the next call.  The taps are the same
    whatever the start (the projection has one solution).

    ``search_limit``: when the rate is refused and finding the lowest rate
    that works would take more than this many realizations (one per whole
    Hz between the rate and :data:`SAFE_RATIO` times the highest mode), the
    error brackets it instead (above twice the highest zero, at most the
    ceiling if that works) and its ``lowest_rate_hz`` is None: a caller with
    a deadline answers at once.  ``search_limit=0``: the error names the
    problem only (one realization in all, what a retune can afford).
    """
    rate = check_positive_finite('rate_hz', rate_hz)
    promise = promise or Promise.of(shaper)
    taps, problem, warm = _attempt(shaper, rate, promise, warm)
    if problem is None:
        return taps, warm
    if search_limit == 0:
        raise RateTooLowError(f'rate_hz {rate:g} is too low for this design '
                              f'({_describe(shaper)}): {problem}', rate, None)
    top = max(math.ceil(SAFE_RATIO * _highest_mode_hz(shaper)), math.floor(rate) + 1, 1)
    if search_limit is not None and top - rate > search_limit:
        floor_hz = 2.0 * max([z.frequency_hz for z in shaper.zeros]
                             + [_highest_mode_hz(shaper)])
        where = f'the lowest rate that works is above {floor_hz:.6g} Hz (twice its highest zero)'
        if _attempt(shaper, top, promise)[1] is None:
            where += f' and at most {top:g} Hz'
        raise RateTooLowError(f'rate_hz {rate:g} is too low for this design '
                              f'({_describe(shaper)}): {where} ({problem})', rate, None)
    low = lowest_rate(shaper, above=rate, _promise=promise)
    where = (f'the lowest rate that works is {low:g} Hz' if low is not None
             else 'no rate up to 64 times its highest mode frequency works')
    raise RateTooLowError(f'rate_hz {rate:g} is too low for this design ({_describe(shaper)}): '
                          f'{where} ({problem})', rate, low)
