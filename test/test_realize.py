# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Controller-rate realization (doc/design.md, "Realization at the controller rate").

Every expectation is derived here from first principles: residual vibration
by eq. (1) of the taps (analysis.taps_vibration), the continuous design's
band from its own curve on a fine grid, and once by simulating the mode
exactly (matrix exponential) under the zero-order-held shaped step.
"""
import math
import re

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy.linalg import expm
from zshaper_ros.core.analysis import residual_vibration, taps_vibration
from zshaper_ros.core.design import design, design_modes
from zshaper_ros.core.realize import (lowest_rate, RateTooLowError, realize, RESIDUAL_BOUND,
                                      rounded_taps, split_taps, Taps)

F_HZ = 4.0
W4 = 2 * math.pi * F_HZ
W10 = 2 * math.pi * 10.0
RATES = (50.0, 100.0, 250.0, 500.0, 1000.0)

DESIGNS = {
    'zv': lambda: design('zv', W4),
    'zvd': lambda: design('zvd', W4, derivatives=1),
    'zvdd': lambda: design('zvd', W4, derivatives=2),
    'ei1': lambda: design('ei', W4, humps=1),
    'ei2': lambda: design('ei', W4, humps=2),
    'ei3': lambda: design('ei', W4, humps=3),
    'zv-damped': lambda: design('zv', W4, zeta=0.1),
    'zvd-damped': lambda: design('zvd', W4, zeta=0.1),
    'ei1-damped': lambda: design('ei', W4, zeta=0.1, humps=1),
    'ei2-damped': lambda: design('ei', W4, zeta=0.1, humps=2),
    'ei3-damped': lambda: design('ei', W4, zeta=0.1, humps=3),
    'ei2-vtol10': lambda: design('ei', W4, vtol=0.10, humps=2),
    'ei2-2mode': lambda: design_modes('ei', [W4, W10], [0.05, 0.02], humps=2),
    'zvd-2mode': lambda: design_modes('zvd', [W4, W10], [0.0, 0.1], derivatives=1),
}


def _highest_hz(shaper):
    return max(m.frequency_hz for m in shaper.modes)


def _vtol(shaper):
    spec = shaper.spec
    return spec.get('vtol', 0.05)


def _cases():
    for name, make in DESIGNS.items():
        s = make()
        for rate in RATES:
            if rate >= 8 * _highest_hz(s):
                yield pytest.param(name, rate, id=f'{name}@{rate:g}')


def _band(shaper, mode, vtol, step=5e-4):
    """
    Return the band around the mode where the continuous design keeps V <= vtol.

    Frequencies (rad/s) of the contiguous band around the mode where the
    continuous design keeps V <= vtol, on a grid of ``step`` omega_n.
    """
    r = np.arange(step, 4.0, step)
    V = residual_vibration(shaper.amplitudes, shaper.times, r * mode.omega_n, mode.zeta)
    inside = V <= vtol * (1 + 1e-9)
    i = int(np.argmin(np.abs(r - 1.0)))
    assert inside[i], 'the continuous design must keep its promise at the mode'
    lo, hi = i, i
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    while hi + 1 < len(r) and inside[hi + 1]:
        hi += 1
    return r[lo:hi + 1] * mode.omega_n


def _continuous_at(shaper, t_end, omega, zeta):
    """
    Return the continuous design's V observed at ``t_end``.

    The continuous design's V observed at ``t_end`` (>= its last impulse):
    a zero impulse there moves eq. (1)'s reference time, so that damped
    curves are compared at the same instant as the taps'.
    """
    return residual_vibration(np.append(shaper.amplitudes, 0.0), np.append(shaper.times, t_end),
                              omega, zeta)


def _assert_bounds(shaper, taps, rate):
    h = taps.taps
    assert isinstance(taps, Taps) and taps.rate_hz == rate and taps.shaper is shaper
    assert h.min() >= 0.0
    assert h.sum() == pytest.approx(1.0, abs=1e-12)
    assert h[0] > 0.0 and h[-1] > 0.0  # first tap at t = 0, no trailing zeros
    # the realized taps last about as long as the design (support within a tick or two)
    assert shaper.duration - 1.0 / rate <= taps.duration <= shaper.duration + 3.0 / rate
    for z in shaper.zeros:
        assert taps_vibration(h, rate, z.omega, z.zeta) <= RESIDUAL_BOUND, z
    vtol = _vtol(shaper)
    for mode in shaper.modes:
        omegas = _band(shaper, mode, vtol)
        kept = np.mean(taps_vibration(h, rate, omegas, mode.zeta) <= 1.02 * vtol)
        assert kept >= 0.98, (mode, kept)


@pytest.mark.parametrize('name,rate', list(_cases()))
def test_realization_meets_the_bounds(name, rate):
    s = DESIGNS[name]()
    _assert_bounds(s, realize(s, rate), rate)


@pytest.mark.parametrize('name', sorted(DESIGNS))
@settings(max_examples=8, deadline=None)
@given(ratio=st.floats(min_value=8.0, max_value=120.0))
def test_realization_meets_the_bounds_at_any_rate_from_8x(name, ratio):
    s = DESIGNS[name]()
    rate = ratio * _highest_hz(s)
    _assert_bounds(s, realize(s, rate), rate)


@pytest.mark.parametrize('name', sorted(DESIGNS))
@pytest.mark.parametrize('ratio', [60.0, 62.5, 77.7, 125.0, 250.0])
def test_taps_follow_the_continuous_curve_from_60x(name, ratio):
    s = DESIGNS[name]()
    rate = ratio * _highest_hz(s)
    taps = realize(s, rate)
    for mode in s.modes:
        w = np.linspace(0.5, 1.5, 1001) * mode.omega_n
        Vt = taps_vibration(taps.taps, rate, w, mode.zeta)
        Vc = _continuous_at(s, taps.duration, w, mode.zeta)
        assert np.abs(Vt - Vc).max() <= 0.003


def test_sparse_form_and_vibration_match_the_dense_taps():
    s = design('ei', W4, humps=2)
    taps = realize(s, 500)
    dense = np.zeros(len(taps.taps))
    dense[taps.indices] = taps.values
    np.testing.assert_array_equal(dense, taps.taps)
    assert np.all(taps.values > 0)
    np.testing.assert_allclose(taps.times, taps.indices / 500.0)
    w = np.linspace(0.2, 2.0, 50) * W4
    np.testing.assert_allclose(taps.vibration(w), taps_vibration(taps.taps, 500, w), atol=1e-15)
    assert taps.duration == pytest.approx((len(taps.taps) - 1) / 500.0)


def test_no_shaping_is_one_tap():
    taps = realize(design('none'), 250)
    np.testing.assert_array_equal(taps.taps, [1.0])
    assert taps.duration == 0.0


def _zv_rounding_residual(rate):
    """
    Return the residual vibration left by rounding an undamped ZV to ticks.

    ZV for an undamped mode: impulses 1/2 at 0 and at T = half a period.
    Rounding T to the tick kdt leaves V = |cos(omega k dt / 2)|.
    """
    k = round(0.5 / F_HZ * rate)
    return abs(math.cos(W4 * k / rate / 2.0))


def test_rounding_to_the_nearest_tick_does_not_cancel_the_mode():
    s = design('zv', W4)
    rounded = rounded_taps(s, 100)
    v_round = float(taps_vibration(rounded, 100, W4))
    assert v_round == pytest.approx(_zv_rounding_residual(100), rel=1e-9)
    assert v_round > 0.05  # about 6 %, far above the bound
    v_split = float(taps_vibration(split_taps(s, 100), 100, W4))
    assert RESIDUAL_BOUND < v_split < v_round  # the linear split alone is better, not exact
    assert float(taps_vibration(realize(s, 100).taps, 100, W4)) <= RESIDUAL_BOUND


def _simulated_vibration(u_steps, rate, omega, zeta, t_end):
    """
    Return the residual oscillation amplitude of the taps' shaped unit step.

    Residual oscillation amplitude of x'' + 2 zeta w x' + w^2 x = w^2 u
    at ``t_end`` when u is the zero-order hold of the cumulative taps
    ``u_steps`` (the shaped unit step), by exact discretization.
    """
    A = np.array([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]])
    B = np.array([0.0, omega ** 2])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A, B
    Phi = expm(M / rate)
    x = np.zeros(2)
    u = np.cumsum(u_steps)
    n = int(round(t_end * rate))
    for k in range(n):
        x = Phi[:2, :2] @ x + Phi[:2, 2] * (u[min(k, len(u) - 1)])
    e, v = x[0] - 1.0, x[1]
    wd = omega * math.sqrt(1 - zeta ** 2)
    return math.hypot(e, (v + zeta * omega * e) / wd)


@pytest.mark.parametrize('zeta', [0.0, 0.1])
def test_simulated_mode_rings_only_without_the_projection(zeta):
    rate = 100.0
    s = design('zv', W4, zeta=zeta)
    taps = realize(s, rate)
    t_end = taps.duration + 0.5
    unshaped = _simulated_vibration([1.0], rate, W4, zeta, t_end)
    shaped = _simulated_vibration(taps.taps, rate, W4, zeta, t_end) / unshaped
    rounded = _simulated_vibration(rounded_taps(s, rate), rate, W4, zeta, t_end) / unshaped
    assert shaped <= 1e-8
    assert rounded > 0.03


def test_zvd_stays_flat_at_the_mode():
    """A double zero: the taps' V is flat (second order) around omega_n."""
    s = design('zvd', W4)
    taps = realize(s, 100)
    for eps in (1e-3, 1e-4):
        v = float(taps_vibration(taps.taps, 100, W4 * (1 + eps)))
        assert v <= 10.0 * eps ** 2


def _named_rate(message):
    m = re.search(r'the lowest rate that works is ([0-9.]+) Hz', message)
    assert m, message
    return float(m.group(1))


def _works(shaper, rate):
    try:
        realize(shaper, rate)
    except RateTooLowError:
        return False
    return True


@pytest.mark.parametrize('name,rate', [('ei2', 9.0), ('ei3', 10.0), ('zvd-2mode', 30.0),
                                       ('ei1-damped', 8.0)])
def test_too_low_a_rate_is_refused_naming_one_that_works(name, rate):
    s = DESIGNS[name]()
    with pytest.raises(RateTooLowError) as err:
        realize(s, rate)
    msg = str(err.value)
    assert msg.startswith(f'rate_hz {rate:g} is too low for this design')
    assert f'{_highest_hz(s):.2f} Hz' in msg
    low = _named_rate(msg)
    assert err.value.lowest_rate_hz == low == lowest_rate(s, above=rate)
    assert low > rate
    assert low <= 8 * _highest_hz(s)
    _assert_bounds(s, realize(s, low), low)
    # every whole-Hz rate above it up to 8x works ...
    for r in np.arange(low, math.ceil(8 * _highest_hz(s)) + 1):
        assert _works(s, r), r
    # ... and just below it, it does not
    assert not _works(s, low - 1) or low - 1 <= rate


def test_refused_rate_is_a_value_error():
    with pytest.raises(ValueError, match='rate_hz'):
        realize(design('ei', W4), 5)


@pytest.mark.parametrize('bad', [0, -100, float('nan'), float('inf'), 'fast', None])
def test_bad_rate_is_a_value_error_naming_it(bad):
    with pytest.raises(ValueError, match='rate_hz must be a finite number > 0'):
        realize(design('zv', W4), bad)


def test_normal_equations_by_syrk_are_the_stacked_rows_sums():
    """
    Check the projection's normal equations by syrk against plain sums.

    F'F and F'y of the projection's fit, formed by syrk for many taps and
    from the complex rows for few, equal the plain sums of the stacked real
    rows (a three-mode design at 1 kHz: over a hundred taps).
    """
    from zshaper_ros.core import realize as R

    w = 2 * math.pi
    shaper = design_modes('ei', [4 * w, 11 * w, 23 * w], [0.02, 0.05, 0.1], vtol=0.05, humps=2)
    for sh, rate in ((shaper, 1000.0), (design('zv', omega_n=4 * w), 100.0)):
        h0, k = R._split(sh, rate)
        t = R._support(k, 0) / rate
        M, r = R._normal_equations(sh, t, float(t[-1]))
        F, y = R._fit_rows(sh, t, float(t[-1]))
        assert (len(t) >= R._SYRK_TAPS) == (sh is shaper)
        np.testing.assert_allclose(M, F.T @ F, rtol=1e-12, atol=1e-12 * np.abs(M).max())
        np.testing.assert_allclose(r, F.T @ y, rtol=1e-12, atol=1e-12 * np.abs(r).max())
        np.testing.assert_array_equal(M, M.T)


def test_a_short_train_realizes_the_taps_of_the_general_path(monkeypatch):
    """
    Check that the Python-float path for short trains makes the numpy path's taps.

    Trains of a few impulses are split and supported in Python floats; the
    taps must be the very numbers the general (array) path makes: impulses on
    ticks, impulses closer than the support's span (overlapping supports),
    several modes.
    """
    import zshaper_ros.core.realize as realization
    cases = [(design('zv', 2 * math.pi * 4.0), 1000.0),          # the second impulse on a tick
             (design('zv', 2 * math.pi * 4.0), 100.0),
             (design('zvd', 2 * math.pi * 30.0, 0.1, derivatives=2), 250.0),
             (design('ei', 2 * math.pi * 40.0, humps=3), 250.0),  # impulses 3 ticks apart
             (design('ei', 2 * math.pi * 54.0, 0.1, humps=3), 200.0),   # a wider support
             (design('ei', 2 * math.pi * 60.0, 0.05, humps=2), 300.0),
             (design('ei', 2 * math.pi * 4.3, 0.05, humps=2), 1000.0),
             (design_modes('zv', [2 * math.pi * 4.0, 2 * math.pi * 9.0]), 500.0)]
    made = [realize(s, rate).taps for s, rate in cases]
    monkeypatch.setattr(realization, '_SHORT_TRAIN', 0)
    for (s, rate), h in zip(cases, made):
        np.testing.assert_array_equal(realize(s, rate).taps, h)


def test_the_projection_solves_its_problem_at_any_size():
    """
    Check the active-set solve against the optimality conditions of its problem.

    min x'Mx/2 - r'x subject to C x = b, x >= 0 (strictly convex: one
    solution).  The conditions, checked independently of the solver: x
    feasible, and multipliers (least squares on the free taps) that make the
    gradient vanish on the free taps and nonnegative on the bound ones.  A
    short train (the KKT system solved directly), a three-mode train (over
    a hundred taps: a Cholesky factor), each from no start and from a start
    that binds the wrong taps.
    """
    from zshaper_ros.core import realize as R

    w = 2 * math.pi
    three = design_modes('ei', [4 * w, 11 * w, 23 * w], [0.02, 0.05, 0.1], vtol=0.05, humps=2)
    for sh, rate in ((design('ei', 4.3 * w, humps=2), 1000.0), (three, 1000.0)):
        h0, k = R._split(sh, rate)
        S = R._support(k, 0)
        t = S / rate
        x0 = np.where(S < len(h0), h0[np.minimum(S, len(h0) - 1)], 0.0)
        C, b = R._constraints(sh, t, float(t[-1]))
        M, r = R._normal_equations(sh, t, float(t[-1]))
        M += np.diag(np.full(len(S), 0.01))
        # the unconstrained optimum made negative at every third tap: an active set
        r = M @ (x0 - 0.1 * x0.max() * (np.arange(len(S)) % 3 == 0))
        assert (len(S) > R._DIRECT_KKT) == (sh is three)
        wrong = np.ones(len(S), bool)
        wrong[::7] = False
        for start in (None, wrong):
            x, free = R._nonneg_qp(M, r, C, b, start)
            assert x.min() >= 0.0 and not x[~free].any()
            np.testing.assert_allclose(C @ x, b, atol=1e-12)
            g = M @ x - r
            lam = np.linalg.lstsq(C[:, free].T, -g[free], rcond=None)[0]
            scale = np.abs(g).max() + np.abs(r).max()
            np.testing.assert_allclose(g[free] + C[:, free].T @ lam, 0.0, atol=1e-9 * scale)
            assert np.all(g[~free] + C[:, ~free].T @ lam >= -1e-9 * scale)
            assert (~free).any(), 'the problem must bind some taps'


def test_a_warm_start_binds_the_same_positions_or_the_same_ticks():
    """Check that a warm start binds the same positions (same size) or the same ticks."""
    from zshaper_ros.core.realize import _free_but, Warm

    warm = Warm(0, np.array([3, 4, 9, 10, 20, 21]), np.array([1, 0, 1, 1, 1, 0], bool))
    np.testing.assert_array_equal(_free_but(np.array([4, 5, 10, 11, 21, 22]), warm), warm.free)
    np.testing.assert_array_equal(_free_but(np.array([4, 5, 6, 9, 10, 11, 21]), warm),
                                  [0, 1, 1, 1, 1, 1, 0])
    assert _free_but(np.array([4, 5]), Warm(0, np.array([4, 5, 6]), np.ones(3, bool))) is None
