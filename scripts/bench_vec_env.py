#!/usr/bin/env python
"""Benchmark the batched Go2Nav env: env steps per second against the number of envs.

Rows (``--body``: the kinematic Go2 of ``pcbf_gym/Go2Nav-v0``, or the legged Go2 of
``pcbf_gym/Go2NavLegged-v0`` walking on the packaged policy, MuJoCo's C rollout physics on
the CPU, MuJoCo Warp on CUDA; default paper worlds and 1024-ray ring LiDAR, cloud
observations, random full-range actions, autoresets included in the timing):

* ``bare``: ``Go2NavVecEnv`` alone, on ``--device``;
* ``filter``: wrapped in ``VesselSafetyFilterVec`` (Warp backend, clouds read from the
  observation);
* ``filter_mariner``: ``VesselSafetyFilterVec(MarinerSubgoalVec(env))``, Mariner's subgoal
  at 2 Hz (every 5 steps, all envs in one Warp batch) under the filter;
* ``single-bare`` / ``single-filter``: the single ``Go2NavEnv`` of the same body (and
  ``VesselSafetyFilter``) on the CPU, measured in the same run: the baseline.

``steps_per_s`` counts env steps (``num_envs`` per batched step). Every env (single
and batched) draws its worlds from paper worlds ``0..--worlds - 1``, generated before
any timing (generating one takes 3 ms of Python; a GPU trainer likewise builds its
terrains once), so the rows time stepping, not world generation. One thread per process
(``OMP_NUM_THREADS=1`` unless set), no core pinning.

Usage:
    python scripts/bench_vec_env.py [--num-envs 1,64,1024] [--steps 100] [--device cpu]
        [--body kinematic,legged] [--worlds 1024] [--json out.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import gymnasium as gym
import numpy as np
import torch

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.envs import Go2NavEnv
from pcbf_gym.utils.bench import machine_info, print_table, write_json
from pcbf_gym.worlds import PaperWorldConfig, prefetch_paper_worlds
from pcbf_gym.wrappers import MarinerSubgoalVec, VesselSafetyFilter, VesselSafetyFilterVec

IDS = {"kinematic": "pcbf_gym/Go2Nav-v0", "legged": "pcbf_gym/Go2NavLegged-v0"}
COLUMNS = ["device", "body", "config", "num_envs", "steps_per_s"]
VECTOR_CONFIGS = ("bare", "filter", "filter_mariner")
WARMUP_STEPS = 5


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


def _time_steps(step: Callable[[np.ndarray], Any], actions: np.ndarray, device: str) -> float:
    """Seconds for ``step`` over every action batch after a warm-up."""
    for a in actions[:WARMUP_STEPS]:
        step(a)
    _sync(device)
    t0 = time.perf_counter()
    for a in actions[WARMUP_STEPS:]:
        step(a)
    _sync(device)
    return time.perf_counter() - t0


def _actions(rng: np.random.Generator, steps: int, shape: tuple[int, ...], box: Any) -> np.ndarray:
    return rng.uniform(box.low, box.high, (steps + WARMUP_STEPS, *shape)).astype(np.float32)


def world_source(n_worlds: int) -> dict[str, Any]:
    """The envs' ``world`` override: paper worlds ``0..n_worlds - 1``, generated now."""
    cfg = PaperWorldConfig()
    prefetch_paper_worlds(range(n_worlds), cfg)  # into paper_world's cache
    return {"paper": cfg, "id_range": (0, n_worlds)}


def bench_vector(
    config: str, num_envs: int, steps: int, device: str, body: str, world: dict[str, Any]
) -> dict[str, Any]:
    """One batched row: ``config`` is one of :data:`VECTOR_CONFIGS`, ``body`` of :data:`IDS`."""
    env = gym.make_vec(IDS[body], num_envs=num_envs, vectorization_mode="vector_entry_point",
                       device=device, world=world)  # fmt: skip
    if config == "filter_mariner":
        env = MarinerSubgoalVec(
            env, every=5, cloud_source="obs", cloud_key="points", backend="warp", device=device
        )
    if config != "bare":
        env = VesselSafetyFilterVec(
            env, cloud_source="obs", cloud_key="points", backend="warp", device=device
        )
    env.reset(seed=0)
    acts = _actions(np.random.default_rng(0), steps, (num_envs, 3), env.single_action_space)
    elapsed = _time_steps(env.step, acts, device)
    env.close()
    return {"device": device, "body": body, "config": config, "num_envs": num_envs,
            "steps_per_s": num_envs * steps / elapsed}  # fmt: skip


def bench_single(config: str, steps: int, body: str, world: dict[str, Any]) -> dict[str, Any]:
    """The baseline: one ``Go2NavEnv`` (``"single-bare"``) or filtered (``"single-filter"``)."""
    env: gym.Env = Go2NavEnv(body=body, world=world)
    if config == "single-filter":
        env = VesselSafetyFilter(env)
    env.reset(seed=0)
    acts = _actions(np.random.default_rng(0), steps, (3,), env.action_space)

    def step(a: np.ndarray) -> None:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()

    elapsed = _time_steps(step, acts, "cpu")
    return {"device": "cpu", "body": body, "config": config, "num_envs": 1,
            "steps_per_s": steps / elapsed}  # fmt: skip


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--num-envs must be integers, got {text!r}") from err
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"--num-envs must be integers >= 1, got {text!r}")
    return sizes


def _bodies(text: str) -> list[str]:
    bodies = text.split(",")
    if not bodies or any(b not in IDS for b in bodies):
        raise argparse.ArgumentTypeError(f"--body must list {sorted(IDS)}, got {text!r}")
    return bodies


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--num-envs", type=_sizes, default=[1, 64, 1024], help="comma-separated")
    ap.add_argument("--steps", type=int, default=100, help="timed batched steps per row")
    ap.add_argument("--device", default="cpu", help="'cpu' or 'cuda[:N]' for the batched rows")
    ap.add_argument("--body", type=_bodies, default=["kinematic"], help="kinematic,legged")
    ap.add_argument("--worlds", type=int, default=1024, help="paper worlds the envs draw from")
    ap.add_argument("--json", metavar="PATH", help="also write results as JSON ('-' = stdout)")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    if args.worlds < 1:
        ap.error(f"--worlds must be >= 1, got {args.worlds}")
    world = world_source(args.worlds)
    rows = []
    for body in args.body:
        rows += [bench_single(c, args.steps, body, world) for c in ("single-bare", "single-filter")]
        for n in args.num_envs:
            rows += [
                bench_vector(c, n, args.steps, args.device, body, world) for c in VECTOR_CONFIGS
            ]
    print_table(rows, COLUMNS, title=f"Go2Nav env steps/s ({args.steps} timed steps per row)")
    if args.json:
        write_json(args.json, {"machine": machine_info(), "worlds": args.worlds, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
