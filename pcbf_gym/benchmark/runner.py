"""Run benchmark episodes: one (method, world) per task, in parallel, cached on disk.

Each task writes ``<cache>/<method>/<world_id>.json`` (metrics and the driven
trajectory); an interrupted run resumes by skipping tasks whose file exists. Worlds are
the seeded paper worlds (``world_id`` = generator seed, METHOD.md).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pcbf_gym.benchmark.metrics import EpisodeMetrics, episode_metrics

__all__ = ["EpisodeRecord", "RunConfig", "load_records", "run_all", "run_episode"]


@dataclass(frozen=True)
class RunConfig:
    """Episode settings shared by every task.

    Attributes:
        max_steps: Episode horizon (steps of 0.1 s); reaching it is a timeout.
        lidar_noise: LiDAR range noise std, m.
        seed: Reset seed (sensor noise); the world is fixed by its id.
        legged_policy: Exported locomotion policy (``.npz``): run the legged Go2 on it
            instead of the kinematic one ("" = kinematic). A fall ends the episode as a
            failure that is neither a collision nor a timeout.
    """

    max_steps: int = 600
    lidar_noise: float = 0.0
    seed: int = 0
    legged_policy: str = ""

    def env_kwargs(self) -> dict:
        """``Go2NavEnv`` overrides for these settings."""
        kw: dict = {"lidar": {"range_noise_std": self.lidar_noise}}
        if self.legged_policy:
            kw |= {"body": "legged", "legged": {"policy": self.legged_policy}}
        return kw


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished task: its metrics and the driven ``(T, 3)`` trajectory."""

    method: str
    world_id: int
    metrics: EpisodeMetrics
    poses: list[list[float]]


def _policy_tag(path: str) -> str:
    """Cache-folder suffix of a legged run: the policy's name and a hash of its bytes.

    A retrained ``policy.npz`` at the same path must not reuse the old episodes.
    """
    digest = hashlib.sha1(Path(path).read_bytes()).hexdigest()[:8]
    return f"_legged-{Path(path).stem}-{digest}"


def run_episode(method: str, world_id: int, cfg: RunConfig) -> EpisodeRecord:
    """Drive ``method`` in paper world ``world_id`` until success, contact or the horizon."""
    from pcbf_gym.benchmark.methods import METHODS

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; registered: {sorted(METHODS)}")
    m = METHODS[method]
    env, agent = m.build(cfg.env_kwargs())
    obs, info = env.reset(seed=cfg.seed, options={"world_id": world_id})
    if hasattr(agent, "on_reset"):
        agent.on_reset(env)  # e.g. baseline B's rollout-based direction choice
    poses, t_cbf, t_lp = [info["pose"]], [], []
    collision = success = fell = False
    for _ in range(cfg.max_steps):
        obs, _, term, _, info = env.step(agent.act(obs))
        poses.append(info["pose"])
        if "safety" in info and "filter_time" in info["safety"]:
            t_cbf.append(info["safety"]["filter_time"])
        elif hasattr(agent, "last_cbf_time"):  # an agent with its own CBF (baseline B)
            t_cbf.append(agent.last_cbf_time)
        mar = info.get("mariner")
        if mar is not None and mar.get("updated") and "plan_time" in mar:
            t_lp.append(mar["plan_time"])
        elif hasattr(agent, "last_lp_time"):  # an agent with its own planner (baseline A)
            t_lp.append(agent.last_lp_time)
        collision, success = bool(info["collision"]), bool(info["success"])
        fell = bool(info["fall"])
        if term:
            break
    world = env.unwrapped.world
    dt = env.unwrapped.config.control_dt
    env.close()
    metrics = episode_metrics(
        world,
        np.array(poses),
        success,
        collision,
        not (success or collision or fell),
        t_cbf,
        t_lp if m.has_local_planner else None,
        dt,
    )
    return EpisodeRecord(method, world_id, metrics, np.array(poses).round(5).tolist())


def _task(args: tuple[str, int, RunConfig, str]) -> tuple[str, int]:
    method, world_id, cfg, cache = args
    rec = run_episode(method, world_id, cfg)
    path = Path(cache) / method / f"{world_id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({**asdict(rec), "config": asdict(cfg)}, default=float))
    os.replace(tmp, path)  # atomic: an interrupted write never looks finished
    return method, world_id


def run_all(
    methods: Sequence[str],
    world_ids: Iterable[int],
    cfg: RunConfig,
    cache: str | Path,
    workers: int | None = None,
    progress: bool = True,
) -> list[EpisodeRecord]:
    """Run every (method, world) not yet in ``cache``, in parallel; return all records.

    Args:
        methods: Registered method names.
        world_ids: Paper world ids.
        cfg: Episode settings (a cache made with other settings is not reused: the
            settings are part of the cache folder name).
        cache: Cache root folder.
        workers: Processes (default: all cores).
        progress: Show a progress bar.
    """
    from pcbf_gym.benchmark.methods import METHODS

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; registered: {sorted(METHODS)}")
    body = _policy_tag(cfg.legged_policy) if cfg.legged_policy else ""
    root = Path(cache) / f"steps{cfg.max_steps}_noise{cfg.lidar_noise:g}_seed{cfg.seed}{body}"
    ids = list(world_ids)
    todo = [
        (m, w, cfg, str(root))
        for m in methods
        for w in ids
        if not (root / m / f"{w}.json").exists()
    ]
    if todo:
        n = workers or os.cpu_count() or 1
        with mp.get_context("spawn").Pool(min(n, len(todo))) as pool:
            it = pool.imap_unordered(_task, todo)
            if progress:
                from tqdm import tqdm

                it = tqdm(it, total=len(todo), desc="benchmark", unit="episode")
            for _ in it:
                pass
    return load_records(root, methods, ids)


def load_records(
    root: str | Path, methods: Sequence[str], world_ids: Sequence[int]
) -> list[EpisodeRecord]:
    """Read cached records (missing ones raise ``FileNotFoundError``)."""
    out = []
    for m in methods:
        for w in world_ids:
            d = json.loads((Path(root) / m / f"{w}.json").read_text())
            metrics = EpisodeMetrics(
                **{k: (None if v is None else v) for k, v in d["metrics"].items()}
            )
            out.append(EpisodeRecord(m, w, metrics, d["poses"]))
    return out
