"""Input shaper design by z-domain zero placement (pure numpy, no ROS).

Every shaper is an impulse train: amplitudes ``A_i`` at times ``t_i`` (first at
t = 0, sum of amplitudes 1).  On the grid of half a damped period,
``T = pi / (omega_n sqrt(1 - zeta^2))``, the train is the polynomial
``H(z) = sum A_i z^-i`` and the residual vibration of a mode is ``|p^n H(p)|``
with ``p`` the mode's pole on that grid.  Placing zeros of ``H`` designs the
shaper:

* ZV: one zero on the pole; ZVD^n: the same zero repeated ``n + 1`` times;
* EI with H humps: zeros beside the pole, equal-ripple (Dolph-Chebyshev).

Each shaper is a small function returning a :class:`Shaper`; :data:`SHAPERS`
is the one table of them, :func:`design` validates and dispatches.  Analysis
(residual vibration, sensitivity, insensitivity) lives in
:mod:`zshaper_ros.analysis`; realization at a controller rate in
:mod:`zshaper_ros.realize`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "Mode", "Zero", "Shaper", "SHAPERS", "SHAPER_NAMES",
    "zv", "zvd", "ei", "identity", "convolve", "design", "design_modes",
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
    """A zero the shaper places: residual vibration is nil for the mode
    (``omega`` rad/s, ``zeta``); ``multiplicity`` > 1 also flattens V there."""

    omega: float
    zeta: float = 0.0
    multiplicity: int = 1

    @property
    def frequency_hz(self) -> float:
        return self.omega / (2.0 * math.pi)

    def pole(self) -> complex:
        """The continuous-time pole ``s`` whose response the zero cancels."""
        return complex(-self.zeta * self.omega, self.omega * math.sqrt(1.0 - self.zeta ** 2))


@dataclass(frozen=True)
class Shaper:
    """An impulse train and what it was designed for.

    ``amplitudes`` and ``times`` (s) are float arrays of equal length,
    ``times[0] == 0``, increasing, amplitudes nonnegative and summing to 1.
    ``zeros`` are the zeros placed (used by realization to keep them exact);
    ``modes`` the modes designed for; ``spec`` the request (shaper name and
    parameters), for reports.
    """

    amplitudes: np.ndarray
    times: np.ndarray
    zeros: tuple[Zero, ...]
    modes: tuple[Mode, ...]
    spec: dict = field(default_factory=dict)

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


# --------------------------------------------------------------------------
# validation

def _check_positive_finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _check_zeta(zeta: float) -> float:
    try:
        z = float(zeta)
    except (TypeError, ValueError):
        raise ValueError(f"zeta must be in [0, 1), got {zeta!r}") from None
    if not (0.0 <= z < 1.0):
        raise ValueError(f"zeta must be in [0, 1), got {zeta!r}")
    return z


def _check_vtol(vtol: float) -> float:
    try:
        v = float(vtol)
    except (TypeError, ValueError):
        raise ValueError(f"vtol must be in (0, 1), got {vtol!r}") from None
    if not (0.0 < v < 1.0):
        raise ValueError(f"vtol must be in (0, 1), got {vtol!r}")
    return v


def _check_count(name: str, value: int) -> int:
    if isinstance(value, bool) or not float(value).is_integer() or int(value) < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------
# the z-domain building blocks

def half_period(omega_n: float, zeta: float) -> float:
    """Impulse spacing T: half a damped period of the mode (eq. 8)."""
    return math.pi / (omega_n * math.sqrt(1.0 - zeta ** 2))


def _pole_radius(zeta: float) -> float:
    """|p| on the half-period grid: exp(-zeta pi / sqrt(1 - zeta^2))."""
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))


def _from_z_zeros(z_zeros: Sequence[complex], T: float) -> tuple[np.ndarray, np.ndarray]:
    """Impulse train of H(z) = prod (1 - q z^-1), normalized to unity DC gain."""
    coeffs = np.real(np.poly(np.asarray(z_zeros, dtype=complex))) if len(z_zeros) else np.ones(1)
    amps = coeffs / coeffs.sum()
    return amps, T * np.arange(len(amps), dtype=float)


def _shaper(amps, times, zeros, mode, spec) -> Shaper:
    amps = np.asarray(amps, dtype=float)
    amps = np.where(np.abs(amps) < 1e-15, 0.0, amps)
    return Shaper(amps, np.asarray(times, dtype=float), tuple(zeros), (mode,), dict(spec))


# --------------------------------------------------------------------------
# the shapers

def identity() -> Shaper:
    """No shaping: one impulse of 1 at t = 0."""
    return Shaper(np.ones(1), np.zeros(1), (), (), {"shaper": "none"})


def zv(omega_n: float, zeta: float = 0.0) -> Shaper:
    """Zero Vibration: one zero on the mode's pole (eq. 9-10)."""
    return zvd(omega_n, zeta, derivatives=0)


def zvd(omega_n: float, zeta: float = 0.0, derivatives: int = 1) -> Shaper:
    """ZV with the zero repeated: ``derivatives`` = 1 is ZVD, 2 ZVDD, ...
    (``derivatives`` = 0 is ZV)."""
    omega_n = _check_positive_finite("omega_n", omega_n)
    zeta = _check_zeta(zeta)
    n = int(derivatives)
    T = half_period(omega_n, zeta)
    p = -_pole_radius(zeta)  # the pole on the half-period grid: R e^{j pi}
    amps, times = _from_z_zeros([p] * (n + 1), T)
    name = "zv" if n == 0 else "zvd"
    spec = {"shaper": name, "omega_n": omega_n, "zeta": zeta}
    if n:
        spec["derivatives"] = n
    return _shaper(amps, times, [Zero(omega_n, zeta, n + 1)], Mode(omega_n, zeta), spec)


def ei_zero_ratios(vtol: float, humps: int) -> np.ndarray:
    """Zero frequencies of the undamped equal-hump EI shaper, as omega/omega_n.

    The EI shaper with H humps is the Dolph-Chebyshev window of length H + 2
    with side-lobe level ``vtol``: with N = H + 1 and
    x0 = cosh(arccosh(1/vtol)/N), its zeros lie where
    cos(theta/2) = cos((2k-1) pi / (2N)) / x0, theta = pi omega / omega_n.
    """
    N = humps + 1
    x0 = math.cosh(math.acosh(1.0 / vtol) / N)
    k = np.arange(1, N + 1)
    theta = 2.0 * np.arccos(np.cos((2 * k - 1) * np.pi / (2 * N)) / x0)
    return np.sort(theta / np.pi)


def ei(omega_n: float, zeta: float = 0.0, vtol: float = 0.05, humps: int = 1) -> Shaper:
    """Extra-Insensitive shaper with ``humps`` equal humps of height ``vtol``.

    Undamped: the closed form of :func:`ei_zero_ratios`, exact.  Damped: the
    z-domain placement (both zeros of a pair at the pole's radius) as the
    starting point; see :func:`zshaper_ros.design.ei` refinement.
    """
    omega_n = _check_positive_finite("omega_n", omega_n)
    zeta = _check_zeta(zeta)
    vtol = _check_vtol(vtol)
    humps = _check_count("humps", humps)
    T = half_period(omega_n, zeta)
    R = _pole_radius(zeta)
    ratios = ei_zero_ratios(vtol, humps)
    z_zeros = R * np.exp(1j * np.pi * ratios)
    amps, times = _from_z_zeros(z_zeros, T)
    zeros = [Zero(r * omega_n, zeta) for r in ratios]
    spec = {"shaper": "ei", "omega_n": omega_n, "zeta": zeta, "vtol": vtol, "humps": humps}
    return _shaper(amps, times, zeros, Mode(omega_n, zeta), spec)


#: The one table of shapers: name -> (function, the keyword arguments it takes).
SHAPERS: dict[str, tuple[Callable[..., Shaper], tuple[str, ...]]] = {
    "zv": (zv, ("omega_n", "zeta")),
    "zvd": (zvd, ("omega_n", "zeta", "derivatives")),
    "ei": (ei, ("omega_n", "zeta", "vtol", "humps")),
}
SHAPER_NAMES = ("none",) + tuple(SHAPERS)


# --------------------------------------------------------------------------
# combining

def convolve(a: Shaper, b: Shaper) -> Shaper:
    """The shaper that applies ``a`` then ``b``: the convolution of the trains.

    Its zeros are the union of both; its duration the sum."""
    t = (a.times[:, None] + b.times[None, :]).ravel()
    A = (a.amplitudes[:, None] * b.amplitudes[None, :]).ravel()
    order = np.argsort(t, kind="stable")
    t, A = t[order], A[order]
    # merge impulses that coincide in time
    tol = 1e-12 * max(1.0, float(t[-1]))
    keep = np.concatenate(([True], np.diff(t) > tol))
    groups = np.cumsum(keep) - 1
    A = np.bincount(groups, weights=A)
    t = t[keep]
    spec = {"shaper": "product", "parts": [a.spec, b.spec]}
    return Shaper(A, t, a.zeros + b.zeros, a.modes + b.modes, spec)


def design(shaper: str = "ei", omega_n: float = 2 * math.pi * 4.0, zeta: float = 0.0,
           vtol: float = 0.05, humps: int = 1, derivatives: int = 1) -> Shaper:
    """Design one shaper by name (``none``, ``zv``, ``zvd``, ``ei``),
    validating every parameter (ValueError naming it and its range)."""
    if shaper not in SHAPER_NAMES:
        raise ValueError(f"shaper must be one of {', '.join(SHAPER_NAMES)}, got {shaper!r}")
    omega_n = _check_positive_finite("omega_n", omega_n)
    zeta = _check_zeta(zeta)
    vtol = _check_vtol(vtol)
    humps = _check_count("humps", humps)
    derivatives = _check_count("derivatives", derivatives)
    if shaper == "none":
        return identity()
    fn, keys = SHAPERS[shaper]
    given = {"omega_n": omega_n, "zeta": zeta, "vtol": vtol, "humps": humps,
             "derivatives": derivatives}
    return fn(**{k: given[k] for k in keys})


def design_modes(shaper: str, omegas: Sequence[float], zetas: Sequence[float] | None = None,
                 **kwargs) -> Shaper:
    """One shaper for several modes: the convolution of per-mode designs.

    ``omegas`` and ``zetas`` are parallel lists (``zetas`` defaults to zeros);
    other keyword arguments as :func:`design`."""
    omegas = list(omegas)
    zetas = [0.0] * len(omegas) if zetas is None else list(zetas)
    if not omegas:
        raise ValueError("at least one mode (omega_n) is required")
    if len(zetas) != len(omegas):
        raise ValueError(f"zeta list must match omega_n list in length "
                         f"({len(zetas)} != {len(omegas)})")
    result = None
    for w, z in zip(omegas, zetas):
        s = design(shaper, w, z, **kwargs)
        result = s if result is None else convolve(result, s)
    if len(omegas) > 1:
        result = Shaper(result.amplitudes, result.times, result.zeros, result.modes,
                        {"shaper": shaper, "modes": [{"omega_n": float(w), "zeta": float(z)}
                                                     for w, z in zip(omegas, zetas)], **kwargs})
    return result
