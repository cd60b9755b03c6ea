"""Streaming input shaper with bumpless retuning (pure numpy, no ROS).

The scheme is explained in doc/design.md ("Streaming and bumpless
retuning").  A :class:`ShaperStream` shapes a vector of channels at the
controller rate:

* the latest input of each channel is sampled and held at every tick
  (:meth:`ShaperStream.set_input` stores it, :meth:`ShaperStream.tick` uses it);
* a ring buffer as long as the tap sequence keeps the input history; the
  output is the FIR of that history, vectorized across channels, combining
  only the sparse nonzero taps;
* the first input initializes the whole history to that value (no jump from
  zero); nothing is output before it (:attr:`ShaperStream.initialized`);
* ``tick(k)`` advances ``k`` ticks at once (a late timer callback): the held
  input fills all of them and the output of the last is returned, so time is
  never stretched;
* channels may appear later (a joint starts being published): a new
  channel's history initializes to its first value.

Bumpless retuning by superposition: at a change between ticks, the input
history is frozen as ``u_a`` (held at its last value from then on) and the
output becomes ``H_old * u_a + H_new * (u - u_a)``.  The design in force is
the *active segment*: a ring buffer of its input and its taps, fed
``u - base`` where ``base`` is the input at the last change.  At a change the
active segment is frozen: fed its last input ``c`` from then on, its output
is ``c * sum(h)`` plus a transient that depends only on its frozen history
and lasts one tap sequence minus one tick.  That transient is computed once,
at the change, and added into one *pending-output ring* (``c * sum(h)`` into
a constant offset); a new active segment starts from zero.  Each tick then
costs one FIR of the active taps plus one row of the pending ring, however
many changes are still settling, and the memory is one ring as long as the
longest tap sequence in flight.  Computing a transient costs one outer
product per change when the frozen segment is young (a change on every
tick), at most one pass over its nonzero taps when it is old.  Once nothing
is pending, base and offset are folded back into the active ring.
Switching shaping off/on is the same with the taps ``[1]``.
"""
from __future__ import annotations

import heapq
from typing import Optional

import numpy as np
from scipy.linalg.blas import dger as _ger

from .messages import apply_update

__all__ = ["SparseTaps", "ShaperStream"]


class SparseTaps:
    """The nonzero taps of a controller-rate FIR: ``taps[k]`` applies to the
    input k ticks ago.  ``length`` is the dense length (ring buffer size)."""

    __slots__ = ("indices", "values", "length", "total", "_dense", "_tail")

    def __init__(self, taps) -> None:
        if hasattr(taps, "indices") and hasattr(taps, "values") and hasattr(taps, "taps"):
            # a realization already knows its nonzero taps
            idx = np.asarray(taps.indices, dtype=np.intp)
            vals = np.asarray(taps.values, dtype=np.float64)
            if len(idx) and np.isfinite(vals).all():
                self.indices, self.values = idx, vals.copy()
                self.length = int(idx[-1]) + 1
                self.total = float(vals.sum())
                self._dense = self._tail = None
                return
        dense = np.asarray(getattr(taps, "taps", taps), dtype=np.float64).ravel()
        if dense.size == 0 or not np.isfinite(dense).all():
            raise ValueError("taps must be a nonempty finite sequence")
        dense = np.trim_zeros(dense, "b")
        if dense.size == 0:
            raise ValueError("taps must not be all zero")
        self.indices = np.flatnonzero(dense).astype(np.intp)
        self.values = dense[self.indices].copy()
        self.length = int(dense.size)
        self.total = float(self.values.sum())
        self._dense: Optional[np.ndarray] = None
        self._tail: Optional[np.ndarray] = None

    @classmethod
    def identity(cls) -> "SparseTaps":
        return cls([1.0])

    def dense(self) -> np.ndarray:
        out = np.zeros(self.length)
        out[self.indices] = self.values
        return out

    def _dense_cached(self) -> np.ndarray:
        if self._dense is None:
            self._dense = self.dense()
        return self._dense

    def tail(self) -> np.ndarray:
        """``tail[q] = sum(taps[q:])`` for q = 0..length, then zeros up to
        twice the length (so that any slice ``tail[q:q + length]`` exists)."""
        if self._tail is None:
            t = np.zeros(2 * self.length + 1)
            t[:self.length] = np.cumsum(self._dense_cached()[::-1])[::-1]
            self._tail = t
        return self._tail


class _Segment:
    """The design in force: taps, a ring of its input, preallocated scratch.

    Its input before tick ``start`` is the constant ``pre`` (per channel);
    the ring holds it there too, so the ring always holds the last
    ``length`` inputs."""

    __slots__ = ("taps", "ring", "cap", "rows", "gathered", "pre", "start")

    def __init__(self, taps: SparseTaps, n_channels: int, start: int,
                 spare: Optional[np.ndarray] = None) -> None:
        self.taps = taps
        if spare is not None and len(spare) >= taps.length and spare.shape[1] == n_channels:
            spare.fill(0.0)      # reuse a frozen segment's ring (no allocation)
            self.ring = spare
        else:                    # a little spare room, for longer taps later
            self.ring = np.zeros((taps.length + taps.length // 8, n_channels))
        self.cap = len(self.ring)
        self.rows = np.empty(len(taps.indices), dtype=np.intp)
        self.gathered = np.empty((len(taps.indices), n_channels))
        self.pre = np.zeros(n_channels)
        self.start = start

    def grow(self, n_channels: int, fill: np.ndarray) -> None:
        """Add channels; their history (and ``pre``) is ``fill``."""
        old = self.ring.shape[1]
        ring = np.empty((self.cap, n_channels))
        ring[:, :old] = self.ring
        ring[:, old:] = fill
        self.ring = ring
        self.gathered = np.empty((len(self.taps.indices), n_channels))
        self.pre = np.concatenate([self.pre, fill])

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

    def output(self, n: int, out: np.ndarray) -> np.ndarray:
        """FIR output at tick ``n`` into ``out``."""
        rows = self.rows
        np.subtract(n, self.taps.indices, out=rows)
        np.mod(rows, self.cap, out=rows)
        np.take(self.ring, rows, axis=0, out=self.gathered)
        return np.dot(self.taps.values, self.gathered, out=out)

    def freeze(self, n: int, c: np.ndarray, pending: "_Pending") -> None:
        """Frozen after tick ``n`` (fed ``c`` from tick n + 1 on), its output
        at tick n + j is ``c * sum(h) + d[j]``; adds ``d`` for j = 1..length-1
        into ``pending`` (it is zero from j = length on):
        ``d[j] = sum_{k >= j} h_k (x[n + j - k] - c)``."""
        taps, L = self.taps, self.taps.length
        if L == 1:
            return
        age = n - self.start + 1          # inputs recorded since the start
        nnz = len(taps.indices)
        if 0 <= age < L and age - 1 <= max(1, nnz // 2):
            # young: the constant before the start, then age - 1 samples
            # (x[n] - c is zero), each a shifted copy of the taps
            pending.add_outer(n, taps.tail()[1 + age:L + age], self.pre - c)
            h = taps._dense_cached()
            for i in range(max(self.start, n - L + 2), n):
                back = n - i
                pending.add_outer(n, h[back + 1:L], self.ring[i % self.cap] - c)
            return
        # any age: one pass over the nonzero taps, k >= 1 sees x[n+1-k..n]
        d = np.zeros((L - 1, self.ring.shape[1]))
        rows = np.arange(n - L + 2, n + 1) % self.cap  # x[n-L+2 .. n], oldest first
        e = self.ring[rows] - c                     # (L-1, C)
        for k, v in zip(taps.indices, taps.values):
            if k >= 1:
                d[:k] += v * e[L - 1 - k:]
        pending.add(n, d)


#: Elements per BLAS rank-one update (larger ones may be threaded: slower here).
_GER_CHUNK = 8192


class _Pending:
    """The pending-output ring: row ``m % len`` holds what frozen segments
    still add to the output of tick ``m``, for ticks up to :attr:`until`."""

    __slots__ = ("ring", "until")

    def __init__(self, n_channels: int) -> None:
        self.ring = np.zeros((1, n_channels))
        self.until = 0

    def grow_channels(self, n_channels: int) -> None:
        ring = np.zeros((len(self.ring), n_channels))
        ring[:, :self.ring.shape[1]] = self.ring
        self.ring = ring

    def _reserve(self, n: int, rows: int) -> None:
        """Room for ticks n+1..n+rows, keeping every pending tick at its place."""
        R = len(self.ring)
        if rows + 1 <= R:
            return
        R_new = max(rows + 1, 2 * R)
        grown = np.zeros((R_new, self.ring.shape[1]))
        for m in range(n + 1, self.until + 1):
            grown[m % R_new] = self.ring[m % R]
        self.ring = grown

    def _blocks(self, n: int, rows: int):
        """(ring rows, source rows) slices covering ticks n+1..n+rows."""
        R = len(self.ring)
        a = (n + 1) % R
        first = min(rows, R - a)
        yield slice(a, a + first), slice(0, first)
        if first < rows:
            yield slice(0, rows - first), slice(first, rows)

    def add(self, n: int, d: np.ndarray) -> None:
        """Add ``d`` (rows for ticks n+1, n+2, ...)."""
        rows = len(d)
        if rows == 0:
            return
        self._reserve(n, rows)
        for dst, src in self._blocks(n, rows):
            self.ring[dst] += d[src]
        self.until = max(self.until, n + rows)

    def add_outer(self, n: int, t: np.ndarray, v: np.ndarray) -> None:
        """Add the outer product of ``t`` (rows for ticks n+1, ...) and ``v``
        (channels), in place (a BLAS rank-one update)."""
        rows = len(t)
        if rows == 0 or not v.any():
            return
        self._reserve(n, rows)
        step = max(1, _GER_CHUNK // max(1, len(v)))
        for dst, src in self._blocks(n, rows):
            # Fortran-ordered views, updated in place; in chunks small enough
            # that BLAS does not hand them to threads (slower than the work)
            for lo in range(0, dst.stop - dst.start, step):
                hi = min(lo + step, dst.stop - dst.start)
                block = self.ring[dst.start + lo:dst.start + hi].T
                _ger(1.0, v, t[src.start + lo:src.start + hi], a=block, overwrite_a=1)
        self.until = max(self.until, n + rows)

    def take(self, n0: int, n: int, out: np.ndarray) -> None:
        """Add tick ``n``'s row to ``out`` and clear ticks n0..n."""
        R = len(self.ring)
        if n <= self.until:
            out += self.ring[n % R]
        last = min(n, self.until)
        if last - n0 + 1 >= R:
            self.ring[:] = 0.0
        elif last == n0:
            self.ring[n0 % R] = 0.0
        elif last > n0:
            self.ring[np.arange(n0, last + 1) % R] = 0.0


class ShaperStream:
    """Shapes a vector of channels tick by tick; see the module docstring.

    ``taps``: a dense tap sequence, a :class:`zshaper_ros.realize.Taps`, or a
    :class:`SparseTaps`."""

    def __init__(self, taps) -> None:
        self._taps = taps if isinstance(taps, SparseTaps) else SparseTaps(taps)
        self.reset()

    # -- state -----------------------------------------------------------------
    def reset(self) -> None:
        """Forget all input: the next :meth:`set_input` initializes afresh."""
        self._held = np.zeros(0)
        self._active: Optional[_Segment] = None
        self._pending = _Pending(0)       # transients of frozen segments, by tick
        self._settling: list[int] = []    # heap: first tick each freeze no longer adds to
        self._base = np.zeros(0)
        self._offset = np.zeros(0)
        self._out = np.zeros(0)
        self._input = np.zeros(0)
        self._n = 0

    @property
    def initialized(self) -> bool:
        """True once the first input arrived (output exists)."""
        return self._active is not None

    @property
    def n_channels(self) -> int:
        return len(self._held)

    @property
    def taps(self) -> SparseTaps:
        """The design in force (the active segment's taps)."""
        return self._taps

    @property
    def frozen_segments(self) -> int:
        """How many earlier designs still contribute (0 in steady state)."""
        self._prune()
        return len(self._settling)

    @property
    def pending_ticks(self) -> int:
        """Rows of the pending-output ring (its memory, in ticks)."""
        return len(self._pending.ring)

    @property
    def held(self) -> np.ndarray:
        """The held input (read-only view)."""
        v = self._held.view()
        v.flags.writeable = False
        return v

    # -- input -----------------------------------------------------------------
    def set_input(self, values, index: Optional[np.ndarray] = None) -> None:
        """Hold ``values`` for channels ``index`` (None: channels 0..len-1).

        Channels beyond the current count are added, their history set to
        their first value.  The very first call initializes the stream."""
        values = np.asarray(values, dtype=np.float64)
        if index is None:
            n_new = len(values)
        else:
            index = np.asarray(index, dtype=np.intp)
            n_new = int(index.max()) + 1 if index.size else 0
        old = len(self._held)
        if n_new > old:
            self._held = apply_update(self._held, index, values, n_new)
            self._add_channels(old, n_new)
        else:
            apply_update(self._held, index, values, old)

    def _add_channels(self, old: int, new: int) -> None:
        first = self._held[old:new].copy()
        if self._active is None:
            self._active = _Segment(self._taps, 0, self._n + 1)
        self._active.grow(new, first)
        self._pending.grow_channels(new)
        pad = np.zeros(new - old)
        self._base = np.concatenate([self._base, pad])
        self._offset = np.concatenate([self._offset, pad])
        self._out = np.zeros(new)
        self._input = np.zeros(new)

    # -- time ------------------------------------------------------------------
    def tick(self, k: int = 1) -> np.ndarray:
        """Advance ``k`` >= 1 ticks with the held input; the output of the
        last one (a view, valid until the next call)."""
        if self._active is None:
            raise RuntimeError("tick() before the first input")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        n0, n = self._n + 1, self._n + k
        self._n = n
        active = self._active
        pending = self._pending
        if n0 > pending.until and not self._base.any() and not self._offset.any():
            active.write(n0, n, self._held)
            return active.output(n, self._out)
        np.subtract(self._held, self._base, out=self._input)
        active.write(n0, n, self._input)
        out = active.output(n, self._out)
        out += self._offset
        if n0 <= pending.until:
            pending.take(n0, n, out)
        if n >= pending.until:
            self._fold()
        return out

    def _fold(self) -> None:
        """Nothing pending: y = H (x + base) - sum(h) base + offset; move
        base into the ring so that steady state is the plain FIR again."""
        if not self._base.any() and not self._offset.any():
            return
        active = self._active
        active.ring += self._base
        active.pre += self._base
        self._offset -= active.taps.total * self._base
        self._base[:] = 0.0
        # what is left is rounding of sum(h) c against c (taps sum to 1)
        big = max(1.0, float(np.abs(self._held).max(initial=0.0)))
        self._offset[np.abs(self._offset) <= 1e-13 * big] = 0.0

    def _prune(self) -> None:
        while self._settling and self._settling[0] <= self._n:
            heapq.heappop(self._settling)

    # -- retuning ----------------------------------------------------------------
    def retune(self, taps) -> None:
        """Switch to ``taps`` bumplessly from the next tick on."""
        new = taps if isinstance(taps, SparseTaps) else SparseTaps(taps)
        self._taps = new
        old = self._active
        if old is None:
            return
        n = self._n
        c = old.ring[n % old.cap].copy()
        self._prune()
        heapq.heappush(self._settling, n + old.taps.length)
        old.freeze(n, c, self._pending)
        self._offset += old.taps.total * c
        self._base += c
        self._active = _Segment(new, self.n_channels, n + 1, spare=old.ring)
