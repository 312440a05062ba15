# Go2Nav task defaults (pcbf_gym.envs.config.Go2NavConfig). Every key is optional:
# a file only needs the keys it changes. Load with
#   pcbf_gym.config.load_yaml(Go2NavConfig, "configs/go2nav.yaml")
body: kinematic          # kinematic | legged (the 12-joint Go2; needs legged.policy)
legged:
  policy: ""             # path of an exported locomotion policy (.npz); none ships yet
robot:
  name: go2
  tau: 0.0              # s, velocity lag time constant (0 = none)
  lag_substep: 0.01     # s
  noise_std: [0.0, 0.0, 0.0]   # command noise (vx m/s, vy m/s, wz rad/s)
  standing_height: 0.27 # m
  lidar_pos_b: [0.0, 0.0, 0.25]  # m, LiDAR mount in the base frame
  floor_clearance: 0.01 # m
lidar:
  mode: ring            # ring | multi
  n_rays: 1024
  horizontal_fov: [-180.0, 180.0]  # deg
  channels: 16          # multi mode only
  vertical_fov: [-15.0, 15.0]      # deg, multi mode only
  range_max: 10.0       # m
  range_min: 0.05       # m
  site: lidar
  range_noise_std: 0.0  # m
  dropout_prob: 0.0
  z_min_b: -0.2         # m, ground removal threshold in the body frame
  geomgroup: [1, 1, 0, 0, 1, 1]
  flg_static: true
world:
  source: paper         # paper | wall | empty | yaml
  path: null            # YAML list of worlds for source=yaml
motion: null            # static obstacles; a mapping of MotionConfig keys moves them
                        # (configs/motion.yaml restates its defaults; {} = the defaults)
observation:
  mode: cloud           # cloud | ranges | sectors
  n_sectors: 36
  include_last_action: true
reward:
  progress: 1.0         # per metre of progress
  success: 10.0
  collision: 10.0       # subtracted on contact
  time: 0.01            # subtracted per step
render:
  width: 640
  height: 480
  camera: chase         # chase | top
  show_lidar: true
  lidar_stride: 4
action_low: [-1.0, -1.0, -2.0]   # (vx m/s, vy m/s, wz rad/s)
action_high: [1.0, 1.0, 2.0]
action_mode: clip       # clip | raise
control_dt: 0.1         # s (10 Hz, the LiDAR rate)
substeps: 1
success_radius: 0.5     # m
terminate_on_collision: true
max_episode_steps: 600
