# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Mode maps: the modes identified at a few poses, and the modes between them (pure, no ROS).

:class:`ModeMap` is the map file (YAML, ``{joints: [...], points: [{pose: [...],
modes: [{frequency_hz, zeta}, ...]}, ...]}``): :func:`load_map` validates it
(one-line :class:`MapError`), :meth:`ModeMap.add_point` adds or replaces a
point, :func:`save_map` writes it in the same layout.  :class:`Interpolator`
gives the modes at any pose: exact at the points, piecewise linear for one
joint, linear on the Delaunay triangulation of the poses for more, the
nearest point's modes (flagged outside) beyond the points' hull.
:class:`PoseScheduler` is what the ``mode_map_node`` does per ``joint_states``
message.  Design notes: doc/design.md, section "Mode maps"; the user's
guide: doc/mode_map.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
import tempfile
from typing import Any, Optional, Sequence

import numpy as np
from scipy.spatial import Delaunay, QhullError
import yaml

from . import limits
from .params import Param

__all__ = ['MapError', 'Mode', 'MapPoint', 'ModeMap', 'load_map', 'save_map', 'parse_map',
           'Interpolator', 'Lookup', 'PoseScheduler', 'MODE_MAP', 'relative_change']


class MapError(ValueError):
    """A map (or a point for it) refused: the reason in one line."""


#: the modes' frequencies (Hz) the shaper node takes
FREQUENCY_HZ = (limits.OMEGA_N[0] / (2.0 * math.pi), limits.OMEGA_N[1] / (2.0 * math.pi))


def _number(where: str, value, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise MapError(f'{where} must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise MapError(f'{where} must be finite, got {value!r}')
    if not lo <= v <= hi:
        raise MapError(f'{where} must be in [{lo:g}, {hi:g}], got {value!r}')
    return v


@dataclass(frozen=True)
class Mode:
    """One mode at a point: frequency (Hz), damping ratio, optional standard deviations."""

    frequency_hz: float
    zeta: float
    frequency_std_hz: Optional[float] = None
    zeta_std: Optional[float] = None

    @property
    def omega_n(self) -> float:
        """Return the natural frequency in rad/s."""
        return 2.0 * math.pi * self.frequency_hz

    @classmethod
    def parse(cls, data, where: str) -> 'Mode':
        """Return the mode a map entry describes (MapError naming ``where``)."""
        if not isinstance(data, dict):
            raise MapError(f'{where} must be a mapping {{frequency_hz, zeta}}, got {data!r}')
        for key in ('frequency_hz', 'zeta'):
            if key not in data:
                raise MapError(f'{where} has no {key}')
        f = _number(f'{where} frequency_hz', data['frequency_hz'], *FREQUENCY_HZ)
        z = _number(f'{where} zeta', data['zeta'], *limits.ZETA)
        std = [None if data.get(k) is None else _number(f'{where} {k}', data[k], 0.0)
               for k in ('frequency_std_hz', 'zeta_std')]
        return cls(f, z, *std)

    def as_dict(self) -> dict:
        """Return the map file's entry of this mode."""
        d = {'frequency_hz': float(self.frequency_hz), 'zeta': float(self.zeta)}
        if self.frequency_std_hz is not None:
            d['frequency_std_hz'] = float(self.frequency_std_hz)
        if self.zeta_std is not None:
            d['zeta_std'] = float(self.zeta_std)
        return d


@dataclass
class MapPoint:
    """A pose (one value per joint) and its modes, lowest first; ``extra``: other keys kept."""

    pose: tuple[float, ...]
    modes: tuple[Mode, ...]
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Return the map file's entry of this point."""
        return {'pose': [float(v) for v in self.pose],
                'modes': [m.as_dict() for m in self.modes], **self.extra}


def _parse_point(data, i: int, n_joints: int) -> MapPoint:
    where = f'point {i + 1}'
    if not isinstance(data, dict):
        raise MapError(f'{where} must be a mapping {{pose, modes}}, got {data!r}')
    if 'pose' not in data or 'modes' not in data:
        raise MapError(f'{where} needs pose and modes')
    pose = data['pose']
    if not isinstance(pose, (list, tuple)):
        raise MapError(f'{where}: pose must be a list, got {pose!r}')
    if len(pose) != n_joints:
        raise MapError(f'{where}: pose has {len(pose)} value(s), the map has {n_joints} '
                       f'joint(s)')
    values = tuple(_number(f'{where} pose[{j}]', v) for j, v in enumerate(pose))
    modes = data['modes']
    if not isinstance(modes, (list, tuple)) or not modes:
        raise MapError(f'{where}: modes must be a non-empty list')
    parsed = tuple(Mode.parse(m, f'{where} mode {k + 1}') for k, m in enumerate(modes))
    freqs = [m.frequency_hz for m in parsed]
    if any(b < a for a, b in zip(freqs, freqs[1:])):
        raise MapError(f'{where}: modes must be listed lowest first, got {freqs} Hz')
    extra = {k: v for k, v in data.items() if k not in ('pose', 'modes')}
    return MapPoint(values, parsed, extra)


class ModeMap:
    """The joints the modes depend on and the points identified (see the module docstring)."""

    def __init__(self, joints: Sequence[str], points: Sequence[MapPoint] = ()):
        self.joints = tuple(joints)
        self.points = list(points)
        self.validate(allow_empty=True)

    @property
    def n_modes(self) -> Optional[int]:
        """Return the number of modes at every point (None without points)."""
        return len(self.points[0].modes) if self.points else None

    def validate(self, allow_empty: bool = False) -> None:
        """Check joints and points as a whole (MapError with the reason)."""
        if not self.joints:
            raise MapError('joints must name at least one joint')
        for j in self.joints:
            if not isinstance(j, str) or not j:
                raise MapError(f'joints must be non-empty strings, got {j!r}')
        if len(set(self.joints)) != len(self.joints):
            raise MapError(f'joints must differ, got {list(self.joints)}')
        if not self.points and not allow_empty:
            raise MapError('the map has no points')
        seen = {}
        for i, p in enumerate(self.points):
            if len(p.pose) != len(self.joints):
                raise MapError(f'point {i + 1}: pose has {len(p.pose)} value(s), the map '
                               f'has {len(self.joints)} joint(s)')
            if len(p.modes) != self.n_modes:
                raise MapError(f'point {i + 1}: {len(p.modes)} mode(s), point 1 has '
                               f'{self.n_modes}: every point needs the same number')
            if p.pose in seen:
                raise MapError(f'points {seen[p.pose] + 1} and {i + 1} have the same pose '
                               f'{list(p.pose)}')
            seen[p.pose] = i

    def add_point(self, pose: Sequence[float], modes: Sequence[Mode],
                  tolerance: float = 0.0, joints: Optional[Sequence[str]] = None,
                  extra: Optional[dict] = None) -> tuple[str, int]:
        """
        Add a point, or replace the one within ``tolerance`` (in every joint) of ``pose``.

        Returns ``('added' | 'replaced', index)``.  MapError (nothing
        changed) for joints other than the map's, a pose of the wrong length,
        or a mode count other than the map's.
        """
        if joints is not None and tuple(joints) != self.joints:
            raise MapError(f"the pose joints {list(joints)} are not the map's "
                           f'{list(self.joints)}')
        point = _parse_point({'pose': [float(v) for v in pose],
                              'modes': [m.as_dict() for m in modes], **(extra or {})},
                             len(self.points), len(self.joints))
        if self.n_modes is not None and len(point.modes) != self.n_modes:
            raise MapError(f'{len(point.modes)} mode(s) identified, the map has '
                           f'{self.n_modes} at every point')
        x = np.array(point.pose)
        for i, p in enumerate(self.points):
            if np.max(np.abs(np.array(p.pose) - x)) <= tolerance:
                self.points[i] = point
                return 'replaced', i
        self.points.append(point)
        return 'added', len(self.points) - 1

    def as_dict(self) -> dict:
        """Return the map in the file's layout."""
        return {'joints': list(self.joints), 'points': [p.as_dict() for p in self.points]}

    def dumps(self) -> str:
        """Return the map as YAML text in the file's layout."""
        return yaml.safe_dump(self.as_dict(), default_flow_style=None, sort_keys=False)


def parse_map(data: Any) -> ModeMap:
    """Return the map ``data`` (a YAML document's content) describes (MapError if bad)."""
    if not isinstance(data, dict):
        raise MapError('a map is a mapping {joints: [...], points: [...]}')
    joints = data.get('joints')
    if not isinstance(joints, (list, tuple)):
        raise MapError(f'joints must be a list of joint names, got {joints!r}')
    points = data.get('points')
    if not isinstance(points, (list, tuple)) or not points:
        raise MapError('points must be a non-empty list')
    m = ModeMap(joints, [_parse_point(p, i, len(joints)) for i, p in enumerate(points)])
    m.validate()
    return m


def load_map(path: str) -> ModeMap:
    """Read and validate the map file ``path`` (MapError naming the file and the reason)."""
    try:
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
        return parse_map(data)
    except MapError as e:
        raise MapError(f'map {path}: {e}') from None
    except (OSError, yaml.YAMLError) as e:
        raise MapError(f"map {path}: {' '.join(str(e).split())}") from None


def save_map(mode_map: ModeMap, path: str) -> None:
    """Write the map to ``path`` atomically (a whole file or the old one, never half)."""
    mode_map.validate()
    text = mode_map.dumps()
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix='.mode_map.', suffix='.yaml', dir=folder)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------
# interpolation

@dataclass(frozen=True)
class Lookup:
    """
    The modes at a pose: ``omega_n`` (rad/s) and ``zeta``, one each per mode.

    ``inside``: the pose is in the points' hull (else the modes are the
    point ``nearest``'s).
    """

    omega_n: np.ndarray
    zeta: np.ndarray
    inside: bool
    nearest: Optional[int] = None

    def data(self) -> list[float]:
        """Return the ``modes`` message's data: ``[omega_1, zeta_1, omega_2, ...]``."""
        out = np.empty(2 * len(self.omega_n))
        out[0::2], out[1::2] = self.omega_n, self.zeta
        return out.tolist()


class Interpolator:
    """
    The modes at any pose of a :class:`ModeMap` (see the module docstring).

    The Delaunay triangulation of two or more joints needs points spanning
    every joint (at least joints + 1 not in one hyperplane); without it every
    pose is outside and takes the nearest point's modes.
    """

    def __init__(self, mode_map: ModeMap):
        mode_map.validate()
        self.dim = len(mode_map.joints)
        self.poses = np.array([p.pose for p in mode_map.points], dtype=float)
        self.omega = np.array([[m.omega_n for m in p.modes] for p in mode_map.points])
        self.zeta = np.array([[m.zeta for m in p.modes] for p in mode_map.points])
        self._exact = {p.pose: i for i, p in enumerate(mode_map.points)}
        self.triangulation = None
        if self.dim == 1:
            order = np.argsort(self.poses[:, 0])
            self._x = self.poses[order, 0]
            self._order = order
        elif len(self.poses) > self.dim:
            try:
                self.triangulation = Delaunay(self.poses)
            except (QhullError, ValueError):
                self.triangulation = None

    def _nearest(self, x: np.ndarray, inside: bool = False) -> Lookup:
        i = int(np.argmin(np.sum((self.poses - x) ** 2, axis=1)))
        return Lookup(self.omega[i].copy(), self.zeta[i].copy(), inside, i)

    def __call__(self, pose: Sequence[float]) -> Lookup:
        """Return the :class:`Lookup` at ``pose`` (one value per joint, finite)."""
        x = np.asarray(pose, dtype=float).reshape(-1)
        if len(x) != self.dim:
            raise ValueError(f'pose must have {self.dim} value(s), got {len(x)}')
        i = self._exact.get(tuple(float(v) for v in x))
        if i is not None:
            return Lookup(self.omega[i].copy(), self.zeta[i].copy(), True, i)
        if self.dim == 1:
            return self._piecewise(float(x[0]))
        if self.triangulation is None:
            return self._nearest(x)
        tri = self.triangulation
        s = int(tri.find_simplex(x))
        if s < 0:
            return self._nearest(x)
        t = tri.transform[s]
        b = t[:self.dim] @ (x - t[self.dim])
        w = np.append(b, 1.0 - b.sum())
        idx = tri.simplices[s]
        return Lookup(w @ self.omega[idx], w @ self.zeta[idx], True)

    def _piecewise(self, x: float) -> Lookup:
        xs = self._x
        if x < xs[0] or x > xs[-1] or len(xs) == 1:
            return self._nearest(np.array([x]))
        k = int(np.searchsorted(xs, x, side='right')) - 1
        k = min(k, len(xs) - 2)
        a, b = self._order[k], self._order[k + 1]
        w = (x - xs[k]) / (xs[k + 1] - xs[k])
        return Lookup((1 - w) * self.omega[a] + w * self.omega[b],
                      (1 - w) * self.zeta[a] + w * self.zeta[b], True)


# --------------------------------------------------------------------------
# what the node does per joint_states message

#: The ``mode_map_node``'s parameters (node name ``zshaper_modes``).
MODE_MAP: tuple[Param, ...] = (
    Param('map_file', 'string', '', 'the mode map (YAML) the modes are interpolated in',
          read_only=True, constraints='required'),
    Param('pose_joints', 'string_array', (), "the joint_states names of the map's joints, in "
          "the map's order; empty: the map's own joint names", read_only=True),
    Param('max_rate_hz', 'double', 50.0, 'the most modes messages per second', 'Hz',
          (0.01, 10000.0)),
    Param('min_change', 'double', 0.002, 'the relative change of any omega_n or zeta below '
          'which the modes are not published again (0: every change)', 'fraction',
          (0.0, 1.0)),
    Param('diagnostics_period', 'double', 1.0, 'period of /diagnostics (steady clock, also '
          'under sim time)', 's', (0.01, 3600.0), read_only=True),
    Param('executor', 'string', 'single_threaded', 'executor that spins the node when it runs '
          'as its executable: single_threaded (rclpy.spin) or events (the EventsExecutor of '
          'rclpy, experimental in Jazzy: less CPU per message)',
          choices=('single_threaded', 'events'), read_only=True),
)


def relative_change(new, old) -> float:
    """Return the largest relative change of any entry (``inf`` from zero to nonzero)."""
    new, old = np.asarray(new, dtype=float), np.asarray(old, dtype=float)
    diff = np.abs(new - old)
    scale = np.abs(old)
    with np.errstate(divide='ignore', invalid='ignore'):
        rel = np.where(diff == 0.0, 0.0, diff / scale)
    return float(np.max(rel)) if rel.size else 0.0


class PoseScheduler:
    """
    From ``joint_states`` (names, positions) to the ``modes`` to publish.

    :meth:`pose_of` finds the pose joints by name (any order, others
    ignored); :meth:`update` rate-limits (at most ``max_rate_hz``, a pose
    arriving sooner waits for :meth:`flush`) and decides whether the modes
    changed by ``min_change`` or more since the last published ones.
    """

    def __init__(self, mode_map: ModeMap, pose_joints: Sequence[str] = (),
                 max_rate_hz: float = 50.0, min_change: float = 0.002):
        self.map = mode_map
        self.interpolator = Interpolator(mode_map)
        joints = tuple(pose_joints) or mode_map.joints
        if len(joints) != len(mode_map.joints):
            raise MapError(f'pose_joints names {len(joints)} joint(s), the map has '
                           f'{len(mode_map.joints)} ({list(mode_map.joints)})')
        if len(set(joints)) != len(joints):
            raise MapError(f'pose_joints must differ, got {list(joints)}')
        self.joints = joints
        self.max_rate_hz = float(max_rate_hz)
        self.min_change = float(min_change)
        self._index_cache: dict = {}
        self.last_eval_s: Optional[float] = None
        self.pending: Optional[np.ndarray] = None
        #: the modes last published (None before) and the lookup behind them
        self.published: Optional[list[float]] = None
        self.lookup: Optional[Lookup] = None
        self.pose: Optional[np.ndarray] = None

    def pose_of(self, names: Sequence[str], positions: Sequence[float]
                ) -> tuple[Optional[np.ndarray], str]:
        """Return the pose in a message (or None) and the reason when there is none."""
        key = tuple(names)
        idx = self._index_cache.get(key)
        if idx is None:
            where = {n: i for i, n in enumerate(key)}
            missing = [j for j in self.joints if j not in where]
            if missing:
                return None, f"joint_states lacks the pose joint(s) {', '.join(missing)}"
            idx = np.array([where[j] for j in self.joints])
            if len(self._index_cache) > 64:
                self._index_cache.clear()
            self._index_cache[key] = idx
        if len(positions) != len(key):
            return None, (f'joint_states has {len(key)} names but {len(positions)} '
                          f'positions')
        pose = np.asarray(positions, dtype=float)[idx]
        if not np.all(np.isfinite(pose)):
            return None, f'joint_states has a non-finite pose {pose.tolist()}'
        return pose, ''

    def update(self, pose: np.ndarray, now_s: float) -> Optional[list[float]]:
        """Take ``pose`` at ``now_s`` (s); return the modes data to publish, or None."""
        if (self.last_eval_s is not None and self.max_rate_hz > 0
                and now_s - self.last_eval_s < 1.0 / self.max_rate_hz
                and now_s >= self.last_eval_s):
            self.pending = pose
            return None
        self.pending = None
        self.last_eval_s = now_s
        return self._evaluate(pose)

    def flush(self, now_s: float) -> Optional[list[float]]:
        """Evaluate a pose that waited for the rate limit, once it is due."""
        if self.pending is None:
            return None
        return self.update(self.pending, now_s)

    def _evaluate(self, pose: np.ndarray) -> Optional[list[float]]:
        lookup = self.interpolator(pose)
        data = lookup.data()
        self.pose, self.lookup = pose, lookup
        if self.published is not None and relative_change(data, self.published) < max(
                self.min_change, 1e-15):
            return None
        self.published = data
        return data
