# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The streaming core against an independent reference.

The streaming core against an independent reference: plain numpy
convolution of the held input with each design's taps, superposed as
doc/design.md states it ("Streaming and bumpless retuning"; never by
calling stream.py).
"""
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from reference import fir, superposed

from zshaper_ros.core.design import design
from zshaper_ros.core.realize import realize
from zshaper_ros.core.stream import apply_update, ShaperStream, SparseTaps


def run(stream, u, changes=()):
    changes = dict(changes)
    out = []
    for n, x in enumerate(u):
        if n in changes:
            stream.retune(changes[n])
        stream.set_input(np.atleast_1d(x))
        out.append(stream.tick().copy())
    return np.array(out)


H1 = np.array([0.25, 0.0, 0.5, 0.0, 0.25])
H2 = np.array([0.1, 0.2, 0.0, 0.0, 0.3, 0.0, 0.0, 0.4])
H3 = np.array([0.5, 0.5])


def ramp_step(N=60, C=2):
    n = np.arange(N, dtype=float)
    return np.stack([np.where(n >= 5, 1.0, 0.0), 0.1 * np.clip(n - 3, 0, 30)][:C], axis=1)


def test_step_and_ramp_equal_convolution():
    u = ramp_step()
    s = ShaperStream(H1)
    s.set_input(u[0])
    np.testing.assert_allclose(run(s, u), fir(H1, u, u[0]), atol=1e-12)


def test_realized_design_taps_and_end_at_input():
    taps = realize(design('ei', humps=2), 500.0)
    u = np.concatenate([np.zeros(10), np.ones(300)])[:, None]
    s = ShaperStream(taps)
    s.set_input(u[0])
    y = run(s, u)
    np.testing.assert_allclose(y, fir(taps.taps, u, u[0]), atol=1e-12)
    assert y[-1, 0] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(y[:, 0]) >= -1e-15)  # nonnegative taps: monotone step


def test_first_input_initializes_history_no_jump_from_zero():
    s = ShaperStream(H2)
    assert not s.initialized
    with pytest.raises(RuntimeError):
        s.tick()
    s.set_input([3.0, -2.0])
    assert s.initialized
    np.testing.assert_allclose(s.tick(), [3.0, -2.0])


def test_late_tick_advances_all_elapsed_ticks():
    """tick(k) equals k single ticks with the input held: time is not stretched."""
    u = ramp_step()
    spans = (1, 3, 1, 2, 10, 1, 20)
    s = ShaperStream(H2)
    s.set_input(u[0])
    out, held = [], []
    for k, x in zip(spans, u[::7]):
        s.set_input(x)
        out.append(s.tick(k).copy())
        held.extend([x] * k)
    ends = np.cumsum(spans) - 1
    np.testing.assert_allclose(np.array(out), fir(H2, np.array(held), u[0])[ends], atol=1e-12)
    with pytest.raises(ValueError):
        s.tick(0)


def test_retune_mid_ramp_is_the_superposition_and_continuous():
    u = ramp_step(80)
    s = ShaperStream(H1)
    s.set_input(u[0])
    y = run(s, u, [(12, H2)])
    ref = superposed(u, u[0], H1, [(12, H2)])
    np.testing.assert_allclose(y, ref, atol=1e-12)
    # continuous: no step bigger than the input's own rate of change allows
    assert np.max(np.abs(np.diff(y, axis=0))) <= np.max(np.abs(np.diff(u, axis=0))) + 1e-12
    np.testing.assert_allclose(y[-1], u[-1], atol=1e-12)
    assert s.frozen_segments == 0


def test_several_quick_changes_and_enable_toggles():
    u = ramp_step(100)
    ident = np.array([1.0])
    changes = [(10, H2), (12, ident), (13, H3), (15, H1), (40, ident), (41, H2)]
    s = ShaperStream(H1)
    s.set_input(u[0])
    y = run(s, u, changes)
    np.testing.assert_allclose(y, superposed(u, u[0], H1, changes), atol=1e-12)
    np.testing.assert_allclose(y[-1], u[-1], atol=1e-12)
    assert s.frozen_segments == 0


def test_frozen_segments_are_dropped_after_their_duration():
    s = ShaperStream(H2)
    s.set_input([1.0])
    s.tick()
    s.retune(H1)
    s.set_input([2.0])
    assert s.frozen_segments == 1
    for _ in range(len(H2) - 1):  # the oldest tap still sees the old history
        s.tick()
    assert s.frozen_segments == 1
    s.tick()  # the L-th tick after the change: the whole ring holds the constant
    assert s.frozen_segments == 0


def test_channels_added_later_initialize_to_their_first_value():
    s = ShaperStream(H2)
    s.set_input([1.0])
    ys = []
    for n in range(30):
        if n < 8:
            s.set_input([1.0 + n], index=np.array([0]))
        else:
            s.set_input([1.0 + n, 5.0 - n], index=np.array([0, 1]))
        ys.append(s.tick().copy())
    assert s.n_channels == 2
    ch0 = np.array([1.0 + n for n in range(30)])
    np.testing.assert_allclose([y[0] for y in ys], fir(H2, ch0[:, None], [1.0])[:, 0], atol=1e-12)
    ch1 = np.array([5.0 - n for n in range(8, 30)])
    np.testing.assert_allclose([y[1] for y in ys[8:]], fir(H2, ch1[:, None], [5.0 - 8])[:, 0],
                               atol=1e-12)


def test_channel_added_during_retuning():
    s = ShaperStream(H1)
    s.set_input([0.0])
    for _ in range(3):
        s.tick()
    s.set_input([1.0])
    s.tick()
    s.retune(H2)
    s.set_input([1.0, 7.0])
    np.testing.assert_allclose(s.tick()[1], 7.0)
    for _ in range(20):
        y = s.tick()
    np.testing.assert_allclose(y, [1.0, 7.0], atol=1e-12)


def test_reset_forgets_state():
    s = ShaperStream(H1)
    s.set_input([1.0, 2.0])
    s.tick()
    s.reset()
    assert not s.initialized and s.n_channels == 0
    s.set_input([5.0])
    np.testing.assert_allclose(s.tick(), [5.0])


def test_retune_before_first_input_just_replaces_taps():
    s = ShaperStream(H1)
    s.retune(H3)
    s.set_input([0.0])
    s.tick()
    s.set_input([1.0])
    np.testing.assert_allclose(s.tick(), [0.5])
    assert s.frozen_segments == 0


def test_sparse_taps():
    t = SparseTaps([0.0, 0.5, 0.0, 0.5, 0.0, 0.0])
    assert t.length == 4
    np.testing.assert_array_equal(t.indices, [1, 3])
    np.testing.assert_array_equal(t.dense(), [0.0, 0.5, 0.0, 0.5])
    for bad in ([], [0.0, 0.0], [np.nan, 1.0]):
        with pytest.raises(ValueError):
            SparseTaps(bad)


def test_apply_update_grows():
    h = apply_update(np.zeros(0), None, np.array([1.0, 2.0]), 2)
    np.testing.assert_array_equal(h, [1.0, 2.0])
    h2 = apply_update(h, np.array([3, 0]), np.array([9.0, 8.0]), 4)
    np.testing.assert_array_equal(h2, [8.0, 2.0, 0.0, 9.0])
    assert apply_update(h2, np.array([1]), np.array([5.0]), 4) is h2


taps_st = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12).filter(
    lambda v: sum(v) > 1e-3).map(lambda v: np.array(v) / sum(v))


@settings(max_examples=60, deadline=None)
@given(h0=taps_st, hs=st.lists(taps_st, max_size=4),
       gaps=st.lists(st.integers(1, 15), min_size=4, max_size=4),
       seed=st.integers(0, 2 ** 31))
def test_property_any_retune_sequence_is_the_superposition(h0, hs, gaps, seed):
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(size=(70, 3)), axis=0)
    ticks = np.cumsum(gaps)[:len(hs)] + 1
    changes = [(int(n), h) for n, h in zip(ticks, hs)]
    s = ShaperStream(h0)
    s.set_input(u[0])
    y = run(s, u, changes)
    np.testing.assert_allclose(y, superposed(u, u[0], h0, changes), atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(h0=taps_st, h1=taps_st, value=st.floats(-1e6, 1e6), seed=st.integers(0, 2 ** 31))
def test_property_a_held_input_comes_out_exactly(h0, h1, value, seed):
    """
    Check that a held input comes out exactly, not to rounding, for taps summing to 1.

    The taps are normalized in floating point, so their sum is 1 only to rounding; the
    first input, and a retune's settling back to the plain FIR, must give the held
    value to the bit.
    """
    rng = np.random.default_rng(seed)
    x = np.array([value, 1.0 + rng.random(), -3.0 * rng.random()])
    s = ShaperStream(h0)
    s.set_input(x)
    for _ in range(len(h0) + 2):
        assert s.tick().tolist() == x.tolist()
    s.retune(h1)
    s.set_input(x + 1.0)
    for _ in range(2 * (len(h0) + len(h1)) + 2):       # the frozen taps end, the FIR resumes
        y = s.tick()
    assert y.tolist() == (x + 1.0).tolist()


gain_taps_st = st.tuples(taps_st, st.sampled_from([1.0, 1.0, 0.5, 3.0])).map(
    lambda t: t[0] * t[1])


@settings(max_examples=80, deadline=None)
@given(h0=gain_taps_st, hs=st.lists(gain_taps_st, max_size=4),
       retune_at=st.lists(st.integers(1, 50), min_size=4, max_size=4),
       steps_at=st.lists(st.integers(1, 59), max_size=5), seed=st.integers(0, 2 ** 31))
def test_property_steps_and_holds_through_retunes_are_the_superposition(
        h0, hs, retune_at, steps_at, seed):
    """
    Check inputs that step now and then and hold between, with retunes, taps of any gain.

    Held inputs let the stream skip the FIR once its whole history is one value: a step
    during a retune's settling, or taps whose gain is not 1, must not fool it.
    """
    rng = np.random.default_rng(seed)
    u = np.zeros((60, 2))
    u[0] = rng.normal(size=2)
    for n in range(1, 60):
        u[n] = u[n - 1] + (rng.normal(size=2) if n in steps_at else 0.0)
    ticks = sorted(set(retune_at))[:len(hs)]
    changes = [(int(n), h) for n, h in zip(ticks, hs)]
    s = ShaperStream(h0)
    s.set_input(u[0])
    y = run(s, u, changes)
    np.testing.assert_allclose(y, superposed(u, u[0], h0, changes), atol=1e-9)


def _ramp_taps(n_changes, rate=200.0):
    """
    Return realized 2-hump EI taps for a mode gliding from 4 to 6 Hz.

    Realized 2-hump EI taps for a mode gliding from 4 to 6 Hz: one design
    per tick, as a scheduler would send them.
    """
    f = np.linspace(4.0, 6.0, n_changes + 1)
    return [realize(design('ei', 2 * np.pi * fk, humps=2), rate).taps for fk in f]


def test_a_retune_on_every_tick_is_the_superposition_sample_for_sample():
    """
    Check that a retune on every tick is the superposition sample for sample.

    Every tick a new design, each frozen at its tick: the output equals the
    superposition reference to 1e-12, and the memory stays one ring.
    """
    N = 260
    hs = _ramp_taps(N - 1)
    rng = np.random.default_rng(7)
    u = np.cumsum(rng.normal(size=(N, 3)), axis=0)
    u[:40] = u[0]               # the move starts from rest ...
    u[200:] = u[199]            # ... and ends at rest
    changes = [(n, hs[n]) for n in range(1, N)]
    s = ShaperStream(hs[0])
    s.set_input(u[0])
    y = run(s, u, changes)
    np.testing.assert_allclose(y, superposed(u, u[0], hs[0], changes), atol=1e-12, rtol=0)
    longest = max(len(h) for h in hs)
    assert s.pending_ticks <= 2 * longest
    assert s.frozen_segments <= longest


def test_retunes_with_late_ticks_and_old_segments_are_the_superposition():
    """
    Check that retunes with late ticks and old segments are the superposition.

    Retunes after long stretches (old segments), two between the same two
    ticks, a change right after a late tick (tick(k)): still the
    superposition.
    """
    hs = _ramp_taps(6)
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(size=(400, 2)), axis=0)
    at = {5: [hs[1]], 6: [hs[2]], 150: [hs[3], hs[4]], 151: [hs[5]], 300: [hs[6]]}
    s = ShaperStream(hs[0])
    s.set_input(u[0])
    out, held, changes, marks = [], [], [], []
    spans = [1, 1, 3, 1, 7]
    for n, x in enumerate(u):
        for h in at.get(n, []):
            s.retune(h)
            changes.append((len(held), h))
        k = spans[n % len(spans)]
        s.set_input(x)
        out.append(s.tick(k).copy())
        held.extend([x] * k)
        marks.append(len(held) - 1)
    ref = superposed(np.array(held), u[0], hs[0], changes)
    np.testing.assert_allclose(np.array(out), ref[marks], atol=1e-11, rtol=0)
    assert s.frozen_segments == 0


@settings(max_examples=40, deadline=None)
@given(h0=taps_st, hs=st.lists(taps_st, min_size=1, max_size=30),
       seed=st.integers(0, 2 ** 31))
def test_property_bursts_of_retunes_are_the_superposition(h0, hs, seed):
    """A retune on every tick of a burst, taps of any length."""
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(size=(len(hs) + 30, 2)), axis=0)
    changes = [(n + 1, h) for n, h in enumerate(hs)]
    s = ShaperStream(h0)
    s.set_input(u[0])
    y = run(s, u, changes)
    np.testing.assert_allclose(y, superposed(u, u[0], h0, changes), atol=1e-9)
    assert s.frozen_segments == 0


def _long_run(s, u, changes, spans=None):
    """
    Drive ``s`` over ``u`` with retunes and tick spans.

    Drive ``s`` over ``u`` with retunes ``changes`` {index: [taps, ...]}
    and tick spans; (outputs, held sequence, changes in held ticks, marks).
    """
    out, held, done, marks = [], [], [], []
    for n, x in enumerate(u):
        for h in changes.get(n, []):
            s.retune(h)
            done.append((len(held), h))
        k = 1 if spans is None else spans[n % len(spans)]
        s.set_input(x)
        out.append(s.tick(k).copy())
        held.extend([x] * k)
        marks.append(len(held) - 1)
    return np.array(out), np.array(held), done, marks


def test_retunes_on_every_tick_for_many_tap_lengths_with_late_ticks():
    """
    Check retunes on every tick for many tap lengths with late ticks.

    A retune on every tick for far longer than the pending buffers (they
    move their rows to the front many times), taps growing past the input
    ring's room (it is reallocated while retunes are in flight), ticks of
    several at once, then quiet (back to the plain FIR) and retunes again
    right after that switch: the superposition throughout.
    """
    rng = np.random.default_rng(11)
    lengths = list(range(3, 40)) + list(range(40, 3, -3)) + [60, 90, 5, 130]
    hs = [rng.random(L) for L in lengths]
    hs = [h / h.sum() for h in hs]
    N = 700
    u = np.cumsum(rng.normal(size=(N, 3)), axis=0)
    changes = {n + 1: [hs[n % len(hs)]] for n in range(300)}
    quiet = 300 + 2 * 130 + 5                     # more than the longest taps later
    changes[quiet] = [hs[3]]
    changes[quiet + 1] = [hs[7], hs[9]]             # two between the same ticks
    s = ShaperStream(hs[0])
    s.set_input(u[0])
    out, held, done, marks = _long_run(s, u, changes, spans=[1, 1, 2, 1, 1, 3])
    ref = superposed(held, u[0], hs[0], done)
    np.testing.assert_allclose(out, ref[marks], atol=1e-11, rtol=0)
    assert s.frozen_segments == 0


def test_plain_fir_after_retunes_stop():
    """
    Check that the output is the plain FIR once retunes stop.

    Once retunes stop for longer than the taps, the output is the plain
    FIR of the input again (to rounding) and no earlier design is left.
    """
    hs = _ramp_taps(30)
    rng = np.random.default_rng(5)
    u = np.cumsum(rng.normal(size=(400, 2)), axis=0)
    s = ShaperStream(hs[0])
    s.set_input(u[0])
    out, held, done, marks = _long_run(s, u, {n + 1: [hs[n + 1]] for n in range(30)})
    np.testing.assert_allclose(out, superposed(held, u[0], hs[0], done), atol=1e-12, rtol=0)
    tail = slice(31 + len(hs[-1]), None)
    np.testing.assert_allclose(out[tail], fir(hs[-1], held, u[0])[tail], atol=1e-12, rtol=0)
    assert s.frozen_segments == 0


def test_channels_added_while_retuning_on_every_tick():
    """
    Check channels added while retuning on every tick.

    A channel that appears during retunes on every tick starts at its
    first value (its history), and then follows the superposition of its
    own input from that value.
    """
    hs = _ramp_taps(40)
    rng = np.random.default_rng(9)
    a = np.cumsum(rng.normal(size=80))
    b = 3.0 + np.cumsum(rng.normal(size=80))
    s = ShaperStream(hs[0])
    s.set_input([a[0]])
    ys = []
    for n in range(80):
        if 1 <= n <= 40:
            s.retune(hs[n])
        if n < 15:
            s.set_input([a[n]])
        else:
            s.set_input([a[n], b[n]])
        ys.append(s.tick().copy())
    changes = [(n, hs[n]) for n in range(1, 41)]
    ref_a = superposed(a[:, None], [a[0]], hs[0], changes)[:, 0]
    np.testing.assert_allclose([y[0] for y in ys], ref_a, atol=1e-12, rtol=0)
    later = [(n - 15, h) for n, h in changes if n > 15]
    h_at_15 = hs[15]
    ref_b = superposed(b[15:, None], [b[15]], h_at_15, later)[:, 0]
    np.testing.assert_allclose([y[1] for y in ys[15:]], ref_b, atol=1e-12, rtol=0)


def test_taps_not_summing_to_one_keep_their_gain_through_retunes():
    """
    Check that taps not summing to one keep their gain through retunes.

    Taps of any gain: the frozen parts keep their own gain (what is left
    after the switch back to the plain FIR is no rounding, and it stays).
    """
    h0, h1, h2 = np.array([0.5, 0.0, 0.5]), np.array([2.0, 1.0]), np.array([0.1, 0.1, 0.1, 0.2])
    rng = np.random.default_rng(2)
    u = np.cumsum(rng.normal(size=(60, 2)), axis=0)
    changes = {5: [h1], 6: [h2], 7: [h1], 30: [h2]}
    s = ShaperStream(h0)
    s.set_input(u[0])
    out, held, done, marks = _long_run(s, u, changes)
    np.testing.assert_allclose(out, superposed(held, u[0], h0, done), atol=1e-12, rtol=0)


def test_the_output_is_a_read_only_view():
    s = ShaperStream(H1)
    s.set_input([1.0])
    outputs = [s.tick()]
    s.retune(H2)                     # the FIR frozen: its rows pending
    s.set_input([2.0])
    outputs.append(s.tick())
    for _ in range(len(H1)):         # then the scattered form alone
        s.retune(H3)
        outputs.append(s.tick())
    for y in outputs:
        with pytest.raises(ValueError):
            y[0] = 5.0
