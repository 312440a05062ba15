# The safe-RL study: every arm x seed, trained by scripts/train.py (one process each).
#   python scripts/train.py --sweep configs/rl/safe_rl/sweep.yaml [--workers 2] [--ray]
# then evaluate each run on the held-out worlds with and without the filter:
#   python scripts/evaluate.py --model runs/safe_rl/<arm>_s<seed> --filter both --json ...
configs:
  - configs/rl/safe_rl/ppo.yaml
  - configs/rl/safe_rl/ppo_lagrangian.yaml
  - configs/rl/safe_rl/ppo_lagrangian_tight.yaml
  - configs/rl/safe_rl/ppo_filter.yaml
  - configs/rl/safe_rl/ppo_filter_penalty.yaml
seeds: [0, 1, 2]
out: runs/safe_rl
args: ["--verbose", "0"]
cpus_per_run: 1
