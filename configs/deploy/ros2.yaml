# pcbf-filter-node on any ROS 2 robot on rmw_cyclonedds_cpp (pcbf_gym.deploy.config.NodeConfig).
# The ROS 2 topic /x is the DDS topic rt/x; keep domain_id = ROS_DOMAIN_ID.
domain_id: 0
cloud_topic: rt/points                 # sensor_msgs/PointCloud2 (remap: your LiDAR's topic)
command_topic: rt/cmd_vel_nav          # the planner's geometry_msgs/Twist, base_link frame
output_topic: rt/cmd_vel               # the filtered Twist, to the base controller
status_topic: rt/pcbf/status           # std_msgs/String, JSON
command_type: Twist                    # or TwistStamped (input and output)
output_frame_id: base_link
sport_api: false
use_arrival_time: false
stop_hold_time: 2.0
cloud_qos: {reliability: best_effort, depth: 5, durability: volatile}    # ROS sensor-data QoS
command_qos: {reliability: reliable, depth: 10, durability: volatile}    # ROS default QoS
status_every: 10
core:
  frame_id: lidar_link                 # the cloud's header.frame_id
  sensor_to_body:                      # base_link -> lidar_link (ros2 run tf2_ros tf2_echo)
    translation: [0.0, 0.0, 0.3]
    quaternion: [1.0, 0.0, 0.0, 0.0]   # (w, x, y, z)
  command_low: [-0.5, -0.5, -1.0]
  command_high: [0.5, 0.5, 1.0]
  control_dt: 0.05                     # s: 20 Hz
  scan_period: 0.1
  command_timeout: 0.5
  max_future: 0.05
  max_points: 200000
  nonfinite: drop                      # organised clouds mark no-return pixels NaN
  z_min_b: 0.05
  z_max_b: 1.0
  range_noise_std: 0.03
  motion_compensation: false           # true: move the cloud by the commands sent since its stamp
  filter:
    center_b: [0.0, 0.0, 0.3]          # m: the Vessel at the height of the sensor's rays
    fault: {policy: stop, stale_periods: 2, max_invalid_fraction: 0.9}
