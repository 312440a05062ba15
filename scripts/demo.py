#!/usr/bin/env python
"""The paper's complete pipeline on one world, with a summary, a top-down plot and a video.

Global RRT* waypoints (on a map that may miss some obstacles) -> Mariner preview subgoal
-> performance controller -> Vessel CBF-QP filter -> the Go2. Prints a one-screen
summary and writes ``<out>/demo.png`` (obstacles: mapped vs new, global path, driven
path, LiDAR scans, needle fans) and ``<out>/demo.gif`` (the run).

The summary's ``filter_us_median`` and ``mariner_us_median`` are wall times per call.
Capturing video frames between steps (software EGL on a CPU-only machine) makes the
filter read about 4x slower (~210 us against ~50 us on this project's 2-core VM; most
likely the rendering evicts it from the caches); time with ``--video none``, as
``scripts/bench_planner.py`` does. ``timed_with_video`` in the summary says which it was.

Usage:
    python scripts/demo.py                         # paper world 0, 2 unmapped obstacles
    python scripts/demo.py --world wall --no-mariner   # the CBF-QP's spurious equilibrium
    python scripts/demo.py --world-id 7 --map-exclude 0 --video none
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import pcbf_gym  # noqa: F401  (registers the environments)
from agents.performance import PerformanceController
from pcbf_gym.utils.frames import path_length, to_world
from pcbf_gym.utils.logs import configure_logging
from pcbf_gym.utils.optional import require_extra
from pcbf_gym.worlds import World
from pcbf_gym.wrappers import GlobalWaypoints, MarinerSubgoal, VesselSafetyFilter

ENV_IDS = {
    "paper": "pcbf_gym/Go2Nav-v0",
    "wall": "pcbf_gym/Go2NavWall-v0",
    "empty": "pcbf_gym/Go2NavEmpty-v0",
}


@dataclass
class Trace:
    """What the run leaves behind for the summary and the plots."""

    poses: list[np.ndarray] = field(default_factory=list)
    scans_w: list[np.ndarray] = field(default_factory=list)
    fans_w: list[tuple[np.ndarray, np.ndarray, int]] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    min_dist: float = np.inf
    collisions: int = 0
    interventions: int = 0
    filter_times: list[float] = field(default_factory=list)
    mariner_times: list[float] = field(default_factory=list)


def _to_world_xy(points_b: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``(K, 2)`` world x, y of body-frame points (the plot is top-down)."""
    return to_world(np.asarray(points_b)[:, :2], pose)


def build(args: argparse.Namespace) -> gym.Env:
    env = gym.make(
        ENV_IDS[args.world],
        render_mode=None if args.video == "none" else "rgb_array",
        render={"camera": "top", "width": 640, "height": 480, "lidar_stride": 8},
    )
    if not args.no_global:
        env = GlobalWaypoints(env, planner={"planning_time": args.plan_time, "seed": args.seed + 1})
    if not args.no_mariner:
        env = MarinerSubgoal(env, mode="replace", backend="warp")
    if not args.no_filter:
        env = VesselSafetyFilter(env)
    return env


def world_options(args: argparse.Namespace) -> dict:
    """The reset options that pick the world (a paper world by id; the others are fixed)."""
    return {"world_id": args.world_id} if args.world == "paper" else {}


def drawn_world(env: gym.Env, args: argparse.Namespace) -> World:
    """The world the run will drive in, drawn by a reset of the bare env.

    The map's excluded obstacles are counted before the wrapped reset that plans on the
    map; the run's own reset (same seed and options) draws the same world again.
    """
    env.unwrapped.reset(seed=args.seed, options=world_options(args))
    return env.unwrapped.world


def run(env: gym.Env, args: argparse.Namespace, exclude: list[int]) -> tuple[dict, Trace]:
    options = {"highlight": exclude, **world_options(args)}
    if not args.no_global:
        options["map_exclude"] = exclude
    ctrl = PerformanceController()
    obs, info = env.reset(seed=args.seed, options=options)
    tr = Trace(poses=[info["pose"]])
    t0 = time.perf_counter()
    for step in range(args.max_steps):
        obs, _, term, trunc, info = env.step(ctrl.act(obs))
        tr.poses.append(info["pose"])
        tr.min_dist = min(tr.min_dist, info["min_obstacle_distance"])
        tr.collisions += info["collision"]
        if "safety" in info:
            tr.interventions += info["safety"]["intervened"]
            tr.filter_times.append(info["safety"]["filter_time"])
        if "mariner" in info and info["mariner"]["updated"]:
            m = info["mariner"]
            tr.mariner_times.append(m["plan_time"])
            if len(tr.mariner_times) % 4 == 1:
                tr.fans_w.append(
                    (_to_world_xy(m["tips_b"], info["pose"]), info["pose"].copy(), m["index"])
                )
        if step % 25 == 0:
            tr.scans_w.append(_to_world_xy(info["points_b"], info["pose"]))
        if args.video != "none" and step % args.frame_every == 0:
            tr.frames.append(env.render())
        if term or trunc:
            break
    poses = np.array(tr.poses)
    summary = {
        "world": env.unwrapped.world.name,
        "success": bool(info["success"]),
        "steps": step + 1,
        "sim_time_s": (step + 1) * env.unwrapped.config.control_dt,
        "wall_time_s": time.perf_counter() - t0,
        "path_length_m": path_length(poses[:, :2]),
        "min_obstacle_distance_m": tr.min_dist,
        "collision_steps": tr.collisions,
        "interventions": tr.interventions,
        "timed_with_video": args.video != "none",
        "filter_us_median": 1e6 * statistics.median(tr.filter_times) if tr.filter_times else None,
        "mariner_us_median": 1e6 * statistics.median(tr.mariner_times)
        if tr.mariner_times
        else None,
    }
    return summary, tr


def plot(env: gym.Env, tr: Trace, exclude: list[int], path: Path) -> None:
    matplotlib = require_extra("matplotlib", extra="viz", user="the demo's plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    world = env.unwrapped.world
    fig, ax = plt.subplots(figsize=(7, 7))
    for i, o in enumerate(world.obstacles):
        color = "#d9552b" if i in exclude else "#9c7b5c"
        if hasattr(o, "radius"):
            ax.add_patch(Circle(o.center, o.radius, color=color))
        else:
            hx, hy = o.half_size
            ax.add_patch(
                Rectangle(
                    (o.center[0] - hx, o.center[1] - hy),
                    2 * hx,
                    2 * hy,
                    angle=np.degrees(o.yaw),
                    rotation_point="center",
                    color=color,
                )
            )
    for scan in tr.scans_w:
        ax.scatter(scan[:, 0], scan[:, 1], s=1, color="#e02020", alpha=0.35)
    for tips, pose, chosen in tr.fans_w:
        for k, tip in enumerate(tips):
            ax.plot(
                [pose[0], tip[0]],
                [pose[1], tip[1]],
                color="#f2a541" if k != chosen else "#1f5fd1",
                lw=0.4 if k != chosen else 1.5,
                alpha=0.5 if k != chosen else 1.0,
            )
    inner = env
    while not isinstance(inner, GlobalWaypoints) and hasattr(inner, "env"):
        inner = inner.env
    if isinstance(inner, GlobalWaypoints):
        wp = inner.waypoints_w
        ax.plot(wp[:, 0], wp[:, 1], "--", color="#333333", lw=1.2, label="global path (RRT*)")
    poses = np.array(tr.poses)
    ax.plot(poses[:, 0], poses[:, 1], color="#1b9e4b", lw=2.0, label="driven path")
    ax.plot(*world.start[:2], "ko", label="start")
    ax.add_patch(Circle(world.goal, 0.5, color="#1b9e4b", alpha=0.3, label="goal"))
    ax.plot([], [], "s", color="#9c7b5c", label="mapped obstacle")
    ax.plot([], [], "s", color="#d9552b", label="new (not in map)")
    b = world.bounds
    ax.set(
        xlim=(b[0], b[1]),
        ylim=(b[2], b[3]),
        aspect="equal",
        xlabel="x [m]",
        ylabel="y [m]",
        title=f"{world.name}: Vessel + Mariner + RRT*",
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--world", choices=sorted(ENV_IDS), default="paper")
    ap.add_argument("--world-id", type=int, default=0, help="benchmark world k (paper worlds)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--map-exclude", type=int, default=2, help="obstacles left out of the planner's map"
    )
    ap.add_argument("--no-filter", action="store_true", help="no Vessel CBF-QP")
    ap.add_argument("--no-mariner", action="store_true", help="no Mariner subgoals")
    ap.add_argument("--no-global", action="store_true", help="no RRT* waypoints (target = goal)")
    ap.add_argument("--max-steps", type=int, default=600)
    ap.add_argument("--plan-time", type=float, default=0.5, help="RRT* budget, s")
    ap.add_argument("--video", choices=["gif", "none"], default="gif")
    ap.add_argument("--frame-every", type=int, default=2, help="video frame every k steps")
    ap.add_argument("--out", default="outputs/demo")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = build(args)
    exclude = list(range(min(args.map_exclude, len(drawn_world(env, args).obstacles))))
    summary, tr = run(env, args, exclude)
    print(
        "pcbf_gym demo: "
        + ", ".join(
            n
            for n, off in (
                ("RRT*", args.no_global),
                ("Mariner", args.no_mariner),
                ("Vessel", args.no_filter),
            )
            if not off
        )
    )
    for k, v in summary.items():
        print(f"  {k:26s} {v:.4g}" if isinstance(v, float) else f"  {k:26s} {v}")
    plot(env, tr, exclude, out / "demo.png")
    print(f"  wrote {out / 'demo.png'}")
    if tr.frames:
        imageio = require_extra("imageio.v2", extra="viz", user="the demo's GIF")
        imageio.mimsave(out / "demo.gif", tr.frames, duration=0.1 * args.frame_every, loop=0)
        print(f"  wrote {out / 'demo.gif'} ({len(tr.frames)} frames)")
    env.close()
    return 0 if summary["collision_steps"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
