# Go2 velocity-tracking task (pcbf_gym.locomotion.LocomotionConfig); every key optional.
control_dt: 0.02        # s, policy at 50 Hz
sim_dt: 0.005           # s, 4 physics steps per control step
episode_time: 20.0      # s
action_scale: 0.5       # rad of joint-target offset per unit action
kp: 40.0                # N m/rad
kd: 1.0                 # N m s/rad
base_height_target: 0.28
fall_height: 0.15       # m
fall_tilt: 1.0          # rad
max_lin_accel: 3.0      # m/s^2: the observed command ramps to the target (0: jumps)
max_yaw_accel: 6.0      # rad/s^2
command:
  vx: [-1.0, 1.0]       # m/s (the navigation env's action limits)
  vy: [-1.0, 1.0]
  wz: [-2.0, 2.0]       # rad/s
  resample_time: 5.0    # s
  standing_prob: 0.1
  slow_prob: 0.0        # of the non-zero commands, drawn from the ranges x slow_scale
  slow_scale: 0.25
  curriculum_start: 0.3  # batched training: ranges x 0.3, growing by ...
  curriculum_step: 0.05  # ... this at each 5 s in which lin-vel tracking reached ...
  curriculum_threshold: 0.8  # ... this fraction of its maximum
reward:
  tracking_lin_vel: 1.5
  tracking_ang_vel: 0.75
  lin_vel_z: -2.0
  ang_vel_xy: -0.05
  orientation: -1.0
  torques: -0.0002
  joint_acc: -2.5e-07
  action_rate: -0.01
  feet_air_time: 1.0
  base_height: -1.0
  termination: -20.0
  tracking_sigma: 0.1    # (m/s)^2, (rad/s)^2; 0.25 let the policy stand for slow commands
  air_time_target: 0.2   # s; swings shorter than this are penalised
  only_positive_rewards: true   # clip the sum of all but termination at 0
randomization:
  friction: [0.4, 1.25]
  payload: [-1.0, 2.0]  # kg on the trunk
  motor_strength: [0.9, 1.1]
  push_interval: 8.0    # s (0: no pushes)
  push_velocity: 0.5    # m/s
  latency_steps: 1      # control steps
  obs_noise: 1.0
  joint_pos_noise: 0.1  # rad
