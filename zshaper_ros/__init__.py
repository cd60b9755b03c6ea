"""zshaper_ros: robust input shaping designed in the z-domain, for ROS 2.

The pure core (no rclpy): :mod:`.design` (with :mod:`.damped_ei`),
:mod:`.analysis`, :mod:`.realize`, :mod:`.stream`, :mod:`.plant`,
:mod:`.trajectory` (whole joint trajectories), :mod:`.report`,
:mod:`.loopback`.  The ROS shell: :mod:`.shaper_node`, :mod:`.plant_node`,
:mod:`.messages`, :mod:`.harness`.  The command line: :mod:`.cli` (and
:mod:`.demo`, :mod:`.demo_trajectory`).  The design is explained in
doc/design.md.
"""
__version__ = "0.1.0"
