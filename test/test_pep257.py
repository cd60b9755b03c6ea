# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""ament_pep257 on the package, its tests, its benchmarks and setup.py."""
import pathlib

from ament_pep257.main import main
import pytest

#: a lint of every file, as test_flake8's: the full suite's, not the quick loop's
pytestmark = pytest.mark.slow

ROOT = pathlib.Path(__file__).resolve().parents[1]
PATHS = [str(ROOT / p) for p in ('zshaper_ros', 'test', 'benchmarks', 'setup.py')]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    missing = [p for p in PATHS if not pathlib.Path(p).exists()]
    assert not missing, f'no such path (the check would pass vacuously): {missing}'
    rc = main(argv=PATHS)
    assert rc == 0, 'Found code style errors / warnings'
