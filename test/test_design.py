# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Shaper design by z-domain zero placement: ZV, ZVD^n, undamped EI, several modes, bad input.

Every expectation is derived here from first principles (the residual
vibration formula evaluated directly, the paper's own equations solved
numerically, an independent time-domain solve in ``timedomain_ei``); the
paper's printed numbers are only compared to those derived values, within
their printed rounding.  Damped EI is in ``test_damped_ei.py``.
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar
from timedomain_ei import ei_timedomain, zvd_timedomain
from zshaper_ros.core.analysis import residual_vibration
from zshaper_ros.core.design import (convolve, design, design_modes, ei, ei_hump_ratios,
                                     ei_zero_ratios, identity, Mode, Shaper, SHAPER_NAMES, Zero,
                                     zv, zvd)

W4 = 2 * math.pi * 4.0  # the paper's 4 Hz mode


def moments(shaper, omega, zeta, k):
    """
    Return the k-th omega-derivative of the residual-vibration sum.

    sum A_i t_i^k e^{(zeta w + j w_d) t_i}: the k-th omega-derivative of the
    (undecayed) residual-vibration sum, up to the factor c^k.
    """
    t, A = shaper.times, shaper.amplitudes
    s = complex(zeta * omega, omega * math.sqrt(1 - zeta ** 2))
    return complex(np.sum(A * t ** k * np.exp(s * (t - t[-1]))))


def hump_maxima(shaper, omega_n, zeta=0.0):
    """
    Return the maxima of V between consecutive designed zeros.

    Each found by a bounded scalar maximization (independent of where the
    design put them).
    """
    zs = sorted(z.omega for z in shaper.zeros)
    out = []
    for a, b in zip(zs[:-1], zs[1:]):
        res = minimize_scalar(lambda w: -residual_vibration(shaper.amplitudes, shaper.times,
                                                            w, zeta),
                              bounds=(a, b), method='bounded',
                              options={'xatol': 1e-12 * omega_n})
        out.append(-res.fun)
    return np.array(out)


# --------------------------------------------------------------------------
# what every design returns

@pytest.mark.parametrize('name, kw', [
    ('zv', {}), ('zvd', {'derivatives': 1}), ('zvd', {'derivatives': 3}),
    ('ei', {'humps': 1}), ('ei', {'humps': 2, 'vtol': 0.1}), ('ei', {'humps': 3, 'zeta': 0.1}),
])
def test_design_returns_a_complete_shaper(name, kw):
    s = design(name, omega_n=W4, **kw)
    assert isinstance(s, Shaper)
    assert s.times[0] == 0.0 and np.all(np.diff(s.times) > 0)
    assert len(s.amplitudes) == len(s.times) == len(s)
    assert np.all(s.amplitudes >= 0) and s.amplitudes.sum() == pytest.approx(1, abs=1e-14)
    assert s.duration == s.times[-1]
    assert s.zeros and all(isinstance(z, Zero) for z in s.zeros)
    assert s.zero_frequencies_hz == sorted(s.zero_frequencies_hz)
    assert s.modes == (Mode(W4, kw.get('zeta', 0.0)),)
    assert s.spec['shaper'] == name and s.spec['omega_n'] == W4
    for key, value in kw.items():
        assert s.spec[key] == value
    assert s.method in ('closed form', 'refined', 'placement')


def test_identity_and_none():
    s = design('none')
    assert s.amplitudes.tolist() == [1.0] and s.times.tolist() == [0.0]
    assert s.duration == 0.0 and s.zeros == () and s.spec == identity().spec
    assert set(SHAPER_NAMES) == {'none', 'zv', 'zvd', 'ei'}


# --------------------------------------------------------------------------
# ZV and ZVD^n: the zero on the pole, exact for any damping

@pytest.mark.parametrize('zeta', [0.0, 0.05, 0.2, 0.5, 0.9])
def test_zv_cancels_the_mode_exactly(zeta):
    s = zv(W4, zeta)
    assert len(s) == 2
    assert residual_vibration(s.amplitudes, s.times, W4, zeta) < 1e-15
    # half a damped period (eq. 8)
    assert s.duration == pytest.approx(math.pi / (W4 * math.sqrt(1 - zeta ** 2)), rel=1e-15)


@pytest.mark.parametrize('n', [1, 2, 3, 5])
@pytest.mark.parametrize('zeta', [0.0, 0.1, 0.3, 0.7])
def test_zvd_cancels_the_mode_and_its_first_n_derivatives(n, zeta):
    s = zvd(W4, zeta, derivatives=n)
    assert len(s) == n + 2
    assert s.zeros == (Zero(W4, zeta, n + 1),)
    scale = s.duration
    for k in range(n + 1):
        assert abs(moments(s, W4, zeta, k)) / scale ** k < 1e-13, k
    # ... and not the (n+1)-th: the zero has multiplicity n + 1 exactly
    assert abs(moments(s, W4, zeta, n + 1)) / scale ** (n + 1) > 1e-12
    # V is flat to order n + 1 at omega_n
    for d in (1e-3, -1e-3):
        v = residual_vibration(s.amplitudes, s.times, W4 * (1 + d), zeta)
        assert v < 10 * (abs(d) * math.pi) ** (n + 1)


@pytest.mark.parametrize('n', [0, 1, 2, 3])
@pytest.mark.parametrize('zeta', [0.0, 0.2])
def test_zv_zvd_equal_the_time_domain_solution(n, zeta):
    """
    Check ZV and ZVD against the numerical solution of the paper's eq. (2)-(6).

    The z-domain zero of multiplicity n+1 is the same shaper as solving
    the paper's eq. (2)-(6) numerically (scipy least squares).
    """
    ref = zvd_timedomain(zeta, n)
    assert ref.converged
    s = zv(1.0, zeta) if n == 0 else zvd(1.0, zeta, n)
    np.testing.assert_allclose(s.amplitudes, ref.amplitudes, atol=1e-9)
    np.testing.assert_allclose(s.times, ref.times, atol=1e-8)


def test_zv_amplitudes_are_the_papers_eq_10():
    zeta = 0.1
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    np.testing.assert_allclose(zv(W4, zeta).amplitudes, [1 / (1 + K), K / (1 + K)], rtol=1e-15)


# --------------------------------------------------------------------------
# undamped EI: the closed form

def eq15_ratio(vtol):
    """
    Return Delta omega / omega_n solving the paper's eq. (15) as printed.

    V = |1 - e^{j pi d}|^2 / (2 + 2 cos(pi d)).
    """
    def f(d):
        return abs(1 - np.exp(1j * math.pi * d)) ** 2 / (2 + 2 * math.cos(math.pi * d)) - vtol
    return brentq(f, 1e-9, 0.999, xtol=1e-15)


@pytest.mark.parametrize('vtol', [0.005, 0.05, 0.1, 0.3])
def test_one_hump_zeros_solve_the_papers_eq_15(vtol):
    r = ei_zero_ratios(vtol, 1)
    d = eq15_ratio(vtol)
    np.testing.assert_allclose(r, [1 - d, 1 + d], atol=1e-12)


def test_papers_eq_14():
    """
    Check the paper's eq. (14), printed to 4 decimals.

    eq. (14): H(z) = 0.2625 + 0.4750 z^-1 + 0.2625 z^-2 (V = 5 %, 4 Hz),
    printed to 4 decimals; the derived amplitudes are (1 + V)/4, (1 - V)/2.
    """
    s = ei(W4, 0.0, 0.05, 1)
    np.testing.assert_allclose(s.amplitudes, [1.05 / 4, 0.95 / 2, 1.05 / 4], atol=1e-15)
    np.testing.assert_allclose(s.amplitudes, [0.2625, 0.4750, 0.2625], atol=5e-5)
    np.testing.assert_allclose(s.times, [0, 0.125, 0.25], atol=1e-15)  # T = 1/8 s at 4 Hz


def test_papers_table_1_and_figures_9_to_11():
    """
    Check Table 1 and Fig. 9-11 of the paper against the zeros the design derives.

    Table 1 and the text around Fig. 9-11 (4 Hz), against the zeros the
    design derives, within the printed rounding.

    Two printed numbers do not follow from the paper's own construction:

    * the one-hump V = 10 % case (Fig. 8b/9) prints Delta omega/omega_n =
      0.3091 but zero frequencies 3.22 and 4.78 Hz.  The frequencies are
      right (Delta omega/omega_n = 0.1950, eq. 15); 0.3091 contradicts them
      (it would put the zeros at 2.76 and 5.24 Hz): it is the two-hump 5 %
      ratio (0.30908) printed in the wrong place.
    * Table 1 prints the two-hump ratio as 0.3088 and the text its zeros as
      2.765 and 5.235 Hz, consistent with each other (4 (1 -+ 0.3088)) but
      both 2.8e-4 (in ratio) off the equal-hump value 0.30908, whose zeros
      are 2.7637 and 5.2363 Hz; with 0.3088 the humps are unequal.
    """
    f = 4.0
    # one hump, 5 %: 0.14 -> 3.44, 4.56 Hz
    r1 = ei_zero_ratios(0.05, 1)
    assert 1 - r1[0] == pytest.approx(0.14, abs=5e-3)
    np.testing.assert_allclose(f * r1, [3.44, 4.56], atol=5e-3)
    # one hump, 10 %: 3.22, 4.78 Hz (right) -- and the printed 0.3091 (wrong)
    r10 = ei_zero_ratios(0.10, 1)
    np.testing.assert_allclose(f * r10, [3.22, 4.78], atol=5e-3)
    assert abs((1 - r10[0]) - 0.3091) > 0.1
    assert ei_zero_ratios(0.05, 2)[2] - 1 == pytest.approx(0.3091, abs=5e-5)
    # two humps, 5 %: zero at omega_n and at omega_n (1 -+ 0.3088)
    r2 = ei_zero_ratios(0.05, 2)
    assert r2[1] == pytest.approx(1.0, abs=1e-15)
    assert 1 - r2[0] == pytest.approx(0.3088, abs=5e-4)      # printed rounding exceeded ...
    assert abs((1 - r2[0]) - 0.3088) > 5e-5                  # ... by the paper's own error
    np.testing.assert_allclose(f * r2[[0, 2]], [2.765, 5.235], atol=1.5e-3)
    # zeros at the printed 0.3088 make humps of 4.985 %, not 5 %
    A, t = _undamped_train(np.array([1 - 0.3088, 1.0, 1 + 0.3088]), f)
    printed = Shaper(A, t, tuple(Zero(2 * math.pi * f * r) for r in (1 - 0.3088, 1.0, 1.3088)),
                     ())
    assert hump_maxima(printed, 2 * math.pi * f) == pytest.approx([0.04985] * 2, abs=5e-5)
    # three humps, 5 %: Delta omega/omega_n = 0.4376, k = 0.387, zeros at
    # 2.2496, 3.3226, 4.6774, 5.7504 Hz (the inner pair printed from rounded k)
    r3 = ei_zero_ratios(0.05, 3)
    d, k = 1 - r3[0], (1 - r3[1]) / (1 - r3[0])
    assert d == pytest.approx(0.4376, abs=5e-5)
    assert k == pytest.approx(0.387, abs=5e-4)
    np.testing.assert_allclose(f * r3, [2.2496, 3.3226, 4.6774, 5.7504], atol=5e-4)
    # and in each case every hump is the tolerance (Fig. 9-11)
    for vtol, humps in [(0.05, 1), (0.10, 1), (0.05, 2), (0.05, 3)]:
        s = ei(2 * math.pi * f, 0.0, vtol, humps)
        if humps == 1:
            v = residual_vibration(s.amplitudes, s.times, 2 * math.pi * f, 0.0)
            assert v == pytest.approx(vtol, abs=1e-12)
        np.testing.assert_allclose(hump_maxima(s, 2 * math.pi * f), vtol, atol=1e-9)


def _undamped_train(ratios, f):
    """
    Return the undamped half-period train with zeros at ``ratios``.

    Amplitudes and times of the undamped half-period train with zeros at
    ``ratios`` (a test-side polynomial product, for the Table 1 check).
    """
    A = np.real(np.poly(np.exp(1j * math.pi * ratios)))
    return A / A.sum(), np.arange(len(A)) / (2 * f)


@pytest.mark.parametrize('humps', [1, 2, 3, 4, 6])
@pytest.mark.parametrize('vtol', [0.005, 0.05, 0.2])
def test_undamped_ei_humps_all_equal_the_tolerance(humps, vtol):
    w = 7.3
    s = ei(w, 0.0, vtol, humps)
    assert len(s) == humps + 2 and len(s.zeros) == humps + 1
    for z in s.zeros:
        assert residual_vibration(s.amplitudes, s.times, z.omega, 0.0) < 1e-14
    peaks = hump_maxima(s, w)
    assert len(peaks) == humps
    np.testing.assert_allclose(peaks, vtol, atol=1e-9)
    # the designed hump locations are where those maxima are
    for r in ei_hump_ratios(vtol, humps):
        assert residual_vibration(s.amplitudes, s.times, r * w, 0.0) == pytest.approx(
            vtol, abs=1e-12)
    # odd hump count: a hump at omega_n; even: a zero there
    v_n = residual_vibration(s.amplitudes, s.times, w, 0.0)
    assert v_n == pytest.approx(vtol if humps % 2 else 0.0, abs=1e-12)
    # duration: one half period per impulse gap
    assert s.duration == pytest.approx((humps + 1) * math.pi / w, rel=1e-14)


@pytest.mark.parametrize('humps', [1, 2, pytest.param(3, marks=pytest.mark.slow),
                                   pytest.param(4, marks=pytest.mark.slow)])
@pytest.mark.parametrize('vtol', [0.01, 0.05, 0.1, 0.2])
def test_undamped_closed_form_equals_a_numeric_equal_ripple_solve(humps, vtol):
    """
    Check the undamped closed form against a numeric equal-ripple solve.

    Singhose's constraints solved numerically from a crude start (no
    z-domain and no Chebyshev): the same amplitudes, times and zeros.
    """
    ref = ei_timedomain(0.0, vtol, humps)
    assert ref.converged
    s = ei(1.0, 0.0, vtol, humps)
    np.testing.assert_allclose(s.amplitudes, ref.amplitudes, atol=1e-8)
    np.testing.assert_allclose(s.times, ref.times, atol=1e-7)
    np.testing.assert_allclose(ei_zero_ratios(vtol, humps), ref.zeros, atol=1e-8)
    np.testing.assert_allclose(ei_hump_ratios(vtol, humps), ref.humps, atol=1e-7)


# --------------------------------------------------------------------------
# several modes

@pytest.mark.parametrize('name, kw', [('zv', {}), ('zvd', {'derivatives': 2}),
                                      ('ei', {'humps': 2, 'vtol': 0.05})])
def test_several_modes_cancel_every_designed_zero(name, kw):
    omegas, zetas = [W4, 3.1 * W4, 0.45 * W4], [0.0, 0.05, 0.2]
    s = design_modes(name, omegas, zetas, **kw)
    parts = [design(name, w, z, **kw) for w, z in zip(omegas, zetas)]
    assert s.duration == pytest.approx(sum(p.duration for p in parts), rel=1e-12)
    assert s.modes == tuple(Mode(w, z) for w, z in zip(omegas, zetas))
    assert len(s.zeros) == sum(len(p.zeros) for p in parts)
    assert np.all(s.amplitudes >= 0) and s.amplitudes.sum() == pytest.approx(1, abs=1e-14)
    assert s.times[0] == 0 and np.all(np.diff(s.times) > 0)
    for z in s.zeros:
        assert residual_vibration(s.amplitudes, s.times, z.omega, z.zeta) < 1e-12
    # the product's V is the product of the parts' V (at any frequency)
    for w in (0.3 * W4, W4 * 1.1, 2.5 * W4):
        for zeta in (0.0, 0.05):
            prod = np.prod([residual_vibration(p.amplitudes, p.times, w, zeta) for p in parts])
            assert residual_vibration(s.amplitudes, s.times, w, zeta) == pytest.approx(
                prod, rel=1e-9, abs=1e-15)


def test_convolve_merges_coincident_impulses():
    a = zv(W4)
    s = convolve(a, a)       # ZV * ZV = ZVD: three impulses, not four
    np.testing.assert_allclose(s.amplitudes, zvd(W4).amplitudes, atol=1e-15)
    np.testing.assert_allclose(s.times, zvd(W4).times, atol=1e-15)
    assert s.method == 'product'


def test_design_modes_one_mode_and_broadcast_zeta():
    assert design_modes('zv', [W4]).spec == design('zv', W4).spec
    s = design_modes('zv', [W4, 2 * W4], 0.1)
    assert [m.zeta for m in s.modes] == [0.1, 0.1]


# --------------------------------------------------------------------------
# bad input

@pytest.mark.parametrize('kw, name', [
    ({'omega_n': 0.0}, 'omega_n'), ({'omega_n': -3.0}, 'omega_n'),
    ({'omega_n': math.inf}, 'omega_n'), ({'omega_n': math.nan}, 'omega_n'),
    ({'omega_n': 'fast'}, 'omega_n'),
    ({'zeta': -0.1}, 'zeta'), ({'zeta': 1.0}, 'zeta'), ({'zeta': math.nan}, 'zeta'),
    ({'vtol': 0.0}, 'vtol'), ({'vtol': 1.0}, 'vtol'), ({'vtol': -0.05}, 'vtol'),
    ({'vtol': math.nan}, 'vtol'),
    ({'humps': 0}, 'humps'), ({'humps': 1.5}, 'humps'), ({'humps': None}, 'humps'),
    ({'derivatives': 0}, 'derivatives'), ({'derivatives': -2}, 'derivatives'),
])
@pytest.mark.parametrize('shaper', ['zv', 'zvd', 'ei'])
def test_bad_parameters_raise_naming_parameter_and_range(shaper, kw, name):
    with pytest.raises(ValueError, match=name) as info:
        design(shaper, **kw)
    assert any(word in str(info.value) for word in ('> 0', 'must be a finite number in [',
                                                    'must be an integer in ['))


@pytest.mark.parametrize('call, name', [
    (lambda: zv(-1.0), 'omega_n'), (lambda: zvd(1.0, 0.0, 0), 'derivatives'),
    (lambda: ei(1.0, 1.5), 'zeta'), (lambda: ei(1.0, 0.0, 2.0), 'vtol'),
    (lambda: ei(1.0, 0.0, 0.05, 0), 'humps'),
])
def test_shaper_functions_validate_too(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_unknown_shaper_name():
    with pytest.raises(ValueError, match='shaper must be one of none, zv, zvd, ei'):
        design('zvdd')


def test_mode_lists_of_unequal_length():
    with pytest.raises(ValueError, match='zetas.*omegas'):
        design_modes('zv', [10.0, 20.0], [0.0])
    with pytest.raises(ValueError, match='omegas'):
        design_modes('zv', [])
    with pytest.raises(ValueError, match='omega_n'):
        design_modes('zv', [10.0, -1.0])
