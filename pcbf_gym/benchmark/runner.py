"""Run benchmark episodes: one (method, world) per task, in parallel, cached on disk.

Each finished task is written to ``<cache>/<method>/<world_id>.json`` (metrics and the
driven trajectory) by the calling process, so tasks may run on other machines (a Ray
cluster, :mod:`~pcbf_gym.benchmark.executors`); an interrupted run resumes by skipping
tasks whose file exists. Worlds are the seeded paper worlds (``world_id`` = generator
seed). Methods come from
the registry (:mod:`~pcbf_gym.benchmark.registry`); each episode is one
:func:`~pcbf_gym.benchmark.episode.drive_episode`.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from pcbf_gym.benchmark.episode import drive_episode
from pcbf_gym.benchmark.executors import run_tasks
from pcbf_gym.benchmark.metrics import EpisodeMetrics, episode_metrics
from pcbf_gym.benchmark.registry import get_method, load_plugins
from pcbf_gym.config import Config, NonNegative, NonNegativeInt, PositiveInt, require
from pcbf_gym.worlds.motion import MotionConfig

__all__ = ["EpisodeRecord", "RunConfig", "load_records", "run_all", "run_episode"]


@dataclass(frozen=True)
class RunConfig(Config):
    """Episode settings shared by every task.

    Attributes:
        max_steps: Episode horizon (steps of 0.1 s); reaching it is a timeout.
        lidar_noise: LiDAR range noise std, m.
        seed: Reset seed (sensor noise); the world is fixed by its id.
        legged_policy: Exported locomotion policy (``.npz``): run the legged Go2 on it
            instead of the kinematic one ("" = kinematic). A fall ends the episode as a
            failure that is neither a collision nor a timeout.
        motion: How the obstacles move (:mod:`pcbf_gym.worlds.motion`); None: static.
        scenario: ``"paper"`` (world ``k`` is paper world ``k``) or ``"corridor"``
            (:func:`~pcbf_gym.worlds.corridor.corridor_world` ``k``: an open corridor
            for a crowd; needs ``motion``).
    """

    max_steps: PositiveInt = 600
    lidar_noise: NonNegative = 0.0
    seed: NonNegativeInt = 0
    legged_policy: str = ""
    motion: MotionConfig | None = None
    scenario: Literal["paper", "corridor"] = "paper"

    def __post_init__(self) -> None:
        super().__post_init__()
        ok = self.scenario == "paper" or self.motion is not None
        require(ok, "scenario", self.scenario, "'paper' unless a motion is given")

    def env_kwargs(self) -> dict:
        """``Go2NavEnv`` overrides for these settings."""
        kw: dict = {"lidar": {"range_noise_std": self.lidar_noise}}
        if self.legged_policy:
            kw |= {"body": "legged", "legged": {"policy": self.legged_policy}}
        if self.motion is not None:
            kw["motion"] = asdict(self.motion)
        return kw

    def reset_options(self, world_id: int) -> dict[str, Any]:
        """``env.reset`` options of world ``world_id`` in this scenario."""
        if self.scenario == "corridor":
            from pcbf_gym.worlds.corridor import corridor_world

            return {"world": corridor_world(world_id)}
        return {"world_id": world_id}

    def cache_tag(self) -> str:
        """Cache-folder suffix of the motion settings ("" for static paper worlds)."""
        if self.motion is None:
            return ""
        text = json.dumps(asdict(self.motion), sort_keys=True)
        return f"_{self.scenario}-motion-{hashlib.sha1(text.encode()).hexdigest()[:10]}"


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
    """Drive ``method`` in paper world ``world_id`` until success, contact or the horizon.

    Raises:
        ValueError: If ``method`` is not registered (:func:`get_method`).
    """
    m = get_method(method)
    env, agent = m.build(cfg.env_kwargs())
    ep = drive_episode(
        env,
        agent,
        seed=cfg.seed,
        options=cfg.reset_options(world_id),
        max_steps=cfg.max_steps,
        stop_on_truncation=False,
    )
    world = env.unwrapped.world
    env.close()
    metrics = episode_metrics(
        world,
        ep.poses,
        ep.success,
        ep.collision,
        not (ep.success or ep.collision or ep.fell),
        ep.t_cbf,
        ep.t_lp if m.has_local_planner else None,
        ep.dt,
        end_speed=ep.end_speed,
        obstacle_xy=ep.obstacle_xy,
        safety=ep.safety,
    )
    return EpisodeRecord(method, world_id, metrics, ep.poses.round(5).tolist())


def _task(args: tuple[str, int, RunConfig]) -> tuple[str, int, str]:
    """One episode as ``(method, world_id, JSON record)`` (runs in a worker)."""
    method, world_id, cfg = args
    rec = run_episode(method, world_id, cfg)
    return method, world_id, json.dumps({**asdict(rec), "config": asdict(cfg)}, default=float)


def _write(root: Path, method: str, world_id: int, text: str) -> None:
    path = root / method / f"{world_id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)  # atomic: an interrupted write never looks finished


def run_all(
    methods: Sequence[str],
    world_ids: Iterable[int],
    cfg: RunConfig,
    cache: str | Path,
    workers: int | None = None,
    progress: bool = True,
    plugins: Sequence[str] = (),
    executor: str = "pool",
    address: str | None = None,
) -> list[EpisodeRecord]:
    """Run every (method, world) not yet in ``cache``, in parallel; return all records.

    Args:
        methods: Registered method names.
        world_ids: Paper world ids.
        cfg: Episode settings (a cache made with other settings is not reused: the
            settings are part of the cache folder name).
        cache: Cache root folder.
        workers: Processes, or local Ray CPUs (default: all cores).
        progress: Show a progress bar.
        plugins: Modules that register methods (e.g. ``"agents.benchmark_methods"``),
            imported here and in every worker; methods from entry points
            (:data:`~pcbf_gym.benchmark.registry.ENTRY_POINT_GROUP`) need none.
        executor: ``"pool"`` (local processes) or ``"ray"``; both give the same
            episodes.
        address: A Ray cluster to join (``executor="ray"``); None: a local instance.

    Raises:
        ValueError: If a method is not registered.
    """
    plugins = tuple(plugins)
    load_plugins(plugins)
    for m in methods:
        get_method(m)
    body = _policy_tag(cfg.legged_policy) if cfg.legged_policy else ""
    tag = f"steps{cfg.max_steps}_noise{cfg.lidar_noise:g}_seed{cfg.seed}{body}{cfg.cache_tag()}"
    root = Path(cache) / tag
    ids = list(world_ids)
    todo = [(m, w, cfg) for m in methods for w in ids if not (root / m / f"{w}.json").exists()]
    results = run_tasks(
        _task, todo, executor=executor, workers=workers, address=address, plugins=plugins
    )
    if progress and todo:
        from tqdm import tqdm

        results = tqdm(results, total=len(todo), desc="benchmark", unit="episode")
    for method, world_id, text in results:
        _write(root, method, world_id, text)
    return load_records(root, methods, ids)


def load_records(
    root: str | Path, methods: Sequence[str], world_ids: Sequence[int]
) -> list[EpisodeRecord]:
    """Read cached records (missing ones raise ``FileNotFoundError``)."""
    out = []
    for m in methods:
        for w in world_ids:
            d = json.loads((Path(root) / m / f"{w}.json").read_text())
            out.append(EpisodeRecord(m, w, EpisodeMetrics(**d["metrics"]), d["poses"]))
    return out
