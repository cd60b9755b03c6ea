# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Scheduled modes of the shaper node (pure, no ROS).

:class:`ModeScheduler` holds which modes are in force and which wait, the
``modes`` topic's counters, and the policy of where a retune is made (on
the ticking thread before or after a tick's outputs, or on the retuner's
thread): doc/design.md, "Scheduled modes: where a retune is made".  The
caller owns the lock that guards it and says when a tick starts and ends.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Optional, Sequence

from .retune import BackgroundRetuner, DesignCache, Family, Outcome, parse_modes, Retuner

__all__ = ['ModeScheduler', 'Snapshot', 'INLINE_SHARE', 'IDLE_RETUNE_S', 'HERE', 'LATER',
           'THREAD']

#: The share of a period a retune made on the ticking thread may take
#: (doc/design.md, "Scheduled modes: where a retune is made").
INLINE_SHARE = 0.75

#: While no input needs them, the modes waiting on the ticking thread are
#: retuned this often (s) anyway, so that ``~/describe`` follows a schedule.
IDLE_RETUNE_S = 0.1

#: Where a retune is made (:meth:`ModeScheduler.place`).
HERE, LATER, THREAD = 'here', 'later', 'thread'

Modes = tuple


@dataclass(frozen=True)
class Snapshot:
    """What a parameter re-design started from (:meth:`ModeScheduler.snapshot`)."""

    source: str
    newest: Optional[Modes]
    sequence: int


class ModeScheduler:
    """
    The modes state of one shaper, and where its retunes are made.

    It holds ``source`` (``'parameters'`` or ``'scheduled'``), the modes in
    force, the newest taken, the retunes waiting and ready, and the counters
    ``~/describe`` reports.  Not thread-safe: the caller holds its lock around every call (the
    retuner's own thread synchronizes itself).
    """

    def __init__(self, family: Family, parameter_modes: Sequence[tuple[float, float]],
                 cache: Optional[DesignCache] = None) -> None:
        self.retuner = BackgroundRetuner(family, cache)
        self.source = 'parameters'
        self.in_force = [tuple(m) for m in parameter_modes]
        #: the newest valid modes taken (waiting, being retuned or in force);
        #: None while the parameters are the design
        self.newest: Optional[Modes] = None
        self.waiting: Optional[Modes] = None     # taken, not retuned nor submitted yet
        self._ready: Optional[Outcome] = None    # a retune made here, to switch in
        #: the retune waiting did not fit before a tick's outputs: made after them
        self.deferred = False
        self._idle_ticks = 0                     # ticks whose input did not need the modes
        self._submitted = False                  # the retuner's thread may have outcomes
        self.sequence = 0                        # valid new modes taken so far
        self.received = self.rejected = self.applied = self.repeated = 0
        self.retuned_here = 0
        self._superseded_here = 0
        self.rejected_reported = 0
        self.reason = ''

    # -- a message ---------------------------------------------------------
    def offer(self, data, rate_hz: float, omega_range, zeta_range) -> bool:
        """
        Take a ``modes`` message's data; True when new modes now wait.

        A bad one is counted with its reason (:attr:`reason`) and changes
        nothing; one naming the newest modes again is counted as repeated.
        """
        try:
            modes = parse_modes(data, omega_range, zeta_range)
            nyquist = 0.5 * float(rate_hz)
            top = max(w for w, _ in modes) / (2 * math.pi)
            if top >= nyquist:
                raise ValueError(f'rate_hz {2 * nyquist:g} is too low for these modes: '
                                 f'{top:.4g} Hz is at or above the Nyquist frequency '
                                 f'{nyquist:g} Hz')
        except (ValueError, TypeError) as exc:
            self.reject(str(exc))
            return False
        self.received += 1
        modes = tuple(modes)
        if modes == self.newest:
            self.repeated += 1
            return False
        self.newest = modes
        self.sequence += 1
        self._superseded_here += self.waiting is not None
        self.waiting = modes
        return True

    def reject(self, reason: str) -> None:
        """Count a rejected message (or a failed retune) and keep its reason."""
        self.rejected += 1
        self.reason = reason

    # -- where and when a retune is made ------------------------------------
    def place(self, modes: Modes, period_s: Optional[float], since_deadline_s: float = 0.0,
              before_outputs: bool = False) -> str:
        """
        Return where the retune of ``modes`` is made.

        :data:`HERE`, :data:`LATER` (after the tick's outputs) or
        :data:`THREAD` (the retuner's thread), by the policy of
        doc/design.md, "Scheduled modes: where a retune is made".
        ``period_s`` None (ticks from a timer on the executor): the thread.
        """
        if period_s is None:
            return THREAD
        budget = INLINE_SHARE * period_s + (0.0 if before_outputs else period_s) \
            - since_deadline_s
        if budget > 0.0 and self.retuner.fits(modes, budget):
            return HERE
        return LATER if before_outputs else THREAD

    def retune(self, period_s: Optional[float] = None, deadline_ns: Optional[int] = None,
               before_outputs: bool = False, needed: bool = True) -> None:
        """
        Make the retune of the modes waiting, where :meth:`place` says.

        ``deadline_ns`` (monotonic): when the current tick was due.
        ``needed``: an input waits to be shaped with them; else, on the
        ticking thread, they wait for one (at most :data:`IDLE_RETUNE_S`),
        and after a tick's outputs only a :attr:`deferred` one is made.
        Made here, it is switched in by the next :meth:`take_ready`; on the
        thread, by the first one after it finished.
        """
        modes = self.waiting
        if modes is None:
            return
        if not needed and period_s is not None:
            if not before_outputs:
                return
            self._idle_ticks += 1
            if self._idle_ticks * period_s < IDLE_RETUNE_S:
                return
        self._idle_ticks = 0
        since = 0.0 if deadline_ns is None else (time.monotonic_ns() - deadline_ns) * 1e-9
        where = self.place(modes, period_s, since, before_outputs)
        outcome = self.retuner.retune_here(modes) if where == HERE else None
        self.deferred = where == LATER
        if self.deferred:
            return
        self.waiting = None
        if outcome is None:
            self.retuner.submit(modes)
            self._submitted = True
            return
        self.retuned_here += 1
        self._superseded_here += self._ready is not None
        self._ready = outcome

    def take_ready(self) -> Optional[Outcome]:
        """
        Return the newest finished retune to switch in now (None: none).

        Failed ones are counted; a failure of the newest modes makes those in
        force the newest again.
        """
        if self._ready is None and not self._submitted:
            return None                  # nothing made since the last call (every tick)
        latest = None
        here, self._ready = self._ready, None
        idle = self._submitted and self.retuner.idle()
        done = self.retuner.poll() if self._submitted else []
        self._submitted = self._submitted and not idle   # (idle: everything is in done)
        # one made here is newer than any from the thread (made only while it idles)
        for outcome in done + ([here] if here is not None else []):
            if outcome.error is None:
                latest = outcome
                continue
            self.reject(outcome.error)
            if outcome.modes == self.newest:
                self.newest = tuple(self.in_force) if self.source == 'scheduled' else None
        if latest is not None:
            self.source = 'scheduled'
            self.in_force = [tuple(m) for m in latest.modes]
            self.applied += 1
        return latest

    # -- parameter re-designs -------------------------------------------------
    def snapshot(self) -> Snapshot:
        """Return what a parameter re-design plans from (take it under the lock)."""
        return Snapshot(self.source, self.newest, self.sequence)

    @property
    def cache(self) -> DesignCache:
        """Return the normalized designs of every retune and parameter re-design."""
        return self.retuner.cache

    def design(self, family: Family, modes: Modes):
        """Return ``(shaper, taps)`` of ``modes`` in ``family``, with the shared design cache."""
        return Retuner(family, self.retuner.cache).retune(modes)

    def redesigned(self, family: Family, source: str, modes: Optional[Modes],
                   parameter_modes, start: Snapshot, mode_change: bool = False) -> None:
        """
        Record that a parameter re-design planned from ``start`` is in force.

        ``source`` and ``modes``: what it put in force.  Modes taken since
        ``start`` (during the re-design) stay the newest and are retuned in
        ``family``: never lost, never rolled back.  So are modes taken before
        and not in force yet, unless ``mode_change`` (the mode parameters,
        set after them, are the design).
        """
        pending = self.newest is not None and (self.source != 'scheduled'
                                               or list(self.newest) != self.in_force)
        newer = self.sequence != start.sequence or (pending and not mode_change)
        arrived = self.newest if newer else None
        self.source = source
        if source == 'parameters':
            self.in_force = [tuple(m) for m in parameter_modes]
            self.newest = None
        elif modes is not None:
            self.in_force = [tuple(m) for m in modes]
            self.newest = tuple(modes)
        if source == 'parameters' or family != self.retuner.family:
            self.retuner.reset(family)
            self.waiting = self._ready = None
            self.deferred = False
        if arrived is not None and arrived != self.newest:
            self.newest = self.waiting = arrived

    # -- reports --------------------------------------------------------------
    @property
    def superseded(self) -> int:
        """Count the valid messages replaced by a newer one before their retune."""
        return self.retuner.superseded + self._superseded_here

    def report(self) -> dict:
        """Return ``~/describe``'s keys beyond the design's."""
        return {'design_source': self.source,
                'modes_in_force': [{'omega_n': w, 'frequency_hz': w / (2 * math.pi), 'zeta': z}
                                   for w, z in self.in_force],
                'modes_topic': {'received': self.received, 'rejected': self.rejected,
                                'applied': self.applied, 'superseded': self.superseded,
                                'repeated': self.repeated,
                                'retuned_on_tick_thread': self.retuned_here,
                                'pending': self.waiting is not None or not self.retuner.idle(),
                                'last_rejection': self.reason}}

    def close(self) -> None:
        """Stop the retuner's thread."""
        self.retuner.close()
