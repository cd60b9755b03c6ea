# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""What the shaper node reports: the /diagnostics message and a design's summary line."""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from std_msgs.msg import Header

from .ros_common import status
from ..core.plan import Plan

__all__ = ['summary', 'diagnostics']


def summary(plan: Plan) -> str:
    """Return one line naming the design ``plan`` puts in force."""
    c = plan.config
    state = '' if c['enabled'] else ' (disabled: pass-through)'
    return (f"{c['shaper']} shaper, {len(plan.shaper.modes) or 1} mode(s), duration "
            f'{plan.taps.duration:.4g} s, {len(plan.effective.indices)} nonzero taps at '
            f"{c['rate_hz']:g} Hz{state}")


def diagnostics(node, shaping, late: dict) -> DiagnosticArray:
    """Return the /diagnostics message of ``node`` (call with ``shaping.lock`` held)."""
    now = node.get_clock().now()
    plan, c, modes, sched = shaping.plan, shaping.plan.config, shaping.modes, shaping.schedule
    hw, name = node.get_fully_qualified_name(), node.get_name()
    frozen = max((s.core.frozen_segments for s in shaping.streams if s.ticks), default=0)
    report = plan.report_if_made or {}
    level, message = 'ok', summary(plan)
    recent = modes.rejected - modes.rejected_reported
    if recent:  # warn while rejections go on
        level, message = 'warn', (f'{recent} rejected modes message(s) since the last '
                                  f'report ({modes.rejected} in all): {modes.reason}')
    in_force = ', '.join(f'{w / (2 * math.pi):.4g} Hz zeta {z:.4g}' for w, z in modes.in_force)
    statuses = [status(
        f'{name}: design', hw, level, message,
        {'type': c['shaper'], 'enabled': c['enabled'],
         'design_source': modes.source, 'modes': in_force,
         'duration_s': float(plan.taps.duration),
         'delay_s': float(np.dot(plan.taps.values, plan.taps.times)),
         'insensitivity': report.get('insensitivity'), 'vtol': float(c['vtol']),
         'rate_hz': float(c['rate_hz']), 'nonzero_taps': len(plan.effective.indices),
         'tick_source': node.tick_source,
         **late,
         'tick_overruns': sched.overruns, 'ticks': sched.ticks,
         'ticks_skipped': sched.skipped, 'clock_resets': sched.clock_resets,
         'retuning_segments': frozen, 'modes_received': modes.received,
         'modes_rejected': modes.rejected, 'modes_applied': modes.applied,
         'modes_superseded': modes.superseded, 'modes_repeated': modes.repeated,
         'modes_retuned_on_tick_thread': modes.retuned_here})]
    for s in shaping.streams:
        age = s.input.age_s(now.nanoseconds)
        level, message = 'ok', 'shaping'
        if not s.initialized:
            level, message = 'warn', 'no input yet'
        elif s.input.stale(now.nanoseconds):
            level, message = 'warn', (f'input stale: none for {age:.3g} s (input_timeout '
                                      f'{s.input.timeout_s:g} s); holding the last input')
        recent = s.rejected - s.rejected_reported
        if recent:  # warn while rejections go on, not forever after one
            level, message = 'warn', (f'{recent} rejected input(s) since the last report '
                                      f'({s.rejected} in all): {s.last_reason}')
        statuses.append(status(
            f'{name}: stream {s.name}', hw, level, message,
            {'message_type': s.type_name, 'input': s.sub.topic_name,
             'output': s.pub.topic_name, 'messages': s.received, 'rejected': s.rejected,
             'published': s.published, 'input_age_s': age,
             'input_timeout_s': s.input.timeout_s, **s.status_values()}))
    return DiagnosticArray(header=Header(stamp=now.to_msg()), status=statuses)
