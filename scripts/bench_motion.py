#!/usr/bin/env python
"""What moving obstacles cost: the same env static and moving, timed in alternation.

Three variants of one env, built side by side and stepped through the same actions in
interleaved blocks of ``--block`` steps (so a busy machine slows all of them alike):

* ``static``: ``motion=None``, the paper worlds as generated;
* ``moving``: ``motion={"crowd": (0, 0)}``: the same obstacles, about half of them
  moving (bounce, loops, circles), no pedestrians;
* ``dynamic``: ``motion={}`` (``pcbf_gym/Go2NavDynamic-v0``): as ``moving`` plus 2 to 4
  pedestrians, which are more obstacles for the ray cast and the filter too.

Rows: the single ``Go2NavEnv`` (``single``; with ``--filter``, under
``VesselSafetyFilter``; resets excluded from the timing) and the batched
``Go2NavVecEnv(rng="device")`` for each ``--num-envs`` (with ``--filter``, under
``VesselSafetyFilterVec``, Warp backend; autoresets included). ``cost`` is each
variant's time per step over the static one's, minus 1. Worlds: paper worlds
``0..--worlds - 1``; actions uniform over the action box. One thread.

Usage:
    python scripts/bench_motion.py [--num-envs 16,128] [--steps 200] [--filter]
        [--no-single] [--json out.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np
import torch
from bench_vec_env import MOTIONS  # the variants and their motion override

from pcbf_gym.envs import Go2NavEnv
from pcbf_gym.utils.bench import machine_info, print_table, write_json
from pcbf_gym.vector import Go2NavVecEnv
from pcbf_gym.wrappers import VesselSafetyFilter, VesselSafetyFilterVec


def _interleave(steppers: dict[str, Any], steps: int, block: int) -> dict[str, float]:
    """Seconds each ``stepper(i)`` spent over ``steps`` steps, run in alternating blocks."""
    spent = dict.fromkeys(steppers, 0.0)
    for start in range(0, steps, block):
        for name, step in steppers.items():
            spent[name] += sum(step(i) for i in range(start, min(start + block, steps)))
    return spent


def single_rows(steps: int, block: int, world: dict, filtered: bool) -> list[dict]:
    """The single env's rows (seconds per step exclude resets)."""
    rng = np.random.default_rng(0)
    acts = (rng.uniform(-1, 1, (steps, 3)) * [1.0, 1.0, 2.0]).astype(np.float32)

    def make(motion: Any) -> Any:
        env: Any = Go2NavEnv(world=world, motion=motion)
        env = VesselSafetyFilter(env) if filtered else env
        env.reset(seed=0)

        def step(i: int) -> float:
            t0 = time.perf_counter()
            _, _, term, trunc, _ = env.step(acts[i])
            dt = time.perf_counter() - t0
            if term or trunc:
                env.reset()
            return dt

        return step

    spent = _interleave({k: make(m) for k, m in MOTIONS.items()}, steps, block)
    return _rows(spent, "single", 1, steps, filtered)


def vector_rows(n: int, steps: int, block: int, world: dict, filtered: bool) -> list[dict]:
    """The batched env's rows (autoresets included)."""
    g = torch.Generator().manual_seed(0)
    low, high = torch.tensor([-1.0, -1.0, -2.0]), torch.tensor([1.0, 1.0, 2.0])
    acts = low + (high - low) * torch.rand((steps + 5, n, 3), generator=g)

    def make(motion: Any) -> Any:
        env: Any = Go2NavVecEnv(n, rng="device", world=world, motion=motion)
        if filtered:
            env = VesselSafetyFilterVec(env, backend="warp", cloud_source="obs",
                                        cloud_key="points")  # fmt: skip
        env.reset(seed=0)
        for a in acts[steps:]:  # warm-up: kernels and buffers
            env.step(a)

        def step(i: int) -> float:
            t0 = time.perf_counter()
            env.step(acts[i])
            return time.perf_counter() - t0

        return step

    spent = _interleave({k: make(m) for k, m in MOTIONS.items()}, steps, block)
    return _rows(spent, "vector", n, steps, filtered)


def _rows(spent: dict[str, float], env: str, n: int, steps: int, filtered: bool) -> list[dict]:
    return [{"env": env, "filter": filtered, "num_envs": n, "variant": k,
             "steps_per_s": n * steps / s, "cost": s / spent["static"] - 1.0}
            for k, s in spent.items()]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--num-envs", default="16,128", help="comma-separated batched sizes")
    ap.add_argument("--steps", type=int, default=200, help="timed steps per variant")
    ap.add_argument("--block", type=int, default=20, help="steps per interleaved block")
    ap.add_argument("--worlds", type=int, default=64, help="paper worlds the envs draw from")
    ap.add_argument("--filter", action="store_true", help="under the safety filter")
    ap.add_argument("--no-single", action="store_true", help="skip the single env")
    ap.add_argument("--json", metavar="PATH", help="also write results as JSON ('-' = stdout)")
    args = ap.parse_args(argv)
    try:
        sizes = [int(s) for s in args.num_envs.split(",") if s]
    except ValueError:
        ap.error(f"--num-envs must be integers, got {args.num_envs!r}")
    if min(sizes, default=1) < 1 or args.steps < 1 or args.block < 1 or args.worlds < 1:
        ap.error("--num-envs, --steps, --block and --worlds must be >= 1")
    world = {"id_range": (0, args.worlds)}
    rows = [] if args.no_single else single_rows(args.steps, args.block, world, args.filter)
    for n in sizes:
        rows += vector_rows(n, args.steps, args.block, world, args.filter)
    print_table(rows, ["env", "filter", "num_envs", "variant", "steps_per_s", "cost"],
                title=f"moving obstacles' cost ({args.steps} steps per variant)")  # fmt: skip
    if args.json:
        write_json(args.json, {"machine": machine_info(), "steps": args.steps,
                               "worlds": args.worlds, "rows": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
