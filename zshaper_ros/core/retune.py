# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Cheap retunes: designs and realizations for modes that change while the robot moves (no ROS).

A scheduler (a pose-dependent model, an estimator) sends new modes as often as every controller
tick; designing and realizing each from scratch costs milliseconds.  :class:`Retuner` keeps the
family fixed (shaper type, tolerance V, hump count, ZVD order, controller rate) and makes a retune
cheap: one-mode designs are cached normalized (omega_n = 1, :class:`DesignCache`) and rescaled,
a damped EI at a new damping ratio continues from the nearest cached one, the promise is rescaled
or evaluated from the parts, and the realization starts from the previous active set
(:class:`zshaper_ros.core.realize.Warm`).  The details are in doc/design.md, "Cheap retunes".

A retune that fails (a rate too low for the modes, a shaper too long) raises ValueError with the
reason and leaves the retuner as it was.  :func:`parse_modes` validates a ``modes`` message's
data.  :class:`BackgroundRetuner` runs retunes on a thread of its own, newest first, so that a
caller with a deadline (a controller tick) never waits.
"""
from __future__ import annotations

import bisect
from collections import OrderedDict
from dataclasses import dataclass, replace
import functools
import math
import threading
import time
from typing import Iterable, Sequence

import numpy as np

from .damped_ei import EIConstraints, is_valid, move_with_damping
from .design import (convolve, design, ei_hump_ratios, half_period, identity, Mode, Shaper,
                     Zero)
from .realize import check_length, MAX_TAPS, Promise, realize_from, Taps, Warm

__all__ = ['Retuner', 'BackgroundRetuner', 'Outcome', 'DesignCache', 'Family', 'parse_modes',
           'MAX_MODES']

#: Most modes a ``modes`` message may name.
MAX_MODES = 16
#: Farthest damping ratio a continuation starts from.
CONTINUATION_REACH = 0.05
#: Longest rest of the retuner's thread between two retunes (s).
_MAX_REST_S = 0.05
#: Newton evaluations a continuation may use.
CONTINUATION_BUDGET = 12
#: Of the retunes of a kind judged too long for a caller's thread, every
#: this many is tried there anyway (:meth:`BackgroundRetuner.fits`).
PROBE_EVERY = 8


@dataclass(frozen=True)
class Family:
    """
    What stays fixed across retunes.

    That is the shaper type and its parameters other than the modes, and
    the controller rate.
    """

    shaper: str
    vtol: float = 0.05
    humps: int = 1
    derivatives: int = 1
    rate_hz: float = 500.0


def parse_modes(data: Iterable[float], omega_range=(0.1, 1.0e5),
                zeta_range=(0.0, 0.99), max_modes: int = MAX_MODES) -> list[tuple[float, float]]:
    """
    Parse ``[omega_n_1, zeta_1, omega_n_2, zeta_2, ...]`` into (omega_n, zeta) pairs.

    omega_n is in rad/s.  ValueError with the reason if the data is empty,
    of odd length, longer than ``max_modes`` pairs, not finite or out of
    range.
    """
    values = [float(v) for v in data]
    if not values:
        raise ValueError('modes must name at least one mode (data = [omega_n, zeta, ...])')
    if len(values) % 2:
        raise ValueError(f'modes must be pairs [omega_n, zeta, ...], got {len(values)} numbers')
    if len(values) > 2 * max_modes:
        raise ValueError(f'modes may name at most {max_modes} modes, got {len(values) // 2}')
    out = []
    for i in range(0, len(values), 2):
        w, z = values[i], values[i + 1]
        n = i // 2 + 1
        if not (math.isfinite(w) and omega_range[0] <= w <= omega_range[1]):
            raise ValueError(f'mode {n}: omega_n must be in [{omega_range[0]:g}, '
                             f'{omega_range[1]:g}] rad/s, got {w!r}')
        if not (math.isfinite(z) and zeta_range[0] <= z <= zeta_range[1]):
            raise ValueError(f'mode {n}: zeta must be in [{zeta_range[0]:g}, '
                             f'{zeta_range[1]:g}], got {z!r}')
        out.append((w, z))
    return out


# --------------------------------------------------------------------------
# normalized designs

class _Normalized:
    """
    A one-mode design at omega_n = 1, with its promise and EI solution.

    The promise is made when first asked for (a design of several modes
    has a promise of its own); for a damped EI (refined) the solution of
    the EI constraints (:class:`zshaper_ros.core.damped_ei.EIConstraints`)
    is where a continuation starts.
    """

    __slots__ = ('shaper', 'seed', 'continued', '_promise')

    def __init__(self, shaper: Shaper, seed: np.ndarray | None = None,
                 continued: bool = False) -> None:
        self.shaper, self.seed, self.continued, self._promise = shaper, seed, continued, None

    @property
    def promise(self) -> Promise:
        if self._promise is None:
            self._promise = Promise.of(self.shaper)
        return self._promise


class DesignCache:
    """
    Normalized one-mode designs by (type, zeta, V, humps, derivatives).

    The least recently used are dropped beyond ``size``.
    """

    def __init__(self, size: int = 256) -> None:
        self.size = int(size)
        self._items: OrderedDict[tuple, _Normalized] = OrderedDict()
        # continuation seeds by family (type, V, humps, derivatives): sorted zetas
        self._seeds: dict[tuple, list[float]] = {}
        self.hits = self.misses = self.continued = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._items)

    def has(self, shaper: str, zeta: float, vtol: float, humps: int, derivatives: int) -> bool:
        """Whether that normalized design is made (a retune needs no design)."""
        return (shaper, float(zeta), float(vtol), int(humps), int(derivatives)) in self._items

    def get(self, shaper: str, zeta: float, vtol: float, humps: int, derivatives: int,
            continued: bool = True) -> _Normalized:
        """
        Return that normalized design, made (designed or continued) if missing.

        ``continued`` False: a design made from scratch, the same bits
        whatever the cache holds (one continued before is replaced).
        Thread-safe: the bookkeeping is under a lock of the cache, the design
        is made outside it (a caller whose design is cached never waits for
        another's design).
        """
        key = (shaper, float(zeta), float(vtol), int(humps), int(derivatives))
        with self._lock:
            hit = self._items.get(key)
            if hit is not None and (continued or not hit.continued):
                self._items.move_to_end(key)
                self.hits += 1
                return hit
            self.misses += 1
            near = (self._near(key) if continued and shaper == 'ei' and zeta > 0.0
                    and hit is None else ())
        made = self._continue(key, near) if near else None
        if made is None:
            made = self._from_scratch(key)
        with self._lock:
            was = self._items.get(key)
            if was is not None and (continued or not was.continued):
                return was                   # made meanwhile by another thread
            self.continued += made.continued
            had, has = was is not None and was.seed is not None, made.seed is not None
            if has and not had:
                bisect.insort(self._seeds.setdefault((key[0],) + key[2:], []), key[1])
            elif had and not has:
                self._seeds[(key[0],) + key[2:]].remove(key[1])
            self._items[key] = made
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                old, gone = self._items.popitem(last=False)
                if gone.seed is not None:
                    self._seeds[(old[0],) + old[2:]].remove(old[1])
        return made

    def _from_scratch(self, key) -> _Normalized:
        shaper, zeta, vtol, humps, derivatives = key
        s = design(shaper, 1.0, zeta, vtol=vtol, humps=humps, derivatives=derivatives)
        seed = None
        if s.method == 'refined':
            problem = EIConstraints(humps, zeta, vtol)
            z = np.array([zz.omega for zz in s.zeros])
            x = problem.pack(s.amplitudes, s.times, z, _peaks(humps, vtol))
            x, _ = problem.newton(x, CONTINUATION_BUDGET)
            seed = x
        return _Normalized(s, seed)

    def _near(self, key) -> list[tuple[float, np.ndarray]]:
        """
        Return the (zeta, seed) of the nearest cached damping ratios of the same EI.

        At most two, nearest first, within :data:`CONTINUATION_REACH`
        (the caller holds the lock).
        """
        shaper, zeta, vtol, humps, derivatives = key
        zetas = self._seeds.get((shaper,) + key[2:], [])
        i = bisect.bisect_left(zetas, zeta)
        near = sorted(zetas[max(0, i - 2):i + 2], key=lambda z: abs(z - zeta))[:2]
        near = [z for z in near if abs(z - zeta) <= CONTINUATION_REACH]
        return [(z, self._items[(shaper, z) + key[2:]].seed) for z in near]

    def _continue(self, key, near) -> _Normalized | None:
        """Newton from the nearest cached damping ratios ``near`` of the same EI."""
        shaper, zeta, vtol, humps, derivatives = key
        problem = EIConstraints(humps, zeta, vtol)
        # each near solution moved to this damping by the placement map ...
        moved = []
        for z_near, seed in near:
            A0, t0, z0, h0 = problem.unpack(seed)
            moved.append(problem.pack(*move_with_damping(A0, t0, z_near, zeta), z0, h0))
        y = moved[0]
        if len(moved) == 2:
            # ... misses by about a constant times the distance moved: the
            # line through the two cancels that (a miss of second order)
            y = y + (y - moved[1]) * ((zeta - near[0][0]) / (near[0][0] - near[1][0]))
        with np.errstate(all='ignore'):
            x, _ = problem.newton(y, CONTINUATION_BUDGET, chord=True)
            if x is None:
                return None
            A, t, z, h = problem.unpack(x)
            if not is_valid(A, t, z, h, zeta, vtol):
                return None
        A = np.where(A < 0.0, 0.0, A)
        A = A / A.sum()
        A = np.where(np.abs(A) < 1e-15, 0.0, A)
        spec = {'shaper': 'ei', 'omega_n': 1.0, 'zeta': zeta, 'vtol': vtol, 'humps': humps}
        s = Shaper(A, t, tuple(Zero(r, zeta) for r in z), (Mode(1.0, zeta),), spec, 'refined')
        return _Normalized(s, x, continued=True)


def _peaks(humps: int, vtol: float) -> np.ndarray:
    h = np.array(ei_hump_ratios(vtol, humps), float)
    if humps % 2:
        h[humps // 2] = 1.0
    return h


@functools.lru_cache(maxsize=64)
def _grid(n: int) -> np.ndarray:
    """Return 0, 1, ..., n - 1 as floats (read only)."""
    g = np.arange(n, dtype=float)
    g.flags.writeable = False
    return g


def _scaled(norm: Shaper, omega_n: float) -> Shaper:
    """
    Return the normalized design rescaled to ``omega_n``.

    The amplitudes stay the same, the times are divided by omega_n, the
    zeros and the mode multiplied by it.  A train on the half-period grid
    (every method but "refined") gets the times :func:`design` gives it
    at ``omega_n``, to the bit.
    """
    zeros = tuple(Zero(z.omega * omega_n, z.zeta, z.multiplicity) for z in norm.zeros)
    modes = tuple(Mode(m.omega_n * omega_n, m.zeta) for m in norm.modes)
    spec = dict(norm.spec)
    if 'omega_n' in spec:
        spec['omega_n'] = omega_n
    if norm.method == 'refined':
        times = norm.times / omega_n
    else:
        times = half_period(omega_n, norm.modes[0].zeta) * _grid(len(norm.times))
    return Shaper(norm.amplitudes, times, zeros, modes, spec, norm.method)


# --------------------------------------------------------------------------
# the retuner

class Retuner:
    """
    Design and realize one :class:`Family` for any list of modes.

    It is cheap when the modes change a little (see the module docstring).

    :meth:`retune` returns ``(shaper, taps)`` for a list of (omega_n, zeta)
    pairs, the same design :func:`zshaper_ros.core.design.design_modes` makes
    (to rounding) and taps meeting every bound of
    :func:`zshaper_ros.core.realize.realize`.
    """

    def __init__(self, family: Family, cache: DesignCache | None = None,
                 taps_cache: int = 64, max_taps: int = MAX_TAPS,
                 continued: bool = True) -> None:
        self.family = family
        self.designs = cache if cache is not None else DesignCache()
        #: False: every design as made from scratch (a parameter plan: the
        #: same bits whatever the cache holds), never continued
        self.continued = continued
        self.max_taps = int(max_taps)
        self._warm: dict[int, Warm | None] = {}
        self._taps: OrderedDict[tuple, tuple[Shaper, Taps]] = OrderedDict()
        self._taps_size = int(taps_cache)

    def design(self, modes: Sequence[tuple[float, float]]) -> tuple[Shaper, tuple, Promise]:
        """(shaper, its per-mode parts, its promise) for ``modes``."""
        f = self.family
        if f.shaper == 'none':
            s = identity()
            return s, (s,), Promise.of(s)
        parts, norms = [], []
        for w, z in modes:
            norm = self.designs.get(f.shaper, z, f.vtol, f.humps, f.derivatives,
                                    self.continued)
            parts.append(_scaled(norm.shaper, w))
            norms.append(norm)
        if len(parts) == 1:
            return parts[0], tuple(parts), norms[0].promise.rescaled(parts[0])
        result = parts[0]
        for p in parts[1:]:
            result = convolve(result, p)
        kwargs = {'vtol': f.vtol, 'humps': f.humps, 'derivatives': f.derivatives}
        spec = {'shaper': f.shaper, 'modes': [{'omega_n': float(w), 'zeta': float(z)}
                                              for w, z in modes], **kwargs}
        result = replace(result, spec=spec)
        return result, tuple(parts), Promise.of(result, parts=tuple(parts))

    def retune(self, modes: Sequence[tuple[float, float]],
               search_limit: int | None = 0) -> tuple[Shaper, Taps]:
        """
        Return the design and its taps for ``modes`` at the family's rate.

        ValueError (:class:`zshaper_ros.core.realize.RateTooLowError` for a rate
        too low) with the reason if they cannot be realized.  ``search_limit``
        is :func:`zshaper_ros.core.realize.realize_from`'s: 0 (a retune's)
        names the problem only, None searches for the lowest rate that works
        (it takes many realizations).
        """
        modes = tuple((float(w), float(z)) for w, z in modes)
        rate = float(self.family.rate_hz)
        hit = self._taps.get(modes)
        if hit is not None:
            self._taps.move_to_end(modes)
            return hit
        shaper, _parts, promise = self.design(modes)
        check_length(shaper, rate, self.max_taps)
        # a refusal names the lowest rate only when asked (many realizations)
        taps, warm = realize_from(shaper, rate, self._warm.get(len(modes)), promise,
                                  search_limit=search_limit)
        self._warm[len(modes)] = warm
        self._taps[modes] = (shaper, taps)
        while len(self._taps) > self._taps_size:
            self._taps.popitem(last=False)
        return shaper, taps


# --------------------------------------------------------------------------
# off the caller's thread

@dataclass(frozen=True)
class Outcome:
    """
    A finished retune: the modes asked for and its result.

    The result is either the design and its taps or the reason it failed.
    """

    modes: tuple
    shaper: Shaper | None = None
    taps: Taps | None = None
    error: str | None = None


class BackgroundRetuner:
    """
    A :class:`Retuner` on a thread of its own.

    :meth:`submit` hands it modes and returns at once, :meth:`poll`
    collects what finished.

    Newest wins: modes submitted while earlier ones wait are replaced
    (counted in :attr:`superseded`), so the thread always works on the
    latest and its cost is bounded however fast modes arrive: when a request
    is already waiting as a retune ends, the thread rests as long as that
    retune took (at most 50 ms) before it takes the newest, so it never
    holds the interpreter more than half the time from the caller's
    deadlines.
    :meth:`reset` (a new family, or modes that no longer apply) discards
    what is waiting or in flight.  The thread starts with the first
    :meth:`submit`.
    """

    def __init__(self, family: Family, cache: DesignCache | None = None) -> None:
        self._cond = threading.Condition()
        self._family = family
        self._cache = cache if cache is not None else DesignCache()
        self._here: Retuner | None = None        # the caller's, for retune_here
        # CPU seconds of the latest retune of each kind (see _kind), on either thread
        self._cost: dict[tuple, float] = {}
        # retunes of each kind judged too long for the caller's thread since
        # one was last tried there (see fits)
        self._over: dict[tuple, int] = {}
        self._generation = 0
        self._request: tuple | None = None      # (generation, family, modes)
        self._busy = False
        self._done: list[tuple[int, Outcome]] = []
        self._stop = False
        self._thread: threading.Thread | None = None
        self.superseded = 0

    @property
    def family(self) -> Family:
        return self._family

    @property
    def cache(self) -> DesignCache:
        """Return the normalized designs shared by every retune of this retuner."""
        return self._cache

    def submit(self, modes: Sequence[tuple[float, float]]) -> None:
        """Retune to ``modes`` (already validated by :func:`parse_modes`)."""
        with self._cond:
            if self._request is not None:
                self.superseded += 1
            self._request = (self._generation, self._family, tuple(modes))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name='zshaper-retune',
                                                daemon=True)
                self._thread.start()
            self._cond.notify()

    def _kind(self, family: Family, modes) -> tuple:
        """
        Return what a retune's cost depends on.

        That is the family, how many modes, and whether each mode's
        normalized design is made (else it is designed).
        """
        return (family, len(modes), all(self._cache.has(family.shaper, z, family.vtol,
                                                        family.humps, family.derivatives)
                                        for _, z in modes))

    def cost_s(self, modes: Sequence[tuple[float, float]]) -> float | None:
        """
        Return the CPU seconds the latest retune of the kind of ``modes`` took.

        On either thread; None while none was measured.
        """
        with self._cond:
            return self._cost.get(self._kind(self._family, modes))

    def fits(self, modes: Sequence[tuple[float, float]], budget_s: float) -> bool:
        """
        Tell whether a caller with a deadline should retune ``modes`` itself.

        True (retune with :meth:`retune_here`) when the latest of its kind
        took at most ``budget_s`` of CPU; of those that did not, every
        :data:`PROBE_EVERY`-th too, so that a kind measured slow once (a slow
        spell; on the retuner's thread, competing with the caller for the
        interpreter, a retune costs more) is measured on the caller's thread
        again.  False while none of its kind was measured.
        """
        with self._cond:
            kind = self._kind(self._family, modes)
            cost = self._cost.get(kind)
            if cost is None:
                return False
            if cost <= budget_s:
                return True
            over = self._over[kind] = self._over.get(kind, 0) + 1
            if over >= PROBE_EVERY:
                self._over[kind] = 0
                return True
            return False

    def retune_here(self, modes: Sequence[tuple[float, float]]) -> Outcome | None:
        """
        Retune ``modes`` on the caller's thread and return the outcome.

        The retune shares the thread's designs; None (nothing done) while
        the thread runs a retune.  Modes waiting for the thread are older:
        they are dropped (counted in :attr:`superseded`).  The outcome is
        returned here, not by :meth:`poll`.
        """
        with self._cond:
            if self._busy:
                return None
            if self._request is not None:   # older than these: superseded
                self._request = None
                self.superseded += 1
            family = self._family
            if self._here is None or self._here.family != family:
                self._here = Retuner(family, self._cache)
            self._busy = True        # the thread does not start while the cache is in use
        try:
            return self._timed(self._here, family, tuple(modes))
        finally:
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def _timed(self, retuner: 'Retuner', family: Family, modes: tuple) -> Outcome:
        kind = self._kind(family, modes)
        t0 = time.thread_time()    # CPU of this thread: not what waiting for others took
        try:
            shaper, taps = retuner.retune(modes)
            outcome = Outcome(modes, shaper, taps)
        except (ValueError, ArithmeticError) as exc:
            outcome = Outcome(modes, error=str(exc))
        except Exception as exc:  # never let the thread die: report it as a failure
            outcome = Outcome(modes, error=f'could not design these modes: {exc!r}')
        cost = time.thread_time() - t0
        with self._cond:
            self._cost[kind] = cost
        return outcome

    def poll(self) -> list[Outcome]:
        """
        Return the retunes finished since the last call, oldest first.

        Only those submitted since the last :meth:`reset`.
        """
        with self._cond:
            done, self._done = self._done, []
            return [o for g, o in done if g == self._generation]

    def reset(self, family: Family | None = None) -> None:
        """Forget what waits or runs; later submissions use ``family``."""
        with self._cond:
            self._generation += 1
            self._request = None
            self._done = []
            if family is not None:
                self._family = family

    def idle(self) -> bool:
        """Nothing waiting and nothing running."""
        with self._cond:
            return self._request is None and not self._busy

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until :meth:`idle` (True) or ``timeout`` s passed (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._request is None and not self._busy,
                                       timeout)

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._request = None
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        retuner: Retuner | None = None
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stop or (self._request is not None
                                                           and not self._busy))
                if self._stop:
                    return
                generation, family, modes = self._request
                self._request = None
                self._busy = True
            if retuner is None or retuner.family != family:
                retuner = Retuner(family, self._cache)
            started = time.monotonic()
            outcome = self._timed(retuner, family, modes)
            took = time.monotonic() - started
            with self._cond:
                self._busy = False
                if generation == self._generation:
                    # keep every failure (each is counted), only the newest success
                    if outcome.error is None:
                        self._done = [d for d in self._done if d[1].error is not None]
                    self._done.append((generation, outcome))
                    del self._done[:-64]
                self._cond.notify_all()
                # modes arriving faster than they are designed: rest as long
                # as the retune took before the next (the newest by then), so
                # the thread takes at most half of the interpreter from the
                # ticks however fast modes come (a lone request waits for nothing)
                if self._request is not None:
                    self._cond.wait_for(lambda: self._stop, timeout=min(took, _MAX_REST_S))
