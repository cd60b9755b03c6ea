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
output becomes ``H_old * u_a + H_new * (u - u_a)``.  Each design in force is a
*segment*: a ring buffer and its taps.  At a change the active segment is
frozen (fed its last input value as a constant from then on) and a new
active segment starts from zero, fed ``u - base`` where ``base`` is the input
at the change.  After several quick changes there are several frozen
segments, each fed its own constant.  Once a frozen segment has been fed its
constant for its whole length its output is that constant (taps sum to 1):
it is dropped and the constant added to an offset; when no frozen segment
is left, offset and base cancel and are folded back into the active ring.
Switching shaping off/on is the same with the taps ``[1]``.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .messages import apply_update

__all__ = ["SparseTaps", "ShaperStream"]


class SparseTaps:
    """The nonzero taps of a controller-rate FIR: ``taps[k]`` applies to the
    input k ticks ago.  ``length`` is the dense length (ring buffer size)."""

    __slots__ = ("indices", "values", "length")

    def __init__(self, taps) -> None:
        dense = np.asarray(getattr(taps, "taps", taps), dtype=np.float64).ravel()
        if dense.size == 0 or not np.isfinite(dense).all():
            raise ValueError("taps must be a nonempty finite sequence")
        dense = np.trim_zeros(dense, "b")
        if dense.size == 0:
            raise ValueError("taps must not be all zero")
        self.indices = np.flatnonzero(dense).astype(np.intp)
        self.values = dense[self.indices].copy()
        self.length = int(dense.size)

    @classmethod
    def identity(cls) -> "SparseTaps":
        return cls([1.0])

    def dense(self) -> np.ndarray:
        out = np.zeros(self.length)
        out[self.indices] = self.values
        return out


class _Segment:
    """One design in force: taps, a ring of its input, preallocated scratch."""

    __slots__ = ("taps", "ring", "rows", "gathered", "constant", "frozen_at")

    def __init__(self, taps: SparseTaps, n_channels: int) -> None:
        self.taps = taps
        self.ring = np.zeros((taps.length, n_channels))
        self.rows = np.empty(len(taps.indices), dtype=np.intp)
        self.gathered = np.empty((len(taps.indices), n_channels))
        self.constant: Optional[np.ndarray] = None   # set when frozen
        self.frozen_at = 0                           # first tick fed the constant

    def grow(self, n_channels: int, fill: Optional[np.ndarray]) -> None:
        """Add channels; their history is ``fill`` (or zero)."""
        old = self.ring.shape[1]
        ring = np.zeros((self.taps.length, n_channels))
        ring[:, :old] = self.ring
        if fill is not None:
            ring[:, old:] = fill
        self.ring = ring
        self.gathered = np.empty((len(self.taps.indices), n_channels))
        if self.constant is not None:
            self.constant = np.concatenate([self.constant, np.zeros(n_channels - old)])

    def write(self, n_from: int, n_to: int, value: np.ndarray) -> None:
        """Write ``value`` at ticks ``n_from..n_to`` (inclusive)."""
        L = self.taps.length
        count = n_to - n_from + 1
        if count >= L:
            self.ring[:] = value
        elif count == 1:
            self.ring[n_to % L] = value
        else:
            self.ring[np.arange(n_from, n_to + 1) % L] = value

    def output(self, n: int, out: np.ndarray) -> np.ndarray:
        """FIR output at tick ``n`` into ``out``."""
        rows = self.rows
        np.subtract(n, self.taps.indices, out=rows)
        np.mod(rows, self.taps.length, out=rows)
        np.take(self.ring, rows, axis=0, out=self.gathered)
        return np.dot(self.taps.values, self.gathered, out=out)

    def last_input(self, n: int) -> np.ndarray:
        return self.ring[n % self.taps.length].copy()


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
        self._frozen: list[_Segment] = []
        self._base = np.zeros(0)
        self._offset = np.zeros(0)
        self._out = np.zeros(0)
        self._scratch = np.zeros(0)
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
        return len(self._frozen)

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
        first = self._held[old:new]
        if self._active is None:
            self._active = _Segment(self._taps, 0)
        self._active.grow(new, first)
        for seg in self._frozen:
            seg.grow(new, None)
        pad = np.zeros(new - old)
        self._base = np.concatenate([self._base, pad])
        self._offset = np.concatenate([self._offset, pad])
        self._out = np.zeros(new)
        self._scratch = np.zeros(new)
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
        if self._frozen:
            np.subtract(self._held, self._base, out=self._input)
            active.write(n0, n, self._input)
            out = active.output(n, self._out)
            for seg in self._frozen:
                seg.write(n0, n, seg.constant)
                out += seg.output(n, self._scratch)
            out += self._offset
            self._drop_settled(n)
            return out
        active.write(n0, n, self._held)
        return active.output(n, self._out)

    def _drop_settled(self, n: int) -> None:
        """Fold frozen segments whose whole ring holds their constant."""
        keep = []
        for seg in self._frozen:
            if n - (seg.taps.length - 1) >= seg.frozen_at:
                self._offset += seg.constant
            else:
                keep.append(seg)
        self._frozen = keep
        if not keep:
            # offset == base: y = base + H*(u - base) = H*u
            self._active.ring += self._base
            self._base[:] = 0.0
            self._offset[:] = 0.0

    # -- retuning ----------------------------------------------------------------
    def retune(self, taps) -> None:
        """Switch to ``taps`` bumplessly from the next tick on."""
        new = taps if isinstance(taps, SparseTaps) else SparseTaps(taps)
        self._taps = new
        old = self._active
        if old is None:
            return
        c = old.last_input(self._n)
        old.constant = c
        old.frozen_at = self._n + 1
        self._frozen.append(old)
        self._base = self._base + c
        self._active = _Segment(new, self.n_channels)
