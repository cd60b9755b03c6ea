# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Cheap retunes against designs and realizations made from scratch.

Cheap retunes (zshaper_ros.core.retune) against designs and realizations made
from scratch: the rescaled and continued designs are the same shapers, the
warm-started realizations the same taps, and every one meets the bounds of a
realization (checked here from eq. (1) of the taps, not by calling the
realization's own check).
"""
import math

import numpy as np
import pytest

from zshaper_ros.core.analysis import residual_vibration, taps_vibration
from zshaper_ros.core.design import design, design_modes
from zshaper_ros.core.realize import Promise, RateTooLowError, realize, RESIDUAL_BOUND
from zshaper_ros.core.retune import DesignCache, Family, parse_modes, Retuner

W = 2 * math.pi


def _same_shaper(a, b, tol=1e-10):
    assert a.method == b.method
    np.testing.assert_allclose(a.amplitudes, b.amplitudes, atol=tol, rtol=0)
    np.testing.assert_allclose(a.times, b.times, atol=tol * max(1.0, b.duration), rtol=0)
    assert len(a.zeros) == len(b.zeros)
    for za, zb in zip(a.zeros, b.zeros):
        assert za.omega == pytest.approx(zb.omega, rel=tol)
        assert za.zeta == pytest.approx(zb.zeta, abs=tol)
        assert za.multiplicity == zb.multiplicity
    assert len(a.modes) == len(b.modes)
    for ma, mb in zip(a.modes, b.modes):
        assert (ma.omega_n, ma.zeta) == pytest.approx((mb.omega_n, mb.zeta), rel=1e-12)


def _meets_bounds(shaper, taps, rate):
    h = taps.taps
    assert h.min() >= 0.0 and h.sum() == pytest.approx(1.0, abs=1e-12)
    for z in shaper.zeros:
        assert taps_vibration(h, rate, z.omega, z.zeta) <= RESIDUAL_BOUND


FAMILIES = [('zv', 1, 1), ('zvd', 1, 2), ('ei', 1, 1), ('ei', 2, 1), ('ei', 3, 1)]


@pytest.mark.parametrize('shaper,humps,derivatives', FAMILIES)
@pytest.mark.parametrize('zeta', [0.0, 0.03, 0.1])
def test_an_omega_only_change_is_the_design_rescaled(shaper, humps, derivatives, zeta):
    r = Retuner(Family(shaper, 0.05, humps, derivatives, 1000.0))
    for f in (4.0, 4.37, 5.9):
        got, parts, _ = r.design([(f * W, zeta)])
        want = design(shaper, f * W, zeta, vtol=0.05, humps=humps, derivatives=derivatives)
        _same_shaper(got, want)
    assert len(r.designs) == 1  # one normalized design served all three


@pytest.mark.parametrize('humps', [1, 2, 3])
def test_a_zeta_change_continues_from_the_nearest_design(humps):
    cache = DesignCache()
    r = Retuner(Family('ei', 0.05, humps, 1, 1000.0), cache)
    zetas = np.round(np.arange(0.01, 0.2, 0.01), 4)
    for z in zetas:
        got, _, _ = r.design([(25.0, float(z))])
        _same_shaper(got, design('ei', 25.0, float(z), vtol=0.05, humps=humps))
    assert cache.continued >= len(zetas) - 2  # all but the first ones by continuation


def test_the_design_cache_is_bounded():
    cache = DesignCache(size=5)
    r = Retuner(Family('ei', 0.05, 2, 1, 1000.0), cache)
    for z in np.linspace(0.0, 0.1, 30):
        r.design([(25.0, float(z))])
    assert len(cache) == 5


@pytest.mark.parametrize('zeta', [0.0, 0.05])
def test_warm_started_taps_are_the_taps_from_scratch(zeta):
    rate = 1000.0
    r = Retuner(Family('ei', 0.05, 2, 1, rate))
    for f in np.linspace(4.0, 6.0, 23):
        shaper, taps = r.retune([(f * W, zeta)])
        cold = realize(design('ei', f * W, zeta, humps=2), rate)
        assert len(taps.taps) == len(cold.taps)
        np.testing.assert_allclose(taps.taps, cold.taps, atol=1e-9, rtol=0)
        _meets_bounds(shaper, taps, rate)


def test_three_damped_modes_are_the_product_and_meet_the_bounds():
    rate = 1000.0
    r = Retuner(Family('ei', 0.05, 2, 1, rate))
    for scale in (1.0, 1.03, 1.1):
        modes = [(4 * W * scale, 0.02), (11 * W * scale, 0.05), (23 * W * scale, 0.1)]
        shaper, taps = r.retune(modes)
        want = design_modes('ei', [w for w, _ in modes], [z for _, z in modes], vtol=0.05,
                            humps=2, derivatives=1)
        np.testing.assert_allclose(shaper.amplitudes, want.amplitudes, atol=1e-12)
        np.testing.assert_allclose(shaper.times, want.times, atol=1e-12)
        assert shaper.spec == want.spec
        _meets_bounds(shaper, taps, rate)
        # V of the product is the product of the parts' V: the promise agrees
        _, parts, promise = r.design(modes)
        assert promise == Promise.of(want) or all(
            a[2] == b[2] and a[0] == pytest.approx(b[0]) for a, b in
            zip(promise.bands, Promise.of(want).bands))
        w = np.linspace(0.2, 3.0, 300) * modes[0][0]
        prod = np.prod([residual_vibration(p.amplitudes, p.times, w, 0.02) for p in parts], axis=0)
        np.testing.assert_allclose(prod, residual_vibration(want.amplitudes, want.times, w, 0.02),
                                   atol=1e-13)


def test_repeated_modes_come_from_the_taps_cache():
    r = Retuner(Family('ei', 0.05, 2, 1, 500.0))
    shaper, taps = r.retune([(25.0, 0.0)])
    r.retune([(26.0, 0.0)])
    again = r.retune([(25.0, 0.0)])
    assert again[0] is shaper and again[1] is taps


def test_a_rate_too_low_is_refused_and_changes_nothing():
    r = Retuner(Family('ei', 0.05, 2, 1, 50.0))
    shaper, taps = r.retune([(25.0, 0.0)])
    with pytest.raises(RateTooLowError, match='too low'):
        r.retune([(2 * math.pi * 30.0, 0.0)])
    again = r.retune([(25.0, 0.0)])
    assert again[0] is shaper and again[1] is taps


def test_parse_modes():
    assert parse_modes([25.0, 0.0, 70.0, 0.05]) == [(25.0, 0.0), (70.0, 0.05)]
    for bad, why in [([], 'at least one'), ([25.0], 'pairs'), ([float('nan'), 0.0], 'omega_n'),
                     ([25.0, float('inf')], 'zeta'), ([-1.0, 0.0], 'omega_n'),
                     ([25.0, 1.5], 'zeta'), ([25.0, 0.0] * 17, 'at most')]:
        with pytest.raises(ValueError, match=why):
            parse_modes(bad)


def test_background_retuner_newest_wins_and_reports_failures():
    from zshaper_ros.core.retune import BackgroundRetuner
    bg = BackgroundRetuner(Family('ei', 0.05, 2, 1, 100.0))
    try:
        assert bg.poll() == [] and bg.idle()
        for f in np.linspace(4.0, 6.0, 50):
            bg.submit([(f * W, 0.0)])
        assert bg.wait_idle()
        done = bg.poll()
        assert done and done[-1].modes == ((6.0 * W, 0.0),) and done[-1].error is None
        assert len(done) == 1   # only the newest success is kept
        want = realize(design('ei', 6.0 * W, humps=2), 100.0)
        np.testing.assert_allclose(done[-1].taps.taps, want.taps, atol=1e-9)
        bg.submit([(2 * math.pi * 40.0, 0.0)])   # 40 Hz at 100 Hz: above Nyquist
        assert bg.wait_idle()
        (bad,) = bg.poll()
        assert bad.error and 'too low' in bad.error and bad.taps is None
        bg.submit([(25.0, 0.0)])
        bg.reset(Family('zv', 0.05, 1, 1, 100.0))   # discards what was in flight
        assert bg.wait_idle()
        assert bg.poll() == []
        bg.submit([(25.0, 0.0)])
        assert bg.wait_idle()
        (ok,) = bg.poll()
        assert ok.shaper.spec['shaper'] == 'zv'
    finally:
        bg.close()


def test_retune_here_shares_the_designs_and_measures_each_kind():
    """
    Check that retune_here shares the designs and measures each kind.

    retune_here makes on the caller's thread what the thread would, only
    while the thread idles, and not through poll(); cost_s is the CPU time
    of the latest retune of a kind (family, mode count, designs made).
    """
    from zshaper_ros.core.retune import BackgroundRetuner
    bg = BackgroundRetuner(Family('ei', 0.05, 2, 1, 100.0))
    try:
        assert bg.cost_s([(4.0 * W, 0.0)]) is None       # nothing measured yet
        bg.submit([(4.0 * W, 0.0)])                        # designs zeta 0
        assert bg.wait_idle() and len(bg.poll()) == 1
        assert bg.cost_s([(4.0 * W, 0.0)]) is None        # a rescale: not measured yet
        designed = bg.cost_s([(4.0 * W, 0.01)])            # a design: measured
        assert designed is not None and designed > 0.0
        here = bg.retune_here([(5.0 * W, 0.0)])
        assert here is not None and here.error is None and bg.poll() == []
        want = realize(design('ei', 5.0 * W, humps=2), 100.0)
        np.testing.assert_allclose(here.taps.taps, want.taps, atol=1e-9)
        assert bg.cost_s([(4.5 * W, 0.0)]) > 0.0          # any omega_n: the same kind
        assert bg.cost_s([(4.5 * W, 0.01)]) == designed   # a new damping: a design
        assert bg.cost_s([(4.5 * W, 0.0), (9.0 * W, 0.0)]) is None
        bad = bg.retune_here([(2 * math.pi * 40.0, 0.0)])  # above Nyquist: refused
        assert bad.error and 'too low' in bad.error
        with bg._cond:                                     # the thread is busy
            bg._busy = True
        assert bg.retune_here([(5.0 * W, 0.0)]) is None
        bg.submit([(4.2 * W, 0.0)])                        # waits for the thread
        with bg._cond:       # (reentrant) the thread cannot start meanwhile
            bg._busy = False
            before = bg.superseded
            # the caller takes over: the waiting modes are older than its own
            here = bg.retune_here([(5.5 * W, 0.0)])
            assert bg.superseded == before + 1
        assert here is not None and here.modes == ((5.5 * W, 0.0),)
        assert bg.wait_idle() and bg.poll() == []
    finally:
        bg.close()


def test_a_kind_measured_too_slow_is_tried_on_the_callers_thread_now_and_then():
    """
    Check that a kind measured too slow is tried on the caller's thread now and then.

    fits: a kind whose latest retune took at most the budget fits; one
    measured slower goes to the retuner's thread, except every PROBE_EVERY-th,
    which is measured on the caller's thread again (and fits from then on
    if it was cheap there).
    """
    from zshaper_ros.core.retune import PROBE_EVERY, BackgroundRetuner
    bg = BackgroundRetuner(Family('ei', 0.05, 2, 1, 100.0))
    try:
        m = [(4.3 * W, 0.0)]
        assert not bg.fits(m, 1.0)                         # nothing measured yet
        bg.submit([(4.0 * W, 0.0)])                        # designs zeta 0
        bg.submit([(4.1 * W, 0.0)])
        assert bg.wait_idle()
        bg.submit([(4.2 * W, 0.0)])                        # a rescale, on the thread
        assert bg.wait_idle()
        assert bg.fits(m, 1.0)
        kind = bg._kind(bg.family, m)
        with bg._cond:
            bg._cost[kind] = 1.0                           # one very slow
        judged = [bg.fits(m, 0.5) for _ in range(2 * PROBE_EVERY)]
        assert judged == ([False] * (PROBE_EVERY - 1) + [True]) * 2
        assert bg.retune_here([(4.4 * W, 0.0)]).error is None   # the probe: cheap here
        assert bg.cost_s(m) < 0.5 and bg.fits(m, 0.5)
    finally:
        bg.close()


@pytest.mark.slow
def test_a_refused_parameter_rate_answers_at_once_with_a_bracket():
    """
    Check that a refused parameter rate answers at once with a bracket.

    A mode far above the rate: finding the lowest rate that works would
    take thousands of realizations, so the plan brackets it (above twice the
    highest zero, at most the 8x ceiling, which works) instead of searching.
    """
    from zshaper_ros.core.params import SHAPER_DEFAULTS
    from zshaper_ros.core.plan import plan_design
    with pytest.raises(RateTooLowError) as err:
        plan_design({**SHAPER_DEFAULTS, 'omega_n': 5.0e3, 'rate_hz': 500.0})
    msg = str(err.value)
    assert 'lowest rate that works is above' in msg and err.value.lowest_rate_hz is None
    s = design('ei', 5.0e3, humps=2)
    top_zero = max(z.frequency_hz for z in s.zeros)
    ceiling = math.ceil(8 * 5.0e3 / (2 * math.pi))
    assert f'{2 * top_zero:.6g} Hz' in msg and f'at most {ceiling:g} Hz' in msg
    realize(s, float(ceiling))                 # the ceiling named works
    with pytest.raises(RateTooLowError):      # and below the floor named nothing can
        realize(s, math.floor(2 * top_zero))


def _band_from_eq1(trains, mode, vtol, step_ratio=2e-3, span=4.0):
    """
    Return the band around omega_n where eq. (1) is at or under vtol.

    (first omega, points) of the run of the grid k * step_ratio * omega_n,
    k = 1 .. span / step_ratio, around omega_n where the product of the
    trains' V (eq. (1), point by point) is at or under vtol.
    """
    count = int(round(span / step_ratio))
    w = mode.omega_n * step_ratio * np.arange(1, count + 1)
    V = np.ones(count)
    for A, t in trains:
        V *= residual_vibration(A, t, w, mode.zeta)
    ok = V <= vtol * (1.0 + 1e-9)
    centre = int(round(1.0 / step_ratio)) - 1
    lo = hi = centre
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi + 1 < count and ok[hi + 1]:
        hi += 1
    return w[lo], hi - lo + 1


@pytest.mark.parametrize('modes', [[(4 * W, 0.0)], [(5 * W, 0.2)],
                                   [(4 * W, 0.02), (11 * W, 0.05), (23 * W, 0.1)]])
def test_the_promise_is_the_band_of_eq1(modes):
    """
    Check that the promise is the band of eq. (1).

    The bands the retuner's promise names (one evaluation of the whole
    grid for short trains) are the runs where V, from eq. (1) of the parts,
    stays under the tolerance.
    """
    retuner = Retuner(Family('ei', 0.05, 2, 1, 1000.0))
    shaper, parts, promise = retuner.design(modes)
    assert len(promise.bands) == len(modes)
    for (w0, step, n, mode), (w, z) in zip(promise.bands, modes):
        first, points = _band_from_eq1([(p.amplitudes, p.times) for p in parts], mode, 0.05)
        assert (mode.omega_n, mode.zeta) == pytest.approx((w, z))
        assert w0 == pytest.approx(first, rel=1e-12)
        assert n == points


@pytest.mark.parametrize('shaper', ['zv', 'zvd'])
def test_the_design_cache_tells_nearby_damping_ratios_apart(shaper):
    """
    Check that the design cache tells nearby damping ratios apart.

    zeta 0.0374 after 0.037 (and the reverse) gets its own design: the
    residual vibration at the mode it names is nil, through the cache and
    through a retune (the 0.037 design would leave about 1e-4 there).
    """
    w = 2 * math.pi * 3.0
    for zetas in ((0.037, 0.0374), (0.0374, 0.037)):
        cache = DesignCache()
        retuner = Retuner(Family(shaper, rate_hz=500.0), cache)
        for zeta in zetas:
            norm = cache.get(shaper, zeta, 0.05, 1, 1).shaper
            assert {z.zeta for z in norm.zeros} == {zeta}
            assert residual_vibration(norm.amplitudes, norm.times, 1.0, zeta) < 1e-12
            s, t = retuner.retune([(w, zeta)])
            assert residual_vibration(s.amplitudes, s.times, w, zeta) < 1e-12
            assert float(t.vibration(w, zeta)) <= RESIDUAL_BOUND
