# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Damped EI: the z-domain placement refined against the exact time-domain EI.

The reference is ``timedomain_ei.ei_timedomain``: Singhose's constraints
(zero vibration at the zero frequencies, humps of height V with zero slope,
centred on omega_n) solved with scipy from a crude undamped start and
continued in zeta, independently of the design code.  The design must keep V
at or below the tolerance inside its band, reach at least 99 % of the
reference's strict insensitivity I(V), and be no more than 2 % longer.
"""
import functools
import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from timedomain_ei import ei_timedomain, placement_seed, vibration
from zshaper_ros.core import damped_ei
from zshaper_ros.core.analysis import insensitivity, insensitivity_band, residual_vibration
from zshaper_ros.core.design import ei, ei_hump_ratios, ei_zero_ratios

VTOL = 0.05
GRID = [(z, h) for h in (1, 2, 3) for z in (0.05, 0.1, 0.2, 0.3)]
W = 2 * math.pi * 4.0


@functools.lru_cache(maxsize=None)
def reference(zeta, humps, vtol=VTOL):
    return ei_timedomain(zeta, vtol, humps)


def placement(zeta, humps, vtol=VTOL):
    """
    Return the z-domain placement alone (omega_n = 1).

    Built from the paper's eq. (13) in ``timedomain_ei``.
    """
    seed = placement_seed(zeta, vtol, humps)
    return seed['amplitudes'], seed['times']


CAP = 10.0  # highest omega / omega_n searched for a band edge


def band(A, t, zeta, vtol=VTOL):
    return insensitivity_band(A, t, 1.0, zeta, vtol, max_ratio=CAP)


def max_between(A, t, zeta, a, b):
    """Return the largest V on [a, b] (omega_n = 1): a dense grid, then a bounded search."""
    w = np.linspace(a, b, 4001)
    v = residual_vibration(A, t, w, zeta)
    i = int(np.argmax(v))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    res = minimize_scalar(lambda x: -residual_vibration(A, t, x, zeta), bounds=(lo, hi),
                          method='bounded', options={'xatol': 1e-13})
    return max(float(v[i]), -float(res.fun))


def test_the_reference_converges_and_matches_the_orientation_values():
    """
    Check the reference solver against the orientation values of the exact EI.

    Strict I(5 %) of the exact one-hump EI: about 0.433, 0.472, 0.571 at
    zeta = 0.05, 0.1, 0.2 (three decimals).
    """
    for zeta, expected in [(0.05, 0.433), (0.1, 0.472), (0.2, 0.571)]:
        ref = reference(zeta, 1)
        assert ref.converged
        assert insensitivity(ref.amplitudes, ref.times, 1.0, zeta, VTOL) == pytest.approx(
            expected, abs=1.5e-3)
        # the reference satisfies its own constraints, checked with eq. (1)
        for w in ref.zeros:
            assert vibration(ref.amplitudes, ref.times, w, zeta) < 1e-10
        assert vibration(ref.amplitudes, ref.times, 1.0, zeta) == pytest.approx(VTOL, abs=1e-10)


@pytest.mark.parametrize('zeta, humps', GRID)
def test_damped_ei_against_the_exact_time_domain_ei(zeta, humps):
    ref = reference(zeta, humps)
    assert ref.converged, 'the time-domain EI is expected to exist here'
    s = ei(1.0, zeta, VTOL, humps)
    assert s.method == 'refined'
    A, t = s.amplitudes, s.times

    # V never exceeds the tolerance inside the band
    lo, hi = band(A, t, zeta)
    zs = sorted(z.omega for z in s.zeros)
    assert lo < zs[0] and zs[-1] < hi
    assert max_between(A, t, zeta, zs[0], zs[-1]) <= VTOL * (1 + 1e-9)
    assert max_between(A, t, zeta, lo, min(hi, 3.0)) <= VTOL * (1 + 1e-9)

    # at least 99 % of the exact EI's strict insensitivity ...
    lo_r, hi_r = band(ref.amplitudes, ref.times, zeta)
    I, I_ref = hi - lo, hi_r - lo_r
    assert I >= 0.99 * I_ref
    if hi_r >= CAP - 1e-9:
        # band open above (V stays under the tolerance at every higher
        # frequency, zeta = 0.3, three humps): compare the lower side too
        assert hi >= CAP - 1e-9 and 1 - lo >= 0.99 * (1 - lo_r)
    # ... at a duration no more than 2 % longer
    assert s.duration <= 1.02 * ref.duration

    # (in fact the refinement converges to the same shaper)
    np.testing.assert_allclose(A, ref.amplitudes, atol=1e-7)
    np.testing.assert_allclose(t, ref.times, atol=1e-6)


@pytest.mark.parametrize('zeta, humps', [g for g in GRID if g[0] >= 0.1])
def test_placement_alone_falls_short(zeta, humps):
    """
    Show that the placement alone falls short of the exact EI when damped.

    The half-period placement keeps every zero at the pole's radius; its
    zeros then cancel modes damped differently from the design mode, and
    normalized to unity DC gain its humps stay below the tolerance (it
    under-uses it).  At zeta >= 0.1 its strict band is more than 1 %
    narrower than the exact EI's, and it is longer.
    """
    ref = reference(zeta, humps)
    A, t = placement(zeta, humps)
    zs = ei_zero_ratios(VTOL, humps)
    assert max_between(A, t, zeta, zs[0], zs[-1]) < 0.9 * VTOL
    I_place = insensitivity(A, t, 1.0, zeta, VTOL)
    I_ref = insensitivity(ref.amplitudes, ref.times, 1.0, zeta, VTOL)
    assert I_place < 0.99 * I_ref
    assert t[-1] > ref.duration
    s = ei(1.0, zeta, VTOL, humps)
    assert insensitivity(s.amplitudes, s.times, 1.0, zeta, VTOL) > I_place


@pytest.mark.parametrize('zeta, humps', GRID)
def test_refined_zeros_are_exact_for_the_modes_damping_and_humps_equal(zeta, humps):
    s = ei(W, zeta, VTOL, humps)
    assert len(s.zeros) == humps + 1
    for z in s.zeros:
        assert z.zeta == zeta and z.multiplicity == 1
        assert residual_vibration(s.amplitudes, s.times, z.omega, zeta) < 1e-12
    zs = sorted(z.omega for z in s.zeros)
    s1 = ei(1.0, zeta, VTOL, humps)  # the same shaper for omega_n = 1
    peaks = [max_between(s1.amplitudes, s1.times, zeta, a / W, b / W)
             for a, b in zip(zs[:-1], zs[1:])]
    np.testing.assert_allclose(peaks, VTOL, atol=1e-9)
    # centred: a hump at omega_n with zero slope (odd), a zero there (even)
    v = residual_vibration(s.amplitudes, s.times, W * np.array([1 - 1e-6, 1, 1 + 1e-6]), zeta)
    if humps % 2:
        assert v[1] == pytest.approx(VTOL, abs=1e-12)
        assert abs(v[2] - v[0]) / 2e-6 < 1e-6
    else:
        assert v[1] < 1e-12
    np.testing.assert_allclose(s.times * W, s1.times, rtol=1e-12)


#: where Newton converges, but to no shaper: negative amplitudes or times
#: out of order, and V well above zero at a frequency it would claim to cancel
CONVERGES_TO_NO_SHAPER = [(0.42, 2, 0.05), (0.62, 1, 0.1), (0.32, 4, 0.02)]


@pytest.mark.parametrize('zeta, humps, vtol', [
    (0.5, 3, 0.05), (0.9, 1, 0.05), (0.45, 2, 0.2), (0.6, 4, 0.02), (0.3, 5, 0.3),
] + CONVERGES_TO_NO_SHAPER)
def test_where_the_exact_ei_does_not_exist_the_placement_is_returned(zeta, humps, vtol):
    """
    Return the placement where the exact EI does not exist.

    Beyond zeta ~ 0.32 (three humps, 5 %) the top zero of the exact EI has
    run off to infinity; the design falls back to the placement, still a
    valid shaper with truthful zeros.  In the cases of
    ``CONVERGES_TO_NO_SHAPER`` the Newton solve does converge, to a solution
    the validity check must refuse.
    """
    s = ei(W, zeta, vtol, humps)
    assert s.method == 'placement'
    A, t = placement(zeta, humps, vtol)
    np.testing.assert_allclose(s.amplitudes, A, atol=1e-14)
    np.testing.assert_allclose(s.times * W, t, rtol=1e-14)
    assert np.all(s.amplitudes >= 0) and s.amplitudes.sum() == pytest.approx(1, abs=1e-14)
    assert residual_vibration(s.amplitudes, s.times, W, zeta) <= vtol
    assert np.all(np.diff(s.times) > 0)
    for z in s.zeros:   # each zero cancels the mode it names (its own damping)
        assert residual_vibration(s.amplitudes, s.times, z.omega, z.zeta) < 1e-12


@pytest.mark.parametrize('zeta, humps, vtol', CONVERGES_TO_NO_SHAPER)
def test_the_refinement_refuses_what_it_converged_to(zeta, humps, vtol, monkeypatch):
    """
    Check that the refinement refuses what it converged to when it is no shaper.

    Newton converges here (the validity check is reached), to a point that
    is no shaper, judged independently: some amplitude negative or some time
    out of order, or V above the tolerance somewhere between the outer zeros.
    The refinement returns None for it, and :func:`ei` the placement.
    """
    seen = []
    check = damped_ei.is_valid

    def spy(A, t, zeros, humps_at, zeta_, vtol_):
        seen.append((np.array(A), np.array(t), np.array(zeros)))
        return check(A, t, zeros, humps_at, zeta_, vtol_)
    monkeypatch.setattr(damped_ei, 'is_valid', spy)
    ratios = ei_zero_ratios(vtol, humps)
    undamped = placement(0.0, humps, vtol)[0]
    assert damped_ei.refine(undamped, ratios, ei_hump_ratios(vtol, humps), zeta, vtol) is None
    (A, t, zeros), = seen
    no_train = bool(np.any(A < 0) or np.any(np.diff(t) <= 0))
    finite = zeros[np.isfinite(zeros) & (zeros > 0)]
    w = np.linspace(finite.min(), finite.max(), 2001)
    too_high = max(vibration(A, t, float(x), zeta) for x in w) > vtol * (1 + 1e-6)
    assert no_train or too_high
    monkeypatch.undo()
    assert ei(W, zeta, vtol, humps).method == 'placement'


def test_the_validity_check_refuses_each_kind_of_non_shaper():
    """
    Check that the validity check refuses each kind of non-shaper on its own.

    Each condition of the check on its own, from a valid undamped
    one-hump EI (closed form): a negative amplitude, times out of order,
    zeros and humps not interleaved, a hump above the tolerance.
    """
    s = ei(1.0, 0.0, VTOL, 1)
    A, t = s.amplitudes, s.times
    zs, hs = np.array(sorted(z.omega for z in s.zeros)), np.array([1.0])
    assert damped_ei.is_valid(A, t, zs, hs, 0.0, VTOL)
    assert not damped_ei.is_valid(A * [1.0, -0.01, 1.0] / (A * [1.0, -0.01, 1.0]).sum(),
                                  t, zs, hs, 0.0, VTOL)
    assert not damped_ei.is_valid(A, t[[0, 2, 1]], zs, hs, 0.0, VTOL)
    assert not damped_ei.is_valid(A, t, zs, np.array([zs[1] + 0.1]), 0.0, VTOL)
    assert not damped_ei.is_valid(A, t, zs[::-1], hs, 0.0, VTOL)
    assert not damped_ei.is_valid(A, t, zs, hs, 0.0, 0.9 * VTOL)   # its hump is VTOL


def test_the_three_hump_top_zero_runs_away_near_zeta_0_3():
    """
    Follow the three-hump EI's top zero as it runs away near zeta = 0.3.

    Why (0.3, 3 humps) is the hard case: the exact EI's top zero climbs
    steeply (reference and design agree on it).
    """
    tops = [max(z.omega for z in ei(1.0, zeta, VTOL, 3).zeros) for zeta in (0.2, 0.25, 0.3)]
    assert tops[0] < tops[1] < tops[2] and tops[2] > 3 * tops[0]
    assert tops[2] == pytest.approx(reference(0.3, 3).zeros[-1], rel=1e-6)


@pytest.mark.parametrize('humps', [1, 2, 3])
def test_the_residuals_alone_are_those_of_the_full_system(humps):
    """
    Check that the residuals alone are those of the full system.

    Newton checks a step by the residuals alone: the same numbers as the
    residuals computed with the Jacobian, at any point.
    """
    p = damped_ei.EIConstraints(humps, 0.07, 0.05)
    rng = np.random.default_rng(humps)
    n = humps + 2
    x = p.pack(np.full(n, 1.0 / n), math.pi * np.arange(n) * 1.02,
               np.linspace(0.8, 1.2, humps + 1), np.linspace(0.9, 1.1, humps))
    x = x + 1e-2 * rng.standard_normal(len(x))
    r, J = p.system(x)
    r_alone, none = p.system(x, jacobian=False)
    assert none is None and J.shape == (len(x), len(x))
    np.testing.assert_array_equal(r_alone, r)
