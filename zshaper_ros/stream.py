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

from .messages import apply_update

__all__ = ["SparseTaps", "ShaperStream"]


class SparseTaps:
    """The nonzero taps of a controller-rate FIR: ``taps[k]`` applies to the
    input k ticks ago.  ``length`` is the dense length (ring buffer size)."""

    __slots__ = ("indices", "values", "length", "total", "_steps")

    def __init__(self, taps) -> None:
        self._steps: dict = {}
        if hasattr(taps, "indices") and hasattr(taps, "values") and hasattr(taps, "taps"):
            # a realization already knows its nonzero taps
            idx = np.asarray(taps.indices, dtype=np.intp)
            vals = np.asarray(taps.values, dtype=np.float64)
            if len(idx) and np.isfinite(vals).all():
                self.indices, self.values = idx, vals.copy()
                self.length = int(idx[-1]) + 1
                self.total = float(vals.sum())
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

    @classmethod
    def identity(cls) -> "SparseTaps":
        return cls([1.0])

    def dense(self) -> np.ndarray:
        out = np.zeros(self.length)
        out[self.indices] = self.values
        return out

    def steps(self, age: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """How the output of these taps steps once their input, ``pre``
        before the last ``age`` ticks, is held at ``c`` (0 <= age < length):
        at tick ``n + rel[i]`` (n the last tick fed) by
        ``c * wc[i] + pre * wp[i]``, what the later inputs add left out.

        From n + 1 on the output is ``c * S[age + j - 1] + pre * T[age + j]``
        (S the running sums of the taps, T their tail sums) plus the later
        inputs' share: ``c * S[age] + pre * T[age + 1]`` at n + 1, then a
        step of ``(c - pre) * taps[k]`` at n + 1 + k - age for every nonzero
        tap k > age.  Cached by age (the retune on every tick asks for
        age 1 each time)."""
        hit = self._steps.get(age)
        if hit is not None:
            return hit
        m = int(np.searchsorted(self.indices, age, side="right"))   # taps k <= age
        later = self.values[m:]
        rel = np.empty(len(later) + 1, dtype=np.intp)
        rel[0] = 1
        rel[1:] = self.indices[m:] + (1 - age)
        wc = np.concatenate(([self.values[:m].sum()], later))
        wp = np.concatenate(([later.sum()], -later))
        hit = self._steps[age] = (rel, wc, wp)
        return hit


class _Segment:
    """The design in force: taps, a ring of its input, preallocated scratch.

    Its input before tick ``start`` is the constant ``pre`` (per channel);
    the ring holds it there too, so the ring always holds the last
    ``length`` inputs.  ``clean``: ``pre`` is zero and the ring is zero
    wherever no tick from ``start`` on wrote it (what a restart needs to
    clear is then only the rows written since the start)."""

    __slots__ = ("taps", "ring", "cap", "rows", "gathered", "pre", "start", "clean")

    def __init__(self, taps: SparseTaps, n_channels: int, start: int) -> None:
        self.taps = taps
        # a little spare room, for longer taps later
        self.ring = np.zeros((taps.length + taps.length // 4, n_channels))
        self.cap = len(self.ring)
        self.rows = np.empty(len(taps.indices), dtype=np.intp)
        self.gathered = np.empty((len(taps.indices), n_channels))
        self.pre = np.zeros(n_channels)
        self.start = start
        self.clean = True

    def grow(self, n_channels: int, fill: np.ndarray) -> None:
        """Add channels; their history (and ``pre``) is ``fill``."""
        old = self.ring.shape[1]
        ring = np.empty((self.cap, n_channels))
        ring[:, :old] = self.ring
        ring[:, old:] = fill
        self.ring = ring
        self.gathered = np.empty((len(self.taps.indices), n_channels))
        self.pre = np.concatenate([self.pre, fill])
        self.clean = self.clean and not fill.any()

    def restart(self, taps: SparseTaps, start: int) -> "_Segment":
        """Become the segment of ``taps`` from tick ``start`` on, input zero
        before it, reusing this ring (after :meth:`freeze`): only the rows
        written since the old start are cleared when the ring is clean."""
        C = self.ring.shape[1]
        if taps.length > self.cap:
            self.ring = np.zeros((taps.length + taps.length // 4, C))
            self.cap = len(self.ring)
        elif self.clean and start - self.start < self.cap:
            self.write(self.start, start - 1, 0.0)
        else:
            self.ring.fill(0.0)
        if not self.clean:
            self.pre.fill(0.0)
            self.clean = True
        nnz = len(taps.indices)
        if nnz != len(self.rows):
            self.rows = np.empty(nnz, dtype=np.intp)
            self.gathered = np.empty((nnz, C))
        self.taps = taps
        self.start = start
        return self

    def write(self, n_from: int, n_to: int, value) -> None:
        """Write ``value`` at ticks ``n_from..n_to`` (inclusive; none if
        ``n_to < n_from``)."""
        cap = self.cap
        count = n_to - n_from + 1
        if count >= cap:
            self.ring[:] = value
        elif count == 1:
            self.ring[n_to % cap] = value
        elif count > 1:
            self.ring[np.arange(n_from, n_to + 1) % cap] = value

    def output(self, n: int, out: np.ndarray) -> np.ndarray:
        """FIR output at tick ``n`` into ``out``."""
        rows = self.rows
        np.subtract(n, self.taps.indices, out=rows)
        np.mod(rows, self.cap, out=rows)
        self.ring.take(rows, axis=0, out=self.gathered)
        return np.dot(self.taps.values, self.gathered, out=out)

    def freeze(self, n: int, c: np.ndarray, pending: "_Pending") -> None:
        """Frozen after tick ``n`` (fed ``c`` from tick n + 1 on): adds its
        whole output from tick n + 1 on into ``pending``, which is
        ``c * sum(h)`` from tick n + length on.

        Young (a change on every tick): the constant before the start gives
        a few steps (:meth:`SparseTaps.steps`), each later sample ``x[i]``
        (``x[n] - c`` is zero) one shifted copy of the nonzero taps.  Old:
        ``c * sum(h)`` plus ``d[j] = sum_{k >= j} h_k (x[n + j - k] - c)``,
        one pass over the nonzero taps."""
        taps, L = self.taps, self.taps.length
        age = n - self.start + 1          # inputs recorded since the start
        nnz = len(taps.indices)
        if 0 <= age < L and age - 1 <= max(1, nnz // 2):
            pending.reserve(n, L - 1)
            rel, wc, wp = taps.steps(age)
            pending.add_steps(n, rel, wc, c, wp, None if self.clean else self.pre)
            idx, vals = taps.indices, taps.values
            for i in range(self.start, n):
                later = idx > n - i          # taps that reach past tick n
                pending.add_rows(i + idx[later], vals[later], self.ring[i % self.cap] - c)
            return
        pending.reserve(n, L - 1)
        pending.add_steps(n, _ONE, np.array([taps.total]), c)
        if L == 1:
            return
        # any age: one pass over the nonzero taps, k >= 1 sees x[n+1-k..n]
        d = np.zeros((L - 1, self.ring.shape[1]))
        rows = np.arange(n - L + 2, n + 1) % self.cap  # x[n-L+2 .. n], oldest first
        e = self.ring[rows] - c                     # (L-1, C)
        for k, v in zip(taps.indices, taps.values):
            if k >= 1:
                d[:k] += v * e[L - 1 - k:]
        pending.add(n, d)


_ONE = np.ones(1, dtype=np.intp)


class _Pending:
    """What frozen segments still add to the output, by tick, in two rings
    of the same length: ``steps`` (row ``m % len`` is how much ``level``,
    added to every output, changes at tick ``m``) up to tick
    :attr:`until_steps`, and ``direct`` (row ``m % len`` is added to the
    output of tick ``m`` only) up to tick :attr:`until_direct`.  ``level``
    holds the frozen segments' settled outputs (``c * sum(h)``) once their
    steps are taken."""

    __slots__ = ("steps", "direct", "level", "until_steps", "until_direct")

    def __init__(self, n_channels: int) -> None:
        self.steps = np.zeros((1, n_channels))
        self.direct = np.zeros((1, n_channels))
        self.level = np.zeros(n_channels)
        self.until_steps = self.until_direct = 0

    @property
    def until(self) -> int:
        """The last tick anything is pending for."""
        return max(self.until_steps, self.until_direct)

    def grow_channels(self, n_channels: int) -> None:
        for name in ("steps", "direct"):
            old = getattr(self, name)
            ring = np.zeros((len(old), n_channels))
            ring[:, :old.shape[1]] = old
            setattr(self, name, ring)
        self.level = np.concatenate([self.level, np.zeros(n_channels - len(self.level))])

    def reserve(self, n: int, rows: int) -> None:
        """Room for ticks n+1..n+rows, keeping every pending tick at its place."""
        R = len(self.steps)
        if rows + 1 <= R:
            return
        R_new = max(rows + 1, 2 * R)
        for name, until in (("steps", self.until_steps), ("direct", self.until_direct)):
            old = getattr(self, name)
            grown = np.zeros((R_new, old.shape[1]))
            if until > n:
                m = np.arange(n + 1, until + 1)
                grown[m % R_new] = old[m % R]
            setattr(self, name, grown)

    def add_steps(self, n: int, rel: np.ndarray, wc: np.ndarray, c: np.ndarray,
                  wp: Optional[np.ndarray] = None, pre: Optional[np.ndarray] = None) -> None:
        """Steps of ``wc[i] * c (+ wp[i] * pre)`` at ticks ``n + rel[i]``
        (``rel`` ascending, distinct, within the reserved room)."""
        x = np.multiply.outer(wc, c)
        if pre is not None:
            x += np.multiply.outer(wp, pre)
        self.steps[(rel + n) % len(self.steps)] += x
        last = n + int(rel[-1])
        if last > self.until_steps:
            self.until_steps = last

    def add_rows(self, ticks: np.ndarray, w: np.ndarray, v: np.ndarray) -> None:
        """Add ``w[i] * v`` to the output of tick ``ticks[i]`` (ascending,
        distinct, within the reserved room)."""
        if len(ticks) == 0:
            return
        self.direct[ticks % len(self.direct)] += np.multiply.outer(w, v)
        last = int(ticks[-1])
        if last > self.until_direct:
            self.until_direct = last

    def add(self, n: int, d: np.ndarray) -> None:
        """Add ``d`` to the outputs of ticks n+1, n+2, ... (within the
        reserved room)."""
        rows = len(d)
        R = len(self.direct)
        a = (n + 1) % R
        first = min(rows, R - a)
        self.direct[a:a + first] += d[:first]
        if first < rows:
            self.direct[:rows - first] += d[first:]
        self.until_direct = max(self.until_direct, n + rows)

    def take(self, n0: int, n: int, out: np.ndarray) -> None:
        """Ticks n0..n: their steps into ``level``, then ``level`` and tick
        ``n``'s direct row into ``out``; their rows cleared."""
        R = len(self.steps)
        if n0 <= self.until_steps:
            last = min(n, self.until_steps)
            if last == n0:
                r = n0 % R
                self.level += self.steps[r]
                self.steps[r] = 0.0
            elif last - n0 + 1 >= R:
                self.level += self.steps.sum(axis=0)
                self.steps[:] = 0.0
            else:
                rows = np.arange(n0, last + 1) % R
                self.level += self.steps[rows].sum(axis=0)
                self.steps[rows] = 0.0
        out += self.level
        if n0 <= self.until_direct:
            if n <= self.until_direct:
                out += self.direct[n % R]
            last = min(n, self.until_direct)
            if last == n0:
                self.direct[n0 % R] = 0.0
            elif last - n0 + 1 >= R:
                self.direct[:] = 0.0
            else:
                self.direct[np.arange(n0, last + 1) % R] = 0.0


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
        self._pending = _Pending(0)       # what frozen segments still add, by tick
        self._settling: list[int] = []    # heap: first tick each freeze no longer adds to
        self._base = np.zeros(0)
        self._out = np.zeros(0)
        self._input = np.zeros(0)
        self._n = 0
        self._plain = True                # nothing pending, no base: the plain FIR
        self._settled = True              # folded since the last retune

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
        """Rows of the pending-output rings (their memory, in ticks)."""
        return len(self._pending.steps)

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
        self._base = np.concatenate([self._base, np.zeros(new - old)])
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
        if self._plain:
            active.write(n0, n, self._held)
            return active.output(n, self._out)
        np.subtract(self._held, self._base, out=self._input)
        active.write(n0, n, self._input)
        out = active.output(n, self._out)
        pending = self._pending
        pending.take(n0, n, out)
        if not self._settled and n >= pending.until_steps and n >= pending.until_direct:
            self._fold()
        return out

    def _fold(self) -> None:
        """Nothing pending: y = H (x + base) - sum(h) base + level; move
        base into the ring so that steady state is the plain FIR again."""
        self._settled = True
        active, level = self._active, self._pending.level
        if self._base.any():
            active.ring += self._base
            active.pre += self._base
            active.clean = False
            level -= active.taps.total * self._base
            self._base[:] = 0.0
        # what is left is rounding of sum(h) c against c (taps sum to 1)
        big = max(1.0, float(np.abs(self._held).max(initial=0.0)))
        level[np.abs(level) <= 1e-13 * big] = 0.0
        self._plain = not level.any()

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
        settling = self._settling
        while settling and settling[0] <= n:
            heapq.heappop(settling)
        heapq.heappush(settling, n + old.taps.length)
        old.freeze(n, c, self._pending)
        self._base += c
        self._plain = self._settled = False
        self._active = old.restart(new, n + 1)
