# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
A 30-second soak of the installed shaper node.

benchmarks/soak.py at 1 kHz, 32 channels, moving inputs: memory stays bounded and every
output is finite.  No timing assertion: the figures it prints are for the record.
"""
from benchmarks import soak
import pytest

#: a 30 s run of the installed node
pytestmark = pytest.mark.slow


def test_soak_30_s_bounded_memory_finite_output():
    r = soak.soak(minutes=0.5)
    assert r['outputs'] > 0 and r['inputs'] > 0
    assert r['non_finite_outputs'] == 0
    # the resident set once the stream runs and at the end: no growth beyond
    # allocator noise (a per-tick leak of 200 bytes would add 6 MB)
    assert r['rss_end_kib'] - r['rss_start_kib'] < 4096, r
