# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The response of one vibration mode to a shaped step, from first principles.

The mode is x'' + 2 zeta w x' + w^2 x = w^2 u(t) (unity DC gain); the shaped
step u is piecewise constant (the running sum of the impulse amplitudes).
Between impulses the state is propagated exactly with the matrix exponential
of the free system, so nothing here uses the residual-vibration formula the
package implements.  Shared by the analysis and property tests.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm


def _system(w, zeta):
    return np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]])


def simulate(amplitudes, times, w, zeta, t_eval):
    """
    Return (x, x') of the mode at the sorted times ``t_eval`` for the shaped step.

    Start at rest, u steps up by A_i at t_i.
    """
    M = _system(w, zeta)
    A, t = np.asarray(amplitudes, float), np.asarray(times, float)
    t_eval = np.asarray(t_eval, float)
    out = np.empty((len(t_eval), 2))
    state, u, now, j = np.zeros(2), 0.0, 0.0, 0
    events = list(zip(t, A)) + [(math.inf, 0.0)]
    for t_next, a_next in events:
        while j < len(t_eval) and t_eval[j] < t_next:
            dev = expm(M * (t_eval[j] - now)) @ (state - (u, 0.0))
            out[j] = dev + (u, 0.0)
            j += 1
        if math.isinf(t_next):
            break
        state = expm(M * (t_next - now)) @ (state - (u, 0.0)) + (u, 0.0)
        now, u = t_next, u + a_next
    return out


def simulated_residual(amplitudes, times, w, zeta):
    """
    Return the residual vibration of the shaped step, simulated.

    The residual vibration simulated: the amplitude of the free
    oscillation about the target once the last impulse is in, relative to
    that of the unshaped step (1 / sqrt(1 - zeta^2) at its start).
    """
    t_n = float(np.asarray(times)[-1])
    x, v = simulate(amplitudes, times, w, zeta, [t_n])[0]
    e = x - float(np.sum(amplitudes))
    wd = w * math.sqrt(1.0 - zeta ** 2)
    return math.hypot(e, (v + zeta * w * e) / wd) * math.sqrt(1.0 - zeta ** 2)


def step_response(amplitudes, times, w, zeta, t_eval) -> np.ndarray:
    """
    Return x(t) of the shaped step by superposition of closed-form step responses.

    x(t) of the shaped step by superposition of the mode's closed-form
    unit-step response 1 - e^{-zeta w t} (cos w_d t + zeta / sqrt(1-zeta^2)
    sin w_d t), vectorized (the same solution as :func:`simulate`).
    """
    A, t = np.asarray(amplitudes, float), np.asarray(times, float)
    tau = np.asarray(t_eval, float)[:, None] - t[None, :]
    wd = w * math.sqrt(1.0 - zeta ** 2)
    taup = np.maximum(tau, 0.0)
    s = 1.0 - np.exp(-zeta * w * taup) * (np.cos(wd * taup)
                                          + zeta / math.sqrt(1.0 - zeta ** 2) * np.sin(wd * taup))
    return np.where(tau >= 0.0, s, 0.0) @ A


def step_peak(amplitudes, times, w, zeta, periods_after: float = 3.0,
              per_period: int = 400) -> float:
    """
    Return the largest x of the shaped step response.

    A dense grid over the shaper and ``periods_after`` damped periods after it,
    then a golden-section refinement around the largest samples.
    """
    wd = w * math.sqrt(1.0 - zeta ** 2)
    period = 2.0 * math.pi / wd
    t_end = float(np.asarray(times)[-1]) + periods_after * period
    ts = np.linspace(0.0, t_end, int(per_period * t_end / period) + 2)
    x = step_response(amplitudes, times, w, zeta, ts)
    best = float(x.max())
    h = ts[1] - ts[0]
    for i in np.argsort(x)[-4:]:
        a, b = max(ts[i] - h, 0.0), min(ts[i] + h, t_end)
        for _ in range(40):
            m1, m2 = a + 0.382 * (b - a), a + 0.618 * (b - a)
            f1, f2 = step_response(amplitudes, times, w, zeta, [m1, m2])
            if f1 > f2:
                b = m2
            else:
                a = m1
            best = max(best, f1, f2)
    return best
