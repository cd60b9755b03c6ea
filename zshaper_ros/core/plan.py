# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The design a parameter set stands for (pure, no ROS).

:func:`plan_design` takes the shaper node's design parameters (the keys of
:data:`zshaper_ros.core.params.DESIGN_PARAMETERS`), validates every one against
the parameter table (:mod:`zshaper_ros.core.params`) and the combination (extra
arrays of matching lengths, a rate that realizes the design, a shaper not too
long for the rate), designs the shaper, realizes it at ``rate_hz`` and
returns a :class:`Plan`: what the streams apply and what ``~/describe``
reports.  It designs through :class:`zshaper_ros.core.retune.Retuner`, the
pipeline of the ``modes`` retunes, sharing their design cache when given it
(doc/design.md, "Cheap retunes").  The shaper node validates a parameter
change by planning it and applies the plan after the set.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import json

from .design import design_modes, Shaper
from .params import DESIGN_PARAMETERS, SHAPER, table_by_name
from .realize import check_length, MAX_TAPS, realize_from, Taps
from .report import design_report
from .retune import DesignCache, Family, Retuner
from .stream import SparseTaps

__all__ = ['Plan', 'plan_design', 'design_json', 'with_design', 'family', 'parameter_modes',
           'MAX_TAPS']

#: Most realizations a refused rate may take to name the lowest rate that works.
LOWEST_RATE_SEARCH = 200

_TABLE = table_by_name(SHAPER)


@dataclass(frozen=True)
class Plan:
    """A validated parameter set and the design it stands for."""

    config: dict
    shaper: Shaper
    taps: Taps
    #: what the streams apply: the realized taps, or [1] when disabled/none
    effective: SparseTaps

    @cached_property
    def report(self) -> dict:
        """
        Return the design report of the design and its taps.

        :func:`zshaper_ros.core.report.design_report`, made when first asked
        for (not on the way to the streams).
        """
        return design_report(self.shaper, self.taps)

    @property
    def report_if_made(self) -> dict | None:
        """:attr:`report` if it was made already, else None (never makes it)."""
        return self.__dict__.get('report')


def family(config: dict) -> Family:
    """Return the retune family of a design's parameters."""
    return Family(config['shaper'], float(config['vtol']), int(config['humps']),
                  int(config['derivatives']), float(config['rate_hz']))


def parameter_modes(config: dict) -> list[tuple[float, float]]:
    """Return the (omega_n, zeta) pairs the parameters name."""
    extra_w, extra_z = list(config['extra_omega_n']), list(config['extra_zeta'])
    return [(float(config['omega_n']), float(config['zeta']))] + [
        (float(w), float(z)) for w, z in zip(extra_w, extra_z or [0.0] * len(extra_w))]


def plan_design(config: dict, cache: DesignCache | None = None) -> Plan:
    """
    Validate a full set of design parameters and design it.

    ``config`` holds every name of :data:`~zshaper_ros.core.params.DESIGN_PARAMETERS`
    (other keys are ignored).  ValueError naming the parameter and the
    reason otherwise.  The design is made by a
    :class:`~zshaper_ros.core.retune.Retuner` with ``cache`` (the normalized
    designs of the ``modes`` retunes; a new one if None), never continued:
    the same design and taps, to the bit, as designed from scratch.
    """
    missing = [n for n in DESIGN_PARAMETERS if n not in config]
    if missing:
        raise ValueError(f"missing design parameters: {', '.join(missing)}")
    c = {n: _TABLE[n].check(config[n]) for n in DESIGN_PARAMETERS}
    extra_w, extra_z = c['extra_omega_n'], c['extra_zeta']
    if extra_z and len(extra_z) != len(extra_w):
        raise ValueError(f'extra_zeta must be empty or have one entry per extra_omega_n '
                         f'({len(extra_z)} != {len(extra_w)})')
    rate = c['rate_hz']
    # a refusal answers at once: the lowest rate is searched for only where
    # that takes few realizations, else bracketed
    if c['shaper'] == 'none':   # no design to cache (its report names the modes)
        modes = parameter_modes(c)
        shaper = design_modes('none', [w for w, _ in modes], [z for _, z in modes],
                              vtol=c['vtol'], humps=c['humps'], derivatives=c['derivatives'])
        check_length(shaper, rate)
        taps = realize_from(shaper, rate, search_limit=LOWEST_RATE_SEARCH)[0]
    else:
        retuner = Retuner(family(c), cache, continued=False)   # the same bits as from scratch
        shaper, taps = retuner.retune(parameter_modes(c), search_limit=LOWEST_RATE_SEARCH)
    active = c['enabled'] and c['shaper'] != 'none'
    effective = SparseTaps(taps) if active else SparseTaps.identity()
    return Plan(c, shaper, taps, effective)


def with_design(plan: Plan, shaper: Shaper, taps: Taps) -> Plan:
    """
    Return ``plan``'s parameters with another design in force.

    The other design is a scheduled one (the same family, other modes);
    ``enabled`` still decides what the streams apply.
    """
    c = plan.config
    active = c['enabled'] and c['shaper'] != 'none'
    return Plan(c, shaper, taps, SparseTaps(taps) if active else SparseTaps.identity())


def design_json(plan: Plan, **extra) -> str:
    """
    Return ``~/describe``'s answer as JSON.

    The design report (the keys of ``zshaper design --json``, taps at the
    node's rate) plus ``enabled`` and ``extra``.
    """
    return json.dumps(dict(plan.report, enabled=bool(plan.config['enabled']), **extra))
