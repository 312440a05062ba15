# The paper pipeline (Mariner, 100 needles + the performance controller + the Vessel
# filter, order 1, defaults) on cluttered paper worlds (7 vertical + 9 horizontal
# obstacles at a 0.9 m minimum gap, as configs/rl/rsl_ppo_cluttered.yaml), once per
# filter setting below. Worlds 100000..100099: the held-out range of the rsl_rl runs,
# never used to tune the filter. Run with
#   nice python scripts/bench_intersample.py --config configs/benchmark/intersample_cluttered.yaml
world:
  paper: {n_vertical: 7, n_horizontal: 9, min_gap: 0.9, name_prefix: cluttered}
world_start: 100000
n_worlds: 100
max_steps: 600              # 60 s at 10 Hz; reaching it is a timeout
seed: 0                     # reset seed
variants:                   # name: SafetyFilterConfig overrides
  default: {}               # the default inter-sample check of the code that runs
  bisection:                # the check without the projection (push and retreat alone)
    intersample: {projection_steps: 0}
  no_check:                 # no inter-sample check (the samples only)
    intersample: {enabled: false}
