# Parameters of plant_node, the simulated two-mass spring (the paper's Fig. 12):
#   ros2 run zshaper_ros plant_node --ros-args --params-file config/plant.yaml
# mass, stiffness, damping and rate_hz can also be changed live (ros2 param set).
/**:
  ros__parameters:
    mass: 1.0              # kg
    stiffness: 632.0       # N/m: sqrt(k/m) = 25.14 rad/s = 4.00 Hz
    damping: 0.0           # N s/m
    rate_hz: 500.0         # integration rate (simulation mode: one period per command)
    simulate_clock: false  # true: publish /clock, advance one period per command
    idle_period: 0.05      # simulation mode: wall s between clock advances before the first
                           # command, and before re-publishing the time while waiting
    lockstep_timeout: 1.0  # simulation mode: wall s without a command before advancing anyway
    message_type: std_msgs/msg/Float64MultiArray
    # further payload modes (parallel arrays; extra_zeta/extra_gain empty: 0 / 1 each), e.g.
    # extra_frequency_hz: [11.0], extra_zeta: [0.02], extra_gain: [0.3]
    extra_frequency_hz: []
    extra_zeta: []
    extra_gain: []
    noise_std: 0.0         # Gaussian measurement noise on the published payload position
    noise_seed: 0
