env:
  id: pcbf_gym/Go2NavDynamic-v0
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
    motion:
      speed:
      - 0.5
      - 0.5
  max_episode_steps: null
  train_worlds:
  - 0
  - 4096
  rng: device
filter:
  enabled: true
  overrides:
    obstacle_speed: 0.65
    qp:
      fallback: max_ascent
learner:
  intervention_penalty: 0.0
  store_applied_action: false
eval:
  world_start: 100000
  n_worlds: 50
  freq: 25000
  deterministic: true
num_envs: 4096
device: cuda
iterations: 2000
runner:
  num_steps_per_env: 32
  save_interval: 20
algorithm:
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  gamma: 0.995
  lam: 0.95
  value_loss_coef: 1.0
  entropy_coef: 0.005
  learning_rate: 0.0003
  max_grad_norm: 1.0
  use_clipped_value_loss: true
  schedule: adaptive
  desired_kl: 0.01
policy:
  actor_hidden_dims:
  - 128
  - 128
  critic_hidden_dims:
  - 128
  - 128
  activation: elu
  init_std: 0.6
  std_type: scalar
  obs_normalization: true
