# PPO learning from the raw LiDAR cloud with a PointNet extractor (agents.sb3.AgentConfig).
#   python scripts/train.py --config configs/rl/ppo_pointnet.yaml --seed 0
algo: PPO
policy: MultiInputPolicy
n_timesteps: 1000000
hyperparameters:
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
policy_kwargs:
  features_extractor_class: PointNetExtractor
  features_extractor_kwargs:
    point_layers: [64, 128] # shared per-point MLP; masked max-pool over the points
    vector_layers: [64]     # goal, last_action (and subgoal with Mariner)
    activation: relu
  share_features_extractor: true
  net_arch: {pi: [128], vf: [128]}
  activation_fn: tanh
  log_std_init: -0.5
n_envs: 8
vec_env: subproc
normalize:
  enabled: true
  obs_keys: [goal, last_action]   # not the points: the extractor scales them itself
  norm_reward: true
env:
  id: pcbf_gym/Go2Nav-v0
  kwargs:
    observation: {mode: cloud}
    lidar: {n_rays: 256}    # the cloud the policy sees (and the filter uses)
  train_worlds: [0, 100000]
filter:
  enabled: true
mariner:
  enabled: false
learner:
  intervention_penalty: 0.0
eval:
  world_start: 100000
  n_worlds: 50
  freq: 50000
