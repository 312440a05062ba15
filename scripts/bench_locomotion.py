#!/usr/bin/env python
"""Benchmark a locomotion policy: velocity tracking, falls, and the legged env's speed.

Three sections, each a list of table rows (also written as JSON with ``--json``):

* ``tracking``: for each command profile, one episode of ``Go2LocomotionEnv`` with the
  command held, no randomisation and no observation noise; RMS error of ``(vx, vy)``
  (m/s) and of ``wz`` (rad/s) after a 0.5 s settling time. Targets: <= 0.1
  m/s for |v| <= 1 m/s, <= 0.2 rad/s for |wz| <= 2 rad/s. ``rms_v_step`` and
  ``rms_w_step`` are the same errors of the velocity averaged over each 0.1 s step of
  the navigation env (what its 10 Hz controller sees; the gait's within-step sway
  averages out). ``meets_target`` judges the stricter per-control-step figures.
* ``falls``: ``--fall-minutes`` of simulated time with the task's random commands and
  full domain randomisation, from each of ``--fall-seeds`` env seeds; falls per hour
  (target: none in 10 minutes, for every seed). New commands ramp in within the task's
  acceleration limits (``--no-command-ramp``: they jump).
* ``speed``: env steps per second of ``Go2NavEnv(body="legged")`` (10 Hz commands,
  the 1024-ray LiDAR) on one pinned core (target: >= 200).

Usage:
    python scripts/bench_locomotion.py --policy runs/locomotion/policy.npz
    python scripts/bench_locomotion.py --policy P --quick --json out.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from pcbf_gym.config import replace
from pcbf_gym.envs import Go2NavEnv
from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.locomotion import LocomotionConfig
from pcbf_gym.locomotion.env import Go2LocomotionEnv
from pcbf_gym.locomotion.evaluation import track_command, tracking_env
from pcbf_gym.robots.legged_policy import LocomotionPolicy
from pcbf_gym.utils.bench import machine_info, pin_to_one_core, print_table, write_json
from pcbf_gym.utils.logs import configure_logging

#: Command profiles (vx m/s, vy m/s, wz rad/s) of the tracking section.
PROFILES: dict[str, tuple[float, float, float]] = {
    "stand": (0.0, 0.0, 0.0),
    "slow_0.2": (0.2, 0.0, 0.0),  # the navigation env's approach speeds
    "forward_0.5": (0.5, 0.0, 0.0),
    "forward_1.0": (1.0, 0.0, 0.0),
    "backward_0.5": (-0.5, 0.0, 0.0),
    "lateral_0.5": (0.0, 0.5, 0.0),
    "yaw_0.4": (0.0, 0.0, 0.4),
    "yaw_1.0": (0.0, 0.0, 1.0),
    "yaw_2.0": (0.0, 0.0, 2.0),
    "arc": (0.6, 0.0, 0.8),
}
SETTLE = 0.5  # s
NAV_DT = Go2NavConfig().control_dt  # s, the navigation env's step


def tracking(policy: LocomotionPolicy, seconds: float) -> list[dict]:
    rows, env = [], tracking_env(seconds)
    for name, cmd in PROFILES.items():
        r = track_command(policy, cmd, seconds, settle=SETTLE, nav_dt=NAV_DT, env=env)
        rows.append(
            {
                "profile": name,
                "command": list(cmd),
                "rms_v": r.rms_v,
                "rms_w": r.rms_w,
                "rms_v_step": r.rms_v_step,
                "rms_w_step": r.rms_w_step,
                "fell": r.fell,
                "meets_target": r.meets_target,
            }
        )
    return rows


def falls(policy: LocomotionPolicy, minutes: float, seeds: int = 1, ramp: bool = True) -> dict:
    """Falls in ``minutes`` of random commands from each of ``seeds`` env seeds (1, 2, ...).

    ``ramp=False`` lifts the task's command acceleration limits: each new command
    then reaches the policy as a step.
    """
    cfg = LocomotionConfig()
    if not ramp:
        cfg = replace(cfg, max_lin_accel=0.0, max_yaw_accel=0.0)
    per_seed = [_falls_one_seed(policy, cfg, minutes, seed) for seed in range(1, seeds + 1)]
    total = sum(per_seed)
    return {
        "sim_minutes": minutes,
        "seeds": seeds,
        "command_ramp": ramp,
        "falls": total,
        "falls_per_seed": per_seed,
        "falls_per_hour": total * 60.0 / (minutes * seeds),
        "meets_target": total == 0 and minutes >= 10.0,
    }


def _falls_one_seed(
    policy: LocomotionPolicy, cfg: LocomotionConfig, minutes: float, seed: int
) -> int:
    env = Go2LocomotionEnv(cfg)
    obs, _ = env.reset(seed=seed)
    n_falls = 0
    for _ in range(round(60.0 * minutes / env.config.control_dt)):
        obs, _, term, trunc, info = env.step(policy.act(obs))
        if term or trunc:
            n_falls += int(info["fall"])
            obs, _ = env.reset()
    return n_falls


def speed(policy_path: str, seconds: float) -> dict:
    env = Go2NavEnv(body="legged", legged={"policy": policy_path}, world={"source": "empty"})
    env.reset(seed=0)
    cmd = np.array([0.5, 0.0, 0.0], np.float32)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(cmd)
        n += 1
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t0)
    return {"env_steps_per_s": rate, "target": 200.0, "meets_target": rate >= 200.0}


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="exported policy (.npz)")
    p.add_argument("--quick", action="store_true", help="short episodes (smoke test)")
    p.add_argument("--fall-minutes", type=float, default=10.0, help="simulated minutes")
    p.add_argument(
        "--fall-seeds",
        type=int,
        default=1,
        help="repeat the fall run from this many env seeds (rare falls need more than one)",
    )
    p.add_argument(
        "--no-command-ramp",
        action="store_true",
        help="falls: commands jump (no acceleration limit), the harder, unrealistic case",
    )
    p.add_argument("--json", help="also write results as JSON ('-' = stdout)")
    p.add_argument("--no-pin", action="store_true", help="do not pin to one CPU core")
    args = p.parse_args(argv)
    if args.fall_seeds < 1 or args.fall_minutes <= 0:
        print("--fall-seeds must be >= 1 and --fall-minutes > 0", file=sys.stderr)
        return 2
    if not args.policy.is_file():
        print(f"--policy {args.policy} is not a file", file=sys.stderr)
        return 2
    core = None if args.no_pin else pin_to_one_core()
    policy = LocomotionPolicy(args.policy)
    track = tracking(policy, 1.0 if args.quick else 5.0)
    minutes = 0.2 if args.quick else args.fall_minutes
    fall = falls(policy, minutes, args.fall_seeds, ramp=not args.no_command_ramp)
    fast = speed(str(args.policy), 1.0 if args.quick else 5.0)
    print_table(track, list(track[0]), "tracking")
    print_table([fall], list(fall), "\nfalls (random commands, full randomisation)")
    print_table([fast], list(fast), "\nlegged Go2NavEnv speed (one core)")
    if args.json:
        info = machine_info() | {"pinned_core": core, "policy": str(args.policy)}
        write_json(args.json, {"machine": info, "tracking": track, "falls": fall, "speed": fast})
    return 0


if __name__ == "__main__":
    sys.exit(main())
