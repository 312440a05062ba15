# rsl_ppo_cuda.yaml (one GPU, 4096 worlds) on cluttered paper worlds: 7 vertical + 9
# horizontal obstacles at a 0.9 m minimum gap (the generator fits 9-15 of the 16, 12.0 on
# average over the held-out worlds 100000..100049; the paper's worlds have 5 at 1.25 m).
# Held-out evaluation uses the same generator (worlds 100000..100049). Train with
#   python scripts/train_rsl.py --config rsl_ppo_cluttered --max-minutes 7.5
num_envs: 4096
device: cuda                # env, filter and learner
iterations: 2000            # x 4096 envs x 32 steps = 262M env steps (see --max-minutes)
runner:
  num_steps_per_env: 32     # 4096 x 32 = 131k transitions per update
  save_interval: 20         # checkpoints; --max-minutes stops at one
algorithm:                  # rsl_rl PPO's arguments
  num_learning_epochs: 5
  num_mini_batches: 4
  clip_param: 0.2
  gamma: 0.995              # episodes to the goal take ~150-300 steps at 10 Hz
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
  init_std: 0.6             # in the normalised [-1, 1] action range
  obs_normalization: true   # running mean/std inside the models, exported with the actor
env:                        # the SB3 configs' env section (configs/rl/ppo.yaml)
  id: pcbf_gym/Go2Nav-v0
  kwargs:
    observation: {mode: sectors, n_sectors: 36}
    world:
      paper: {n_vertical: 7, n_horizontal: 9, min_gap: 0.9, name_prefix: cluttered}
    lidar: {n_rays: 360}
    reward: {progress: 1.0, success: 10.0, collision: 10.0, time: 0.01}
  train_worlds: [0, 4096]   # ~150 ms each: generated up front, one process per core
  rng: device              # worlds from a device pool, counter-based draws: no host sync
filter:
  enabled: true             # the batched Warp filter (VesselSafetyFilterVec)
  overrides: {}             # SafetyFilterConfig keys (configs/safety_filter.yaml)
learner:
  intervention_penalty: 0.0 # the filter is part of the environment
eval:
  world_start: 100000       # held-out worlds 100000..100049, disjoint from train_worlds
  n_worlds: 50
