# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""ament_flake8 on the package, its tests, its benchmarks and setup.py."""
import pathlib

from ament_flake8.main import main_with_errors
import pytest

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

ROOT = pathlib.Path(__file__).resolve().parents[1]
PATHS = [str(ROOT / p) for p in ('zshaper_ros', 'test', 'benchmarks', 'setup.py')]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    missing = [p for p in PATHS if not pathlib.Path(p).exists()]
    assert not missing, f'no such path (the check would pass vacuously): {missing}'
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
