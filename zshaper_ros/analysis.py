"""Analysis of impulse trains and tap sequences (pure numpy, no ROS).

The residual vibration of an impulse train on a mode (omega, zeta) is the
paper's eq. (1): the amplitude of the oscillation left after the last impulse,
relative to an unshaped step.  A controller-rate tap sequence h_k is the same
thing with impulses at t_k = k / rate.
"""
from __future__ import annotations

import numpy as np

__all__ = ["residual_vibration", "taps_vibration", "sensitivity", "insensitivity"]


def residual_vibration(amplitudes, times, omega, zeta: float = 0.0) -> np.ndarray:
    """V(omega, zeta) of impulses ``amplitudes`` at ``times`` (s), eq. (1).

    ``omega`` may be a scalar or an array (rad/s); the result has its shape.
    """
    A = np.asarray(amplitudes, dtype=float)
    t = np.asarray(times, dtype=float)
    w = np.asarray(omega, dtype=float)
    wd = w * np.sqrt(1.0 - zeta ** 2)
    tn = t[-1]
    # e^{-zeta w (tn - ti)} keeps the exponent bounded
    decay = np.exp(-zeta * w[..., None] * (tn - t))
    phase = np.exp(1j * wd[..., None] * t)
    return np.abs(np.sum(A * decay * phase, axis=-1))


def taps_vibration(taps, rate_hz: float, omega, zeta: float = 0.0) -> np.ndarray:
    """V(omega, zeta) of a controller-rate FIR (tap k at t = k / rate_hz)."""
    h = np.asarray(taps, dtype=float)
    return residual_vibration(h, np.arange(len(h)) / float(rate_hz), omega, zeta)


def sensitivity(amplitudes, times, omega_n: float, zeta: float = 0.0,
                lo: float = 0.0, hi: float = 2.0, n: int = 801):
    """Sensitivity curve: (omega / omega_n ratios, V) over [lo, hi] * omega_n."""
    r = np.linspace(lo, hi, n)
    return r, residual_vibration(amplitudes, times, r * omega_n, zeta)


def insensitivity(amplitudes, times, omega_n: float, zeta: float = 0.0,
                  vtol: float = 0.05, strict: bool = True, resolution: float = 1e-4) -> float:
    """I(V): width, as a fraction of omega_n, of the contiguous band around
    omega_n where V(omega) <= vtol (strictly: no point of the band above it;
    a relative 1e-9 allows for rounding of humps designed to equal vtol).

    The band edges are found on a grid of ``resolution`` and refined by
    bisection.  Returns 0 if V(omega_n) > vtol.
    """
    A, t = np.asarray(amplitudes, float), np.asarray(times, float)
    vtol = vtol * (1.0 + 1e-9)  # a hump designed to equal vtol counts as inside

    def V(r):
        return residual_vibration(A, t, np.asarray(r) * omega_n, zeta)

    if V(1.0) > vtol:
        return 0.0
    edges = []
    for direction in (-1.0, 1.0):
        span = 1.0 if direction < 0 else 4.0
        r = 1.0 + direction * np.arange(0.0, span, resolution)
        r = r[r > 0]
        above = np.nonzero(V(r) > vtol)[0]
        if len(above) == 0:
            edges.append(r[-1])
            continue
        i = above[0]
        a, b = r[i - 1], r[i]  # inside, outside
        for _ in range(60):
            m = 0.5 * (a + b)
            if V(m) > vtol:
                b = m
            else:
                a = m
        edges.append(a)
    return float(edges[1] - edges[0])
