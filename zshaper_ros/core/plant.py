# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The simulated plant: a base following the command, a payload on a spring (pure numpy/scipy).

The paper's Fig. 12 two-mass model, one copy per channel: the base ``x1`` follows the commanded
position, the payload ``x2`` of mass ``m`` hangs on a spring ``k`` with an optional damper ``c``,
``m x2'' = k (x1 - x2) + c (x1' - x2')``.  Between ticks the base moves linearly to the new
command (a first-order hold); each step is exact, a matrix exponential (:func:`discretize`).
:class:`ExtraMode` adds further modes, :class:`MeasurementNoise` seeded noise, :class:`SimClock`
the simulation mode's time base; :func:`mode_amplitude` and :func:`residual_amplitude` measure
residual vibration in a recorded window.  doc/design.md, "The plant", has the equations.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math
from typing import Sequence

import numpy as np
from scipy.linalg import expm

from . import limits

__all__ = [
    'PARAMETER_RANGES', 'check_parameter', 'SpringParams', 'discretize', 'TwoMassPlant',
    'SimClock', 'residual_amplitude', 'mode_amplitude', 'ExtraMode', 'extra_modes',
    'mode_transition', 'MeasurementNoise', 'pose_stiffness', 'pose_transition',
]

#: The one table of admissible parameter values (inclusive), shared by the
#: validation here and the ROS parameter descriptors of the plant node.
PARAMETER_RANGES: dict[str, tuple[float, float]] = {
    'mass': (1e-6, 1e6),          # kg
    'stiffness': (1e-6, 1e9),     # N/m
    'damping': (0.0, 1e6),        # N s/m
    'rate_hz': limits.RATE_HZ,    # Hz
    'extra_frequency_hz': (1e-6, 1e5),   # Hz, each entry
    'extra_zeta': (0.0, 0.99),           # each entry
    'extra_gain': (-1e6, 1e6),           # each entry
    'noise_std': (0.0, 1e6),             # payload units
    'stiffness_slope': (-1e9, 1e9),      # N/m per unit of commanded position
}


def check_parameter(name: str, value) -> float:
    """
    Return ``value`` as a float if finite and inside ``PARAMETER_RANGES[name]``.

    Otherwise ValueError names the parameter and its range.
    """
    lo, hi = PARAMETER_RANGES[name]
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f'{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}')
    return v


@dataclass(frozen=True)
class SpringParams:
    """Mass (kg), stiffness (N/m) and damping (N s/m) of the payload's spring, validated."""

    mass: float = 1.0
    stiffness: float = 632.0
    damping: float = 0.0

    def __post_init__(self):
        for name in ('mass', 'stiffness', 'damping'):
            object.__setattr__(self, name, check_parameter(name, getattr(self, name)))

    @property
    def omega_n(self) -> float:
        """Natural frequency sqrt(k/m), rad/s."""
        return math.sqrt(self.stiffness / self.mass)

    @property
    def frequency_hz(self) -> float:
        return self.omega_n / (2.0 * math.pi)

    @property
    def zeta(self) -> float:
        """Damping ratio c / (2 sqrt(k m))."""
        return self.damping / (2.0 * math.sqrt(self.stiffness * self.mass))


@lru_cache(maxsize=64)
def mode_transition(omega_n: float, zeta: float, dt: float) -> np.ndarray:
    """
    Return one exact step of a mode's deviation, ``expm(A dt)`` (2 x 2, read-only).

    ``A`` is the free oscillator ``e'' = -omega_n^2 e - 2 zeta omega_n e'``.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be a finite number > 0, got {dt!r}')
    A = np.array([[0.0, 1.0], [-omega_n ** 2, -2.0 * zeta * omega_n]])
    Phi = expm(A * dt)
    Phi.setflags(write=False)
    return Phi


@dataclass(frozen=True)
class ExtraMode:
    """
    A further mode of the payload, validated on construction.

    Frequency (Hz), damping ratio and gain (its deviation's response to the
    base acceleration, the primary mode's being 1).
    """

    frequency_hz: float
    zeta: float = 0.0
    gain: float = 1.0

    def __post_init__(self):
        for name in ('frequency_hz', 'zeta', 'gain'):
            object.__setattr__(self, name, check_parameter(f'extra_{name}', getattr(self, name)))

    @property
    def omega_n(self) -> float:
        return 2.0 * math.pi * self.frequency_hz


def extra_modes(frequency_hz, zeta=(), gain=()) -> tuple[ExtraMode, ...]:
    """
    Extra modes from parallel arrays (the plant node's parameters).

    ``zeta`` and ``gain`` are empty (undamped, gain 1) or have one entry per
    frequency; ValueError naming the array otherwise.
    """
    f, z, g = list(frequency_hz or []), list(zeta or []), list(gain or [])
    for name, arr in (('extra_zeta', z), ('extra_gain', g)):
        if arr and len(arr) != len(f):
            raise ValueError(f'{name} must be empty or have one entry per extra_frequency_hz '
                             f'({len(arr)} != {len(f)})')
    z = z or [0.0] * len(f)
    g = g or [1.0] * len(f)
    return tuple(ExtraMode(*m) for m in zip(f, z, g))


class MeasurementNoise:
    """Gaussian noise of standard deviation ``std`` added to a measurement, seeded."""

    def __init__(self, std: float = 0.0, seed: int = 0):
        self.std = check_parameter('noise_std', std)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.std == 0.0:
            return x
        return x + self.std * self._rng.standard_normal(x.shape)


@lru_cache(maxsize=64)
def discretize(params: SpringParams, dt: float) -> np.ndarray:
    """
    Exact one-step map of the payload's motion relative to the base.

    While the base moves linearly (first-order hold), ``x2 = x1`` is a
    particular solution: the spring and the damper stay unloaded and
    ``x1'' = 0``.  So the deviation ``e = x2 - x1`` moves freely,
    ``e'' = -(k/m) e - (c/m) e'``, and one step of ``dt`` seconds is
    ``(e, e') <- Phi (e, e')`` with ``Phi = expm(A dt)``, exactly.
    Returns ``Phi`` (2 x 2, read-only).
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be a finite number > 0, got {dt!r}')
    A = np.array([[0.0, 1.0],
                  [-params.stiffness / params.mass, -params.damping / params.mass]])
    Phi = expm(A * dt)
    Phi.setflags(write=False)
    return Phi


def pose_stiffness(params: SpringParams, slope: float, position) -> np.ndarray:
    """
    Return the stiffness (N/m) of each channel at its commanded ``position``.

    ``stiffness + slope * position``, at least 1 % of ``stiffness`` (a mode
    that moves with the pose, as an arm's does).
    """
    x = np.asarray(position, dtype=float)
    return np.maximum(params.stiffness + slope * x, 0.01 * params.stiffness)


def pose_transition(params: SpringParams, slope: float, position, dt: float) -> np.ndarray:
    """
    Return the exact steps of channels whose spring is :func:`pose_stiffness`'s, 2 x 2 x n.

    The spring of a step is that of the step's command (constant over the
    step, so the step stays exact).
    """
    k = pose_stiffness(params, slope, position)
    out = np.empty((2, 2, len(k)))
    for i, ki in enumerate(k):
        out[:, :, i] = discretize(SpringParams(params.mass, float(ki), params.damping), dt)
    return out


class TwoMassPlant:
    """
    Channels of base + spring payload, advanced exactly tick by tick.

    The state is empty until :meth:`reset` (or the first :meth:`step`, which
    starts every channel at rest at its first command: no jump from zero).
    A change in the number of channels keeps the common ones and starts new
    ones at rest at their command.
    """

    def __init__(self, params: SpringParams | None = None, extra: Sequence[ExtraMode] = ()):
        self.params = params if params is not None else SpringParams()
        self.base = np.zeros(0)
        #: the primary payload (mass/stiffness/damping); without extra modes
        #: this is the payload
        self.position = np.zeros(0)
        self.velocity = np.zeros(0)
        self.extra: tuple[ExtraMode, ...] = tuple(extra)
        #: deviations and their rates, one row per extra mode
        self.extra_position = np.zeros((len(self.extra), 0))
        self.extra_velocity = np.zeros((len(self.extra), 0))
        self.base_rate = np.zeros(0)
        #: the spring's change with the commanded position (N/m per unit):
        #: see :func:`pose_stiffness`
        self.stiffness_slope = 0.0

    def set_extra_modes(self, modes: Sequence[ExtraMode]) -> None:
        """
        Replace the extra modes.

        The first ones, as many as both lists have, keep their motion; added
        modes start at rest (a removed mode's deviation leaves the payload at once).
        """
        modes = tuple(modes)
        n, m = self.n_channels, min(len(modes), len(self.extra))
        pos, vel = np.zeros((len(modes), n)), np.zeros((len(modes), n))
        pos[:m], vel[:m] = self.extra_position[:m], self.extra_velocity[:m]
        self.extra, self.extra_position, self.extra_velocity = modes, pos, vel

    @property
    def payload_position(self) -> np.ndarray:
        """Return the payload: primary position plus every extra mode's deviation."""
        return self.position + self.extra_position.sum(axis=0) if self.extra else self.position

    @property
    def payload_velocity(self) -> np.ndarray:
        return self.velocity + self.extra_velocity.sum(axis=0) if self.extra else self.velocity

    @property
    def n_channels(self) -> int:
        return len(self.base)

    def set_params(self, **changes) -> SpringParams:
        """
        Change mass, stiffness or damping, keeping the state.

        The positions and velocities are kept, so the motion continues
        smoothly with the new spring.
        """
        p = self.params
        self.params = SpringParams(**{**p.__dict__, **changes})
        return self.params

    def reset(self, position) -> None:
        """Every channel at rest: base and payload at ``position``."""
        x = np.array(position, dtype=float, ndmin=1)
        self.base, self.position, self.velocity = x.copy(), x.copy(), np.zeros_like(x)
        self.base_rate = np.zeros_like(x)
        self.extra_position = np.zeros((len(self.extra), len(x)))
        self.extra_velocity = np.zeros((len(self.extra), len(x)))

    def _resize(self, n: int, command: np.ndarray) -> None:
        m = min(n, self.n_channels)
        base, pos, vel = command.copy(), command.copy(), np.zeros(n)
        base[:m], pos[:m], vel[:m] = self.base[:m], self.position[:m], self.velocity[:m]
        self.base, self.position, self.velocity = base, pos, vel
        rate, xp, xv = np.zeros(n), np.zeros((len(self.extra), n)), np.zeros((len(self.extra), n))
        rate[:m] = self.base_rate[:m]
        xp[:, :m], xv[:, :m] = self.extra_position[:, :m], self.extra_velocity[:, :m]
        self.base_rate, self.extra_position, self.extra_velocity = rate, xp, xv

    def step(self, command, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Advance ``dt`` seconds with the base moving linearly to ``command``.

        Returns copies of the payload positions and velocities at the end.
        """
        u = np.array(command, dtype=float, ndmin=1)
        if not np.all(np.isfinite(u)):
            raise ValueError('command must be finite in every channel')
        if len(u) != self.n_channels:
            self._resize(len(u), u)
        dt = float(dt)
        Phi = (discretize(self.params, dt) if not self.stiffness_slope
               else pose_transition(self.params, self.stiffness_slope, u, dt))
        r = (u - self.base) / dt                  # base velocity over the step
        e, w = self.position - self.base, self.velocity - r   # relative to the base
        # elementwise (not a matrix product), so each channel's result is
        # bit for bit the same whatever the number of channels; a payload at
        # rest on a resting base stays exactly there
        self.position = u + (Phi[0, 0] * e + Phi[0, 1] * w)
        self.velocity = r + (Phi[1, 0] * e + Phi[1, 1] * w)
        self.base = u
        jump = r - self.base_rate                 # the base acceleration's impulse
        self.base_rate = r
        if not self.extra:
            return self.position.copy(), self.velocity.copy()
        for i, mode in enumerate(self.extra):
            P = mode_transition(mode.omega_n, mode.zeta, dt)
            e, w = self.extra_position[i], self.extra_velocity[i] - mode.gain * jump
            self.extra_position[i], self.extra_velocity[i] = (P[0, 0] * e + P[0, 1] * w,
                                                              P[1, 0] * e + P[1, 1] * w)
        return self.payload_position.copy(), self.payload_velocity.copy()

    def simulate(self, commands, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Step through ``commands`` and return positions and velocities after each step.

        ``commands`` is ticks x channels, or a 1-D sequence of one channel;
        the results have the same shape.
        """
        cmd = np.asarray(commands, dtype=float)
        flat = cmd.ndim == 1
        cmd = cmd.reshape(len(cmd), -1)
        pos, vel = np.empty_like(cmd), np.empty_like(cmd)
        for i, u in enumerate(cmd):
            pos[i], vel[i] = self.step(u, dt)
        return (pos[:, 0], vel[:, 0]) if flat else (pos, vel)


class SimClock:
    """
    Simulated time for the plant's simulation mode, in whole periods.

    Whole controller periods counted from a base time, in integer
    nanoseconds (no drift).

    Changing the rate starts the count again from the current time.
    """

    def __init__(self, rate_hz: float, start_ns: int = 0):
        self._base_ns = int(start_ns)
        self._ticks = 0
        self.rate_hz = check_parameter('rate_hz', rate_hz)

    @property
    def now_ns(self) -> int:
        return self._base_ns + round(self._ticks * 1e9 / self.rate_hz)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def set_rate(self, rate_hz: float) -> None:
        rate = check_parameter('rate_hz', rate_hz)
        self._base_ns, self._ticks = self.now_ns, 0
        self.rate_hz = rate

    def advance(self) -> tuple[int, float]:
        """One period on; returns the new time (ns) and the step length (s)."""
        before = self.now_ns
        self._ticks += 1
        return self.now_ns, (self.now_ns - before) * 1e-9


def residual_amplitude(position, final: float) -> float:
    """
    Return the largest deviation from the ``final`` rest position in a window.

    The amplitude of the residual vibration in a window of payload positions.

    Over a window of at least one period, sampled at the controller rate,
    this misses the true amplitude by at most a factor cos(omega dt / 2)
    (the same factor for shaped and unshaped runs).
    """
    x = np.asarray(position, dtype=float)
    if x.size == 0:
        raise ValueError('position window is empty')
    return float(np.max(np.abs(x - final)))


def mode_amplitude(deviation, dt: float, omega_n: float, zeta: float = 0.0) -> float:
    """
    Return the amplitude at the first sample of a mode's free oscillation.

    The mode is (``omega_n`` rad/s, ``zeta``), in ``deviation`` (samples
    ``dt`` apart).

    Least squares of ``deviation[i] = exp(-s t_i) (a cos(wd t_i) + b sin(wd t_i))``
    with ``t_i = i dt``, ``s = zeta omega_n``, ``wd = omega_n sqrt(1 - zeta^2)``;
    returns ``hypot(a, b)``.  Exact for a window of the mode's free response
    (no sampling loss as with the largest sample), and it compares windows
    that start at different times of a damped oscillation as eq. (1) does.
    """
    x = np.asarray(deviation, dtype=float)
    if x.size < 2:
        raise ValueError('deviation window needs at least 2 samples')
    if not (0.0 <= zeta < 1.0):
        raise ValueError(f'zeta must be in [0, 1), got {zeta!r}')
    t = dt * np.arange(x.size)
    wd = omega_n * math.sqrt(1.0 - zeta ** 2)
    decay = np.exp(-zeta * omega_n * t)
    basis = np.column_stack((decay * np.cos(wd * t), decay * np.sin(wd * t)))
    (a, b), *_ = np.linalg.lstsq(basis, x, rcond=None)
    return float(math.hypot(a, b))
