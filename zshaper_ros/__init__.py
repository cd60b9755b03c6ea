"""zshaper_ros: robust input shaping designed in the z-domain, for ROS 2.

The pure core (no rclpy): :mod:`.design`, :mod:`.analysis`, :mod:`.realize`,
:mod:`.stream`, :mod:`.plant`, :mod:`.trajectory` (whole joint trajectories).  The ROS shell: :mod:`.shaper_node`,
:mod:`.plant_node`.  The command line: :mod:`.cli`.
"""
__version__ = "0.1.0"
