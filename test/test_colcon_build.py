# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The package builds and installs the way ROS users build it: colcon.

A copy of the package sources goes into a temporary workspace, ``colcon
build`` runs there, and the install space must hold what ``ros2 run`` and
``--params-file`` rely on; the installed CLI then runs from the install space
alone (the source tree off the path).
"""
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

#: every test here starts processes or runs for many seconds
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ['package.xml', 'setup.py', 'setup.cfg', 'resource', 'zshaper_ros', 'config']
COLCON = Path(sys.executable).with_name('colcon')


@pytest.fixture(scope='module')
def install_space(tmp_path_factory):
    if not COLCON.exists():
        pytest.skip('colcon is not installed next to this interpreter')
    ws = tmp_path_factory.mktemp('ws')
    pkg = ws / 'src' / 'zshaper_ros'
    pkg.mkdir(parents=True)
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, pkg / name, ignore=shutil.ignore_patterns('__pycache__'))
        else:
            shutil.copy2(src, pkg / name)
    proc = subprocess.run(
        [str(COLCON), '--log-base', str(ws / 'log'), 'build', '--base-paths', str(ws / 'src'),
         '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install')],
        cwd=ws, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return ws / 'install' / 'zshaper_ros'


def test_executables_installed_where_ros2_run_finds_them(install_space):
    for exe in ('shaper_node', 'plant_node', 'zshaper'):
        path = install_space / 'lib' / 'zshaper_ros' / exe
        assert path.is_file() and os.access(path, os.X_OK), path


def test_ament_index_package_xml_and_config(install_space):
    assert (install_space / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'zshaper_ros').is_file()
    assert (install_space / 'share' / 'zshaper_ros' / 'package.xml').is_file()
    installed = {p.name for p in (install_space / 'share' / 'zshaper_ros' / 'config').iterdir()}
    shipped = {p.name for p in (ROOT / 'config').glob('*.yaml')}
    assert shipped and shipped <= installed


def test_installed_cli_runs_from_install_space(install_space, tmp_path):
    site = next((install_space / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site))
    proc = subprocess.run(
        [sys.executable, '-c', 'import sys; from zshaper_ros.cli.main import main; '
         'sys.exit(main(sys.argv[1:]))', 'design', '--shaper', 'zv', '--frequency', '4',
         '--json'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert abs(sum(report['amplitudes']) - 1.0) < 1e-12
    code = subprocess.run(
        [sys.executable, '-c', 'import zshaper_ros, sys; print(zshaper_ros.__file__)'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60).stdout
    assert str(site) in code
