# PPO-Lagrangian on Go2Nav-v0, no safety filter: the constrained-RL baseline
# (pcbf_gym.rl.PPOLagrangian; agents.sb3.AgentConfig). The same observation, budget and
# network as configs/rl/ppo.yaml; contacts are a cost kept below a per-episode limit.
# Every key is optional; unknown keys are errors. Train with
#   python scripts/train.py --config configs/rl/ppo_lagrangian.yaml --seed 0
algo: PPOLagrangian
policy: MultiInputPolicy
n_timesteps: 1000000
hyperparameters:
  n_steps: 512              # per env: 8 x 512 = 4096 transitions per update
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.995              # episodes to the goal take ~150-300 steps at 10 Hz
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  cost_limit: 0.1           # expected contacts per episode (an episode ends at the first)
  lagrangian_lr: 0.05
  lagrangian_init: 0.0
policy_kwargs:
  net_arch: {pi: [128, 128], vf: [128, 128]}
  activation_fn: tanh
  log_std_init: -0.5        # initial std 0.6 in the normalised [-1, 1] action range
n_envs: 8
vec_env: subproc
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
  overrides: {}             # SafetyFilterConfig keys (configs/safety_filter.yaml)
mariner:
  enabled: false
learner:
  intervention_penalty: 0.0 # the filter is part of the environment (pcbf_gym.rl.wrappers)
eval:
  world_start: 100000       # held-out worlds 100000..100049, disjoint from train_worlds
  n_worlds: 50
  freq: 50000
