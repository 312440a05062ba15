#!/usr/bin/env python
"""Memory soak of the safety filter: resident memory over many filtered env steps.

For each filter backend (``VesselSafetyFilterVec`` with ``backend="numpy"`` and
``backend="warp"``, inter-sample check and scan watchdog on, as built by default) the
script runs ``--steps`` filtered steps of one ``pcbf_gym/Go2Nav-v0`` (paper worlds,
random commands over the whole action box, autoresets included) whose LiDAR drops each
ray with probability ``--dropout``, so every scan holds a different number of valid
points. The filter is called with exactly that many (one env: no padding), which is
the case the Warp runtimes' size-keyed caches must keep bounded; the script counts the
steps whose count differs from the step before (``count_changed``) to show it.

Per backend it reports the process's resident set size (``rss_*_mib``, after a garbage
collection) at the start (before the env is built), after ``--warmup`` steps and at
the end, and ``growth_mib`` = end - after warm-up; target: below ``TARGET_GROWTH_MIB``
(5 MiB) over 100,000 steps. ``rss_trace_mib`` in the JSON samples the RSS 20 times
over the run.

Usage:
    python scripts/soak.py [--steps 100000] [--warmup 5000] [--backends numpy warp]
        [--rays 512] [--dropout 0.3] [--json out.json] [--quick]
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections.abc import Sequence
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import gymnasium as gym
import numpy as np

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.utils import bench
from pcbf_gym.utils.logs import configure_logging
from pcbf_gym.wrappers import VesselSafetyFilterVec

BACKENDS = ("numpy", "warp")
TARGET_GROWTH_MIB = 5.0
TRACE_POINTS = 20
COLUMNS = [
    "backend", "device", "steps", "count_changed", "points_min", "points_max",
    "rss_start_mib", "rss_warm_mib", "rss_end_mib", "growth_mib", "steps_per_s",
    "meets_target",
]  # fmt: skip


def _rss() -> float:
    gc.collect()
    return bench.rss_mib()


def soak(backend: str, device: str, steps: int, warmup: int, rays: int, dropout: float,
         seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """One backend's row: ``steps`` filtered steps, RSS at start, after warm-up and end."""
    rss_start = _rss()
    lidar = {"n_rays": rays, "dropout_prob": dropout}
    venv = gym.make_vec("pcbf_gym/Go2Nav-v0", num_envs=1, vectorization_mode="sync", lidar=lidar)
    env = VesselSafetyFilterVec(venv, backend=backend, device=device)
    rng = np.random.default_rng(seed)
    low, high = env.single_action_space.low, env.single_action_space.high
    env.reset(seed=seed)
    counts = np.empty(steps, np.int64)
    trace, every = [], max(1, steps // TRACE_POINTS)
    rss_warm, t0 = rss_start, time.perf_counter()
    for i in range(steps):
        if i == warmup:
            rss_warm, t0 = _rss(), time.perf_counter()
        counts[i] = env.cloud[0].shape[1]  # the size the barrier is called with
        env.step(rng.uniform(low, high, (1, 3)).astype(np.float32))
        if i % every == 0:
            trace.append(round(bench.rss_mib(), 2))
    elapsed = time.perf_counter() - t0
    rss_end = _rss()
    env.close()
    growth = rss_end - rss_warm
    return {
        "backend": backend,
        "device": device,
        "steps": steps,
        "warmup": warmup,
        "count_changed": int(np.count_nonzero(np.diff(counts))),
        "points_min": int(counts.min()),
        "points_max": int(counts.max()),
        "rss_start_mib": round(rss_start, 2),
        "rss_warm_mib": round(rss_warm, 2),
        "rss_end_mib": round(rss_end, 2),
        "growth_mib": round(growth, 2),
        "steps_per_s": round((steps - warmup) / elapsed, 1),
        "meets_target": growth < TARGET_GROWTH_MIB,
        "rss_trace_mib": trace,
    }


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    bench.add_common_args(ap)
    ap.add_argument("--steps", type=int, default=100_000, help="filtered steps per backend")
    ap.add_argument("--warmup", type=int, default=5000, help="steps before the warm RSS")
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=BACKENDS)
    ap.add_argument("--rays", type=int, default=512, help="LiDAR rays")
    ap.add_argument("--dropout", type=float, default=0.3, help="ray dropout probability")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.warmup = 2000, 500
    if args.steps < 2:
        ap.error(f"--steps must be >= 2, got {args.steps}")
    if not 0 <= args.warmup < args.steps:
        ap.error(f"--warmup must be in [0, --steps), got {args.warmup}")
    if args.rays < 1:
        ap.error(f"--rays must be >= 1, got {args.rays}")
    if not 0.0 < args.dropout < 1.0:
        ap.error(f"--dropout must be in (0, 1) so that the point count varies, got {args.dropout}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    configure_logging()
    args = parse_args(argv)
    cuda = bench.cuda_devices(args.device)
    core = None if args.no_pin else bench.pin_to_one_core()
    rows = [
        soak(b, cuda[0] if cuda and b == "warp" else "cpu", args.steps, args.warmup, args.rays,
             args.dropout)
        for b in args.backends
    ]  # fmt: skip
    settings = {"rays": args.rays, "dropout": args.dropout, "target_growth_mib": TARGET_GROWTH_MIB}
    info = bench.machine_info() | {"pinned_core": core, "gpus": cuda} | settings
    bench.report("soak", rows, COLUMNS, info, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
