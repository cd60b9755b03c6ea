# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Tests of the analysis: residual vibration, sensitivity curves, insensitivity I(V).

Residual vibration of impulse trains and tap sequences is checked against a simulation of
the mode, I(V) against closed forms derived here.
"""
import math

from mode_response import simulate, simulated_residual, step_response
import numpy as np
import pytest
from zshaper_ros.core.analysis import (insensitivity, insensitivity_band, product_vibration,
                                       residual_vibration, sensitivity, taps_vibration,
                                       uniform_vibration)
from zshaper_ros.core.design import ei, zv, zvd

RNG = np.random.default_rng(20260512)


def random_train(n):
    A = RNG.uniform(0.05, 1.0, n)
    t = np.concatenate(([0.0], np.cumsum(RNG.uniform(0.01, 0.4, n - 1))))
    return A / A.sum(), t


# --------------------------------------------------------------------------
# V(omega, zeta)

@pytest.mark.parametrize('zeta', [0.0, 0.05, 0.3, 0.7])
@pytest.mark.parametrize('n', [1, 2, 5, 9])
def test_residual_vibration_is_the_simulated_residual_amplitude(zeta, n):
    A, t = random_train(n)
    for w in (3.0, 17.0, 40.0):
        assert residual_vibration(A, t, w, zeta) == pytest.approx(
            simulated_residual(A, t, w, zeta), rel=1e-9, abs=1e-13)


def test_unshaped_step_has_residual_one_and_shapes_follow_omega():
    assert residual_vibration([1.0], [0.0], 5.0, 0.3) == pytest.approx(1.0, abs=1e-15)
    A, t = random_train(4)
    w = np.linspace(1, 30, 12).reshape(3, 4)
    v = residual_vibration(A, t, w, 0.1)
    assert v.shape == (3, 4)
    assert v[1, 2] == pytest.approx(residual_vibration(A, t, w[1, 2], 0.1), rel=1e-14)
    assert np.ndim(residual_vibration(A, t, 4.0, 0.0)) == 0


def test_superposed_step_response_is_the_simulation():
    """The two first-principles step responses the tests use agree."""
    s = ei(12.0, 0.2, 0.05, 2)
    ts = np.linspace(0, 2.5, 200)
    x = simulate(s.amplitudes, s.times, 12.0, 0.2, ts)[:, 0]
    np.testing.assert_allclose(step_response(s.amplitudes, s.times, 12.0, 0.2, ts), x,
                               atol=1e-12)


@pytest.mark.parametrize('rate', [100.0, 333.0, 1000.0])
def test_taps_vibration_is_the_tap_sequence_as_impulses(rate):
    h = RNG.uniform(0, 1, 37)
    h /= h.sum()
    for w, zeta in [(25.1, 0.0), (60.0, 0.1)]:
        t = np.arange(len(h)) / rate
        assert taps_vibration(h, rate, w, zeta) == pytest.approx(
            residual_vibration(h, t, w, zeta), rel=1e-14)
        assert taps_vibration(h, rate, w, zeta) == pytest.approx(
            simulated_residual(h, t, w, zeta), rel=1e-8)


def test_bad_trains_raise():
    with pytest.raises(ValueError, match='equal nonzero length'):
        residual_vibration([0.5, 0.5], [0.0], 1.0)
    with pytest.raises(ValueError, match='equal nonzero length'):
        residual_vibration([], [], 1.0)
    with pytest.raises(ValueError, match=r'zeta must be in \[0, 1\)'):
        residual_vibration([1.0], [0.0], 1.0, 1.0)
    with pytest.raises(ValueError, match='lo < hi'):
        sensitivity([1.0], [0.0], 1.0, lo=2.0, hi=1.0)


# --------------------------------------------------------------------------
# sensitivity curve

def test_sensitivity_curve():
    s = zv(10.0)
    r, v = sensitivity(s.amplitudes, s.times, 10.0, lo=0.5, hi=1.5, n=101)
    assert r[0] == 0.5 and r[-1] == 1.5 and len(r) == len(v) == 101
    np.testing.assert_allclose(v, np.abs(np.cos(np.pi * r / 2)), atol=1e-14)  # ZV, undamped
    assert v[50] < 1e-15


# --------------------------------------------------------------------------
# insensitivity I(V)

def zvd_I(vtol, n):
    """Undamped ZVD^n: V(r) = |cos(pi r / 2)|^(n+1) -> I = 2 - (4/pi) arccos(V^(1/(n+1)))."""
    return 2 - 4 / math.pi * math.acos(vtol ** (1 / (n + 1)))


def ei1_I(vtol, design_v):
    """
    Return I(vtol) of the undamped one-hump EI designed for ``design_v``.

    Undamped one-hump EI designed for ``design_v``: V(r) = |(1-v)/2 +
    (1+v)/2 cos(pi r)|; the flanks cross ``vtol`` where cos(pi r) =
    (vtol - (1-v)/2) / ((1+v)/2).
    """
    c = (vtol - (1 - design_v) / 2) / ((1 + design_v) / 2)
    return 2 - 2 / math.pi * math.acos(c)


@pytest.mark.parametrize('vtol', [0.01, 0.05, 0.2])
def test_insensitivity_closed_forms(vtol):
    w = 9.0
    s = zv(w)
    assert insensitivity(s.amplitudes, s.times, w, 0.0, vtol) == pytest.approx(
        zvd_I(vtol, 0), abs=1e-9)
    for n in (1, 2, 4):
        s = zvd(w, 0.0, n)
        assert insensitivity(s.amplitudes, s.times, w, 0.0, vtol) == pytest.approx(
            zvd_I(vtol, n), abs=1e-9)
    s = ei(w, 0.0, vtol, 1)
    assert insensitivity(s.amplitudes, s.times, w, 0.0, vtol) == pytest.approx(
        ei1_I(vtol, vtol), abs=1e-9)


def test_insensitivity_matches_the_design_brief_references():
    """Undamped references at V = 5 % (rounded to 3 decimals there)."""
    w = 2 * math.pi * 4
    cases = [(zv(w), 0.064), (zvd(w), 0.287), (zvd(w, 0, 2), 0.480),
             (ei(w, 0, 0.05, 1), 0.399), (ei(w, 0, 0.05, 2), 0.725), (ei(w, 0, 0.05, 3), 0.964)]
    for s, ref in cases:
        assert insensitivity(s.amplitudes, s.times, w, 0.0, 0.05) == pytest.approx(ref,
                                                                                   abs=1e-3)


def test_band_is_symmetric_undamped_and_resolution_independent():
    w = 3.0
    s = ei(w, 0.0, 0.05, 3)
    lo, hi = insensitivity_band(s.amplitudes, s.times, w, 0.0, 0.05)
    assert lo + hi == pytest.approx(2.0, abs=1e-9)
    coarse = insensitivity(s.amplitudes, s.times, w, 0.0, 0.05, resolution=2e-3)
    assert coarse == pytest.approx(hi - lo, abs=1e-9)


def test_strict_and_not_strict():
    """
    Judge a one-hump EI designed for 6 % at 5 %, strictly and not strictly.

    A one-hump EI designed for 6 % judged at 5 %: strictly it has no band
    (its hump at omega_n is above 5 %); not strictly, the flanks count.
    """
    w = 5.0
    s = ei(w, 0.0, 0.06, 1)
    assert insensitivity(s.amplitudes, s.times, w, 0.0, 0.05) == 0.0
    assert insensitivity_band(s.amplitudes, s.times, w, 0.0, 0.05) is None
    assert insensitivity(s.amplitudes, s.times, w, 0.0, 0.05, strict=False) == pytest.approx(
        ei1_I(0.05, 0.06), abs=1e-9)
    # where strict holds, both agree
    s = ei(w, 0.0, 0.05, 2)
    assert insensitivity(s.amplitudes, s.times, w, 0.0, 0.05, strict=False) == pytest.approx(
        insensitivity(s.amplitudes, s.times, w, 0.0, 0.05), abs=1e-9)
    # V at omega_n above twice the tolerance: no band either way
    s = zv(w)
    assert insensitivity(s.amplitudes, s.times, 2 * w, 0.0, 0.05, strict=False) == 0.0


def test_band_edge_capped_at_max_ratio():
    """
    Cap the band's upper edge at the search limit where V stays under the tolerance.

    Heavily damped, the three-hump EI keeps V under 5 % at every higher
    frequency: the upper edge is the search limit.
    """
    s = ei(1.0, 0.3, 0.05, 3)
    for cap in (5.0, 8.0):
        lo, hi = insensitivity_band(s.amplitudes, s.times, 1.0, 0.3, 0.05, max_ratio=cap)
        assert hi == pytest.approx(cap, abs=1e-3) and 0.3 < lo < 0.45


@pytest.mark.parametrize('zeta', [0.0, 0.05, 0.3])
@pytest.mark.parametrize('count', [1, 63, 64, 65, 2000])
def test_uniform_vibration_is_eq1_on_the_grid(zeta, count):
    """
    Check uniform_vibration against eq. (1) point by point, long grids too.

    Long grids too (many blocks of running products): the same numbers as
    eq. (1) point by point.
    """
    A, t = random_train(40)
    w = 0.3 + 0.05 * np.arange(count)
    np.testing.assert_allclose(uniform_vibration(A, t, 0.3, 0.05, count, zeta),
                               residual_vibration(A, t, w, zeta), atol=1e-12, rtol=1e-10)


def test_product_vibration_is_v_of_the_convolution():
    """
    Check that V of a convolution of trains is the product of their V.

    V of a convolution of trains is the product of their V (eq. (1) of
    the convolved train, computed here by brute force).
    """
    trains = [random_train(n) for n in (3, 5, 4)]
    A, t = np.array([1.0]), np.array([0.0])
    for a, tt in trains:
        A = np.multiply.outer(A, a).ravel()
        t = np.add.outer(t, tt).ravel()
    w = 0.2 + 0.01 * np.arange(700)
    for zeta in (0.0, 0.1):
        np.testing.assert_allclose(product_vibration(trains, 0.2, 0.01, 700, zeta),
                                   residual_vibration(A, t, w, zeta), atol=1e-12, rtol=1e-9)
