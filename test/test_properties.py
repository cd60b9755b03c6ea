# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Properties of every design over random modes and parameters (hypothesis).

For any omega_n, zeta, tolerance and hump / derivative count: amplitudes are
nonnegative and sum to one (unity DC gain), the train is causal, the residual
vibration is nil at every zero the shaper reports, and the mode's step
response to the shaped step (simulated from first principles in
``mode_response``) does not overshoot the target by more than the residual
vibration the design allows -- not at all for ZV and ZVD.
"""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
from mode_response import step_peak, step_response
import numpy as np
import pytest
from zshaper_ros.core.analysis import residual_vibration
from zshaper_ros.core.design import design, design_modes, ei
from zshaper_ros.core.realize import RateTooLowError, realize

omega_n = st.floats(0.5, 5000.0).map(float)   # times 0.2 ... 5 stays in range
zeta_any = st.floats(0.0, 0.95)
zeta_ei = st.floats(0.0, 0.3)
vtol = st.floats(0.005, 0.3)
humps = st.integers(1, 5)
derivs = st.integers(1, 5)


@st.composite
def designs(draw, zeta=zeta_any, max_humps=5):
    name = draw(st.sampled_from(['zv', 'zvd', 'ei']))
    kw = {'omega_n': draw(omega_n), 'zeta': draw(zeta), 'vtol': draw(vtol),
          'humps': draw(st.integers(1, max_humps)), 'derivatives': draw(derivs)}
    return name, kw, design(name, **kw)


def check_valid(s, vtol_=None):
    A, t = s.amplitudes, s.times
    assert np.all(np.isfinite(A)) and np.all(np.isfinite(t))
    assert np.all(A >= 0.0)
    assert A.sum() == pytest.approx(1.0, abs=1e-12)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0.0)
    assert s.duration == t[-1] > 0.0
    for z in s.zeros:
        assert residual_vibration(A, t, z.omega, z.zeta) < 1e-10
    # unity DC gain: a very slow mode sees the whole step
    for m in s.modes:
        assert residual_vibration(A, t, 1e-12 * m.omega_n, m.zeta) == pytest.approx(1, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(designs())
def test_every_design_is_a_valid_shaper(case):
    name, kw, s = case
    check_valid(s)
    w, z = kw['omega_n'], kw['zeta']
    v_n = residual_vibration(s.amplitudes, s.times, w, z)
    if name == 'ei':
        assert v_n <= kw['vtol'] * (1 + 1e-9)
        assert len(s) == kw['humps'] + 2
    else:
        assert v_n < 1e-12
        assert len(s) == (2 if name == 'zv' else kw['derivatives'] + 2)


@settings(max_examples=80, deadline=None)
@given(designs(), st.floats(0.2, 5.0), zeta_any)
def test_several_modes_remain_valid(case, ratio, zeta2):
    name, kw, s1 = case
    w2 = kw['omega_n'] * ratio
    s = design_modes(name, [kw['omega_n'], w2], [kw['zeta'], zeta2],
                     **{k: kw[k] for k in ('vtol', 'humps', 'derivatives')})
    check_valid(s)
    assert len(s.zeros) == len(s1.zeros) + len(design(name, w2, zeta2, kw['vtol'],
                                                      kw['humps'], kw['derivatives']).zeros)


@settings(max_examples=120, deadline=None)
@given(st.sampled_from(['zv', 'zvd']), st.floats(1.0, 100.0), zeta_any, derivs)
def test_zv_zvd_shaped_step_never_overshoots(name, w, zeta, n):
    s = design(name, w, zeta, derivatives=n)
    assert step_peak(s.amplitudes, s.times, w, zeta) <= 1.0 + 1e-9
    # and it settles on the target once the shaper is done
    t_after = s.duration + np.linspace(0.0, 10.0 / w, 50)
    np.testing.assert_allclose(step_response(s.amplitudes, s.times, w, zeta, t_after), 1.0,
                               atol=1e-9)


@settings(max_examples=120, deadline=None)
@given(st.floats(1.0, 100.0), zeta_ei, vtol, st.integers(1, 4))
def test_ei_shaped_step_overshoots_at_most_its_residual_vibration(w, zeta, v, h):
    """
    Check that an EI-shaped step overshoots at most by its residual vibration.

    After the last impulse the mode swings about the target with the
    residual amplitude V(omega_n) (relative to an unshaped step, whose swing
    starts at 1 / sqrt(1 - zeta^2)); before it the step never reaches past.
    """
    s = ei(w, zeta, v, h)
    residual = residual_vibration(s.amplitudes, s.times, w, zeta)
    bound = 1.0 + residual / math.sqrt(1 - zeta ** 2) + 1e-9
    assert step_peak(s.amplitudes, s.times, w, zeta) <= bound
    # much less than the unshaped step's overshoot
    if zeta < 0.3:
        assert bound - 1 < math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))


def test_heavily_damped_placement_overshoots_during_the_shaping():
    """
    Show that a heavily damped placement overshoots during the shaping.

    Outside the EI domain claimed above: where the exact EI no longer
    exists and the design falls back to the placement, with a large
    tolerance and heavy damping (here 3 humps, V = 30 %, zeta = 0.5), the
    step overshoots during the shaping, although V(omega_n) is tiny.  It
    still overshoots far less than the unshaped step.
    """
    w, zeta = 10.0, 0.5
    s = ei(w, zeta, 0.3, 3)
    assert s.method == 'placement'
    peak = step_peak(s.amplitudes, s.times, w, zeta)
    residual = residual_vibration(s.amplitudes, s.times, w, zeta)
    assert peak - 1 > residual / math.sqrt(1 - zeta ** 2) + 1e-4
    unshaped = step_peak([1.0], [0.0], w, zeta)
    assert unshaped - 1 == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)),
                                         abs=1e-9)
    assert peak - 1 < 0.1 * (unshaped - 1)


@settings(max_examples=150, deadline=None)
@given(designs(zeta=zeta_ei, max_humps=4), st.floats(8.0, 120.0))
def test_shaped_step_command_never_overshoots_its_target(case, ratio):
    """
    Check that a shaped step command never overshoots its target.

    The shaped command itself -- impulses or the controller-rate taps the
    node applies -- rises monotonically from 0 to the target and never passes
    it: every amplitude and tap is nonnegative and they sum to one.
    """
    name, kw, s = case
    for command in (np.cumsum(s.amplitudes), None):
        if command is None:
            try:
                taps = realize(s, ratio * kw['omega_n'] / (2 * math.pi))
            except RateTooLowError:
                continue
            command = np.cumsum(taps.taps)
        assert np.all(np.diff(command) >= -1e-15)
        assert command.max() <= 1.0 + 1e-12
        assert command[-1] == pytest.approx(1.0, abs=1e-12)
