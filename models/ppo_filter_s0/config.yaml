algo: PPO
policy: MultiInputPolicy
n_timesteps: 200000
hyperparameters:
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
policy_kwargs:
  net_arch:
    pi:
    - 128
    - 128
    vf:
    - 128
    - 128
  activation_fn: tanh
  log_std_init: -0.5
n_envs: 2
vec_env: subproc
start_method: null
normalize:
  enabled: true
  norm_obs: true
  norm_reward: true
  obs_keys: null
  clip_obs: 10.0
  clip_reward: 10.0
env:
  id: pcbf_gym/Go2Nav-v0
  kwargs:
    observation:
      mode: sectors
      n_sectors: 36
    lidar:
      n_rays: 360
    reward:
      progress: 1.0
      success: 10.0
      collision: 10.0
      time: 0.01
  max_episode_steps: null
  train_worlds:
  - 0
  - 100000
global_waypoints:
  enabled: false
  planner: {}
  advance_radius: 1.0
  exclude: []
mariner:
  enabled: false
  overrides: {}
  backend: numpy
  device: cpu
filter:
  enabled: true
  overrides: {}
learner:
  intervention_penalty: 0.0
  store_applied_action: false
eval:
  world_start: 100000
  n_worlds: 50
  freq: 0
  deterministic: true
