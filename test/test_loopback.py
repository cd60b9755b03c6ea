# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
DDS on loopback: the environment and scripts/loopback.sh.

One function sets the environment (zshaper_ros.ros.loopback), and scripts/loopback.sh runs
commands through it.
"""
import json
import os
from pathlib import Path
import subprocess
import sys

from zshaper_ros.ros.loopback import domain_id, ensure_loopback_env, IN_NETNS

ROOT = Path(__file__).resolve().parents[1]

REPORT = ('import json, os; print(json.dumps({k: os.environ.get(k) for k in '
          "('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', '" + IN_NETNS + "')}));"
          "print(json.dumps([l.split(':')[0].strip() for l in "
          "open('/proc/net/dev').read().splitlines()[2:]]))")


def test_defaults_and_what_the_user_set():
    env = ensure_loopback_env({})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] == str(domain_id(os.getpid()))
    user = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_DOMAIN_ID': '7'}
    assert ensure_loopback_env(dict(user)) == user
    assert ensure_loopback_env(dict(user), force=True) == {**user,
                                                           'ROS_AUTOMATIC_DISCOVERY_RANGE':
                                                           'LOCALHOST'}


def test_domain_ids_stay_in_the_range_safe_on_linux():
    ids = {domain_id(pid) for pid in range(1, 100_000, 7)}
    assert min(ids) == 1 and max(ids) == 100


def run_script(*args, env=None):
    env = {k: v for k, v in (env or os.environ).items()
           if k not in ('ROS_DOMAIN_ID', IN_NETNS)}
    return subprocess.run(['bash', str(ROOT / 'scripts' / 'loopback.sh'), *args],
                          capture_output=True, text=True, env=env, timeout=60)


def test_the_script_sets_the_environment_and_isolates_where_it_may():
    res = run_script(sys.executable, '-c', REPORT,
                     env={**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert res.returncode == 0, res.stderr
    first, second = res.stdout.splitlines()
    env, interfaces = json.loads(first), json.loads(second)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'   # forced for tests
    assert 1 <= int(env['ROS_DOMAIN_ID']) <= 100
    if env[IN_NETNS]:                 # a private network namespace: only lo
        assert interfaces == ['lo']


def test_the_script_passes_arguments_and_the_exit_status_through():
    res = run_script(sys.executable, '-c', 'import sys; print(sys.argv[1:]); sys.exit(3)',
                     'two words', '')
    assert res.returncode == 3
    assert res.stdout.strip() == "['two words', '']"
    assert run_script('no-such-command-here').returncode == 127
