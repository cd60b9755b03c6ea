# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""The mode map core: the file, its refusals, the interpolation, the scheduler; the pose plant."""
import math

import numpy as np
import pytest
import yaml

from zshaper_ros.core.mode_map import (Interpolator, load_map, MapError, Mode, ModeMap,
                                       parse_map, PoseScheduler, relative_change, save_map)
from zshaper_ros.core.plant import pose_stiffness, SpringParams, TwoMassPlant

EXAMPLE = """
joints: [shoulder_lift, elbow]        # the joints the modes depend on, in this order
points:
  - pose: [0.0, 0.0]                  # one value per joint
    modes:                            # the same number of modes at every point, lowest first
      - {frequency_hz: 4.0, zeta: 0.02}
      - {frequency_hz: 11.0, zeta: 0.01}
  - pose: [0.0, 1.0]
    modes:
      - {frequency_hz: 4.6, zeta: 0.025}
      - {frequency_hz: 12.0, zeta: 0.012}
"""


def random_map(rng, n_points, dim, n_modes=2):
    poses = rng.uniform(-1.0, 1.0, (n_points, dim))
    points = []
    for x in poses:
        f = np.sort(rng.uniform(2.0, 20.0, n_modes))
        z = rng.uniform(0.0, 0.2, n_modes)
        points.append({'pose': x.tolist(),
                       'modes': [{'frequency_hz': float(a), 'zeta': float(b)}
                                 for a, b in zip(f, z)]})
    return parse_map({'joints': [f'j{i}' for i in range(dim)], 'points': points})


def table(m):
    """Poses (P x d) and the values [omega..., zeta...] (P x 2M) of a map."""
    x = np.array([p.pose for p in m.points])
    v = np.array([[md.omega_n for md in p.modes] + [md.zeta for md in p.modes]
                  for p in m.points])
    return x, v


def values(lookup):
    return np.concatenate((lookup.omega_n, lookup.zeta))


# -- the file ---------------------------------------------------------------------

def test_the_documented_layout_loads_and_round_trips(tmp_path):
    m = parse_map(yaml.safe_load(EXAMPLE))
    assert m.joints == ('shoulder_lift', 'elbow') and m.n_modes == 2
    assert m.points[1].modes[0] == Mode(4.6, 0.025)
    m.points[0].extra['identified_by'] = 'zshaper identify'
    m.points[0] = m.points[0].__class__(m.points[0].pose, (
        Mode(4.0, 0.02, 0.01, 0.001), m.points[0].modes[1]), m.points[0].extra)
    path = tmp_path / 'map.yaml'
    save_map(m, str(path))
    again = load_map(str(path))
    assert again.as_dict() == m.as_dict()
    text = path.read_text()
    assert '- {frequency_hz: 4.6, zeta: 0.025}' in text      # the documented flow style
    assert 'pose: [0.0, 1.0]' in text and 'joints: [shoulder_lift, elbow]' in text
    assert again.points[0].extra == {'identified_by': 'zshaper identify'}


def _point(pose, *freqs, zeta=0.01):
    return {'pose': list(pose), 'modes': [{'frequency_hz': f, 'zeta': zeta} for f in freqs]}


@pytest.mark.parametrize('doc, words', [
    ({'joints': ['a'], 'points': [_point([0.0], float('nan'))]}, 'point 1 mode 1 frequency_hz'),
    ({'joints': ['a'], 'points': [_point([0.0], -4.0)]}, 'point 1 mode 1 frequency_hz'),
    ({'joints': ['a'], 'points': [_point([0.0], 4.0, zeta=-0.1)]}, 'point 1 mode 1 zeta'),
    ({'joints': ['a'], 'points': [_point([0.0], 4.0), _point([float('nan')], 5.0)]},
     'point 2 pose[0]'),
    ({'joints': ['a'], 'points': [_point([0.0], 4.0), _point([1.0], 5.0, 9.0)]},
     'point 2: 2 mode(s), point 1 has 1'),
    ({'joints': ['a', 'b'], 'points': [_point([0.0, 1.0], 4.0), _point([0.0, 1.0], 5.0)]},
     'points 1 and 2 have the same pose'),
    ({'joints': ['a', 'b'], 'points': [_point([0.0], 4.0)]},
     'point 1: pose has 1 value(s), the map has 2'),
    ({'joints': ['a'], 'points': [_point([0.0], 9.0, 4.0)]}, 'lowest first'),
    ({'joints': ['a', 'a'], 'points': [_point([0.0, 0.0], 4.0)]}, 'joints must differ'),
    ({'joints': ['a'], 'points': []}, 'points must be a non-empty list'),
    ({'joints': ['a'], 'points': [{'pose': [0.0], 'modes': [{'zeta': 0.1}]}]}, 'frequency_hz'),
    ({'joints': ['a'], 'points': [_point(['x'], 4.0)]}, 'must be a number'),
])
def test_bad_maps_are_refused_with_one_line(tmp_path, doc, words):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MapError) as e:
        load_map(str(path))
    msg = str(e.value)
    assert words in msg and '\n' not in msg and msg.startswith(f'map {path}: ')


def test_unreadable_maps_are_one_line(tmp_path):
    for text in ('joints: [a\npoints: {', '- 1\n- 2\n'):
        path = tmp_path / 'x.yaml'
        path.write_text(text)
        with pytest.raises(MapError) as e:
            load_map(str(path))
        assert '\n' not in str(e.value)
    with pytest.raises(MapError, match='No such file'):
        load_map(str(tmp_path / 'missing.yaml'))


def test_add_point_adds_replaces_and_refuses_without_change():
    m = ModeMap(['a', 'b'])
    assert m.add_point([0.0, 0.0], [Mode(4.0, 0.01)]) == ('added', 0)
    assert m.add_point([1.0, 0.0], [Mode(5.0, 0.01)]) == ('added', 1)
    assert m.add_point([1.0005, 0.0], [Mode(5.5, 0.02)], tolerance=1e-3) == ('replaced', 1)
    assert m.points[1].modes == (Mode(5.5, 0.02),) and m.points[1].pose == (1.0005, 0.0)
    assert m.add_point([1.0005, 0.0], [Mode(5.5, 0.02)], tolerance=0.0) == ('replaced', 1)
    before = m.as_dict()
    with pytest.raises(MapError, match=r'2 mode\(s\) identified, the map has 1'):
        m.add_point([2.0, 0.0], [Mode(5.0, 0.01), Mode(9.0, 0.01)])
    with pytest.raises(MapError, match='not the map'):
        m.add_point([2.0, 0.0], [Mode(5.0, 0.01)], joints=['b', 'a'])
    with pytest.raises(MapError, match='pose has 1 value'):
        m.add_point([2.0], [Mode(5.0, 0.01)])
    with pytest.raises(MapError, match='frequency_hz must be finite'):
        m.add_point([2.0, 0.0], [Mode(float('nan'), 0.01)])
    assert m.as_dict() == before


# -- interpolation ------------------------------------------------------------------

@pytest.mark.parametrize('dim', [1, 2, 3])
def test_exact_at_every_point(dim):
    m = random_map(np.random.default_rng(dim), 12, dim)
    it = Interpolator(m)
    x, v = table(m)
    for xi, vi in zip(x, v):
        got = it(xi)
        assert got.inside and np.array_equal(values(got), vi)


def test_one_joint_is_piecewise_linear():
    rng = np.random.default_rng(7)
    m = random_map(rng, 9, 1, n_modes=3)
    it = Interpolator(m)
    x, v = table(m)
    order = np.argsort(x[:, 0])
    xs, vs = x[order, 0], v[order]
    for q in rng.uniform(xs[0], xs[-1], 200):
        want = [np.interp(q, xs, vs[:, c]) for c in range(vs.shape[1])]
        got = it([q])
        assert got.inside
        np.testing.assert_allclose(values(got), want, rtol=1e-12)
    for q in (xs[0] - 0.5, xs[-1] + 0.5):    # outside: the nearest end's modes
        got = it([q])
        assert not got.inside
        np.testing.assert_array_equal(values(got), vs[0] if q < xs[0] else vs[-1])


def _barycentric_reference(x, simplices, poses, vals, q):
    """Linear interpolation on the given simplices, solved from scratch."""
    for s in simplices:
        A = np.vstack((poses[s].T, np.ones(len(s))))
        w = np.linalg.solve(A, np.append(q, 1.0))
        if np.all(w >= -1e-12):
            return w @ vals[s]
    return None


@pytest.mark.parametrize('dim', [2, 3])
def test_two_or_more_joints_are_linear_on_the_delaunay_triangulation(dim):
    rng = np.random.default_rng(10 + dim)
    m = random_map(rng, 20, dim)
    it = Interpolator(m)
    x, v = table(m)
    inside = 0
    for q in rng.uniform(-1.0, 1.0, (300, dim)):
        got = it(q)
        ref = _barycentric_reference(q, it.triangulation.simplices, x, v, q)
        if ref is None:      # outside the hull: the nearest point
            assert not got.inside
            i = np.argmin(np.sum((x - q) ** 2, axis=1))
            np.testing.assert_array_equal(values(got), v[i])
            assert got.nearest == i
        else:
            inside += 1
            assert got.inside
            np.testing.assert_allclose(values(got), ref, rtol=1e-10)
    assert inside > 50


def test_affine_modes_are_reproduced_exactly_inside():
    """Linear interpolation on any triangulation reproduces an affine field."""
    rng = np.random.default_rng(3)
    poses = rng.uniform(0.0, 1.0, (15, 2))
    points = [{'pose': p.tolist(), 'modes': [
        {'frequency_hz': 4.0 + 2.0 * p[0] - 0.5 * p[1], 'zeta': 0.02 + 0.01 * p[1]}]}
        for p in poses]
    it = Interpolator(parse_map({'joints': ['a', 'b'], 'points': points}))
    for q in rng.uniform(0.0, 1.0, (100, 2)):
        got = it(q)
        if got.inside:
            assert got.omega_n[0] == pytest.approx(2 * math.pi * (4 + 2 * q[0] - 0.5 * q[1]),
                                                   rel=1e-12)
            assert got.zeta[0] == pytest.approx(0.02 + 0.01 * q[1], rel=1e-12)


def test_points_in_one_line_of_two_joints_take_the_nearest():
    points = [_point([0, 0], 4.0), _point([1, 1], 5.0), _point([2, 2], 6.0)]
    m = parse_map({'joints': ['a', 'b'], 'points': points})
    got = Interpolator(m)([0.9, 1.2])
    assert not got.inside and got.nearest == 1


# -- the node's decisions ---------------------------------------------------------------

def test_scheduler_finds_the_joints_by_name_and_refuses_what_lacks_them():
    m = parse_map(yaml.safe_load(EXAMPLE))
    s = PoseScheduler(m)
    pose, why = s.pose_of(['wrist', 'elbow', 'shoulder_lift'], [9.0, 0.25, -0.5])
    assert why == '' and pose.tolist() == [-0.5, 0.25]
    pose, why = s.pose_of(['wrist', 'elbow'], [9.0, 0.25])
    assert pose is None and 'shoulder_lift' in why
    pose, why = s.pose_of(['shoulder_lift', 'elbow'], [float('nan'), 0.0])
    assert pose is None and 'non-finite' in why
    pose, why = s.pose_of(['shoulder_lift', 'elbow'], [0.0])
    assert pose is None and 'positions' in why
    renamed = PoseScheduler(m, ['arm/shoulder', 'arm/elbow'])
    assert renamed.pose_of(['arm/elbow', 'arm/shoulder'], [1.0, 2.0])[0].tolist() == [2.0, 1.0]
    with pytest.raises(MapError, match='pose_joints names 1'):
        PoseScheduler(m, ['x'])


def test_scheduler_rate_limit_and_min_change():
    m = parse_map({'joints': ['a'], 'points': [_point([0.0], 4.0), _point([1.0], 8.0)]})
    s = PoseScheduler(m, max_rate_hz=10.0, min_change=0.01)
    first = s.update(np.array([0.0]), 0.0)
    assert first == pytest.approx([2 * math.pi * 4.0, 0.01])
    assert s.update(np.array([0.5]), 0.05) is None          # too soon: held back
    assert s.flush(0.08) is None and s.pending is not None
    late = s.flush(0.1)                                       # due: the held pose
    assert late == pytest.approx([2 * math.pi * 6.0, 0.01]) and s.pending is None
    # 6 Hz -> 6.02 Hz is 0.33 %: below min_change, not published again
    assert s.update(np.array([0.505]), 0.3) is None
    assert s.update(np.array([0.54]), 0.5) == pytest.approx([2 * math.pi * 6.16, 0.01])
    assert relative_change([1.0, 0.0], [1.0, 0.0]) == 0.0
    assert relative_change([1.0, 1e-9], [1.0, 0.0]) == math.inf


# -- the plant's mode that moves with the pose ------------------------------------------

def test_pose_stiffness_plant_is_the_fixed_spring_of_its_position():
    slope, k0, x = 790.0, 632.0, np.array([0.2, 0.9])
    moving = TwoMassPlant(SpringParams(1.0, k0, 0.3))
    moving.stiffness_slope = slope
    moving.reset([0.0, 0.0])
    pos, _ = moving.simulate(np.tile(x, (400, 1)), 1 / 500)
    for c in range(2):
        fixed = TwoMassPlant(SpringParams(1.0, k0 + slope * x[c], 0.3))
        fixed.reset([0.0])
        ref, _ = fixed.simulate(np.full(400, x[c]), 1 / 500)
        np.testing.assert_allclose(pos[:, c], ref, rtol=0, atol=1e-12)
    assert pose_stiffness(SpringParams(1.0, k0), -1e6, [1.0]) == pytest.approx([0.01 * k0])


@pytest.mark.ros
def test_mode_map_benchmark_reports_the_nodes_own_work():
    from benchmarks.bench_mode_map import callback_cost
    r = callback_cost(200)
    assert r['messages'] == 200 and r['published'] >= 1
    assert r['us_per_message'] > 0 and r['us_per_evaluation'] > 0
    assert r['percent_at_500hz'] == pytest.approx(
        1e-4 * (500 * r['us_per_message'] + 50 * r['us_per_evaluation']))
