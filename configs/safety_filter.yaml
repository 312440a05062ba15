# VesselSafetyFilter defaults (pcbf_gym.wrappers.SafetyFilterConfig); the paper's values.
vessel:
  semi_axes: [0.5, 0.3, 0.2]   # m (a, b, c)
  order: 1                     # higher-order ellipsoid order d
  beta: 1.5                    # safety margin (>= 1)
  delta: 0.001                 # softmin temperature
  softmin: mean                # mean (paper; bound checked) | sum (conservative)
center_b: null                 # m; null: the env's cloud_origin_b (Go2Nav: LiDAR, 0.25 m up)
qp:
  gamma: 2.0                   # 1/s, class-K gain
  weights: [1.0, 1.1, 1.2]     # diagonal of W
  lower: null                  # null: use the action space's bounds (use_action_bounds)
  upper: null
  n_extra: 0
  fallback: max_ascent         # max_ascent | zero
  method: auto                 # auto | closed_form | osqp
  eps: 1.0e-6
  max_iter: 4000
use_action_bounds: true
cloud_source: info             # info | obs
cloud_key: points_b
mask_key: mask
timing: true                   # solve_time / filter_time in info['safety']
fault:                         # scan watchdog: a stale or degraded scan
  policy: stop                 # stop | slow | pass (pass: apply, still report)
  stale_periods: 2             # stale: stamp not advanced / older for > 2 control periods
  max_invalid_fraction: 0.5    # degraded: more invalid rays / all rays than this
  slow_speed: 0.2              # m/s, linear speed cap of policy slow
  control_dt: null             # s; null: the env's (env.unwrapped.dt / config.control_dt)
range_margin: auto             # m, rays shortened toward the sensor; auto: k * env's range_noise_std
range_margin_k: 3.0            # k of auto (a Gaussian range reads > 3 std too long on 0.13 % of rays)
obstacle_speed: 0.0            # m/s, bound on any world point's speed (0: static scene)
scan_latency: 0.0              # s, scan age when its command starts (motion margin)
obstacle_velocity: bound       # bound | estimate (single-env filter: scan-to-scan estimates)
velocity_error: 0.0            # m/s, bound on an estimate's error (estimate)
