# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Keep DDS on this machine: the one place the loopback environment is set (no ROS import).

Fast DDS announces discovery by multicast on every network interface.  The
tests, the demo and the scripts keep their traffic on loopback and give every
run a ROS domain of its own: :func:`ensure_loopback_env` sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``ROS_DOMAIN_ID`` (from the
process id, :func:`domain_id`; a domain already set is kept) before ``rclpy.init``.
As a command it runs another command that way, in a private network namespace
with only ``lo`` up where the user may create one, else with discovery
restricted to localhost::

    python -m zshaper_ros.ros.loopback CMD [ARGS...]
    python zshaper_ros/ros/loopback.py CMD [ARGS...]     (what scripts/loopback.sh runs)
"""
from __future__ import annotations

import os
import subprocess
import sys
from typing import MutableMapping, Optional

__all__ = ['domain_id', 'ensure_loopback_env', 'main']

#: set in the environment of a command already re-run in its own namespace
IN_NETNS = 'ZSHAPER_IN_NETNS'


def domain_id(pid: Optional[int] = None) -> int:
    """
    Return the ROS_DOMAIN_ID of a run, 1 ... 100, from the process id.

    The ROS_DOMAIN_ID of a run: 1 ... 100 from the process id (``pid``,
    default this process's), inside the range that is safe on Linux (0-101).

    >>> domain_id(4242), domain_id(99), domain_id(100)
    (43, 100, 1)
    """
    return (os.getpid() if pid is None else int(pid)) % 100 + 1


def ensure_loopback_env(environ: Optional[MutableMapping[str, str]] = None,
                        force: bool = False) -> MutableMapping[str, str]:
    """
    Keep DDS on this machine in ``environ`` and return it.

    Discovery on localhost and a ROS_DOMAIN_ID of this run's own
    (:func:`domain_id`), in ``environ`` (default ``os.environ``).

    A ROS_DOMAIN_ID already set is kept.  A discovery range the user chose is
    kept too, unless ``force`` (the tests and scripts force localhost; the
    demo leaves a user's configuration alone).

    >>> ensure_loopback_env({"ROS_DOMAIN_ID": "7"})
    {'ROS_DOMAIN_ID': '7', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    >>> ensure_loopback_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7"})
    {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_DOMAIN_ID': '7'}
    >>> ensure_loopback_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7"},
    ...                     force=True)["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    'LOCALHOST'
    """
    env = os.environ if environ is None else environ
    env.setdefault('ROS_DOMAIN_ID', str(domain_id()))
    if force:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    else:
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return env


def _private_namespace_prefix() -> Optional[list[str]]:
    """
    Return the ``unshare`` command line that gives a private network namespace.

    The ``unshare`` command line that gives a private network namespace
    here, or None where the user may not create one.
    """
    for how in (['unshare', '-n'], ['unshare', '-rn']):
        try:
            if subprocess.run(how + ['true'], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL).returncode == 0:
                return how
        except OSError:
            return None
    return None


def main(argv: Optional[list[str]] = None) -> int:
    """
    Run ``argv`` with DDS on loopback, replacing this process.

    Run ``argv`` (default: the process arguments) with DDS on loopback;
    replaces this process (exit status: the command's).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['--']:
        argv = argv[1:]
    if not argv or argv[0] in ('-h', '--help'):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    env = ensure_loopback_env(dict(os.environ), force=True)
    if not env.get(IN_NETNS):
        how = _private_namespace_prefix()
        if how is not None:
            env[IN_NETNS] = '1'
            os.execvpe(how[0], how + ['sh', '-c', 'ip link set lo up 2>/dev/null || true; '
                                      'exec "$@"', 'loopback', *argv], env)
    try:
        os.execvpe(argv[0], argv, env)
    except OSError as exc:
        print(f'loopback: cannot run {argv[0]!r}: {exc.strerror}', file=sys.stderr)
    return 127


if __name__ == '__main__':
    sys.exit(main())
