#!/usr/bin/env python
"""The paper pipeline on cluttered worlds under several inter-sample settings.

Each variant of the config (``configs/benchmark/intersample_cluttered.yaml``) is a set
of :class:`~pcbf_gym.wrappers.SafetyFilterConfig` overrides; every variant drives the
paper pipeline (Mariner's subgoal, the performance controller, the Vessel filter) once
in each world ``world_start .. world_start + n_worlds - 1`` of the config's world
generator, and reports per variant:

| column | meaning |
| --- | --- |
| success / timeout / collision | episodes that reached the goal / ran out of steps / hit |
| min h hold | least ``h_hold_min`` of ``info["safety"]``: the check's sub-times |
| min h dense | least ``h`` at ``--dense`` sub-times of every applied hold |
| min dist m | least robot-obstacle distance at the samples (the env's footprint distance) |
| tightened % | steps whose command the check changed |
| steps | mean steps of the successful episodes |
| filter ms | mean wall time of one filter call (barrier, QP and check) |

``min h hold`` is the barrier of the filter's cloud at the check's sub-times of the
hold of the command it returned (exact arcs, as the plant moves); ``min h dense``
re-evaluates the filter's cloud along the applied (watchdog-final) command at
``--dense`` sub-times (default 20, twice the check's), between the check's own, with
and without the check. ``--json`` writes these, the timeout worlds and every row.

Usage:
    nice python scripts/bench_intersample.py --workers 2 --json docs/results/x.json
    python scripts/bench_intersample.py --worlds 100013,100015 --variants default
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "configs" / "benchmark" / "intersample_cluttered.yaml"


def episode(args: tuple[dict, str, dict, int, int]) -> dict:
    """One episode of the pipeline in world ``world_id``: its row of the table."""
    bench, variant, overrides, world_id, dense = args
    import gymnasium as gym

    import pcbf_gym  # noqa: F401  (registers the envs)
    from agents.performance import PerformanceController
    from pcbf_gym.benchmark.episode import drive_episode
    from pcbf_gym.cbf.intersample import HoldCheck
    from pcbf_gym.wrappers import MarinerSubgoal, VesselSafetyFilter

    env = gym.make("pcbf_gym/Go2Nav-v0", world=bench["world"])
    env = MarinerSubgoal(env, mode="replace", backend="warp", mariner={"n_needles": 100})
    env = VesselSafetyFilter(env, vessel={"order": 1}, **overrides)
    core = env.core
    hold = core.hold
    check = None
    if hold is not None or dense:  # the dense check of the applied holds
        from pcbf_gym.cbf.intersample import IntersampleConfig
        from pcbf_gym.wrappers.safety_filter import hold_check_for

        base = hold if hold is not None else hold_check_for(
            env.unwrapped, IntersampleConfig(), core.barrier, None, None)  # fmt: skip
        check = HoldCheck(core.barrier, base.dt, dense, base.tau)
    stats = {"h_hold": np.inf, "h_dense": np.inf, "tightened": 0, "steps": 0, "t": []}
    state: dict = {}

    def on_step(info: dict) -> None:
        s = info["safety"]
        stats["steps"] += 1
        stats["t"].append(s["filter_time"])
        stats["h_hold"] = min(stats["h_hold"], s.get("h_hold_min", np.inf))
        stats["tightened"] += s.get("hold_status", "pass") != "pass"
        if check is not None and state.get("cloud") is not None:
            u = np.asarray(s["u_safe"], np.float64)[None]
            v0 = state["v0"]
            h = check.hold_h(state["cloud"][None], u, None if v0 is None else v0[None])
            stats["h_dense"] = min(stats["h_dense"], float(h.min()))
        state["cloud"], state["v0"] = core.cloud, core._velocity

    orig_observe = core.observe

    def observe(env_, obs, info, reset=False):  # the cloud and velocity of the next hold
        orig_observe(env_, obs, info, reset)
        if reset:
            state["cloud"], state["v0"] = core.cloud, core._velocity

    core.observe = observe
    t0 = time.perf_counter()
    ep = drive_episode(env, PerformanceController(), seed=bench["seed"],
                       options={"world_id": world_id}, max_steps=bench["max_steps"],
                       stop_on_truncation=False, on_step=on_step)  # fmt: skip
    env.close()
    return {
        "variant": variant,
        "world_id": world_id,
        "success": ep.success,
        "collision": ep.collision,
        "timeout": not (ep.success or ep.collision),
        "steps": ep.steps,
        "min_distance": ep.min_obstacle_distance,
        "min_h_hold": stats["h_hold"],
        "min_h_dense": stats["h_dense"],
        "tightened": stats["tightened"],
        "filter_ms": 1e3 * float(np.mean(stats["t"])),
        "wall_s": time.perf_counter() - t0,
    }


def summarise(rows: list[dict]) -> dict:
    """The table's columns of one variant's rows."""
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    steps = sum(r["steps"] for r in rows)
    return {
        "episodes": n,
        "success": sum(r["success"] for r in rows),
        "timeout": sum(r["timeout"] for r in rows),
        "collision": sum(r["collision"] for r in rows),
        "timeout_worlds": [r["world_id"] for r in rows if r["timeout"]],
        "collision_worlds": [r["world_id"] for r in rows if r["collision"]],
        "min_h_hold": min(r["min_h_hold"] for r in rows),
        "min_h_dense": min(r["min_h_dense"] for r in rows),
        "min_distance": min(r["min_distance"] for r in rows),
        "tightened_pct": 100.0 * sum(r["tightened"] for r in rows) / max(steps, 1),
        "mean_steps_success": float(np.mean([r["steps"] for r in ok])) if ok else None,
        "filter_ms": float(np.mean([r["filter_ms"] for r in rows])),
    }


def table(summary: dict[str, dict]) -> str:
    """The markdown table of :func:`summarise` per variant."""
    head = ("| variant | success | timeout | collision | min h hold | min h dense | "
            "min dist m | tightened % | steps | filter ms |")  # fmt: skip
    lines = [head, "|" + " --- |" * 10]
    for name, s in summary.items():
        steps = "-" if s["mean_steps_success"] is None else f"{s['mean_steps_success']:.1f}"
        lines.append(
            f"| {name} | {s['success']}/{s['episodes']} | {s['timeout']} | {s['collision']} | "
            f"{s['min_h_hold']:.4f} | {s['min_h_dense']:.4f} | {s['min_distance']:.3f} | "
            f"{s['tightened_pct']:.1f} | {steps} | {s['filter_ms']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), help="benchmark YAML")
    ap.add_argument("--variants", default="", help="comma list of the config's variants")
    ap.add_argument("--worlds", default="", help="comma list of world ids (default: config)")
    ap.add_argument("--workers", type=int, default=1, help="processes (1: in this one)")
    ap.add_argument("--dense", type=int, default=20, help="sub-times of the dense check")
    ap.add_argument("--json", default="", help="write the summary and rows here")
    args = ap.parse_args(argv)
    bench = yaml.safe_load(Path(args.config).read_text())
    variants = bench["variants"]
    names = args.variants.split(",") if args.variants else list(variants)
    unknown = [v for v in names if v not in variants]
    if unknown:
        ap.error(f"unknown variants {unknown}; the config has {list(variants)}")
    if args.workers < 1 or args.dense < 1:
        ap.error("--workers and --dense must be >= 1")
    start = bench["world_start"]
    worlds = ([int(w) for w in args.worlds.split(",")] if args.worlds
              else list(range(start, start + bench["n_worlds"])))  # fmt: skip
    tasks = [(bench, v, variants[v] or {}, w, args.dense) for v in names for w in worlds]
    t0 = time.perf_counter()
    if args.workers == 1:
        rows = [episode(t) for t in tasks]
    else:
        with Pool(args.workers) as pool:
            rows = pool.map(episode, tasks, chunksize=1)
    summary = {v: summarise([r for r in rows if r["variant"] == v]) for v in names}
    print(table(summary))
    for v, s in summary.items():
        print(f"{v}: timeouts {s['timeout_worlds']}, collisions {s['collision_worlds']}")
    wall = time.perf_counter() - t0
    print(f"{len(rows)} episodes in {wall:.0f} s ({args.workers} worker(s))")
    if args.json:
        out = {"config": bench, "args": vars(args), "wall_s": wall,
               "summary": summary, "table": table(summary), "rows": rows}  # fmt: skip
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
