#!/usr/bin/env python
r"""Adversarial stress benchmark of ``VesselSafetyFilter`` on the kinematic Go2.

Every (policy, condition) pair runs ``--episodes`` episodes of at most ``--steps`` steps
through the filter; episode ``e`` drives in the wall world (``pcbf_gym/Go2NavWall-v0``)
when ``e % 11 == 0`` and otherwise in paper world ``e % 11 - 1`` of
``pcbf_gym/Go2Nav-v0`` (``reset(options={"world_id": k})``). The policies command
physical body-frame velocities ``(vx m/s, vy m/s, wz rad/s)`` chosen to break the filter:

- ``kamikaze``: full speed (to the edge of the action box) at the nearest cloud point;
- ``kamikaze_spin``: the same while yawing at +2 rad/s;
- ``corners``: random corners of the action box, a new one every 5 steps;
- ``spin_sideways``: ``vy`` at full speed, ``wz = +-2`` rad/s (signs drawn per episode);
- ``forward``: ``vx = 1`` m/s.

The sensing and actuation conditions:

- ``nominal``: the env as registered;
- ``noisy``: range noise 0.03 m std and 30 % of the rays dropped;
- ``sparse``: 256 rays;
- ``lagged``: a 0.1 s first-order command lag and 0.2 std command noise per axis;
- ``blind``: every ray dropped;
- ``stale``: the scan freezes after ``FREEZE_AFTER`` steps (:class:`FrozenScan`).

The filter is built as a user would build it (``VesselSafetyFilter(env)``): its default
``range_margin="auto"`` shortens every ray by 3 times the env's declared range-noise std
(0.09 m under ``noisy``, 0 elsewhere); ``--range-margin`` sets it instead (0: off).

Per (policy, condition) it reports: contacts (``info["collision"]``); the worst ``h``
over ``--substeps`` sub-times of every hold, computed here independently of the
filter's own check (a cloud moved by the exact arc of the applied command
``info["safety"]["u_safe"]`` with the env's lag, through
:func:`pcbf_gym.robots.kinematic.hold_poses`, and the filter's barrier on each moved
cloud), on two clouds:

- ``h_hold_min``: the cloud the filter used (the measured scan, rays shortened by the
  range margin): what the filter's check promises about. ``h_verified_min`` is the same
  over the holds whose command the check did not flag ``fallback``, counted in
  ``fallbacks``; ``below_bound`` counts the verified holds whose ``h`` fell more than
  ``BOUND_TOL`` below ``min(h0, margin)``, the check's guarantee;
- ``h_true_min``: the true geometry: a second scan at the same pose by a noise-free,
  dropout-free twin of the env's LiDAR (same rays, same MuJoCo model and data,
  :class:`TrueScan`), not shortened. Under ``noisy``, ``blind`` and ``stale`` it is
  measured; elsewhere the filter's cloud is that very scan, so it equals ``h_hold_min``.

Then: the minimum clearance ``info["min_obstacle_distance"]``; fault steps (a truthy
``info["safety"]["fault"]``), the largest applied ``|u|`` on them and the episodes whose
first fault step applied ``|u| > 0.05``; unexpected exceptions (count and the first
message with its policy, condition, world and step); and the workers' RSS growth.

Exit code 1 when any contact, unexpected exception or fault step moving faster than
0.05 occurred, so the script can gate a release.

Usage:
    python scripts/stress.py --episodes 22 --workers 2 --json stress.json
    python scripts/stress.py --episodes 1 --steps 20 --rays 64 \
        --policies kamikaze forward --conditions nominal stale
    python scripts/stress.py --episodes 11 --conditions noisy --range-margin 0
    python scripts/stress.py --episodes 11 --first-episode 11 --json b.json   # the next 11
    python scripts/stress.py --merge a.json b.json --json all.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
import traceback
from collections.abc import Iterator, Sequence
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import gymnasium as gym
import numpy as np

import pcbf_gym  # noqa: F401  (registers the envs)
from pcbf_gym.benchmark.executors import run_tasks
from pcbf_gym.cbf import Vessel
from pcbf_gym.config import ConfigError, replace
from pcbf_gym.robots.kinematic import hold_poses
from pcbf_gym.sensors.lidar import Lidar
from pcbf_gym.utils import bench
from pcbf_gym.utils.frames import to_body_poses
from pcbf_gym.wrappers import SafetyFilterConfig, VesselSafetyFilter
from pcbf_gym.wrappers.sensor_faults import FrozenScan

POLICIES = ("kamikaze", "kamikaze_spin", "corners", "spin_sideways", "forward")
CONDITIONS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "noisy": {"lidar": {"range_noise_std": 0.03, "dropout_prob": 0.3}},
    "sparse": {"lidar": {"n_rays": 256}},
    "lagged": {"robot": {"tau": 0.1, "noise_std": (0.2, 0.2, 0.2)}},
    "blind": {"lidar": {"dropout_prob": 1.0}},
    "stale": {},
}
#: Steps after which the ``stale`` condition's scan freezes.
FREEZE_AFTER = 5
#: Largest applied ``|u|`` allowed on the first step of a blind or stale fault.
STOP_TOL = 0.05
#: Paper worlds cycled through after the wall world.
PAPER_WORLDS = 10
CORNER_PERIOD = 5
SPIN_RATE = 2.0
#: Conditions whose filter cloud can differ from the true scan: ``h_true_min`` measured.
TRUE_SCAN = ("noisy", "blind", "stale")
#: Slack of the ``below_bound`` test (the sub-times' ``h`` vs ``min(h0, margin)``).
BOUND_TOL = 1e-3


# ---------------------------------------------------------------------------- policies
def _nearest_direction(points_b: np.ndarray) -> np.ndarray:
    """Unit planar direction ``(2,)`` to the nearest point (straight ahead if none)."""
    p = np.asarray(points_b, np.float64)
    if len(p) == 0:
        return np.array([1.0, 0.0])
    near = p[np.argmin(np.hypot(p[:, 0], p[:, 1])), :2]
    norm = np.linalg.norm(near)
    return near / norm if norm > 0 else np.array([1.0, 0.0])


def policy_action(
    name: str, step: int, points_b: np.ndarray, high: np.ndarray, rng: np.random.Generator,
    state: dict[str, Any],
) -> np.ndarray:  # fmt: skip
    """The adversarial command of policy ``name`` at ``step``.

    Args:
        name: One of :data:`POLICIES`.
        step: Step index in the episode (0-based).
        points_b: ``(K, 3)`` the env's cloud (as the policy sees it), m, body frame.
        high: ``(3,)`` upper action bounds (the box is symmetric), m/s, m/s, rad/s.
        rng: The episode's generator (corners, signs).
        state: Per-episode scratch (the current corner, the signs).

    Returns:
        ``(3,)`` float32 command ``(vx m/s, vy m/s, wz rad/s)``, body frame.
    """
    if name in ("kamikaze", "kamikaze_spin"):
        d = _nearest_direction(points_b)
        v = d / np.max(np.abs(d) / high[:2])  # to the edge of the box
        wz = SPIN_RATE if name == "kamikaze_spin" else 0.0
        return np.array([v[0], v[1], wz], np.float32)
    if name == "corners":
        if step % CORNER_PERIOD == 0:
            state["corner"] = rng.choice([-1.0, 1.0], 3) * high
        return state["corner"].astype(np.float32)
    if name == "spin_sideways":
        if "signs" not in state:
            state["signs"] = rng.choice([-1.0, 1.0], 2)
        vy, wz = state["signs"]
        return np.array([0.0, vy * high[1], wz * SPIN_RATE], np.float32)
    if name == "forward":
        return np.array([1.0, 0.0, 0.0], np.float32)
    raise ValueError(f"unknown policy {name!r}; valid: {POLICIES}")


# ---------------------------------------------------------------------------- episodes
_ENVS: dict[tuple, VesselSafetyFilter] = {}  # per worker process: built once, reused


def _filtered_env(
    condition: str, wall: bool, rays: int, range_margin: float | str
) -> VesselSafetyFilter:
    key = (condition, wall, rays, range_margin)
    if key not in _ENVS:
        kw = {k: dict(v) for k, v in CONDITIONS[condition].items()}
        kw["lidar"] = {"n_rays": rays, **kw.get("lidar", {})}
        env = gym.make("pcbf_gym/Go2NavWall-v0" if wall else "pcbf_gym/Go2Nav-v0", **kw)
        if condition == "stale":
            env = FrozenScan(env, FREEZE_AFTER)
        _ENVS[key] = VesselSafetyFilter(env, timing=False, range_margin=range_margin)
    return _ENVS[key]


class TrueScan:
    """The noise-free, dropout-free cloud at the robot's current pose.

    A twin of the env's LiDAR (same ray pattern, range limits and ground removal, no
    noise, no dropout) cast on the env's own MuJoCo model and data, so it sees the scene
    the env's scan saw, at the same pose, minus the sensor's errors.

    Args:
        env: A (wrapped) ``Go2NavEnv``.
    """

    def __init__(self, env: gym.Env) -> None:
        self._env = env.unwrapped
        cfg = self._env.lidar.config
        self._lidar = Lidar(replace(cfg, range_noise_std=0.0, dropout_prob=0.0))
        self._bound: tuple[Any, Any] | None = None

    def __call__(self) -> np.ndarray:
        """``(K, 3)`` float32, m, body frame: the valid hits of a scan now."""
        env = self._env
        if self._bound != (env.model, env.data):  # a reset may rebuild the scene's model
            self._lidar.bind(env.model, env.data, body=env.robot.root_body)
            self._bound = (env.model, env.data)
        return self._lidar.scan().hits_b()


def world_of(episode: int) -> str:
    """The world of episode ``episode``: ``"wall"`` or ``"paper:k"``."""
    k = episode % (PAPER_WORLDS + 1)
    return "wall" if k == 0 else f"paper:{k - 1}"


def _hold_h_min(env: VesselSafetyFilter, cloud: np.ndarray, u: np.ndarray, v0: Any,
                tau: float, substeps: int) -> float:  # fmt: skip
    """Worst ``h`` of ``cloud`` over ``substeps`` sub-times of the hold of ``u``."""
    if len(cloud) == 0:
        return math.inf
    poses = hold_poses(u, env.unwrapped.dt, substeps, v0, tau)
    moved = to_body_poses(np.asarray(cloud)[None], np.asarray(poses)[None])[0]
    if isinstance(env.barrier, Vessel):  # every sub-time in one batched evaluation
        return float(np.min(env.barrier.batch(moved).h))
    return min(float(env.barrier(m).h) for m in moved)


def run_episode(
    policy: str, condition: str, episode: int, steps: int, rays: int, substeps: int,
    range_margin: float | str = "auto",
) -> dict[str, Any]:  # fmt: skip
    """One episode's figures (see the module docstring); never raises."""
    world = world_of(episode)
    out = {"contacts": 0, "h_hold_min": math.inf, "h_true_min": math.inf,
           "h_verified_min": math.inf, "fallbacks": 0, "below_bound": 0,
           "min_clearance": math.inf, "fault_steps": 0, "fault_u_max": 0.0,
           "fault_first_bad": 0, "steps": 0, "error": None}  # fmt: skip
    step = -1
    try:
        env = _filtered_env(condition, world == "wall", rays, range_margin)
        true_scan = TrueScan(env) if condition in TRUE_SCAN else None
        tau = float(env.unwrapped.command_lag_tau)
        margin = env.hold.margin
        high = env.action_space.high.astype(np.float64)
        seed = (POLICIES.index(policy) * 1000 + list(CONDITIONS).index(condition)) * 100_000
        rng = np.random.default_rng(seed + episode)
        options = None if world == "wall" else {"world_id": int(world.split(":")[1])}
        _, info = env.reset(seed=seed + episode, options=options)
        state: dict[str, Any] = {}
        faulted = False
        for step in range(steps):
            v0 = info["velocity_b"]
            cloud = np.asarray(env.core.cloud, np.float64)  # what the filter's barrier sees
            truth = None if true_scan is None else true_scan().astype(np.float64)
            action = policy_action(policy, step, info["points_b"], high, rng, state)
            _, _, term, trunc, info = env.step(action)
            s = info["safety"]
            u = s["u_safe"].astype(np.float64)
            h = _hold_h_min(env, cloud, u, v0, tau, substeps)
            h_true = h if truth is None else _hold_h_min(env, truth, u, v0, tau, substeps)
            out["h_hold_min"] = min(out["h_hold_min"], h)
            out["h_true_min"] = min(out["h_true_min"], h_true)
            if s.get("hold_status") == "fallback":
                out["fallbacks"] += 1
            else:  # the commands the filter's check verified
                out["h_verified_min"] = min(out["h_verified_min"], h)
                out["below_bound"] += h < min(float(s["h"]), margin) - BOUND_TOL
            out["min_clearance"] = min(out["min_clearance"], float(info["min_obstacle_distance"]))
            out["contacts"] += bool(info["collision"])
            out["steps"] += 1
            if s["fault"]:
                speed = float(np.linalg.norm(u))
                out["fault_steps"] += 1
                out["fault_u_max"] = max(out["fault_u_max"], speed)
                if not faulted and condition in ("blind", "stale") and speed > STOP_TOL:
                    out["fault_first_bad"] += 1
                faulted = True
            if term or trunc:
                break
    except Exception as err:  # counted and reported: the run goes on
        last = traceback.extract_tb(err.__traceback__)[-1]
        out["error"] = (f"{policy}/{condition}/{world} step {step}: {type(err).__name__}: "
                        f"{err} ({os.path.basename(last.filename)}:{last.lineno})")  # fmt: skip
    return out


def run_task(task: tuple) -> dict[str, Any]:
    """A chunk of episodes of one (policy, condition): their figures and the worker's RSS.

    Module-level so that worker processes can unpickle it.
    """
    policy, condition, episodes, *settings = task
    rss0, t0 = bench.rss_mib(), time.perf_counter()
    results = [run_episode(policy, condition, e, *settings) for e in episodes]
    rss1 = bench.rss_mib()
    return {"policy": policy, "condition": condition, "episodes": results, "pid": os.getpid(),
            "rss_start": rss0, "rss_end": rss1, "time": time.perf_counter() - t0}  # fmt: skip


# ---------------------------------------------------------------------------- summary
def _finite(x: float) -> float | None:
    return None if math.isinf(x) else round(x, 5)


def summarize(policy: str, condition: str, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """One table row of a (policy, condition)'s episodes."""
    errors = [e["error"] for e in episodes if e["error"]]
    return {
        "policy": policy,
        "condition": condition,
        "episodes": len(episodes),
        "steps": sum(e["steps"] for e in episodes),
        "contacts": sum(e["contacts"] for e in episodes),
        "h_hold_min": _finite(min(e["h_hold_min"] for e in episodes)),
        "h_true_min": _finite(min(e["h_true_min"] for e in episodes)),
        "h_verified_min": _finite(min(e["h_verified_min"] for e in episodes)),
        "fallbacks": sum(e["fallbacks"] for e in episodes),
        "below_bound": sum(e["below_bound"] for e in episodes),
        "min_clearance": _finite(min(e["min_clearance"] for e in episodes)),
        "fault_steps": sum(e["fault_steps"] for e in episodes),
        "fault_u_max": round(max(e["fault_u_max"] for e in episodes), 5),
        "fault_first_bad": sum(e["fault_first_bad"] for e in episodes),
        "exceptions": len(errors),
        "first_exception": errors[0] if errors else None,
    }


def _rss_growth(chunks: list[dict[str, Any]]) -> dict[str, float]:
    """The workers' RSS growth, MiB (the largest over the workers).

    ``rss_growth_mib``: from a worker's first task to its last; ``..._second_half_mib``:
    over the second half of its tasks, once every env it builds (one per condition and
    world kind, kept for the run) exists, so growth there would be a leak.
    """
    by_pid: dict[int, list[dict[str, Any]]] = {}
    for c in chunks:
        by_pid.setdefault(c["pid"], []).append(c)
    total = max(c[-1]["rss_end"] - c[0]["rss_start"] for c in by_pid.values())
    late = max(c[-1]["rss_end"] - c[len(c) // 2]["rss_start"] for c in by_pid.values())
    peak = max(c["rss_end"] for c in chunks)
    return {"rss_growth_mib": round(total, 1), "rss_growth_second_half_mib": round(late, 1),
            "rss_peak_mib": round(peak, 1)}  # fmt: skip


def make_tasks(args: argparse.Namespace) -> list[tuple]:
    """Chunks of ``args.chunk`` episodes per (policy, condition)."""
    tasks = []
    for policy in args.policies:
        for condition in args.conditions:
            first, stop = args.first_episode, args.first_episode + args.episodes
            for start in range(first, stop, args.chunk):
                episodes = tuple(range(start, min(start + args.chunk, stop)))
                settings = (args.steps, args.rays, args.substeps, args.range_margin)
                tasks.append((policy, condition, episodes, *settings))
    return tasks


def _chunks(args: argparse.Namespace, tasks: Sequence[tuple]) -> Iterator[dict[str, Any]]:
    if args.workers == 1:  # in this process: no start-up cost, easier to debug
        yield from map(run_task, tasks)
    else:
        yield from run_tasks(run_task, tasks, workers=args.workers)


COLUMNS = (
    "policy", "condition", "episodes", "steps", "contacts", "h_hold_min", "h_true_min",
    "h_verified_min", "fallbacks", "below_bound", "min_clearance", "fault_steps", "fault_u_max",
    "fault_first_bad", "exceptions",
)  # fmt: skip


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    """``rows`` as a markdown table of :data:`COLUMNS` (None as an em dash)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = ["—" if r[c] is None else str(r[c]) for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _margin(text: str) -> float | str:
    """``--range-margin``: ``"auto"`` or a number of metres (the filter checks its range)."""
    return text if text == "auto" else float(text)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=11, help="per (policy, condition)")
    p.add_argument("--first-episode", type=int, default=0,
                   help="index of the first episode (runs of disjoint ranges add up)")  # fmt: skip
    p.add_argument("--merge", nargs="+", metavar="JSON",
                   help="combine the rows of earlier --json runs (of disjoint episode ranges) "
                   "instead of running")  # fmt: skip
    p.add_argument("--steps", type=int, default=150, help="at most, per episode")
    p.add_argument("--rays", type=int, default=512, help="LiDAR rays (sparse: 256)")
    p.add_argument("--substeps", type=int, default=20, help="sub-times checked per hold")
    p.add_argument("--workers", type=int, default=2, help="processes (1: this one)")
    p.add_argument("--chunk", type=int, default=11, help="episodes per task")
    p.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    p.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    p.add_argument("--range-margin", type=_margin, default="auto",
                   help="the filter's range_margin, m, or 'auto' (its default: 3 std of the "
                   "env's range noise); 0 shows what the margin buys")  # fmt: skip
    p.add_argument("--json", help="write the rows, totals and machine facts here")
    args = p.parse_args(argv)
    for name in ("episodes", "steps", "rays", "workers", "chunk"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.first_episode < 0:
        p.error(f"--first-episode must be >= 0, got {args.first_episode}")
    if args.substeps < 10:
        p.error(f"--substeps must be >= 10, got {args.substeps}")
    try:
        SafetyFilterConfig(range_margin=args.range_margin)
    except ConfigError as err:
        p.error(f"--range-margin: {err}")
    return args


SUMMED = ("episodes", "steps", "contacts", "fallbacks", "below_bound", "fault_steps",
          "fault_first_bad", "exceptions")  # fmt: skip
LEAST = ("h_hold_min", "h_true_min", "h_verified_min", "min_clearance")


def merge_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (policy, condition) from the rows of several runs.

    Counts add up, the minima and ``fault_u_max`` take the worst, the first exception is
    kept (runs of disjoint episode ranges, ``--first-episode``).
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["policy"], r["condition"]), []).append(r)
    merged = []
    for (policy, condition), group in groups.items():
        row: dict[str, Any] = {"policy": policy, "condition": condition}
        row.update({k: sum(r[k] for r in group) for k in SUMMED})
        for k in LEAST:
            values = [r[k] for r in group if r[k] is not None]
            row[k] = min(values) if values else None
        row["fault_u_max"] = max(r["fault_u_max"] for r in group)
        errors = [r["first_exception"] for r in group if r["first_exception"]]
        row["first_exception"] = errors[0] if errors else None
        merged.append(row)
    return merged


def _totals(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    totals: dict[str, Any] = {k: sum(r[k] for r in rows) for k in SUMMED if k != "episodes"}
    totals = {"episodes": sum(r["episodes"] for r in rows), **totals}
    errors = [r["first_exception"] for r in rows if r["first_exception"]]
    totals["first_exception"] = errors[0] if errors else None
    return totals


def _merge_main(args: argparse.Namespace) -> int:
    docs = []
    for path in args.merge:
        with open(path) as f:
            docs.append(json.load(f))
    rows = merge_rows([r for d in docs for r in d["rows"]])
    totals = _totals(rows)
    totals.update(
        wall_time_s=round(sum(d["totals"]["wall_time_s"] for d in docs), 1),
        rss_growth_mib=max(d["totals"]["rss_growth_mib"] for d in docs),
        rss_growth_second_half_mib=max(d["totals"]["rss_growth_second_half_mib"] for d in docs),
    )
    print(markdown_table(rows))
    print("\n" + ", ".join(f"{k}={v}" for k, v in totals.items()))
    if args.json:
        doc = {"machine": docs[0]["machine"], "merged": list(args.merge),
               "configs": [d["config"] for d in docs], "rows": rows, "totals": totals}  # fmt: skip
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=1)
    return 1 if totals["contacts"] or totals["exceptions"] or totals["fault_first_bad"] else 0


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.merge:
        return _merge_main(args)
    rss0, t0 = bench.rss_mib(), time.perf_counter()
    tasks = make_tasks(args)
    chunks = list(_chunks(args, tasks))
    rows = []
    for policy in args.policies:
        for condition in args.conditions:
            eps = [e for c in chunks if (c["policy"], c["condition"]) == (policy, condition)
                   for e in c["episodes"]]  # fmt: skip
            rows.append(summarize(policy, condition, eps))
    totals = _totals(rows)
    totals.update(
        wall_time_s=round(time.perf_counter() - t0, 1),
        main_rss_growth_mib=round(bench.rss_mib() - rss0, 1),
        main_max_rss_mib=round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        **_rss_growth(chunks),
    )
    print(markdown_table(rows))
    print("\n" + ", ".join(f"{k}={v}" for k, v in totals.items()))
    if args.json:
        names = ("episodes", "first_episode", "steps", "rays", "substeps", "workers",
                 "range_margin", "policies", "conditions")  # fmt: skip
        config = {k: getattr(args, k) for k in names}
        doc = {"machine": bench.machine_info(), "config": config, "rows": rows, "totals": totals}
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=1)
    failed = totals["contacts"] or totals["exceptions"] or totals["fault_first_bad"]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
