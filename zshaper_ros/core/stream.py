# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Streaming input shaper with bumpless retuning (pure numpy, no ROS).

A :class:`ShaperStream` shapes a vector of channels at the controller rate:
:meth:`ShaperStream.set_input` stores the latest input of each channel and
:meth:`ShaperStream.tick` holds it for one tick or ``k`` (a late callback: time
is never stretched) and returns the output.  The first input of a channel fills
its whole history (nothing is output before it, no jump from zero); channels
may appear later.  A retune between ticks is bumpless by superposition,
``H_old * u_a + H_new * (u - u_a)``: the stream runs in a *direct* form (the FIR
of a ring of input history) or, after a retune, a *scattered* form (each input
change scattered once into a ring of steps), and goes back to the direct form
once the taps have stayed the same for a tap sequence.  doc/design.md
("Streaming and bumpless retuning") explains the scheme.
"""
from __future__ import annotations

from typing import Optional

import numpy as np


__all__ = ['SparseTaps', 'ShaperStream', 'apply_update']


def apply_update(held: np.ndarray, index: Optional[np.ndarray], values: np.ndarray,
                 n_channels: int) -> np.ndarray:
    """
    Return ``held`` with ``values`` written at ``index``.

    ``held`` with ``values`` written at ``index`` (None: all channels), as
    an adapter's ``decode`` returns them.

    ``held`` grows to ``n_channels`` first if needed (new channels are the
    ones this update sets).  Returns ``held`` itself when it did not grow.
    """
    if len(held) < n_channels:
        grown = np.zeros(n_channels)
        grown[:len(held)] = held
        held = grown
    if index is None:
        held[:len(values)] = values
    else:
        held[index] = values
    return held


#: Farther back than any history: the tick of no input change yet.
_LONG_AGO = 1 << 62
#: Taps whose sum is this close to 1 are a shaper's: their gain is exactly 1.
UNIT_GAIN_TOL = 1e-12


def _gain(values: np.ndarray) -> float:
    """Return the taps' sum, or exactly 1 where it is 1 up to rounding (a shaper's taps)."""
    total = float(values.sum())
    return 1.0 if abs(total - 1.0) <= UNIT_GAIN_TOL else total


class SparseTaps:
    """
    The nonzero taps of a controller-rate FIR.

    ``taps[k]`` applies to the input k ticks ago.  ``length`` is the dense
    length (ring buffer size), ``total`` the gain (exactly 1 for a shaper's
    taps: doc/design.md, "Streaming and bumpless retuning").
    """

    __slots__ = ('indices', 'values', 'length', 'total', '_steps')

    def __init__(self, taps) -> None:
        self._steps: dict = {}
        if hasattr(taps, 'indices') and hasattr(taps, 'values') and hasattr(taps, 'taps'):
            # a realization already knows its nonzero taps
            idx = np.asarray(taps.indices, dtype=np.intp)
            vals = np.asarray(taps.values, dtype=np.float64)
            if len(idx) and np.isfinite(vals).all():
                self.indices, self.values = idx, vals.copy()
                self.length = int(idx[-1]) + 1
                self.total = _gain(vals)
                return
        dense = np.asarray(getattr(taps, 'taps', taps), dtype=np.float64).ravel()
        if dense.size == 0 or not np.isfinite(dense).all():
            raise ValueError('taps must be a nonempty finite sequence')
        dense = np.trim_zeros(dense, 'b')
        if dense.size == 0:
            raise ValueError('taps must not be all zero')
        self.indices = np.flatnonzero(dense).astype(np.intp)
        self.values = dense[self.indices].copy()
        self.length = int(dense.size)
        self.total = _gain(self.values)

    @classmethod
    def identity(cls) -> 'SparseTaps':
        return cls([1.0])

    def dense(self) -> np.ndarray:
        out = np.zeros(self.length)
        out[self.indices] = self.values
        return out

    def steps(self, age: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Tell how the output of these taps steps once their input is held.

        How the output of these taps steps once their input, ``pre``
        before the last ``age`` ticks, is held at ``c`` (0 <= age < length):
        at tick ``n + rel[i]`` (n the last tick fed) by
        ``c * wc[i] + pre * wp[i]``, what the later inputs add left out.

        From n + 1 on the output is ``c * S[age + j - 1] + pre * T[age + j]``
        (S the running sums of the taps, T their tail sums) plus the later
        inputs' share: ``c * S[age] + pre * T[age + 1]`` at n + 1, then a
        step of ``(c - pre) * taps[k]`` at n + 1 + k - age for every nonzero
        tap k > age.  Cached by age (the retune on every tick asks for
        age 1 each time).
        """
        hit = self._steps.get(age)
        if hit is not None:
            return hit
        m = int(np.searchsorted(self.indices, age, side='right'))   # taps k <= age
        later = self.values[m:]
        rel = np.empty(len(later) + 1, dtype=np.intp)
        rel[0] = 1
        rel[1:] = self.indices[m:] + (1 - age)
        wc = np.concatenate(([self.values[:m].sum()], later))
        wp = np.concatenate(([later.sum()], -later))
        hit = self._steps[age] = (rel, wc, wp)
        return hit


class _Pending:
    """
    What is still to come, by tick: output steps and direct additions.

    Two buffers of the same length, row ``m - origin`` for tick ``m``:
    ``steps`` (how much ``level``, the output of the scattered form, changes at
    tick ``m``) up to tick :attr:`until_steps`, and ``direct`` (added to the
    output of tick ``m`` only) up to tick :attr:`until_direct`.  Rows of ticks
    already taken are left as they are (no clearing per tick); when the rows
    run out, the rows still to come move to the front and the rest is cleared
    at once.
    """

    __slots__ = ('steps', 'direct', 'level', 'shown', 'origin', 'until_steps', 'until_direct')

    def __init__(self, n_channels: int) -> None:
        self.steps = np.zeros((1, n_channels))
        self.direct = np.zeros((1, n_channels))
        self._set_level(np.zeros(n_channels))
        self.origin = 0
        self.until_steps = self.until_direct = 0

    def grow_channels(self, n_channels: int, level: np.ndarray) -> None:
        """Add channels, their ``level`` given."""
        for name in ('steps', 'direct'):
            old = getattr(self, name)
            buf = np.zeros((len(old), n_channels))
            buf[:, :old.shape[1]] = old
            setattr(self, name, buf)
        self._set_level(np.concatenate([self.level, level]))

    def _set_level(self, level: np.ndarray) -> None:
        self.level = level
        self.shown = level.view()          # what take() returns: read-only
        self.shown.flags.writeable = False

    def room(self, n0: int, rows: int) -> None:
        """Rows for ticks n0..n0+rows (ticks before n0 are taken)."""
        B = len(self.steps)
        if n0 + rows - self.origin < B and 2 * rows <= B:
            return
        first = n0 - self.origin
        live = max(self.until_steps, self.until_direct) - n0 + 1   # rows still to come
        if 2 * rows > B:
            B = max(2 * rows, 16)  # a shift at most every ``rows`` ticks
        for name in ('steps', 'direct'):
            old = getattr(self, name)
            buf = old if B == len(old) else np.zeros((B, old.shape[1]))
            if live > 0:
                buf[:live] = old[first:first + live]   # (overlapping: numpy copies)
                buf[live:] = 0.0
            else:
                buf[:] = 0.0
            setattr(self, name, buf)
        self.origin = n0

    def scatter(self, n: int, ticks: np.ndarray, w: np.ndarray, v: np.ndarray) -> None:
        """
        Scatter steps of ``w[i] * v`` at ticks ``n + ticks[i]``.

        Steps of ``w[i] * v`` at ticks ``n + ticks[i]`` (``ticks``
        ascending, distinct, within :meth:`room`).
        """
        self.steps[n - self.origin:][ticks] += np.multiply.outer(w, v)
        last = n + int(ticks[-1])
        if last > self.until_steps:
            self.until_steps = last

    def add(self, n: int, d: np.ndarray) -> None:
        """Add ``d`` to the outputs of ticks n+1, n+2, ... (within :meth:`room`)."""
        if len(d):
            a = n + 1 - self.origin
            self.direct[a:a + len(d)] += d
            self.until_direct = max(self.until_direct, n + len(d))

    def take(self, n0: int, n: int, out: np.ndarray, steps: bool = True) -> np.ndarray:
        """
        Take ticks n0..n (within :meth:`room`) and return the output of tick ``n``.

        Ticks n0..n (within :meth:`room`): their steps into ``level``
        (unless ``steps`` is false: already taken); the output of tick
        ``n``: ``level`` (a read-only view) or, while direct rows are
        pending, ``out`` = ``level`` plus tick ``n``'s.
        """
        level = self.level
        if not steps:
            pass
        elif n == n0:
            level += self.steps[n0 - self.origin]
        elif n0 <= self.until_steps:
            level += self.steps[n0 - self.origin:min(n, self.until_steps) + 1 - self.origin].sum(0)
        if n > self.until_direct:
            return self.shown
        np.copyto(out, level)
        out += self.direct[n - self.origin]
        return out

    def drop_steps(self, n: int) -> None:
        """Forget the steps after tick ``n``."""
        if self.until_steps > n:
            self.steps[n + 1 - self.origin:self.until_steps + 1 - self.origin] = 0.0
        self.until_steps = n


class _History:
    """
    The ring of the input's last ``cap`` ticks, and its FIR.

    Row ``m % cap`` holds tick ``m``.
    """

    __slots__ = ('ring', 'cap', 'rows', 'gathered')

    def __init__(self, length: int, n_channels: int) -> None:
        # a little spare room, for longer taps later
        self.cap = length + length // 4
        self.ring = np.zeros((self.cap, n_channels))
        self.rows = np.empty(0, dtype=np.intp)
        self.gathered = np.empty((0, n_channels))

    def grow(self, n_channels: int, fill: np.ndarray) -> None:
        """Add channels; their whole history is ``fill``."""
        old = self.ring.shape[1]
        ring = np.empty((self.cap, n_channels))
        ring[:, :old] = self.ring
        ring[:, old:] = fill
        self.ring = ring
        self.gathered = np.empty((len(self.rows), n_channels))

    def resize(self, length: int, n: int) -> None:
        """Room for ``length`` ticks, keeping ticks up to ``n`` that fit."""
        if length <= self.cap:
            return
        cap = length + length // 4
        ring = np.zeros((cap, self.ring.shape[1]))
        m = np.arange(max(0, n - self.cap + 1), n + 1)
        ring[m % cap] = self.ring[m % self.cap]
        self.ring, self.cap = ring, cap

    def write(self, n_from: int, n_to: int, value: np.ndarray) -> None:
        """Write ``value`` at ticks ``n_from..n_to`` (inclusive)."""
        cap = self.cap
        count = n_to - n_from + 1
        if count >= cap:
            self.ring[:] = value
        elif count == 1:
            self.ring[n_to % cap] = value
        else:
            self.ring[np.arange(n_from, n_to + 1) % cap] = value

    def output(self, taps: SparseTaps, n: int, out: np.ndarray) -> np.ndarray:
        """Write the FIR of ``taps`` at tick ``n`` into ``out``."""
        rows = self.rows
        if len(rows) != len(taps.indices):
            rows = self.rows = np.empty(len(taps.indices), dtype=np.intp)
            self.gathered = np.empty((len(rows), self.ring.shape[1]))
        np.subtract(n, taps.indices, out=rows)
        np.mod(rows, self.cap, out=rows)
        self.ring.take(rows, axis=0, out=self.gathered)
        return np.dot(taps.values, self.gathered, out=out)

    def freeze(self, taps: SparseTaps, n: int, pending: _Pending) -> None:
        """
        Split the FIR of ``taps`` frozen after tick ``n`` into a step and direct rows.

        The FIR of ``taps`` frozen after tick ``n`` (fed its last input
        ``c`` from then on): its output from tick n + 1 on, ``c * sum(h)``
        (a step) plus ``d[j] = sum_{k >= j} h_k (x[n + j - k] - c)`` (direct
        rows), one pass over the nonzero taps.
        """
        L = taps.length
        c = self.ring[n % self.cap]
        pending.room(n, L)
        pending.scatter(n, _ONE, np.array([taps.total]), c)
        if L == 1:
            return
        d = np.zeros((L - 1, self.ring.shape[1]))
        rows = np.arange(n - L + 2, n + 1) % self.cap  # x[n-L+2 .. n], oldest first
        e = self.ring[rows] - c                     # (L-1, C)
        for k, v in zip(taps.indices, taps.values):
            if k >= 1:
                d[:k] += v * e[L - 1 - k:]
        pending.add(n, d)


_ONE = np.ones(1, dtype=np.intp)


class ShaperStream:
    """
    Shapes a vector of channels tick by tick; see the module docstring.

    ``taps``: a dense tap sequence, a :class:`zshaper_ros.core.realize.Taps`, or a
    :class:`SparseTaps`.
    """

    def __init__(self, taps) -> None:
        self._taps = taps if isinstance(taps, SparseTaps) else SparseTaps(taps)
        self.reset()

    # -- state -----------------------------------------------------------------
    def reset(self) -> None:
        """Forget all input: the next :meth:`set_input` initializes afresh."""
        self._held = np.zeros(0)
        self._history: Optional[_History] = None
        self._pending = _Pending(0)       # what is still to come, by tick
        self._settling: list[int] = []    # first tick each retune's old taps no longer add to
        self._prune_at = 64
        self._set_out(np.zeros(0))
        self._delta = np.zeros(0)
        self._n = 0
        self._scattered = False           # the scattered form (after a retune)
        self._mixed_until = 0             # last tick earlier taps may still add to
        self._level_on = False            # the direct form adds a (nonzero) level
        self._changed = False             # set_input since the last tick
        self._moved = -_LONG_AGO          # the last tick whose input differed from the one before

    @property
    def initialized(self) -> bool:
        """Return True once the first input arrived (output exists)."""
        return self._history is not None

    @property
    def n_channels(self) -> int:
        return len(self._held)

    @property
    def taps(self) -> SparseTaps:
        """Return the design in force."""
        return self._taps

    @property
    def frozen_segments(self) -> int:
        """How many earlier designs still contribute (0 in steady state)."""
        self._prune()
        return len(self._settling)

    def _prune(self) -> None:
        n = self._n
        self._settling = [m for m in self._settling if m > n]
        self._prune_at = 2 * len(self._settling) + 64   # amortized: a few per retune

    @property
    def pending_ticks(self) -> int:
        """Rows of the pending buffers (their memory, in ticks)."""
        return len(self._pending.steps)

    @property
    def held(self) -> np.ndarray:
        """Return the held input (read-only view)."""
        v = self._held.view()
        v.flags.writeable = False
        return v

    # -- input -----------------------------------------------------------------
    def set_input(self, values, index: Optional[np.ndarray] = None) -> None:
        """
        Hold ``values`` for channels ``index`` (None: channels 0..len-1).

        Channels beyond the current count are added, their history set to
        their first value.  The very first call initializes the stream.
        """
        values = np.asarray(values, dtype=np.float64)
        if index is None:
            n_new = len(values)
        else:
            index = np.asarray(index, dtype=np.intp)
            n_new = int(index.max()) + 1 if index.size else 0
        old = len(self._held)
        self._changed = True
        if n_new > old:
            self._held = apply_update(self._held, index, values, n_new)
            self._add_channels(old, n_new)
        else:
            apply_update(self._held, index, values, old)

    def _add_channels(self, old: int, new: int) -> None:
        first = self._held[old:new].copy()
        if self._history is None:
            self._history = _History(self._taps.length, 0)
        self._history.grow(new, first)
        # the scattered form's output of a constant history: sum(h) times it
        self._pending.grow_channels(new, self._taps.total * first if self._scattered
                                    else np.zeros(new - old))
        self._set_out(np.zeros(new))
        self._delta = np.zeros(new)

    # -- time ------------------------------------------------------------------
    def tick(self, k: int = 1) -> np.ndarray:
        """
        Advance ``k`` >= 1 ticks with the held input and return the last output.

        The output is a read-only view, valid until the next call.
        """
        history = self._history
        if history is None:
            raise RuntimeError('tick() before the first input')
        if k < 1:
            raise ValueError(f'k must be >= 1, got {k}')
        n0, n = self._n + 1, self._n + k
        self._n = n
        if not self._scattered:
            held = self._held
            if self._changed:
                self._changed = False
                # (equal bytes are equal values: the cheapest exact test of 64 floats)
                if held.tobytes() != history.ring[(n0 - 1) % history.cap].tobytes():
                    self._moved = n0
            history.write(n0, n, held)
            if n - self._moved >= self._taps.length - 1 and not self._level_on:
                # the whole history is the held input: the output is exactly it (the
                # FIR would be it to rounding), at no cost
                return self._settled(held)
            out = history.output(self._taps, n, self._out)
            if self._level_on:
                out += self._pending.level
            return self._shown
        # scattered: this tick's change, shaped by the taps in force now
        # (pending.scatter and pending.take written out: the hot path)
        ring, held, pending, taps = history.ring, self._held, self._pending, self._taps
        changed = self._changed           # (else held is the ring's last row)
        if changed:
            self._changed = False
            delta = np.subtract(held, ring[(n0 - 1) % history.cap], out=self._delta)
            if delta.any():
                self._moved = n0
        if k == 1:
            ring[n % history.cap] = held
        else:
            history.write(n0, n, held)
        p = n0 - pending.origin
        if p + taps.length > len(pending.steps):
            pending.room(n0, taps.length)
            p = 0
        steps = pending.steps
        if changed:
            steps[p:][taps.indices] += np.multiply.outer(taps.values, delta)
            if n0 + taps.length - 1 > pending.until_steps:
                pending.until_steps = n0 + taps.length - 1
        if k == 1:
            pending.level += steps[p]
            out = pending.shown if n > pending.until_direct else pending.take(n0, n, self._out, 0)
        else:
            out = pending.take(n0, n, self._out)
        if n >= self._mixed_until and n >= pending.until_direct:
            return self._to_direct(n, out)
        return self._shown if out is self._out else out

    def _settled(self, held: np.ndarray) -> np.ndarray:
        """Return the output of a history that is all ``held``: it times the taps' gain."""
        if self._taps.total == 1.0:
            np.copyto(self._out, held)
        else:
            np.multiply(held, self._taps.total, out=self._out)
        return self._shown

    def _to_direct(self, n: int, out: np.ndarray) -> np.ndarray:
        """
        Go back to the direct FIR once the ring holds the taps' whole history.

        Only the taps in force are in flight and the ring holds their
        whole history: their FIR is the output up to rounding (and up to
        what taps not summing to 1 left in ``level``); go back to it.
        Returns tick ``n``'s output.
        """
        pending = self._pending
        y = np.array(out)                 # (out may be a view of the level)
        fir = self._history.output(self._taps, n, self._out)
        level = pending.level
        np.subtract(y, fir, out=level)
        pending.drop_steps(n)
        # what is left is rounding (taps sum to 1)
        big = max(1.0, float(np.abs(self._held).max(initial=0.0)))
        level[np.abs(level) <= 1e-13 * big] = 0.0
        self._level_on = bool(level.any())
        self._scattered = False
        np.copyto(self._out, y)
        return self._shown

    def _set_out(self, out: np.ndarray) -> None:
        self._out = out
        self._shown = out.view()          # what tick() returns: read-only
        self._shown.flags.writeable = False

    # -- retuning ----------------------------------------------------------------
    def retune(self, taps) -> None:
        """Switch to ``taps`` bumplessly from the next tick on."""
        new = taps if isinstance(taps, SparseTaps) else SparseTaps(taps)
        old = self._taps
        self._taps = new
        history = self._history
        if history is None:
            return
        n = self._n
        settling = self._settling
        settling.append(n + old.length)
        if len(settling) > self._prune_at:
            self._prune()
        pending = self._pending
        if not self._scattered:
            history.freeze(old, n, pending)
            self._scattered = True
            self._level_on = False
        # the old taps' last changes reach n + old.length - 1; the ring must
        # hold the new taps' whole history before the FIR can take over
        L = new.length
        if n + L > self._mixed_until or old.length > L:
            self._mixed_until = max(self._mixed_until, n + old.length - 1, n + L)
        if L > history.cap:
            history.resize(L, n)
        if n + L - pending.origin >= len(pending.steps) or 2 * L > len(pending.steps):
            pending.room(n, L)
