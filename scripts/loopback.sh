#!/usr/bin/env bash
# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0
# Run a command with DDS kept on loopback and a ROS_DOMAIN_ID of its own:
# as root (or where user namespaces are allowed) in a private network
# namespace with only `lo` up, otherwise with discovery restricted to
# localhost.  The environment is set in one place, zshaper_ros/ros/loopback.py
# (standard library only, so any python3 runs it).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
exec "${PYTHON:-python3}" "$here/zshaper_ros/ros/loopback.py" "$@"
