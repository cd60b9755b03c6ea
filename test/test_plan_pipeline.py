# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
One design pipeline: a parameter plan goes through the retuner and its design cache.

A plan made through a design cache shared with earlier plans and retunes (rescaled,
continued in the damping ratio) is the plan designed from scratch (design_modes and
realize, independently of the cache); a parameter plan and a later ``modes`` retune at
the same modes share the cache's normalized designs.
"""
import math
import threading

import numpy as np
import pytest

from zshaper_ros.core.design import design_modes
from zshaper_ros.core.limits import OMEGA_N, ZETA
from zshaper_ros.core.modes import ModeScheduler
from zshaper_ros.core.params import SHAPER_DEFAULTS
from zshaper_ros.core.plan import family, parameter_modes, plan_design
from zshaper_ros.core.realize import realize
from zshaper_ros.core.report import design_report
from zshaper_ros.core.retune import DesignCache, Retuner

W = 2 * math.pi
RATE = 500.0

#: parameter sets (beyond the defaults); several share a family and a damping ratio
CASES = {
    'zv': {'shaper': 'zv', 'omega_n': W * 4.0, 'zeta': 0.0},
    'zv_damped': {'shaper': 'zv', 'omega_n': W * 4.3, 'zeta': 0.07},
    'zvd': {'shaper': 'zvd', 'omega_n': W * 5.0, 'zeta': 0.03},
    'zvdd': {'shaper': 'zvd', 'omega_n': W * 5.0, 'zeta': 0.03, 'derivatives': 2},
    'ei': {'shaper': 'ei', 'omega_n': W * 4.0, 'zeta': 0.0, 'humps': 1},
    'ei_3_humps': {'shaper': 'ei', 'omega_n': W * 3.0, 'zeta': 0.0, 'humps': 3},
    'ei_damped': {'shaper': 'ei', 'omega_n': W * 4.0, 'zeta': 0.05, 'humps': 1},
    'ei_2_damped': {'shaper': 'ei', 'omega_n': W * 4.0, 'zeta': 0.0374, 'humps': 2},
    'ei_2_damped_other_omega': {'shaper': 'ei', 'omega_n': W * 6.5, 'zeta': 0.0374, 'humps': 2},
    'ei_3_damped': {'shaper': 'ei', 'omega_n': W * 3.5, 'zeta': 0.08, 'humps': 3},
    'ei_three_modes': {'shaper': 'ei', 'omega_n': W * 4.0, 'zeta': 0.02, 'humps': 2,
                       'extra_omega_n': [W * 11.0, W * 23.0], 'extra_zeta': [0.05, 0.1]},
    'zvd_two_modes': {'shaper': 'zvd', 'omega_n': W * 4.0, 'zeta': 0.02,
                      'extra_omega_n': [W * 11.0]},
    'zv_two_modes_damped': {'shaper': 'zv', 'omega_n': W * 4.0, 'zeta': 0.01,
                            'extra_omega_n': [W * 9.0], 'extra_zeta': [0.04]},
}


def config(**change):
    return {**SHAPER_DEFAULTS, 'rate_hz': RATE, **change}


def from_scratch(c):
    """Return the design and taps of parameters ``c``, made without any cache."""
    modes = parameter_modes(c)
    s = design_modes(c['shaper'], [w for w, _ in modes], [z for _, z in modes],
                     vtol=c['vtol'], humps=c['humps'], derivatives=c['derivatives'])
    return s, realize(s, c['rate_hz'])


def assert_same_report(a, b, tol=1e-12):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], (str, bool)) or a[k] is None or k == 'spec':
            assert a[k] == b[k], k
        elif k in ('modes', 'zeros'):
            assert [x.keys() for x in a[k]] == [x.keys() for x in b[k]]
            for x, y in zip(a[k], b[k]):
                for kk in x:
                    assert x[kk] == pytest.approx(y[kk], rel=tol, abs=tol), (k, kk)
        else:
            np.testing.assert_allclose(a[k], b[k], rtol=tol, atol=tol, err_msg=k)


def warmed(c):
    """
    Return a cache that ``modes`` retunes of the family of ``c`` filled.

    Retunes at nearby damping ratios and other omega_n, then at the modes of ``c``
    themselves: a damped EI there is continued, not made from scratch.
    """
    cache = DesignCache()
    retuner = Retuner(family(c), cache)
    modes = parameter_modes(c)
    for dz in (-0.0004, 0.001, 0.006, 0.0):
        retuner.retune([(1.3 * w, max(0.0, z + dz)) for w, z in modes])
    return cache


@pytest.mark.parametrize('name', list(CASES))
def test_a_plan_through_the_cache_is_the_plan_from_scratch(name):
    c = config(**CASES[name])
    warm = warmed(c)
    continued = warm.continued
    assert continued > 0 or not (c['shaper'] == 'ei' and c['zeta'] > 0.0)
    for cache in (None, DesignCache(), warm):
        plan = plan_design(c, cache)
        s, taps = from_scratch(plan.config)
        assert plan.shaper.method == s.method and plan.shaper.spec == s.spec
        np.testing.assert_allclose(plan.shaper.amplitudes, s.amplitudes, rtol=0, atol=1e-12)
        np.testing.assert_allclose(plan.shaper.times, s.times, rtol=1e-12, atol=0)
        assert [z.multiplicity for z in plan.shaper.zeros] == [z.multiplicity for z in s.zeros]
        np.testing.assert_allclose([(z.omega, z.zeta) for z in plan.shaper.zeros],
                                   [(z.omega, z.zeta) for z in s.zeros], rtol=1e-12, atol=1e-14)
        modes = [(m.omega_n, m.zeta) for m in s.modes]
        assert [(m.omega_n, m.zeta) for m in plan.shaper.modes] == modes
        assert len(plan.taps.taps) == len(taps.taps)
        np.testing.assert_allclose(plan.taps.taps, taps.taps, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(plan.effective.indices, taps.indices)
        assert_same_report(plan.report, design_report(s, taps))
        # to the bit: what ``zshaper design --json`` reports of the same design
        assert plan.report == design_report(s, taps)
    # the continued designs at these modes were made again from scratch, and kept
    assert warm.continued == continued
    again = plan_design(c, warm)
    np.testing.assert_array_equal(again.taps.taps, plan.taps.taps)


def test_a_parameter_plan_then_a_retune_at_the_same_modes_hit_the_cache():
    cache = DesignCache()
    plan = plan_design(config(shaper='ei', humps=2, omega_n=W * 4.0, zeta=0.031,
                              extra_omega_n=[W * 9.0], extra_zeta=[0.06]), cache)
    assert len(cache) == 2 and cache.misses == 2
    sched = ModeScheduler(family(plan.config), parameter_modes(plan.config), cache)
    try:
        assert sched.cache is cache
        modes = parameter_modes(plan.config)
        assert sched.offer([v for m in modes for v in m], RATE, OMEGA_N, ZETA)
        sched.retune()                                   # on the retuner's thread
        assert sched.retuner.wait_idle(10.0)
        done = sched.take_ready()
        assert done is not None and done.error is None
        assert (len(cache), cache.misses, cache.hits) == (2, 2, 2)   # no design made
        np.testing.assert_array_equal(done.taps.taps, plan.taps.taps)
        # another omega_n at the same damping ratios: rescaled, still no design
        assert sched.offer([W * 4.4, 0.031, W * 9.5, 0.06], RATE, OMEGA_N, ZETA)
        sched.retune()
        assert sched.retuner.wait_idle(10.0)
        assert sched.take_ready().error is None
        assert (len(cache), cache.misses, cache.hits) == (2, 2, 4)
    finally:
        sched.close()


def test_a_plan_refused_through_the_cache_names_the_lowest_rate():
    # 30 Hz: the 2-hump EI's top zero (about 39 Hz) is above the Nyquist frequency of 75 Hz
    c = config(shaper='ei', humps=2, omega_n=W * 30.0, zeta=0.0, rate_hz=75.0)
    with pytest.raises(ValueError, match='lowest rate that works is') as caught:
        plan_design(c, DesignCache())
    low = caught.value.lowest_rate_hz
    top = max(z.frequency_hz for z in design_modes('ei', [W * 30.0], humps=2).zeros)
    assert low is not None and low > 2 * top
    assert plan_design(dict(c, rate_hz=low), DesignCache()).taps.rate_hz == low
    with pytest.raises(ValueError, match='too low'):
        plan_design(dict(c, rate_hz=low - 1.0), DesignCache())


def test_the_cache_is_shared_safely_between_threads():
    cache = DesignCache()
    zetas = [0.01 * i for i in range(1, 21)]
    errors = []

    def use(order):
        try:
            r = Retuner(family(config(shaper='ei', humps=2)), cache)
            for z in order:
                r.retune([(W * 5.0, z)])
        except Exception as exc:    # reported below
            errors.append(exc)
    threads = [threading.Thread(target=use, args=(o,)) for o in (zetas, zetas[::-1])]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert len(cache) == len(zetas) and cache.hits + cache.misses == 2 * len(zetas)
    # every design kept is the one made from scratch
    for z in zetas:
        s = Retuner(family(config(shaper='ei', humps=2)), cache).design([(W * 5.0, z)])[0]
        ref = design_modes('ei', [W * 5.0], [z], vtol=0.05, humps=2, derivatives=1)
        np.testing.assert_allclose(s.amplitudes, ref.amplitudes, atol=1e-12, rtol=0)
        np.testing.assert_allclose(s.times, ref.times, rtol=1e-12, atol=0)
