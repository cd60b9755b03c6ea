"""Realization of a shaper at the controller rate (pure numpy, no ROS).

PLACEHOLDER (linear split only); to be replaced by the exact projection of
DESIGN.md section 3.  The API below is the contract the node relies on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design import Shaper

__all__ = ["Taps", "realize"]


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
    def duration(self) -> float:
        return (len(self.taps) - 1) / self.rate_hz


def realize(shaper: Shaper, rate_hz: float) -> Taps:
    """Taps at ``rate_hz`` for ``shaper``."""
    pos = shaper.times * rate_hz
    k = np.floor(pos).astype(int)
    frac = pos - k
    h = np.zeros(int(k[-1]) + 2)
    np.add.at(h, k, shaper.amplitudes * (1 - frac))
    np.add.at(h, k + 1, shaper.amplitudes * frac)
    h = np.trim_zeros(h, "b")
    return Taps(h / h.sum(), float(rate_hz), shaper)
