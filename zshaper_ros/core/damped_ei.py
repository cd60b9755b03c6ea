# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Damped EI: the z-domain placement refined to the exact time-domain EI (numpy, scipy; no ROS).

:func:`refine` starts from the z-domain placement (close but not exact for a
damped mode) and solves the time-domain EI constraints (:class:`EIConstraints`)
with Newton's method, continued in the damping ratio from the undamped closed
form; :func:`is_valid` decides whether the converged solution is a shaper worth
returning (:func:`zshaper_ros.core.design.ei` returns the placement where it is
not).  doc/design.md ("Damped EI: the placement refined") explains why and how.

Everything here is for omega_n = 1 (rad/s): frequencies are ratios
omega / omega_n, times are in units of 1 / omega_n.  Names: ``amplitudes``
(``A``) and ``times`` (``t``) of the impulses; ``zero_ratios`` (``zeros``)
the frequencies V vanishes at; ``hump_ratios`` (``peaks``) where V peaks
between them; ``humps`` their count; ``zeta`` always a damping ratio.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy.linalg.lapack import dgesv as _gesv

from .analysis import uniform_vibration

__all__ = ['EIConstraints', 'refine', 'is_valid', 'move_with_damping']


class EIConstraints:
    """
    The time-domain EI constraints for omega_n = 1 and ``humps`` humps.

    Singhose's, as in the paper's eq. 11-12, generalized to any hump count.

    With u_i = t_i - t_n and S(w) = sum A_i exp(c w u_i), c = zeta + j
    sqrt(1 - zeta^2), the residual vibration is V(w) = |S(w)| (eq. 1).
    Equations: sum A = 1; Re S = Im S = 0 at each of the H + 1 zero
    frequencies; |S|^2 = vtol^2 and d|S|^2/dw = 0 at each of the H humps; the
    middle hump (odd H) or the middle zero (even H) pinned at omega_n.

    Unknowns, as one flat vector: the amplitudes, the times t_1..t_n, the
    reciprocals of the free zero frequencies and the free hump frequencies.
    (The top zero runs off to infinity as zeta nears the limit where the
    shaper ceases to exist, about 0.32 for three humps; its reciprocal stays
    smooth.)
    """

    def __init__(self, humps: int, zeta: float, vtol: float):
        self.humps, self.zeta, self.vtol = humps, zeta, vtol
        self.c = complex(zeta, math.sqrt(1.0 - zeta ** 2))
        self.__dict__.update(_layout(humps))

    # the layout of the unknowns and rows (:func:`_layout`), for the type checkers
    n_impulses: int
    n_train: int
    size: int
    free_zeros: np.ndarray
    free_humps: np.ndarray

    def pack(self, amplitudes, times, zero_ratios, hump_ratios) -> np.ndarray:
        """Return the unknowns as one vector (``times[0]`` is 0, not an unknown)."""
        return np.concatenate((amplitudes, times[1:], 1.0 / zero_ratios[self.free_zeros],
                               hump_ratios[self.free_humps]))

    def unpack(self, x: np.ndarray):
        """``(amplitudes, times, zero_ratios, hump_ratios)`` of the vector ``x``."""
        zero_ratios, hump_ratios = np.ones(self.humps + 1), np.ones(self.humps)
        zero_ratios[self.free_zeros] = 1.0 / x[self.x_zeros]
        hump_ratios[self.free_humps] = x[self.x_humps]
        times = np.concatenate(((0.0,), x[self.n_impulses:self.n_train]))
        return x[:self.n_impulses], times, zero_ratios, hump_ratios

    def system(self, x: np.ndarray, jacobian: bool = True):
        """Residuals r(x) and Jacobian dr/dx (None unless ``jacobian``)."""
        N, c, n_train, nz = self.n_impulses, self.c, self.n_train, self.humps + 1
        # :meth:`unpack`, straight into the frequencies (zeros, then humps)
        A = x[:N]
        w = np.ones(nz + self.humps)
        w[self._w_free] = np.concatenate((1.0 / x[self.x_zeros], x[self.x_humps]))
        zeros, peaks = w[:nz], w[nz:]
        u = np.empty(N)
        u[0] = 0.0 - x[n_train - 1]
        u[1:] = x[N:n_train] - x[n_train - 1]
        cu = c * u
        E = np.exp(np.multiply.outer(w, cu))
        EA = E * A
        EAu = EA * cu
        S, S1 = EA.sum(axis=1), EAu.sum(axis=1)          # S1 = dS/dw
        if not jacobian:
            Sh = S[nz:]
            o = 1 + 2 * nz
            r = np.empty(self.size)
            r[0] = A.sum() - 1.0
            r[1:o:2], r[2:o:2] = S[:nz].real, S[:nz].imag
            r[o::2] = (Sh * Sh.conj()).real - self.vtol ** 2
            r[o + 1::2] = (Sh.conj() * S1[nz:]).real
            return r, None
        cw = c * w
        # dS/d(A, t_1..t_n) for every frequency
        dS = np.empty((len(w), n_train), complex)
        dS[:, :N] = E
        dS[:, N:] = cw[:, None] * EA[:, 1:]
        dS[:, -1] -= cw * S
        # the humps: dS1/d(A, t_1..t_n) and d2S/dw2
        Sh, S1h, EAh, EAuh = S[nz:], S1[nz:], EA[nz:], EAu[nz:]
        dS1 = np.empty((len(peaks), n_train), complex)
        dS1[:, :N] = E[nz:] * cu
        dS1[:, N:] = c * EAh[:, 1:] + cw[nz:, None] * EAuh[:, 1:]
        dS1[:, -1] -= c * Sh + cw[nz:] * S1h
        S2h = EAuh @ cu
        r = np.empty(self.size)
        J = np.zeros((self.size, self.size))
        r[0] = A.sum() - 1.0
        J[0, :N] = 1.0
        o = 1 + 2 * nz
        r[1:o:2], r[2:o:2] = S[:nz].real, S[:nz].imag
        J[1:o:2, :n_train], J[2:o:2, :n_train] = dS[:nz].real, dS[:nz].imag
        re, im, cols = self.rows_zeros
        fz = self.free_zeros
        dq = S1[fz] * -(zeros[fz] ** 2)                  # d/d(1/z) = -z^2 d/dz
        J[re, cols], J[im, cols] = dq.real, dq.imag
        Shc = Sh.conj()
        slope = (Shc * S1h).real
        r[o::2] = (Sh * Shc).real - self.vtol ** 2
        r[o + 1::2] = slope
        J[o::2, :n_train] = 2.0 * (Shc[:, None] * dS[nz:]).real
        J[o + 1::2, :n_train] = (dS[nz:].conj() * S1h[:, None] + Shc[:, None] * dS1).real
        rows_height, rows_slope, cols = self.rows_humps
        fh = self.free_humps
        J[rows_height, cols] = 2.0 * slope[fh]
        J[rows_slope, cols] = (S1h * S1h.conj() + Shc * S2h).real[fh]
        return r, J

    def newton(self, x: np.ndarray, budget: int, tol: float = 1e-13, chord: bool = False):
        """
        Run damped Newton iterations from ``x`` within ``budget`` evaluations.

        Newton iterations from ``x``, halving steps that do not reduce the
        residual, using at most ``budget`` evaluations of :meth:`system`.
        ``chord``: keep the Jacobian while full steps shrink the residual
        tenfold (a start close to the solution: each step then costs a
        residual, not a Jacobian).  Returns (solution or None, evaluations
        used).
        """
        r, J = self.system(x)
        used = 1
        norm = math.sqrt(r @ r)        # numpy's norm, without its checks
        solve = _solve if chord else np.linalg.solve
        while norm >= tol:
            try:
                dx = solve(J, -r)
            except np.linalg.LinAlgError:
                return None, used
            for lam in (1.0, 0.5, 0.25, 0.125):
                if used >= budget:
                    return None, used
                trial = x + lam * dx
                r2, _ = self.system(trial, jacobian=False)
                used += 1
                norm2 = math.sqrt(r2 @ r2)
                if norm2 < norm:
                    break
            else:
                return None, used
            fast = lam == 1.0 and norm2 <= 0.1 * norm
            x, r, norm = trial, r2, norm2
            if norm >= tol and not (chord and fast):   # another step: its Jacobian
                _, J = self.system(x)
        return x, used


def _solve(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Solve J x = r by LAPACK's gesv without numpy's checks (LinAlgError if singular)."""
    _, _, x, info = _gesv(J, r)
    if info != 0 or not math.isfinite(x.sum()):
        raise np.linalg.LinAlgError(f'singular matrix (gesv info {info})')
    return x


@functools.lru_cache(maxsize=None)
def _layout(humps: int) -> dict:
    """Return where the unknowns and equations of ``humps`` humps sit (read only)."""
    n_impulses = humps + 2
    #: which zeros and humps are unknowns (the centred one is pinned at 1)
    free_zeros = np.array([k for k in range(humps + 1) if 2 * k != humps], dtype=int)
    free_humps = np.array([k for k in range(humps) if 2 * k + 1 != humps], dtype=int)
    n_free_zeros = len(free_zeros)
    n_train = 2 * n_impulses - 1              # amplitudes and t_1..t_n
    size = n_train + n_free_zeros + len(free_humps)
    x_zeros = slice(n_train, n_train + n_free_zeros)   # 1 / zero ratio
    x_humps = slice(n_train + n_free_zeros, size)      # hump ratio
    first_hump_row = 3 + 2 * humps
    layout = {'n_impulses': n_impulses, 'free_zeros': free_zeros, 'free_humps': free_humps,
              'n_train': n_train, 'size': size, 'x_zeros': x_zeros, 'x_humps': x_humps,
              'rows_zeros': (1 + 2 * free_zeros, 2 + 2 * free_zeros,
                             np.arange(x_zeros.start, x_zeros.stop)),
              'rows_humps': (first_hump_row + 2 * free_humps,
                             first_hump_row + 1 + 2 * free_humps, np.arange(x_humps.start, size)),
              # where the free zeros and humps sit among the frequencies of system()
              '_w_free': np.concatenate((free_zeros, humps + 1 + free_humps))}
    for v in layout.values():        # shared by every instance: read only
        for a in (v if isinstance(v, tuple) else (v,)):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
    return layout


def move_with_damping(amplitudes: np.ndarray, times: np.ndarray, zeta_from: float,
                      zeta_to: float):
    """
    Map the z-domain placement from one damping ratio to another (omega_n = 1).

    The z-domain placement as a map between damping ratios (omega_n = 1):
    stretch the times to the new half damped period and weight each impulse
    by exp(-(zeta_to - zeta_from) t_i), i.e. move every zero radially with
    the pole.  Applied to the undamped closed form it gives the placement.
    ZV from zeta = 0 to 0.1: the second impulse moves to pi / sqrt(1 - 0.1^2)
    and is weighted by exp(-0.1 t_1) before the train is scaled back to sum 1.

    >>> import numpy as np
    >>> A, t = move_with_damping(np.array([0.5, 0.5]), np.array([0.0, np.pi]), 0.0, 0.1)
    >>> round(float(A.sum()), 12), round(float(t[1]), 6)
    (1.0, 3.157419)
    """
    times = times * math.sqrt((1.0 - zeta_from ** 2) / (1.0 - zeta_to ** 2))
    amplitudes = amplitudes * np.exp(-(zeta_to - zeta_from) * times)
    return amplitudes / amplitudes.sum(), times


def refine(amplitudes, zero_ratios, hump_ratios, zeta: float, vtol: float,
           first_step: float = 0.1, min_step: float = 0.02, budget: int = 40):
    """
    Solve the damped EI constraints for omega_n = 1, seeded by the z-domain design.

    The undamped closed form (``amplitudes`` at t_i = i pi, exact at
    zeta = 0, with its ``zero_ratios`` and ``hump_ratios``) is carried to the
    first damping ratio by the placement map :func:`move_with_damping` and
    Newton-corrected; further steps in zeta start from the secant through the
    last two solutions; a step that fails is halved (down to ``min_step``),
    one that converged easily lengthened; at most ``budget`` evaluations of
    the constraints in all (a few milliseconds).

    Returns ``(amplitudes, times, zero_ratios)``, or None if it does not
    converge to a shaper that :func:`is_valid` accepts.
    """
    humps = len(hump_ratios)
    A = np.asarray(amplitudes, float)
    t = math.pi * np.arange(len(A), dtype=float)
    zeros, peaks = np.array(zero_ratios, float), np.array(hump_ratios, float)
    (zeros if humps % 2 == 0 else peaks)[humps // 2] = 1.0  # the centred one, exactly
    # the path in "undamped coordinates": each solution with the placement
    # map undone, so that the secant only has to predict what the map misses
    path = [(0.0, EIConstraints(humps, 0.0, vtol).pack(A, t, zeros, peaks))]
    step = min(first_step, zeta)
    with np.errstate(all='ignore'):
        while path[-1][0] < zeta:
            zeta_last, x_last = path[-1]
            target = min(zeta, zeta_last + step)
            if zeta - target < 0.25 * step:
                target = zeta
            problem = EIConstraints(humps, target, vtol)
            if len(path) > 1:
                zeta_before, x_before = path[-2]
                x_last = x_last + (x_last - x_before) * ((target - zeta_last)
                                                         / (zeta_last - zeta_before))
            A0, t0, zeros, peaks = problem.unpack(x_last)
            x, used = problem.newton(
                problem.pack(*move_with_damping(A0, t0, 0.0, target), zeros, peaks), budget)
            budget -= used
            if x is None:
                step *= 0.5
                if step < min_step or budget <= 0:
                    return None
                continue
            A1, t1, zeros, peaks = problem.unpack(x)
            path.append((target, problem.pack(*move_with_damping(A1, t1, target, 0.0),
                                              zeros, peaks)))
            solution = x
            if used <= 5:          # an easy step: take a longer one next
                step = min(2.0 * first_step, 1.5 * step)
        A, t, zeros, peaks = EIConstraints(humps, zeta, vtol).unpack(solution)
        if not is_valid(A, t, zeros, peaks, zeta, vtol):
            return None
    A = np.where(A < 0.0, 0.0, A)
    return A / A.sum(), t, zeros


def is_valid(amplitudes, times, zero_ratios, hump_ratios, zeta: float, vtol: float) -> bool:
    """
    Tell whether a converged EI solution is a shaper we accept.

    Nonnegative amplitudes, increasing times, zeros and humps interleaved (and
    above 0), and no point of V between the outer zeros above ``vtol`` (checked
    on a grid of 64 points per gap).

    >>> import numpy as np
    >>> t = np.pi * np.arange(3.0)
    >>> is_valid(np.array([0.25, 0.5, 0.25]), t, np.array([0.9, 1.1]), np.array([1.0]),
    ...          0.0, 0.05)
    True
    >>> is_valid(np.array([0.6, -0.1, 0.5]), t, np.array([0.9, 1.1]), np.array([1.0]),
    ...          0.0, 0.05)
    False
    """
    A, t = np.asarray(amplitudes, float), np.asarray(times, float)
    zeros, peaks = np.asarray(zero_ratios, float), np.asarray(hump_ratios, float)
    if A.min() < -1e-14 or (t[1:] <= t[:-1]).any():
        return False
    interleaved = np.empty(len(zeros) + len(peaks))
    interleaved[0::2], interleaved[1::2] = zeros, peaks
    if interleaved[0] <= 0.0 or (interleaved[1:] <= interleaved[:-1]).any():
        return False
    count = 64 * (len(zeros) - 1) + 1          # the grid from the first zero to the last
    V = uniform_vibration(A, t, zeros[0], (zeros[-1] - zeros[0]) / (count - 1), count, zeta)
    return bool(np.max(V) <= vtol * (1.0 + 1e-9))
