# Replaying the simulator's bag (scripts/make_sim_bag.py, tests/data/sim_go2.mcap) through
# the core: the kinematic Go2 of pcbf_gym/Go2Nav-v0, its ring LiDAR 0.25 m above the base
# (frame "lidar", axes along the base's), clouds and reference commands at 10 Hz.
cloud_topic: rt/utlidar/cloud          # the bag's /utlidar/cloud
command_topic: rt/pcbf/cmd_vel_in      # the bag's /pcbf/cmd_vel_in
command_type: Twist
use_arrival_time: false
core:
  frame_id: lidar
  sensor_to_body:
    translation: [0.0, 0.0, 0.25]
  command_low: [-1.0, -1.0, -2.0]
  command_high: [1.0, 1.0, 2.0]
  control_dt: 0.02                     # s: the node's 50 Hz loop
  scan_period: 0.1
  command_timeout: 0.5
  max_future: 0.05
  nonfinite: reject
  z_min_b: -0.2                        # the env's ground removal
