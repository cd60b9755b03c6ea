# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Every source file starts with the package's copyright and licence lines.

ament_copyright has no wheel, so this is the package's own check.
"""
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
HEADER = ('# Copyright 2026 The zshaper_ros Authors', '# SPDX-License-Identifier: Apache-2.0')


def sources():
    for folder in ('zshaper_ros', 'test', 'benchmarks', 'scripts', '.ci'):
        for path in sorted((ROOT / folder).rglob('*')):
            if path.suffix in ('.py', '.sh') or path.name == 'run':
                yield path
    yield ROOT / 'setup.py'


def header_of(text: str) -> tuple:
    lines = text.splitlines()
    if lines and lines[0].startswith('#!'):
        lines = lines[1:]
    return tuple(lines[:2])


def test_the_check_tells_a_header_from_none():
    assert header_of('#!/bin/sh\n' + '\n'.join(HEADER) + '\necho\n') == HEADER
    assert header_of('"""No header."""\n') != HEADER


@pytest.mark.parametrize('path', list(sources()), ids=lambda p: str(p.relative_to(ROOT)))
def test_source_file_has_the_licence_header(path):
    assert header_of(path.read_text()) == HEADER
