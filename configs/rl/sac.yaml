# SAC on Go2Nav-v0 with the Vessel safety filter on (agents.sb3.AgentConfig).
#   python scripts/train.py --config configs/rl/sac.yaml --seed 0 --out runs/sac_filter_s0
algo: SAC
policy: MultiInputPolicy
n_timesteps: 500000
hyperparameters:
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  learning_rate: 3.0e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1             # each vectorised step (4 transitions) is followed by
  gradient_steps: 2         # 2 gradient updates
  ent_coef: auto
policy_kwargs:
  net_arch: [256, 256]
n_envs: 4
vec_env: subproc
normalize:
  enabled: true
  norm_obs: true
  norm_reward: false        # the replay buffer keeps raw rewards; SAC's scale is the reward's
env:
  id: pcbf_gym/Go2Nav-v0
  kwargs:
    observation: {mode: sectors, n_sectors: 36}
    lidar: {n_rays: 360}
  train_worlds: [0, 100000]
filter:
  enabled: true
mariner:
  enabled: false
learner:
  intervention_penalty: 0.0
  store_applied_action: false   # true: the replay buffer holds u_safe, not the sample
eval:
  world_start: 100000
  n_worlds: 50
  freq: 25000
