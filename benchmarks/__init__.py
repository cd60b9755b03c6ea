# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
Benchmarks of zshaper_ros, run as ``python -m benchmarks`` from the repository root.

``python -m benchmarks [NAME ...] [--quick] [--json FILE]``; see ``python -m benchmarks --help``
and BENCHMARKS.md.

Each benchmark is a module here with ``run(quick: bool) -> dict`` (it prints
its own tables and returns its results) and ``main()`` (its own command line).
Speed is always reported as ratios against a baseline measured in the same
run; ROS benchmarks keep DDS on loopback.
"""
