# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
zshaper_ros: robust input shaping designed in the z-domain, for ROS 2.

Three layers, one subpackage each (doc/design.md, "Where things live"):
:mod:`.core`, the pure numeric core (no ROS package at all); :mod:`.ros`, the
thin ROS shell (nodes, message adapters, the harness); :mod:`.cli`, the
``zshaper`` command line (design, identify, demos, plotting).
"""
import os as _os

# Small dense solves (realizations) are several times slower when BLAS
# spreads them over threads on a loaded machine, and a node's tick must not
# wait for that: one thread unless the user chose otherwise.  (Effective
# when the package is imported before numpy, as its executables do.)
for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    _os.environ.setdefault(_name, '1')
del _os, _name

__version__ = '0.1.0'
