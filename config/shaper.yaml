# Parameters of the shaper node (ros2 run zshaper_ros shaper_node --ros-args
# --params-file shaper.yaml).  Defaults: the paper's setup, a 2-hump EI shaper
# (V = 5 %) for an undamped 4 Hz mode, at a 500 Hz controller rate.  Every
# parameter of the node is listed; `ros2 param dump /zshaper` writes a file of
# this form (plus ROS's own use_sim_time), which --params-file takes back.
zshaper:
  ros__parameters:
    shaper: ei                  # none | zv | zvd | ei
    omega_n: 25.132741228718345 # rad/s (2 pi 4 Hz), primary mode
    zeta: 0.0                   # damping ratio of the primary mode, [0, 0.99]
    vtol: 0.05                  # EI vibration tolerance V (fraction)
    humps: 2                    # EI hump count
    derivatives: 1              # ZVD order (1 ZVD, 2 ZVDD, ...)
    rate_hz: 500.0              # controller (output) rate, Hz
    enabled: true               # false: pass-through
    # Trajectory streams (message type trajectory_msgs/msg/JointTrajectory):
    trajectory_dt: 0.01         # s between the points of a shaped trajectory
    # trajectory_joints: [shoulder_pan_joint, elbow_joint]  # the controller's joints (empty: any)
    allow_nonzero_velocity_at_trajectory_end: false  # as the controller's parameter
    # Further modes: parallel arrays, one shaper per mode, convolved.
    # extra_zeta is empty (all undamped) or has one entry per extra_omega_n,
    # e.g. extra_omega_n: [62.83] and extra_zeta: [0.02].
    extra_omega_n: []
    extra_zeta: []
    # Read-only (set at start only):
    catch_up: 0.25              # s: a late timer callback still publishes the ticks it missed
    message_type: std_msgs/msg/Float64MultiArray  # type of the default stream
    qos_depth: 10               # reliable, keep-last depth of every topic but modes (1)
    diagnostics_period: 1.0     # s between /diagnostics messages
    input_timeout: 1.0          # s without input before a stream's status warns "input stale"
    executor: single_threaded   # or events: rclpy's EventsExecutor (experimental in Jazzy)
    tick_thread: true           # ticks from a thread on the steady clock (timer: false; sim time: timer)
    # Several streams instead of the default input -> output: list the names;
    # each has <name>.message_type (default message_type), <name>.input
    # (default <name>/input) and <name>.output (default <name>/output).
    streams: []
    # streams: [arm, base]
    # arm.message_type: sensor_msgs/msg/JointState
    # arm.input: arm/joint_command_raw
    # arm.output: arm/joint_command
    # base.message_type: geometry_msgs/msg/Twist
