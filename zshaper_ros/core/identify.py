# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Modal identification and shaper recommendation (pure numpy/scipy, no ROS).

The pieces of ``zshaper identify``, usable on their own: the excitation
(:func:`chirp`, :func:`step`, :func:`ramp`), the measurement's time base
(:func:`resample`, :func:`lockstep_times`, :func:`pair_stamps`,
:func:`interval_jitter`, :func:`loop_timing`), the identification
(:func:`identify`: FRF, candidate mode sets on it, output-error refinement on
the samples decimated to about 4 f_max, the mode count by per-mode evidence
against the residual's own spectrum, with pruning, the chosen set refitted at
the full rate) and the recommendation (:func:`recommend`: the
shortest shaper of the design library within ``vtol`` over every mode's
band).  The method is described in doc/identify.md and doc/design.md
(Identification).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Optional, Sequence

import numpy as np
from scipy import fft, linalg, ndimage, optimize, signal

from .analysis import residual_vibration
from .design import design_modes

__all__ = [
    'chirp', 'step', 'ramp', 'resample', 'FRF', 'frf_estimate', 'ModeEstimate',
    'Identification', 'identify', 'NoModeIdentified', 'matrix_pencil', 'Candidate',
    'Recommendation', 'recommend', 'CANDIDATES', 'model_frf', 'report', 'lockstep_times',
    'interval_jitter', 'loop_timing', 'pair_stamps', 'EVIDENCE_MIN', 'EVIDENCE_STRONG',
    'measured',
]


# --------------------------------------------------------------------------
# excitation

def _raised_cosine(x: np.ndarray) -> np.ndarray:
    """0 at x <= 0, 1 at x >= 1, a raised cosine between."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def _check(name: str, value, lo: float = 0.0, strict: bool = True) -> float:
    v = float(value)
    if not math.isfinite(v) or (v <= lo if strict else v < lo):
        raise ValueError(f'{name} must be a finite number {">" if strict else ">="} {lo:g}, '
                         f'got {value!r}')
    return v


def chirp(duration: float, rate_hz: float, f_min: float, f_max: float, amplitude: float,
          method: str = 'logarithmic', ramp_s: Optional[float] = None) -> np.ndarray:
    """
    Return chirp offsets sweeping ``f_min`` -> ``f_max`` Hz.

    Chirp offsets at ``rate_hz`` for ``duration`` s: the instantaneous
    frequency sweeps ``f_min`` -> ``f_max`` Hz (``linear`` or
    ``logarithmic``), the envelope ramps from 0 to ``amplitude`` and back
    over ``ramp_s`` at each end (default: 10 % of the duration, at most 2 s),
    so the first and last samples are 0 and ``|u| <= amplitude``.
    """
    duration, rate_hz = _check('duration', duration), _check('rate_hz', rate_hz)
    f_min, f_max = _check('f_min', f_min), _check('f_max', f_max)
    amplitude = _check('amplitude', amplitude)
    if f_max <= f_min:
        raise ValueError(f'f_max must be above f_min, got {f_min:g} and {f_max:g} Hz')
    if f_max >= rate_hz / 2:
        raise ValueError(f'f_max must be below half the rate ({rate_hz / 2:g} Hz), '
                         f'got {f_max:g} Hz')
    if method not in ('linear', 'logarithmic'):
        raise ValueError(f'method must be linear or logarithmic, got {method!r}')
    n = int(round(duration * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    ramp_s = min(0.1 * duration, 2.0) if ramp_s is None else _check('ramp_s', ramp_s, strict=False)
    ramp_s = min(ramp_s, duration / 2)
    envelope = np.ones(n) if ramp_s == 0 else (_raised_cosine(t / ramp_s)
                                               * _raised_cosine((duration - t) / ramp_s))
    u = amplitude * envelope * np.sin(_chirp_phase(t, f_min, f_max, duration, method))
    u[0] = u[-1] = 0.0
    return u


def _chirp_phase(t, f0, f1, T, method):
    if method == 'linear':
        return 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / T * t ** 2)
    k = math.log(f1 / f0) / T
    return 2 * np.pi * f0 * (np.exp(k * t) - 1.0) / k


def step(duration: float, rate_hz: float, amplitude: float, rise_s: float = 0.0) -> np.ndarray:
    """
    Return step offsets rising to ``amplitude``.

    Step offsets: 0 -> ``amplitude`` along a raised cosine of ``rise_s``
    (0: at the first tick), then held until ``duration`` s.
    """
    duration, rate_hz = _check('duration', duration), _check('rate_hz', rate_hz)
    amplitude = float(amplitude)
    if not math.isfinite(amplitude) or amplitude == 0:
        raise ValueError(f'amplitude must be a finite nonzero number, got {amplitude!r}')
    rise_s = _check('rise_s', rise_s, strict=False)
    n = int(round(duration * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    if rise_s == 0:
        u = np.full(n, amplitude)
        u[0] = 0.0
        return u
    return amplitude * _raised_cosine(t / rise_s)


def ramp(start: float, stop: float, duration: float, rate_hz: float) -> np.ndarray:
    """
    Return a raised-cosine move from ``start`` to ``stop``.

    A raised-cosine move from ``start`` to ``stop`` over ``duration`` s
    (both ends included; a single sample if the duration is 0).
    """
    n = max(1, int(round(max(0.0, duration) * rate_hz)) + 1)
    if n == 1:
        return np.array([float(stop)])
    return start + (stop - start) * _raised_cosine(np.linspace(0.0, 1.0, n))


# --------------------------------------------------------------------------
# measurement

def measured(t, grid, factor: float = 2.5) -> np.ndarray:
    """
    Return which grid points lie between two samples closer than ``factor`` median intervals.

    Interpolation over a stall of the samples is no measurement of what
    happened in it (an oscillation interpolated linearly over 20 ms is
    another signal): such grid points are masked out of the fit.
    """
    t = np.sort(np.asarray(t, float))
    grid = np.asarray(grid, float)
    if t.size < 3:
        return np.ones(grid.size, bool)
    d = np.diff(t)
    limit = factor * float(np.median(d[d > 0])) if np.any(d > 0) else math.inf
    i = np.clip(np.searchsorted(t, grid, side='right') - 1, 0, t.size - 2)
    inside = (grid >= t[0]) & (grid <= t[-1])
    return inside & (d[i] <= max(limit, 1e-12)) | np.isin(grid, t)


def resample(t, x, rate_hz: float, start: Optional[float] = None,
             stop: Optional[float] = None) -> tuple[np.ndarray, np.ndarray, int]:
    """
    Resample ``x`` at times ``t`` onto a uniform grid.

    ``(grid, values, dropped)``: samples ``x`` at times ``t`` (s)
    interpolated linearly onto a uniform grid at ``rate_hz`` from ``start``
    to ``stop`` (default: the first and last finite sample).  Samples whose
    time or value is not finite are dropped (``dropped`` counts them), as are
    repeated times (the later kept).
    """
    t = np.asarray(t, dtype=float).ravel()
    x = np.asarray(x, dtype=float).ravel()
    if t.shape != x.shape:
        raise ValueError(f'times and values must have the same length ({t.size} != {x.size})')
    ok = np.isfinite(t) & np.isfinite(x)
    dropped = int(t.size - ok.sum())
    t, x = t[ok], x[ok]
    if t.size < 2:
        raise ValueError(f'need at least 2 finite samples, got {t.size}')
    order = np.argsort(t, kind='stable')
    t, x = t[order], x[order]
    last = np.concatenate((np.diff(t) > 0, [True]))
    t, x = t[last], x[last]
    start = t[0] if start is None else float(start)
    stop = t[-1] if stop is None else float(stop)
    n = int(math.floor((stop - start) * rate_hz + 1e-6)) + 1
    if n < 2:
        raise ValueError('the samples span less than two periods of the rate')
    grid = start + np.arange(n) / rate_hz
    return grid, np.interp(grid, t, x), dropped


# --------------------------------------------------------------------------
# transfer-function estimate

@dataclass
class FRF:
    """
    A transfer-function estimate.

    A transfer-function estimate: frequencies (Hz), complex ``H`` and the
    magnitude-squared coherence.
    """

    frequency_hz: np.ndarray
    H: np.ndarray
    coherence: np.ndarray


def frf_estimate(u, y, rate_hz: float, segment_s: Optional[float] = None) -> FRF:
    """
    Estimate the transfer function ``H1`` of ``u`` to ``y`` and its coherence.

    ``H1 = P_uy / P_uu`` and the coherence of ``u`` (excitation) and ``y``
    (response), both at ``rate_hz``: Welch averages of Hann-windowed
    segments of ``segment_s`` (default: an eighth of the record, at least
    1 s), half overlapping.
    """
    u, y = np.asarray(u, float), np.asarray(y, float)
    n = len(u)
    seg = int(round((segment_s or max(1.0, n / rate_hz / 8.0)) * rate_hz))
    seg = max(16, min(n, seg))
    u0, y0 = u - u.mean(), y - y.mean()
    f, Puu = signal.welch(u0, rate_hz, nperseg=seg)
    _, Pyy = signal.welch(y0, rate_hz, nperseg=seg)
    _, Puy = signal.csd(u0, y0, rate_hz, nperseg=seg)
    with np.errstate(divide='ignore', invalid='ignore'):
        H = Puy / Puu
        coh = np.abs(Puy) ** 2 / (Puu * Pyy)
    H = np.where(np.isfinite(H), H, 0.0)
    coh = np.clip(np.where(np.isfinite(coh), coh, 0.0), 0.0, 1.0)
    return FRF(f, H, coh)


# --------------------------------------------------------------------------
# the model

def _den(s: np.ndarray, w: float, z: float) -> np.ndarray:
    return s * s + 2.0 * z * w * s + w * w


def _frf_columns(s: np.ndarray, omegas, zetas, tau: float, order: int = 0) -> np.ndarray:
    """
    Return the complex columns of the model's linear coefficients.

    Complex columns of the model's linear coefficients at ``s = j 2 pi f``:
    d0 .. d_order, then (b_i, c_i) per mode, all delayed by tau.
    """
    cols = [s ** j for j in range(order + 1)]
    for w, z in zip(omegas, zetas):
        d = _den(s, w, z)
        cols += [w * w / d, w * s / d]   # scaled so coefficients are O(gain)
    return np.exp(-s * tau)[:, None] * np.column_stack(cols)


def model_frf(frequency_hz, params: dict) -> np.ndarray:
    """
    Return the fitted model's complex FRF at ``frequency_hz``.

    The fitted model's complex FRF at ``frequency_hz`` (``params`` as in
    :attr:`Identification.model`).
    """
    s = 2j * np.pi * np.asarray(frequency_hz, float)
    cols = _frf_columns(s, params['omegas'], params['zetas'], params['tau'], params['order'])
    return cols @ np.asarray(params['coefficients'], float)


def _shift(u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Return ``u(t - tau)`` on the same grid (linear interpolation, the end values held)."""
    if tau == 0.0:
        return u
    x = tau / dt
    m = int(math.floor(x))
    frac = x - m
    n = len(u)
    idx = np.arange(n) - m
    lo = u[np.clip(idx, 0, n - 1)]
    hi = u[np.clip(idx - 1, 0, n - 1)]
    return lo + frac * (hi - lo)


def _mode_columns(u: np.ndarray, dt: float, w: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the responses of ``w^2/den`` and ``w s/den`` to ``u``.

    Responses of ``w^2/den`` and ``w s/den`` to ``u`` under a first-order
    hold, exact, from rest at ``u[0]``.

    Both share the pole ``p``: with ``x' = p x + u`` and ``u`` linear between
    samples, ``x[k+1] = a x[k] + b0 u[k] + b1 u[k+1]``, ``a = exp(p dt)``,
    ``b1 = -1/p + (a - 1) / (p^2 dt)``, ``b0 = (a - 1)/p - b1``; each
    response is ``2 Re(r x)`` with ``r`` its residue at ``p``.
    """
    p = complex(-z * w, w * math.sqrt(max(0.0, 1.0 - z * z)))
    a = complex(np.exp(p * dt))
    b1 = -1.0 / p + (a - 1.0) / (p * p * dt)
    b0 = (a - 1.0) / p - b1
    u0 = float(u[0])
    x = signal.lfilter([b1, b0], [1.0, -a], u - u0)
    d = p - p.conjugate()
    r1, r2 = w * w / d, w * p / d
    xr, xi = x.real, x.imag
    # plus the steady state for u0: w^2/den -> u0, w s/den -> 0
    return ((2.0 * r1.real) * xr - (2.0 * r1.imag) * xi + u0,
            (2.0 * r2.real) * xr - (2.0 * r2.imag) * xi)


def _time_columns(u: np.ndarray, dt: float, omegas, zetas, tau: float,
                  order: int = 0) -> np.ndarray:
    """
    Return the columns of the time-domain model.

    Columns of the time-domain model: an offset, the delayed excitation
    and its first ``order`` derivatives, two per mode.
    """
    us = _shift(u, dt, tau)
    cols = [np.ones_like(us), us]
    for _ in range(order):
        cols.append(np.gradient(cols[-1], dt))
    for w, z in zip(omegas, zetas):
        cols.extend(_mode_columns(us, dt, w, z))
    return np.column_stack(cols)


def _project(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the least-squares coefficients and residual of ``y ~ A c``.

    Least-squares coefficients and residual of ``y ~ A c`` (columns
    scaled for conditioning).
    """
    scale = np.sqrt(np.einsum('ij,ij->j', A, A))
    scale[scale == 0] = 1.0
    As = A / scale
    # normal equations of unit columns: orders of magnitude faster than an
    # SVD of a tall matrix where BLAS threads compete, and accurate enough
    # for these well-scaled columns; least squares if they are degenerate
    G = As.T @ As
    try:
        c = np.linalg.solve(G + 1e-13 * np.eye(len(G)), As.T @ y)
    except np.linalg.LinAlgError:
        c, *_ = np.linalg.lstsq(As, y, rcond=None)
    c = c / (scale[:, None] if c.ndim > 1 else scale)
    return c, y - A @ c


class _Fit:
    """A fit of a given mode count: nonlinear parameters and what follows."""

    def __init__(self, omegas, zetas, tau, rss, coefficients, n, jac=None, n_linear=0):
        self.omegas = np.asarray(omegas, float)
        self.zetas = np.asarray(zetas, float)
        self.tau = float(tau)
        self.rss = float(rss)
        self.coefficients = np.asarray(coefficients, float)
        self.n = n
        self.jac = jac
        self.n_params = 2 * len(self.omegas) + 1 + n_linear
        self.converged = True

    @property
    def k(self) -> int:
        return len(self.omegas)

    @property
    def bic(self) -> float:
        return self.n * math.log(max(self.rss, 1e-300) / self.n) + self.n_params * math.log(self.n)


def _unpack(x: np.ndarray, k: int):
    return x[0:2 * k:2], x[1:2 * k:2], x[2 * k]


def _pack(omegas, zetas, tau) -> np.ndarray:
    x = np.empty(2 * len(omegas) + 1)
    x[0:2 * len(omegas):2], x[1:2 * len(omegas):2], x[-1] = omegas, zetas, tau
    return x


ZETA_MAX = 0.9


def _to_free(omegas, zetas, tau) -> np.ndarray:
    """
    Map (omegas, zetas, tau) to unbounded coordinates.

    Unbounded coordinates of (omegas, zetas, tau): log omega,
    sqrt(zeta), tau (so that MINPACK's Levenberg-Marquardt, which takes no
    bounds, keeps omega > 0 and zeta >= 0).
    """
    return _pack(np.log(omegas), np.sqrt(np.clip(zetas, 0.0, ZETA_MAX)), tau)


def _from_free(x: np.ndarray, k: int, tau_lo: float, tau_hi: float):
    a, b, t = _unpack(x, k)
    return (np.exp(np.clip(a, -5.0, 15.0)), np.minimum(b * b, ZETA_MAX),
            float(np.clip(t, tau_lo, tau_hi)))


def _minimize(residual, omegas, zetas, tau, tau_lo, tau_hi, max_nfev, jacobian=None,
              ftol=1e-9):
    """
    Run Levenberg-Marquardt on the free coordinates.

    Levenberg-Marquardt on the free coordinates; returns (omegas, zetas,
    tau, converged).  ``jacobian(omegas, zetas, tau)``, if given, is the
    residual's in those (columns in :func:`_pack` order); else forward
    differences.  ``ftol``: the relative reduction of the cost that stops it.
    """
    k = len(omegas)

    def res(x):
        return residual(*_from_free(x, k, tau_lo, tau_hi))

    def jac(x):
        a, b, t = _unpack(x, k)
        J = jacobian(*_from_free(x, k, tau_lo, tau_hi)).copy()
        # the chain rule through _from_free (0 where it clips)
        J[:, 0:2 * k:2] *= np.where((a < -5.0) | (a > 15.0), 0.0, np.exp(np.clip(a, -5.0, 15.0)))
        J[:, 1:2 * k:2] *= np.where(b * b < ZETA_MAX, 2.0 * b, 0.0)
        J[:, 2 * k] *= float(tau_lo < t < tau_hi)
        return J
    x0 = _to_free(omegas, zetas, tau)
    sol = optimize.least_squares(res, x0, jac=jac if jacobian else '2-point', method='lm',
                                 x_scale='jac', diff_step=1e-7, max_nfev=max_nfev, ftol=ftol,
                                 xtol=min(1e-7, ftol))
    return (*_from_free(sol.x, k, tau_lo, tau_hi), sol.status > 0)


def _jacobian(residual, omegas, zetas, tau, r0) -> np.ndarray:
    """
    Return the forward-difference Jacobian of ``residual``.

    Forward-difference Jacobian of ``residual`` in (omega_i, zeta_i, tau)
    (columns in :func:`_pack` order), for the covariance.
    """
    x = _pack(omegas, zetas, tau)
    k = len(omegas)
    cols = []
    for j in range(len(x)):
        h = 1e-6 * max(abs(x[j]), 1e-2)
        xp = x.copy()
        xp[j] += h
        cols.append((residual(*_unpack(xp, k)) - r0) / h)
    return np.column_stack(cols)


class _Problem:
    """The data and both residuals (FRF and time domain) of one record."""

    def __init__(self, u, y, rate_hz, f_min, f_max, frf: FRF, order: int):
        self.u, self.y, self.rate_hz, self.dt = u, y, rate_hz, 1.0 / rate_hz
        self.mask: Optional[np.ndarray] = None
        self.order = order
        self.f_min, self.f_max = f_min, f_max
        self.frf = frf
        f = frf.frequency_hz
        band = (f >= f_min) & (f <= f_max) & (f > 0)
        self.band = band
        self.s = 2j * np.pi * f[band]
        coh = frf.coherence[band]
        # H1's variance goes as (1 - coh) / coh: weight by its inverse root
        self.weight = np.sqrt(np.clip(coh, 1e-3, None) / np.clip(1.0 - coh, 1e-2, None))
        self.H = frf.H[band]
        self.w_lo = 2 * np.pi * 0.5 * f_min
        self.w_hi = 2 * np.pi * min(2.0 * f_max, 0.45 * rate_hz)
        self.tau_max = 0.5
        self.seg_s = max(1.0, len(u) / rate_hz / 8.0)
        self.taus = np.arange(0.0, self.tau_max, 1.0 / (8.0 * f_max))
        self.y_norm = float(np.linalg.norm(y - np.mean(y))) or 1.0

    # -- frequency domain ---------------------------------------------------
    def frf_residual(self, omegas, zetas, tau):
        A = _frf_columns(self.s, omegas, zetas, tau, self.order) * self.weight[:, None]
        b = self.H * self.weight
        Ar = np.vstack((A.real, A.imag))
        br = np.concatenate((b.real, b.imag))
        c, r = _project(Ar, br)
        return c, r

    def grid_search(self, omegas, zetas, taus) -> tuple[float, float, float]:
        """
        Return the (w, zeta) of one more mode and the delay among ``taus`` that fit best.

        Given the modes so far, every (w, zeta, tau) of a grid is scored at
        once: a delay multiplies the data by ``exp(s tau)`` instead of the
        columns (the same weighted residual, since ``|exp(s tau)| = 1``), so
        the columns and their projections do not depend on the delay and
        all delays are one matrix product.
        """
        freqs = np.geomspace(self.f_min, self.f_max, 240)
        ws = (2 * np.pi * freqs)[:, None] * np.ones(3)[None, :]
        zs = np.ones(len(freqs))[:, None] * np.array([0.01, 0.05, 0.2])[None, :]
        ws, zs = ws.ravel(), zs.ravel()
        far = np.ones(len(ws), bool)
        for w0 in omegas:
            far &= np.abs(ws / w0 - 1.0) >= 0.02
        ws, zs = ws[far], zs[far]
        if len(ws) == 0:
            return None, None, None
        s = self.s[None, :]
        wgt = self.weight[None, :]
        d = s * s + 2.0 * (zs * ws)[:, None] * s + (ws * ws)[:, None]
        n1, n2 = wgt * (ws * ws)[:, None] / d, wgt * ws[:, None] * s / d
        A = _frf_columns(self.s, omegas, zetas, 0.0, self.order) * self.weight[:, None]
        Ar = np.vstack((A.real, A.imag))
        Q, _ = np.linalg.qr(Ar / np.linalg.norm(Ar, axis=0))
        taus = np.asarray(taus, float)
        b = (self.H * self.weight)[:, None] * np.exp(self.s[:, None] * taus[None, :])
        R = np.vstack((b.real, b.imag))
        R = R - Q @ (Q.T @ R)
        N1 = np.concatenate((n1.real, n1.imag), axis=1)
        N2 = np.concatenate((n2.real, n2.imag), axis=1)
        N1 = N1 - (N1 @ Q) @ Q.T
        N2 = N2 - (N2 @ Q) @ Q.T
        g11, g12, g22 = (N1 * N1).sum(1), (N1 * N2).sum(1), (N2 * N2).sum(1)
        h1, h2 = N1 @ R, N2 @ R
        det = (g11 * g22 - g12 * g12)[:, None]
        with np.errstate(divide='ignore', invalid='ignore'):
            gain = (g22[:, None] * h1 * h1 - 2 * g12[:, None] * h1 * h2
                    + g11[:, None] * h2 * h2) / det
        gain = np.where(np.isfinite(gain), gain, -math.inf)
        rss = np.einsum('ij,ij->j', R, R)[None, :] - gain
        i, j = np.unravel_index(int(np.argmin(rss)), rss.shape)
        return float(ws[i]), float(zs[i]), float(taus[j])

    def frf_jacobian(self, omegas, zetas, tau) -> np.ndarray:
        """Return the Jacobian of the FRF residual in (omega_i, zeta_i, tau) (as time_jacobian)."""
        A = _frf_columns(self.s, omegas, zetas, tau, self.order) * self.weight[:, None]
        Ar = np.vstack((A.real, A.imag))
        c, _ = _project(Ar, np.concatenate(((self.H * self.weight).real,
                                            (self.H * self.weight).imag)))
        s, k, j0 = self.s, len(omegas), self.order + 1
        lag = np.exp(-s * tau) * self.weight
        D = np.empty((len(s), 2 * k + 1), complex)
        for i, (w, z) in enumerate(zip(omegas, zetas)):
            b, cc = c[j0 + 2 * i], c[j0 + 2 * i + 1]
            d = _den(s, w, z)
            dd_w, dd_z = 2.0 * z * s + 2.0 * w, 2.0 * w * s
            num = b * w * w + cc * w * s
            D[:, 2 * i] = lag * ((2.0 * b * w + cc * s) / d - num * dd_w / (d * d))
            D[:, 2 * i + 1] = lag * (-num * dd_z / (d * d))
        D[:, 2 * k] = -s * (A @ c)
        return -_project(Ar, np.vstack((D.real, D.imag)))[1]

    def fit_frf(self, omegas, zetas, tau):
        """Refine on the FRF; returns (omegas, zetas, tau, rss)."""
        def res(w, z, t):
            return self.frf_residual(w, z, t)[1]
        w, z, t, _ = _minimize(res, omegas, zetas, tau, -0.05, self.tau_max, 200,
                               self.frf_jacobian)
        r = res(w, z, t)
        return w, z, t, float(r @ r)

    # -- time domain -----------------------------------------------------------
    def columns(self, omegas, zetas, tau):
        """Return the model's time-domain columns: see :func:`_time_columns`."""
        return self._columns(omegas, zetas, tau)[0]

    def _columns(self, omegas, zetas, tau):
        """Return the columns and the delayed excitation the modes see."""
        return (_time_columns(self.u, self.dt, omegas, zetas, tau, self.order),
                _shift(self.u, self.dt, tau))

    def time_residual(self, omegas, zetas, tau):
        A, um = self._columns(omegas, zetas, tau)
        c, r = self.project(A)
        self._last = (_pack(omegas, zetas, tau).tobytes(), A, um, c)
        return c, r

    def time_jacobian(self, omegas, zetas, tau) -> np.ndarray:
        """
        Return the Jacobian of the time residual in (omega_i, zeta_i, tau).

        Kaufman's variable projection: ``-P (dA/dx) c`` with ``P`` the
        projector off the columns, ``c`` their coefficients; each mode's
        derivative needs its own columns only.
        """
        key = _pack(omegas, zetas, tau).tobytes()
        if getattr(self, '_last', (None,))[0] != key:
            self.time_residual(omegas, zetas, tau)
        _, A, um, c = self._last
        k, j0 = len(omegas), 2 + self.order
        D = np.empty((len(self.y), 2 * k + 1))
        for i, (w, z) in enumerate(zip(omegas, zetas)):
            ci = c[j0 + 2 * i:j0 + 2 * i + 2]
            m0 = A[:, j0 + 2 * i:j0 + 2 * i + 2] @ ci
            for j, (dw, dz) in enumerate(((1e-6 * w, 0.0), (0.0, 1e-6 * max(z, 1e-2)))):
                m1 = np.column_stack(_mode_columns(um, self.dt, w + dw, z + dz)) @ ci
                D[:, 2 * i + j] = (m1 - m0) / (dw + dz)
        h = 1e-6 * max(abs(tau), 1e-2)
        D[:, 2 * k] = (self.columns(omegas, zetas, tau + h) @ c - A @ c) / h
        if self.mask is None:
            return -_project(A, D)[1]
        J = np.zeros_like(D)
        J[self.mask] = -_project(A[self.mask], D[self.mask])[1]
        return J

    def project(self, A):
        """
        Return the coefficients and residual of ``y ~ A c`` over the measured points.

        Grid points inside a gap of the response (a stall: no sample within
        2.5 of its intervals) are interpolation, not measurement: they take no
        part in the fit, and their residual is 0.
        """
        if self.mask is None:
            return _project(A, self.y)
        c, r = _project(A[self.mask], self.y[self.mask])
        out = np.zeros(len(self.y))
        out[self.mask] = r
        return c, out

    def fit_time(self, omegas, zetas, tau, max_nfev: int = 60, ftol: float = 1e-9) -> _Fit:
        """
        Refine the fit by output error.

        Output-error refinement from (omegas, zetas, tau); ``converged``
        is False when ``max_nfev`` evaluations did not suffice.
        """
        def res(w, z, t):
            return self.time_residual(w, z, t)[1]
        w, z, t, converged = _minimize(res, omegas, zetas, tau, -0.05, self.tau_max, max_nfev,
                                       self.time_jacobian, ftol)
        c, r = self.time_residual(w, z, t)
        fit = _Fit(w, z, t, r @ r, c, len(self.y), None, n_linear=len(c))
        fit.converged, fit.y_norm = converged, self.y_norm
        fit.residual_fn = res
        return fit

    def evidence(self, fit: _Fit) -> np.ndarray:
        """
        Return each mode's evidence in ``fit``: what it explains against the noise around it.

        The energy mode ``i`` explains is the rise of the residual sum of
        squares when its two columns are dropped (the rest re-projected).
        Under noise alone a mode fitted at a free frequency explains about
        its four parameters' worth of the noise's variance *in its own
        band*: the residual's spectrum there (Welch), not its mean, so that
        coloured noise and a structured misfit count where they are.  The
        evidence is that energy over four such variances (1 for noise).
        """
        A = self.columns(fit.omegas, fit.zetas, fit.tau)
        _, r = self.project(A)
        rss = float(r @ r)
        seg = max(16, min(len(r), int(round(self.seg_s * self.rate_hz))))
        f, S = signal.welch(r, self.rate_hz, nperseg=seg)
        df = f[1] - f[0]
        out = []
        for i, (w, z) in enumerate(zip(fit.omegas, fit.zetas)):
            j = 2 + self.order + 2 * i
            keep = [c for c in range(A.shape[1]) if c not in (j, j + 1)]
            _, r_i = self.project(A[:, keep])
            gain = max(0.0, float(r_i @ r_i) - rss)
            fi = w / (2 * np.pi)
            half = max(3.0 * z * fi, 2.0 * df)
            near = (f >= fi - half) & (f <= fi + half)
            level = float(np.mean(S[near])) if near.any() else float(np.interp(fi, f, S))
            var = max(level * self.rate_hz / 2.0, 1e-300)
            out.append(gain / (4.0 * var))
        return np.array(out)

    def baseline(self) -> _Fit:
        """No mode: the polynomial baseline alone (the delay fitted)."""
        sol = optimize.minimize_scalar(
            lambda t: float(np.sum(self.time_residual([], [], t)[1] ** 2)),
            bounds=(-0.05, self.tau_max), method='bounded',
            options={'xatol': 1e-5})
        c, r = self.time_residual([], [], sol.x)
        fit = _Fit([], [], sol.x, r @ r, c, len(self.y), None, n_linear=len(c))
        fit.y_norm = self.y_norm
        return fit


#: the time-domain fits run at about this many times f_max (see _Decimated)
DECIMATED_RATE = 4.0


def _decimation(rate_hz: float, f_max: float) -> int:
    """Return the decimation factor of the time-domain fits for ``f_max``."""
    return max(1, int(rate_hz // (DECIMATED_RATE * f_max)))


class _Decimated(_Problem):
    """
    The record low-passed and decimated by ``q``, for the candidates' time-domain fits.

    The same zero-phase FIR low-pass is applied to the excitation and the
    response, so the plant relates them as before.  The delay shifts the
    excitation through its spectrum (exact for a band-limited signal), and
    the modes' input is corrected so that their first-order hold at this
    rate acts as the one at the full rate.  The filter's reach at the
    record's end and around stalls is masked out.
    """

    def __init__(self, prob: _Problem, q: int):
        taps = signal.firwin(32 * q + 1, 0.8 / q)
        half = len(taps) // 2

        def low(x):
            x = np.concatenate((np.full(half, x[0]), x, np.full(half, x[-1])))
            return signal.fftconvolve(x, taps, mode='valid')[::q]
        super().__init__(low(prob.u), low(prob.y), prob.rate_hz / q, prob.f_min, prob.f_max,
                         prob.frf, prob.order)
        self.q, self.tau_max, self.taus, self.seg_s = q, prob.tau_max, prob.taus, prob.seg_s
        bad = np.zeros(len(prob.y), bool) if prob.mask is None else ~prob.mask
        bad[-half:] = True
        bad = ndimage.maximum_filter1d(bad.astype(np.uint8), 2 * half + 1) > 0
        self.mask = ~bad[::q][:len(self.y)]
        u, n = self.u, len(self.u)
        # padded so that a delay in (-0.05, tau_max) wraps only held values
        pad = int(math.ceil((self.tau_max + 0.1) * self.rate_hz)) + 4
        back = u[-1] + (u[0] - u[-1]) * _raised_cosine(np.linspace(0.0, 1.0, pad))
        ext = np.concatenate((np.full(pad, u[0]), u, np.full(pad, u[-1]), back,
                              np.full(pad, u[0])))
        m = fft.next_fast_len(len(ext), real=True)
        ext = np.concatenate((ext, np.full(m - len(ext), u[0])))
        f = np.fft.rfftfreq(m, self.dt)
        self._spectrum, self._jw, self._m, self._span = (
            fft.rfft(ext), 2j * np.pi * f, m, slice(pad, pad + n))
        self._hold = (np.sinc(f / prob.rate_hz) / np.sinc(f / self.rate_hz)) ** 2

    def _columns(self, omegas, zetas, tau):
        """Return the columns as :func:`_time_columns` does, the delay exact."""
        shifted = self._spectrum * np.exp(-self._jw * tau)

        def back(x):
            return fft.irfft(x, self._m)[self._span]
        us = back(shifted)
        cols = [np.ones_like(us), us]
        for j in range(1, self.order + 1):
            cols.append(back(shifted * self._jw ** j))
        um = back(shifted * self._hold)
        for w, z in zip(omegas, zetas):
            cols.extend(_mode_columns(um, self.dt, w, z))
        return np.column_stack(cols), um


def matrix_pencil(x, dt: float, order: int) -> np.ndarray:
    """
    Return the continuous-time poles of the damped exponentials in ``x``.

    Continuous-time poles ``s`` (1/s) of the damped exponentials in
    ``x`` (samples ``dt`` apart), by the matrix-pencil method keeping
    ``order`` singular values; also returns what is not a mode (real poles).
    """
    x = np.asarray(x, float)
    n = len(x)
    L = max(order + 1, n // 3)
    Y = linalg.hankel(x[:n - L], x[n - L - 1:])
    _, _, Vh = linalg.svd(Y, full_matrices=False)
    V = Vh[:order].T
    z = linalg.eigvals(np.linalg.pinv(V[:-1]) @ V[1:])
    z = z[np.abs(z) > 1e-12]
    return np.log(z.astype(complex)) / dt


def _pencil_candidates(u, y, rate_hz, f_min, f_max, max_modes) -> list[tuple[float, float]]:
    """
    Return (w, zeta) of the oscillations in a free decay.

    (w, zeta) of the oscillations in the longest stretch where the
    command holds still after it has moved (a step's free decay), strongest
    first.
    """
    du = np.abs(np.diff(u))
    scale = max(float(np.ptp(u)), 1e-300)
    still = np.concatenate(([False], du <= 1e-9 * scale))
    moved = np.cumsum(np.concatenate(([0.0], du))) > 1e-9 * scale
    still &= moved
    # longest run of still samples
    best, run_start = (0, 0), None
    for i, s in enumerate(np.concatenate((still, [False]))):
        if s and run_start is None:
            run_start = i
        elif not s and run_start is not None:
            if i - run_start > best[1] - best[0]:
                best = (run_start, i)
            run_start = None
    seg = y[best[0]:best[1]]
    if len(seg) < 16:
        return []
    q = max(1, int(rate_hz / (8.0 * f_max)))
    seg = seg[::q][:1500]
    seg = seg - seg[-len(seg) // 4:].mean()
    dt = q / rate_hz
    s = matrix_pencil(seg, dt, min(2 * max_modes + 2, len(seg) // 3))
    s = s[s.imag > 0]
    w = np.abs(s)
    zeta = -s.real / np.where(w > 0, w, 1.0)
    keep = (w >= 2 * np.pi * 0.5 * f_min) & (w <= 2 * np.pi * 2 * f_max) & (zeta < 0.6)
    s, w, zeta = s[keep], w[keep], np.clip(zeta[keep], 0.0, 0.9)
    if len(s) == 0:
        return []
    t = dt * np.arange(len(seg))
    basis = np.column_stack([np.exp(si * t) for si in s])
    amp, *_ = np.linalg.lstsq(np.column_stack((basis, basis.conj(), np.ones(len(t)))),
                              seg.astype(complex), rcond=None)
    order = np.argsort(-np.abs(amp[:len(s)]))
    return [(float(w[i]), float(zeta[i])) for i in order]


# --------------------------------------------------------------------------
# the result

@dataclass
class ModeEstimate:
    """
    One identified mode.

    One identified mode: natural frequency, damping and their standard
    deviations; ``peak_gain`` is the mode term's |H| at its frequency,
    ``coherence`` the FRF coherence there.
    """

    omega_n: float
    zeta: float
    omega_std: float
    zeta_std: float
    peak_gain: float = math.nan
    coherence: float = math.nan
    evidence: float = math.nan
    weak: bool = False

    @property
    def frequency_hz(self) -> float:
        return self.omega_n / (2 * math.pi)

    @property
    def frequency_std_hz(self) -> float:
        return self.omega_std / (2 * math.pi)

    def as_dict(self) -> dict:
        return {'frequency_hz': self.frequency_hz, 'omega_n': self.omega_n, 'zeta': self.zeta,
                'frequency_std_hz': self.frequency_std_hz, 'omega_std': self.omega_std,
                'zeta_std': self.zeta_std, 'peak_gain': self.peak_gain,
                'coherence': self.coherence, 'evidence': self.evidence, 'weak': self.weak}


class NoModeIdentified(ValueError):
    """Nothing to identify (the reason is the message)."""


@dataclass
class Identification:
    """
    What :func:`identify` found.

    What :func:`identify` found.  ``modes`` sorted by frequency (empty
    when ``reason`` says why nothing was identified); ``fit_percent`` is
    100 (1 - |residual| / |y - mean y|) of the time-domain fit;
    ``model`` the fitted model (for :func:`model_frf`); ``frf`` the
    estimate; ``candidates`` the mode counts tried with their BIC.
    """

    modes: list[ModeEstimate]
    method: str
    rate_hz: float
    samples: int
    duration_s: float
    dropped: dict
    coherence_mean: float
    fit_percent: float
    delay_s: float
    frf: FRF
    model: dict
    noise_std: float
    candidates: list = field(default_factory=list)
    reason: str = ''
    #: grid points left out of the fit: inside a stall of the response
    gaps: int = 0

    @property
    def identified(self) -> bool:
        return bool(self.modes)

    def as_dict(self) -> dict:
        return {'identified': self.identified, 'reason': self.reason or None,
                'modes': [m.as_dict() for m in self.modes], 'method': self.method,
                'rate_hz': self.rate_hz, 'samples': self.samples,
                'duration_s': self.duration_s, 'dropped': dict(self.dropped),
                'coherence_mean': self.coherence_mean, 'fit_percent': self.fit_percent,
                'delay_s': self.delay_s, 'noise_std': self.noise_std,
                'mode_counts': self.candidates, 'response_gap_points': self.gaps}


def identify(t_command, command, t_response, response, rate_hz: Optional[float] = None,
             method: str = 'chirp', f_min: float = 1.0, f_max: float = 30.0,
             max_modes: int = 4, coherence_min: float = 0.5,
             measures: str = 'position') -> Identification:
    """
    Identify the modes from an excitation and the response it caused.

    Identify the modes from an excitation (``command`` at times
    ``t_command``, s) and the response it caused (``response`` at
    ``t_response``).  ``method`` is ``chirp`` or ``step`` (how the modes are
    first found); ``f_min``..``f_max`` (Hz) the excited band; ``rate_hz``
    the analysis rate (default: the command's median rate); ``measures``
    what the response is of the commanded quantity: ``position`` (the same
    quantity: the model's baseline is a gain), ``velocity`` or
    ``acceleration`` (its first or second derivative: the baseline also has
    terms in s, s^2).

    Both series are resampled onto one grid over the span they share
    (:func:`resample`; dropped samples are counted in ``dropped``).  See the
    module docstring for the model and the choice of the mode count.
    Returns an :class:`Identification` (with no modes and a ``reason`` when
    nothing is identified); ValueError for unusable input.
    """
    if method not in ('chirp', 'step'):
        raise ValueError(f'method must be chirp or step, got {method!r}')
    orders = {'position': 0, 'velocity': 1, 'acceleration': 2}
    if measures not in orders:
        raise ValueError(f"measures must be one of {', '.join(orders)}, got {measures!r}")
    if not 1 <= int(max_modes) <= 8:
        raise ValueError(f'max_modes must be in 1..8, got {max_modes!r}')
    f_min, f_max = _check('f_min', f_min), _check('f_max', f_max)
    if f_max <= f_min:
        raise ValueError(f'f_max must be above f_min, got {f_min:g} and {f_max:g} Hz')
    tc = np.asarray(t_command, float)
    tr = np.asarray(t_response, float)
    if rate_hz is None:
        d = np.diff(tc[np.isfinite(tc)])
        d = d[d > 0]
        if d.size == 0:
            raise ValueError('cannot tell the rate from the command times')
        rate_hz = 1.0 / float(np.median(d))
    rate_hz = _check('rate_hz', rate_hz)
    if f_max >= 0.5 * rate_hz:
        raise ValueError(f'f_max ({f_max:g} Hz) must be below half the rate ({rate_hz:g} Hz)')
    finite_r = np.isfinite(tr) & np.isfinite(np.asarray(response, float))
    if finite_r.sum() < 2:
        raise NoModeIdentified(f'the response has {int(finite_r.sum())} finite sample(s)')
    start = max(np.nanmin(tc), np.min(tr[finite_r]))
    stop = min(np.nanmax(tc), np.max(tr[finite_r]))
    if stop - start < 10.0 / f_min and stop - start < 2.0:
        raise ValueError(f'command and response overlap for {max(0.0, stop - start):.3g} s only')
    _, u, drop_u = resample(tc, command, rate_hz, start, stop)
    _, y, drop_y = resample(tr, response, rate_hz, start, stop)
    dropped = {'command': drop_u, 'response': drop_y}
    frf = frf_estimate(u, y, rate_hz)
    prob = _Problem(u, y, rate_hz, f_min, f_max, frf, orders[measures])
    grid = start + np.arange(len(y)) / rate_hz
    mask = measured(tr[finite_r], grid)
    if not mask.all():
        prob.mask = mask
    band_coh = frf.coherence[prob.band]
    coherence_mean = float(band_coh.mean()) if band_coh.size else 0.0
    # the candidates are fitted on the decimated record, the chosen one at the full rate
    q = _decimation(rate_hz, f_max)
    fast = _Decimated(prob, q) if q > 1 else prob
    base = fast.baseline()

    def result(fit: _Fit, modes, reason=''):
        return Identification(
            modes=modes, method=method, rate_hz=rate_hz, samples=len(y),
            duration_s=len(y) / rate_hz, dropped=dropped, coherence_mean=coherence_mean,
            fit_percent=100.0 * (1.0 - math.sqrt(fit.rss) / fit.y_norm), delay_s=fit.tau,
            frf=frf,
            model={'omegas': fit.omegas.tolist(), 'zetas': fit.zetas.tolist(), 'tau': fit.tau,
                   'coefficients': fit.coefficients[1:].tolist(), 'order': prob.order},
            noise_std=math.sqrt(fit.rss / max(1, fit.n - fit.n_params)),
            candidates=tried, reason=reason, gaps=int((~mask).sum()))

    tried = [{'modes': 0, 'bic': base.bic, 'rss': base.rss}]
    # a response unrelated to the excitation has a coherence near 1/K (K
    # averages) everywhere; a real one is coherent at least where the modes
    # respond (not necessarily over the whole band: the response may roll off
    # into the noise above them)
    coherent = float(np.mean(band_coh >= coherence_min)) if band_coh.size else 0.0
    if method == 'chirp' and coherent < 0.1:
        return result(base, [], f'low coherence: the response is not correlated with the '
                      f'excitation (coherence >= {coherence_min:g} in {100 * coherent:.0f} % '
                      f'of {f_min:g}-{f_max:g} Hz, mean {coherence_mean:.2f})')
    pencil = (_pencil_candidates(u, y, rate_hz, f_min, f_max, max_modes)
              if method == 'step' else [])
    # 1. modes added one at a time on the FRF (cheap), each set refitted
    #    jointly; 2. each set refined in the time domain; 3. the count is the
    #    largest whose every mode stands on its own evidence

    def candidate_sets():
        # one set per mode count, made only when the previous did not settle it
        omegas, zetas, tau = [], [], 0.0
        # a mode or two beyond the count asked for, to prune back from
        for k in range(1, int(max_modes) + 3):
            if method == 'chirp':
                # each new mode also picks the delay from a grid (its phase
                # wraps, and a fit with a mode missing may have bent it)
                w, z, tau_grid = prob.grid_search(omegas, zetas, prob.taus)
                if w is None:
                    return
                starts = [tau_grid] if k == 1 else [tau_grid, tau]
                omegas, zetas, tau = min((prob.fit_frf(omegas + [w], zetas + [z], t0)
                                          for t0 in starts), key=lambda x: x[3])[:3]
                omegas, zetas = list(omegas), list(zetas)
                taus = [tau]
            else:
                fresh = [(w, z) for w, z in pencil
                         if all(abs(w / w0 - 1) > 0.02 for w0 in omegas)]
                if not fresh:
                    return
                omegas, zetas = omegas + [fresh[0][0]], zetas + [fresh[0][1]]
                taus = np.concatenate(([tau], prob.taus[::4]))
            yield list(omegas), list(zetas), taus
    best, best_evidence = base, []
    previous = base

    def consider(omegas, zetas, starts):
        rss = [float(np.sum(fast.time_residual(omegas, zetas, t)[1] ** 2)) for t in starts]
        # (to the precision the count needs: the chosen set is finished below)
        fit = fast.fit_time(omegas, zetas, float(starts[int(np.argmin(rss))]), ftol=1e-6)
        evidence = fast.evidence(fit)
        bad = _unsupported(fit, evidence, f_min, f_max)
        entry = {'modes': fit.k, 'bic': fit.bic, 'rss': fit.rss,
                 'frequency_hz': (fit.omegas / (2 * np.pi)).tolist(),
                 'evidence': [float(e) for e in evidence], 'rejected': sorted(bad),
                 'accepted': bool(not bad and fit.rss < base.rss)}
        tried.append(entry)
        return fit, evidence, bad

    for omegas, zetas, taus in candidate_sets():
        starts = list(taus) + ([previous.tau] if previous.k else [])
        fit, evidence, bad = consider(omegas, zetas, starts)
        previous = fit
        while bad and len(bad) < fit.k:
            # a fit with a mode too many often has the others right: the
            # rest, refitted, is a candidate of its own (and pruned again)
            keep = [i for i in range(fit.k) if i not in bad]
            fit, evidence, bad = consider(list(fit.omegas[keep]), list(fit.zetas[keep]),
                                          [fit.tau])
        # every mode of the fit must stand on its own (see _unsupported); of
        # the fits that pass, the one that explains most
        # (an improvement by rounding only is none: the count would never settle)
        if not bad and fit.k <= max_modes and fit.rss < best.rss * (1.0 - 1e-5):
            best, best_evidence = fit, evidence
        elif best.k and len(omegas) > best.k + 1 and fit.k == best.k and np.allclose(
                np.sort(fit.omegas), np.sort(best.omegas), rtol=0.01):
            break   # two modes more came back to the same modes: the count is settled
    if best.k:  # finish it, at the full rate and tolerance
        polished = prob.fit_time(best.omegas, best.zetas, best.tau, max_nfev=400)
        evidence = prob.evidence(polished)
        bad = _unsupported(polished, evidence, f_min, f_max)
        while fast is not prob and bad and len(bad) < polished.k:
            # a mode the full rate does not support is pruned there too
            keep = [i for i in range(polished.k) if i not in bad]
            polished = prob.fit_time(polished.omegas[keep], polished.zetas[keep],
                                     polished.tau, max_nfev=400)
            evidence = prob.evidence(polished)
            bad = _unsupported(polished, evidence, f_min, f_max)
        if (fast is not prob or polished.rss <= best.rss) and not bad:
            best, best_evidence = polished, evidence
    if best.k == 0:
        return result(base, [], 'no mode: no fit with a mode explains the response better '
                      'than a baseline without one')
    return result(best, _estimates(best, prob, best_evidence))


#: a mode's evidence (the energy it explains over the noise's in its band, per
#: parameter) below which it is not reported; below EVIDENCE_STRONG it is weak
EVIDENCE_MIN = 10.0
EVIDENCE_STRONG = 30.0


def _unsupported(fit: _Fit, evidence, f_min: float, f_max: float) -> set:
    """
    Return the indices of the modes of ``fit`` that the data do not support.

    A mode is unsupported when it lies outside the excited band, is damped
    past a resonance (zeta >= 0.85), explains less than ``EVIDENCE_MIN``
    times what noise alone would in its band, or lies inside the half-power
    band of a mode with more evidence (the weaker of the two).
    """
    f = fit.omegas / (2 * np.pi)
    ev = np.asarray(evidence, float)
    bad = {i for i in range(fit.k)
           if not f_min <= f[i] <= f_max or fit.zetas[i] >= 0.85 or not ev[i] >= EVIDENCE_MIN}
    order = np.argsort(fit.omegas)
    w, z = fit.omegas, fit.zetas
    for a, b in zip(order[:-1], order[1:]):
        width = max(z[a] * w[a], z[b] * w[b], 0.005 * w[a])
        if w[b] - w[a] < width:
            bad.add(int(a) if ev[a] < ev[b] else int(b))
    return bad


def _valid(fit: _Fit, base: _Fit, f_min: float, f_max: float) -> bool:
    f = fit.omegas / (2 * np.pi)
    inside = bool(np.all((f >= 0.9 * f_min) & (f <= 1.1 * f_max)))
    separated = fit.k < 2 or bool(np.min(np.diff(np.sort(fit.omegas)) / np.sort(fit.omegas)[1:])
                                  > 0.01)
    return inside and separated and bool(np.all(fit.zetas < 0.85))


def _estimates(fit: _Fit, prob: _Problem, evidence=()) -> list[ModeEstimate]:
    k = fit.k
    dof = max(1, fit.n - fit.n_params)
    s2 = fit.rss / dof
    J = _jacobian(fit.residual_fn, fit.omegas, fit.zetas, fit.tau,
                  fit.residual_fn(fit.omegas, fit.zetas, fit.tau))
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except (np.linalg.LinAlgError, ValueError):
        std = np.full(2 * k + 1, math.nan)
    w_std, z_std, _ = _unpack(std, k)
    coef = fit.coefficients[1:]  # drop the offset column
    out = []
    f = prob.frf.frequency_hz
    for i in range(k):
        w, z = float(fit.omegas[i]), float(fit.zetas[i])
        s = 1j * w
        b, c = coef[prob.order + 1 + 2 * i], coef[prob.order + 2 + 2 * i]
        gain = abs((b * w * w + c * w * s) / _den(s, w, z)) if z > 0 else math.inf
        coh = float(np.interp(w / (2 * np.pi), f, prob.frf.coherence))
        e = float(evidence[i]) if len(evidence) > i else math.nan
        out.append(ModeEstimate(w, z, float(w_std[i]), float(z_std[i]), float(gain), coh,
                                e, bool(e < EVIDENCE_STRONG)))
    return sorted(out, key=lambda m: m.omega_n)


# --------------------------------------------------------------------------
# recommendation

#: candidate designs, shortest first within a type: (shaper, humps,
#: derivatives, design tolerance as a fraction of vtol)
CANDIDATES: tuple[tuple[str, int, int, float], ...] = (
    ('zv', 1, 1, 1.0),
    ('zvd', 1, 1, 1.0), ('zvd', 1, 2, 1.0), ('zvd', 1, 3, 1.0),
    ('ei', 1, 1, 1.0), ('ei', 1, 1, 0.5),
    ('ei', 2, 1, 1.0), ('ei', 2, 1, 0.5),
    ('ei', 3, 1, 1.0), ('ei', 3, 1, 0.5),
    ('ei', 4, 1, 1.0), ('ei', 4, 1, 0.5),
)


@dataclass
class Candidate:
    """
    One shaper considered.

    One shaper considered: its node parameters, duration (s), the worst
    residual vibration over every mode's band and damping range, and per
    mode.
    """

    parameters: dict
    duration_s: float
    worst_residual: float
    per_mode: list[float]
    meets_target: bool

    def as_dict(self) -> dict:
        p = self.parameters
        name = p['shaper']
        label = {'zv': 'ZV', 'zvd': 'ZV' + 'D' * p['derivatives'],
                 'ei': f"EI{p['humps']}"}[name]
        if name == 'ei':
            label += f" (V {100 * p['vtol']:g} %)"
        return {'type': label, 'shaper': name, 'humps': p['humps'],
                'derivatives': p['derivatives'], 'design_vtol': p['vtol'],
                'duration_s': self.duration_s, 'worst_residual': self.worst_residual,
                'worst_residual_per_mode': list(self.per_mode),
                'meets_target': self.meets_target}


@dataclass
class Recommendation:
    """
    The recommended node parameters and the alternatives.

    The recommended node parameters (None when no mode was given or no
    candidate meets the target: then ``best`` is the closest), the
    alternatives (every candidate, by duration) and the bands used.
    """

    recommended: Optional[dict]
    alternatives: list[Candidate]
    bands: list[dict]
    vtol: float
    best: Optional[Candidate] = None
    reason: str = ''

    def as_dict(self) -> dict:
        return {'recommended': self.recommended, 'vtol': self.vtol, 'bands': self.bands,
                'alternatives': [c.as_dict() for c in self.alternatives],
                'recommendation_note': self.reason or None}


def _bands(modes: Sequence[ModeEstimate], band: float, sigmas: float) -> list[dict]:
    out = []
    for m in modes:
        rel = band
        if math.isfinite(m.omega_std):
            rel = max(band, sigmas * m.omega_std / m.omega_n)
        dz = sigmas * m.zeta_std if math.isfinite(m.zeta_std) else 0.0
        out.append({'frequency_hz': m.frequency_hz, 'relative': rel,
                    'omega_lo': m.omega_n * (1 - rel), 'omega_hi': m.omega_n * (1 + rel),
                    'zeta_lo': max(0.0, m.zeta - dz), 'zeta_hi': min(0.99, m.zeta + dz)})
    return out


def worst_residual(amplitudes, times, bands: Sequence[dict], points: int = 161,
                   zeta_points: int = 5) -> list[float]:
    """
    Return the worst residual vibration of an impulse train over each band.

    Worst residual vibration of an impulse train over each band (omega
    and zeta ranges as :func:`recommend` builds them).
    """
    out = []
    for b in bands:
        w = np.linspace(b['omega_lo'], b['omega_hi'], points)
        worst = 0.0
        for z in np.unique(np.linspace(b['zeta_lo'], b['zeta_hi'], zeta_points)):
            worst = max(worst, float(np.max(residual_vibration(amplitudes, times, w, z))))
        out.append(worst)
    return out


def recommend(modes: Sequence[ModeEstimate], vtol: float = 0.05, band: float = 0.10,
              sigmas: float = 3.0,
              candidates: Sequence[tuple[str, int, int, float]] = CANDIDATES) -> Recommendation:
    """
    Recommend the shortest candidate shaper that meets ``vtol``.

    The shortest candidate shaper for all ``modes`` whose residual
    vibration stays at or below ``vtol`` over every mode's band
    ``+-max(band, sigmas * omega_std / omega_n)`` and damping range
    ``zeta +- sigmas * zeta_std`` (see :class:`Recommendation`).

    Each candidate is designed with :func:`zshaper_ros.core.design.design_modes`
    at the identified frequencies and damping ratios (the first mode is the
    node's ``omega_n``/``zeta``, the others ``extra_omega_n``/``extra_zeta``).
    """
    vtol = float(vtol)
    if not 0 < vtol < 1:
        raise ValueError(f'vtol must be in (0, 1), got {vtol!r}')
    if not 0 <= band < 1:
        raise ValueError(f'band must be in [0, 1), got {band!r}')
    if not modes:
        return Recommendation(None, [], [], vtol, reason='no mode identified: nothing to shape')
    modes = sorted(modes, key=lambda m: m.omega_n)
    bands = _bands(modes, band, sigmas)
    omegas = [m.omega_n for m in modes]
    zetas = [min(0.99, max(0.0, m.zeta)) for m in modes]
    rows = []
    for name, humps, derivatives, frac in candidates:
        design_vtol = vtol * frac
        shaper = design_modes(name, omegas, zetas, vtol=design_vtol, humps=humps,
                              derivatives=derivatives)
        per_mode = worst_residual(shaper.amplitudes, shaper.times, bands)
        params = {'shaper': name, 'omega_n': float(omegas[0]), 'zeta': float(zetas[0]),
                  'vtol': float(design_vtol), 'humps': int(humps),
                  'derivatives': int(derivatives),
                  'extra_omega_n': [float(w) for w in omegas[1:]],
                  'extra_zeta': [float(z) for z in zetas[1:]]}
        worst = max(per_mode)
        # a hump designed to equal vtol counts as within it (rounding)
        rows.append(Candidate(params, shaper.duration, worst, per_mode,
                              worst <= vtol * (1 + 1e-6)))
    rows.sort(key=lambda c: (round(c.duration_s, 9), c.worst_residual))
    passing = [c for c in rows if c.meets_target]
    if passing:
        return Recommendation(dict(passing[0].parameters), rows, bands, vtol, passing[0])
    closest = min(rows, key=lambda c: c.worst_residual)
    return Recommendation(None, rows, bands, vtol, closest,
                          reason=f'no candidate keeps the residual vibration within '
                          f'{100 * vtol:g} % over the bands (closest: '
                          f'{closest.as_dict()["type"]}, '
                          f'{100 * closest.worst_residual:.1f} %); widen --vtol or '
                          f'narrow --band')


def report(ident: Identification, rec: Recommendation) -> dict:
    """Return the one JSON object of ``zshaper identify --json``."""
    out = ident.as_dict()
    out.update(rec.as_dict())
    return out


# --------------------------------------------------------------------------
# the time base (see doc/identify.md)

def lockstep_times(arrival, period: float) -> tuple[np.ndarray, int]:
    """
    Return the times of a lockstep plant's unstamped answers, and how many ticks were lost.

    A plant in lockstep publishes one answer per tick of its own clock, so
    the n-th answer is one period after the one before; its arrival on the
    simulated clock races the clock message and may read a tick early.  The
    answers are put on the period's grid at the later tick of the two
    adjacent offsets most of the first answers read (a stall that delays a
    few of them moves nothing); arrivals later than 2.5 periods from there
    on (answers lost) move the rest by whole periods.
    """
    a = np.asarray(arrival, float)
    period = _check('period', period)
    if a.size == 0:
        return a.copy(), 0
    n = np.arange(a.size)
    off = a - n * period
    # an answer is read when the clock shows its tick or, the /clock message
    # not yet taken, the one before: its tick is the later of the two
    head = off[:min(a.size, 1000)]
    ticks = np.round((head - head[0]) / period).astype(np.int64)
    values, counts = np.unique(ticks, return_counts=True)
    count = dict(zip(values.tolist(), counts.tolist()))
    m = int(values[np.argmax(counts)])
    tick = m if count.get(m - 1, 0) >= count.get(m + 1, 0) else m + 1
    t0 = float(head[0] + tick * period)
    drift = off - t0
    raw = drift / period
    # (the upper decile, as the anchor: most answers may read a tick early)
    smooth = ndimage.percentile_filter(raw, 90, size=101, mode='nearest')
    shift = np.where(np.abs(smooth) > 2.5, np.round(smooth), 0.0)
    # whole periods lost stay lost to the end; a run read late (a stall) is
    # back on its ticks once the answers after it are
    shift = np.minimum.accumulate(shift[::-1])[::-1]
    # each step where it is closest to the raw offsets
    for i in np.flatnonzero(np.diff(shift)) + 1:
        lo, hi = max(0, i - 60), min(a.size, i + 60)
        lo_s, hi_s = shift[lo], shift[hi - 1]
        seg = raw[lo:hi]
        cost = [np.abs(seg[:j] - lo_s).sum() + np.abs(seg[j:] - hi_s).sum()
                for j in range(hi - lo + 1)]
        j = lo + int(np.argmin(cost))
        shift[lo:j], shift[j:hi] = lo_s, hi_s
    t = t0 + (n + shift) * period
    return t, int(shift[-1])


def interval_jitter(times, period: Optional[float] = None) -> float:
    """
    Return the jitter (s) of a nominally periodic series: the robust spread of its intervals.

    1.4826 times the median absolute deviation of the intervals from their
    median (or from ``period``), over sqrt 2 (an interval is the difference
    of two jittered instants); stalls are outliers and do not count.
    """
    d = np.diff(np.asarray(times, float))
    d = d[np.isfinite(d)]
    if d.size < 3:
        return math.nan
    ref = float(np.median(d)) if period is None else float(period)
    return float(1.4826 * np.median(np.abs(d - ref)) / math.sqrt(2.0))


def loop_timing(command_t, command_v, applied_t, applied_v) -> dict:
    """
    Return the loop's delay and jitter from what was sent and what the plant applied.

    Each command value sent once (a chirp's samples are distinct) is looked
    up among the applied ones: the delay of that command is the stamp of
    the first tick that applied it minus the time it was sent.  Returns
    ``{'delay_s', 'jitter_s', 'matched', 'stalls'}`` (median, robust spread,
    how many commands were matched, and how many were applied more than 10
    ms later than the median).
    """
    ct, cv = np.asarray(command_t, float), np.asarray(command_v, float)
    at, av = np.asarray(applied_t, float), np.asarray(applied_v, float)
    out = {'delay_s': math.nan, 'jitter_s': math.nan, 'matched': 0, 'stalls': 0}
    if ct.size < 3 or at.size < 3:
        return out
    vals, idx, counts = np.unique(cv, return_index=True, return_counts=True)
    once = counts == 1
    vals, idx = vals[once], idx[once]
    order = np.argsort(at, kind='stable')
    at, av = at[order], av[order]
    # the first tick applying each value
    fv, fi = np.unique(av, return_index=True)
    pos = np.searchsorted(fv, vals)
    ok = pos < fv.size
    ok[ok] = fv[pos[ok]] == vals[ok]
    if not ok.any():
        return out
    delay = at[fi[pos[ok]]] - ct[idx[ok]]
    delay = delay[(delay > -1.0) & (delay < 5.0)]
    if delay.size < 3:
        return out
    med = float(np.median(delay))
    out.update(delay_s=med, jitter_s=float(1.4826 * np.median(np.abs(delay - med))),
               matched=int(delay.size), stalls=int(np.sum(delay > med + 0.01)))
    return out


def pair_stamps(arrival, applied_arrival, applied_stamp, window: float) -> np.ndarray:
    """
    Return a stamp for each unstamped answer: that of the applied message of its tick.

    A plant publishing its answer and what it applied in the same tick sends
    them in pairs: the n-th answer goes with the (n + L)-th applied message,
    L the lag (messages missed at the start) whose arrivals agree best.
    Where the pairs' arrivals differ by more than ``window`` seconds over a
    run of them (a message lost on one topic shifts every pair after it; a
    burst delays a few), the answers get NaN.
    """
    a = np.asarray(arrival, float)
    pa, ps = np.asarray(applied_arrival, float), np.asarray(applied_stamp, float)
    out = np.full(a.size, math.nan)
    if pa.size == 0 or a.size == 0:
        return out
    best = (math.inf, 0)
    for lag in range(-min(50, a.size - 1), min(50, pa.size - 1) + 1):
        i0, j0 = max(0, -lag), max(0, lag)
        m = min(a.size - i0, pa.size - j0)
        if m < max(3, min(a.size, pa.size) // 2):
            continue
        score = float(np.median(np.abs(a[i0:i0 + m] - pa[j0:j0 + m])))
        if score < best[0]:
            best = (score, lag)
    lag = best[1]
    i0, j0 = max(0, -lag), max(0, lag)
    m = min(a.size - i0, pa.size - j0)
    # a burst delays single messages; a loss shifts every pair after it
    d = np.abs(a[i0:i0 + m] - pa[j0:j0 + m])
    ok = (d <= window) & (ndimage.median_filter(d, size=min(51, 2 * (m // 2) - 1 or 1),
                                                mode='nearest') <= window)
    seg = out[i0:i0 + m]
    seg[ok] = ps[j0:j0 + m][ok]
    return out
