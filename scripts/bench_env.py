#!/usr/bin/env python
"""Benchmark the bare Go2Nav env: steps per second and reset time, one process, one core.

"Bare" means ``Go2NavEnv`` itself, without Gymnasium's checker/order/time-limit
wrappers. Each row uses a fixed sequence of random actions; episodes that end are reset
(resets are timed separately and excluded from the step figure).

``--dynamic`` adds the first rows again with moving obstacles (``motion=MotionConfig()``,
the defaults of ``pcbf_gym/Go2NavDynamic-v0``), to time what the motion costs.

Usage:
    python scripts/bench_env.py [--steps 5000] [--json out.json] [--quick] [--dynamic]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np

from pcbf_gym.envs import Go2NavEnv
from pcbf_gym.utils.bench import machine_info, pin_to_one_core, print_table, write_json
from pcbf_gym.utils.logs import configure_logging

TARGET_STEPS_PER_S = 3000.0
TARGET_RESET_MS = 20.0


def bench(label: str, steps: int, targeted: bool = True, **overrides) -> dict:
    """Time ``steps`` random-action steps of one configuration (targets: ring LiDAR)."""
    env = Go2NavEnv(**overrides)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = (rng.uniform(-1, 1, (steps, 3)) * [0.6, 0.3, 1.0]).astype(np.float32)
    step_time, resets = 0.0, []
    for a in actions:
        t0 = time.perf_counter()
        _, _, term, _, _ = env.step(a)
        step_time += time.perf_counter() - t0
        if term:
            t0 = time.perf_counter()
            env.reset()
            resets.append(time.perf_counter() - t0)
    for _ in range(50):
        t0 = time.perf_counter()
        env.reset()
        resets.append(time.perf_counter() - t0)
    sps = steps / step_time
    reset_ms = statistics.median(resets) * 1e3
    return {
        "config": label,
        "steps_per_s": sps,
        "step_us": 1e6 / sps,
        "reset_ms": reset_ms,
        "target_steps_per_s": TARGET_STEPS_PER_S if targeted else None,
        "target_reset_ms": TARGET_RESET_MS if targeted else None,
        "meets_target": (sps >= TARGET_STEPS_PER_S and reset_ms <= TARGET_RESET_MS)
        if targeted
        else None,
    }


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-pin", action="store_true")
    ap.add_argument("--dynamic", action="store_true", help="also time moving obstacles")
    args = ap.parse_args(argv)
    core = None if args.no_pin else pin_to_one_core()
    steps = 300 if args.quick else args.steps
    rows = [
        bench("paper worlds, 1024-ray ring, cloud obs", steps),
        bench("paper worlds, 1024-ray ring, sectors obs", steps, observation={"mode": "sectors"}),
        bench(
            "paper worlds, lag 0.1 s + noise",
            steps,
            robot={"tau": 0.1, "noise_std": (0.05, 0.05, 0.1)},
        ),
    ]
    if args.dynamic:
        rows += [
            bench("moving obstacles, 1024-ray ring, cloud obs", steps, False, motion={}),
            bench("moving obstacles, 1024-ray ring, sectors obs", steps, False, motion={},
                  observation={"mode": "sectors"}),
        ]
    if not args.quick:
        rows.append(
            bench(
                "paper worlds, 16x1024 3D LiDAR",
                max(steps // 10, 100),
                False,
                lidar={"mode": "multi"},
            )
        )
    info = machine_info() | {"pinned_core": core}
    print_table(
        rows,
        ["config", "steps_per_s", "step_us", "reset_ms", "meets_target"],
        title=f"bench_env  cpu={info['cpu']}  pinned_core={core}",
    )
    if args.json:
        write_json(args.json, {"machine": info, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
