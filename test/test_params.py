# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The parameter tables as data.

One source for every range, used by the design core's own checks and by the planner; the
pure modules import no ROS client library.
"""
import math
import subprocess
import sys

import pytest
from zshaper_ros.core import limits
from zshaper_ros.core.design import design
from zshaper_ros.core.params import (DESIGN_PARAMETERS, PLANT, SHAPER, SHAPER_DEFAULTS,
                                     table_by_name)
from zshaper_ros.core.plan import plan_design
from zshaper_ros.core.plant import check_parameter, SpringParams

BY_NAME = table_by_name(SHAPER)


def _outside(lo, hi):
    """Values just outside an inclusive range."""
    return [lo - max(abs(lo), 1.0) * 1e-9, hi + max(abs(hi), 1.0) * 1e-9]


@pytest.mark.parametrize('name', ['omega_n', 'zeta', 'vtol'])
def test_design_core_and_table_accept_the_same_double_range(name):
    p = BY_NAME[name]
    lo, hi = p.limits
    for edge in (lo, hi):
        design('ei', **{name: edge})                  # the core takes both edges
        assert p.check(edge) == edge
    for bad in _outside(lo, hi):
        with pytest.raises(ValueError, match=name):
            design('ei', **{name: bad})
        with pytest.raises(ValueError, match=name):
            p.check(bad)


@pytest.mark.parametrize('name', ['humps', 'derivatives'])
def test_design_core_and_table_accept_the_same_count_range(name):
    p = BY_NAME[name]
    lo, hi = p.limits
    for edge in (lo, hi):
        design('ei' if name == 'humps' else 'zvd', omega_n=100.0, **{name: edge})
    for bad in (lo - 1, hi + 1):
        with pytest.raises(ValueError, match=name):
            design('ei' if name == 'humps' else 'zvd', **{name: bad})
        with pytest.raises(ValueError, match=name):
            p.check(bad)


def test_the_ranges_are_the_limits():
    assert BY_NAME['omega_n'].limits == limits.OMEGA_N == BY_NAME['extra_omega_n'].limits
    assert BY_NAME['zeta'].limits == limits.ZETA == BY_NAME['extra_zeta'].limits
    assert BY_NAME['rate_hz'].limits == limits.RATE_HZ == table_by_name(PLANT)['rate_hz'].limits
    for p in PLANT:
        if p.name in ('mass', 'stiffness', 'damping', 'rate_hz'):
            lo, hi = p.limits
            assert check_parameter(p.name, lo) == lo and check_parameter(p.name, hi) == hi
            for bad in _outside(lo, hi):
                with pytest.raises(ValueError, match=p.name):
                    check_parameter(p.name, bad)


def test_check_takes_an_integer_for_a_double_and_refuses_other_types():
    assert BY_NAME['omega_n'].check(30) == 30.0 and isinstance(BY_NAME['omega_n'].check(30), float)
    assert BY_NAME['extra_omega_n'].check([30, 40]) == [30.0, 40.0]
    for name, bad in (('omega_n', 'fast'), ('omega_n', True), ('humps', 2.5), ('humps', False),
                      ('enabled', 1), ('shaper', 'magic'), ('extra_zeta', [0.5, 2.0]),
                      ('omega_n', math.nan)):
        with pytest.raises(ValueError, match=name):
            BY_NAME[name].check(bad)


def test_planner_validates_with_the_table():
    plan = plan_design(SHAPER_DEFAULTS)
    assert set(plan.config) == set(DESIGN_PARAMETERS)
    assert plan.config['omega_n'] == SHAPER_DEFAULTS['omega_n']
    with pytest.raises(ValueError, match='zeta must be a finite number in'):
        plan_design(dict(SHAPER_DEFAULTS, zeta=limits.ZETA[1] + 0.001))
    with pytest.raises(ValueError, match='missing design parameters: rate_hz'):
        plan_design({k: v for k, v in SHAPER_DEFAULTS.items() if k != 'rate_hz'})
    assert plan_design(dict(SHAPER_DEFAULTS, humps=3)).config['humps'] == 3
    SpringParams()   # the plant's defaults are valid too


def test_demo_defaults_are_the_nodes():
    from zshaper_ros.cli.demo import DemoConfig
    from zshaper_ros.core.params import PLANT_DEFAULTS
    d = DemoConfig()
    assert {k: v for k, v in d.shaper_params().items() if k != 'enabled'} == {
        k: SHAPER_DEFAULTS[k] for k in ('shaper', 'omega_n', 'zeta', 'vtol', 'humps',
                                        'derivatives', 'rate_hz')}
    assert (d.mass, d.damping) == (PLANT_DEFAULTS['mass'], PLANT_DEFAULTS['damping'])


def test_pure_modules_import_no_ros_client_library():
    code = ('import sys; import zshaper_ros.core.limits, zshaper_ros.core.params, '
            'zshaper_ros.core.plan, zshaper_ros.core.schedule, zshaper_ros.ros.messages, '
            'zshaper_ros.core.stream, zshaper_ros.cli.main; '
            "bad = [m for m in ('rclpy', 'matplotlib') if m in sys.modules]; "
            'print(bad); sys.exit(1 if bad else 0)')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
