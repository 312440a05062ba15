# Safe-RL study arm `ppo`: PPO without the filter: the unconstrained reference.
# Every arm of configs/rl/safe_rl/ shares the observation, network, budget, batch and
# env; only `algo`, `filter.enabled`, `learner.intervention_penalty` and the Lagrangian
# keys differ (tests/test_safe_rl_configs.py checks it). The training env is the
# device-batched Go2NavVecEnv: 64 worlds per call, 64 steps each per update (4096
# transitions, as 8 envs x 512 steps in configs/rl/ppo.yaml). Run all arms x seeds with
#   python scripts/train.py --sweep configs/rl/safe_rl/sweep.yaml
algo: PPO
policy: MultiInputPolicy
n_timesteps: 500000
hyperparameters:
  n_steps: 64               # per env: 64 x 64 = 4096 transitions per update
  batch_size: 512           # 8 minibatches per update
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.995              # episodes to the goal take ~150-300 steps at 10 Hz
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
policy_kwargs:
  net_arch: {pi: [128, 128], vf: [128, 128]}
  activation_fn: tanh
  log_std_init: -0.5        # initial std 0.6 in the normalised [-1, 1] action range
n_envs: 64
vec_env: batched
env_device: cpu
normalize:
  enabled: true
  norm_obs: true
  norm_reward: true
env:
  id: pcbf_gym/Go2Nav-v0
  kwargs:
    observation: {mode: sectors, n_sectors: 36}
    lidar: {n_rays: 360}    # 1 ray per degree: the filter's cloud, and 10 rays per sector
    reward: {progress: 1.0, success: 10.0, collision: 10.0, time: 0.01}
  train_worlds: [0, 100000]
filter:
  enabled: false
  overrides: {}
mariner:
  enabled: false
learner:
  intervention_penalty: 0.0
eval:
  world_start: 100000       # held-out worlds 100000..100049, disjoint from train_worlds
  n_worlds: 50
  freq: 0                   # held-out evaluation after training (scripts/safe_rl_report.py)
