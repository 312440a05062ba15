# rsl_ppo_cuda.yaml (one GPU, 4096 worlds) among moving obstacles: the paper worlds with
# about half of their obstacles moving (bouncing, waypoint loops, circles) and 2-4
# pedestrians (social force), every mover at 0.5 m/s (pedestrians up to 1.3x that, 0.65
# m/s). The filter is told that top speed (obstacle_speed 0.65 m/s, escaping along the
# barrier's gradient when no command keeps the worst case safe). Held-out evaluation:
# worlds 100000..100049 with the same motion. Train with
#   python scripts/train_rsl.py --config rsl_ppo_dynamic_cuda --max-minutes 7.5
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
  learning_rate: 3.0e-4
  max_grad_norm: 1.0
  schedule: adaptive
  desired_kl: 0.01
policy:
  actor_hidden_dims: [128, 128]
  critic_hidden_dims: [128, 128]
  activation: elu
  init_std: 0.6
  obs_normalization: true
env:
  id: pcbf_gym/Go2NavDynamic-v0
  kwargs:
    observation: {mode: sectors, n_sectors: 36}
    lidar: {n_rays: 360}
    reward: {progress: 1.0, success: 10.0, collision: 10.0, time: 0.01}
    motion: {speed: [0.5, 0.5]}
  train_worlds: [0, 4096]
  rng: device
filter:
  enabled: true
  overrides:
    obstacle_speed: 0.65    # MotionConfig(speed=(0.5, 0.5)).speed_bound
    qp: {fallback: max_ascent}
learner:
  intervention_penalty: 0.0
eval:
  world_start: 100000
  n_worlds: 50
