# pcbf-filter-node on a Unitree Go2 (pcbf_gym.deploy.config.NodeConfig), driving its sport API.
# Topics are DDS names (a ROS 2 topic /x is rt/x). Check every value marked CHECK on your robot.
domain_id: 0
cloud_topic: rt/utlidar/cloud          # sensor_msgs/PointCloud2 from the Go2's L1 LiDAR
command_topic: rt/pcbf/cmd_vel_in      # your planner/teleop's geometry_msgs/Twist (body frame)
output_topic: rt/pcbf/cmd_vel          # the filtered Twist (for logging; the sport API moves the robot)
status_topic: rt/pcbf/status           # std_msgs/String, JSON
command_type: Twist
sport_api: true                        # Move (1008) each period; StopMove (1003) while stopped
sport_topic: rt/api/sport/request
use_arrival_time: false                # true if the LiDAR's stamps are not on this computer's clock
stop_hold_time: 2.0                    # s of stops published after a fault starts
cloud_qos: {reliability: best_effort, depth: 5, durability: volatile}
command_qos: {reliability: reliable, depth: 10, durability: volatile}
status_every: 10
core:
  frame_id: utlidar_lidar              # CHECK: the frame_id your firmware stamps the cloud with
  sensor_to_body:                      # CHECK: base -> LiDAR (the Go2 URDF's radar joint)
    translation: [0.28945, 0.0, -0.046825]
    rpy: [0.0, 2.8782, 0.0]            # rad: the LiDAR is mounted upside down, tilted forward
  command_low: [-1.0, -1.0, -2.0]      # m/s, m/s, rad/s
  command_high: [1.0, 1.0, 2.0]
  control_dt: 0.02                     # s: 50 Hz Move requests
  scan_period: 0.1                     # s, CHECK: your LiDAR's period (stale after 2 periods)
  command_timeout: 0.5                 # s
  max_future: 0.05                     # s of clock skew tolerated
  max_points: 100000
  nonfinite: reject
  allow_empty: false
  z_min_b: -0.25                       # m: ground removal (the base stands about 0.3 m up)
  z_max_b: 0.5                         # m
  lag_tau: 0.0
  range_noise_std: 0.02                # m, CHECK (with range_margin auto: rays shortened 6 cm)
  on_infeasible: stop
  motion_compensation: false           # true: move the cloud by the commands sent since its stamp
  filter:                              # the library's safety filter (configs/safety_filter.yaml)
    vessel: {semi_axes: [0.5, 0.3, 0.2], order: 1, beta: 1.5, delta: 0.001, softmin: mean}
    center_b: [0.0, 0.0, 0.0]          # m: the Vessel around the base, not the LiDAR
    qp: {gamma: 2.0, weights: [1.0, 1.1, 1.2], fallback: max_ascent, method: auto}
    fault: {policy: stop, stale_periods: 2, max_invalid_fraction: 0.5}
    intersample: {enabled: true, substeps: 10, margin: 0.05}
    range_margin: auto
    range_margin_k: 3.0
