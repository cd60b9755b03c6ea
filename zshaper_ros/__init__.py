"""zshaper_ros: robust input shaping designed in the z-domain, for ROS 2.

The pure core (no rclpy): :mod:`.design` (with :mod:`.damped_ei`),
:mod:`.analysis`, :mod:`.realize`, :mod:`.stream`, :mod:`.retune` (cheap
retunes), :mod:`.plant`,
:mod:`.trajectory` (whole joint trajectories), :mod:`.report`,
:mod:`.loopback`.  The ROS shell: :mod:`.shaper_node`, :mod:`.plant_node`,
:mod:`.messages`, :mod:`.harness`.  The command line: :mod:`.cli` (and
:mod:`.demo`, :mod:`.demo_trajectory`, :mod:`.demo_schedule`).  The design is explained in
doc/design.md.
"""
import os as _os

# Small dense solves (realizations) are several times slower when BLAS
# spreads them over threads on a loaded machine, and a node's tick must not
# wait for that: one thread unless the user chose otherwise.  (Effective
# when the package is imported before numpy, as its executables do.)
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_name, "1")
del _os, _name

__version__ = "0.1.0"
