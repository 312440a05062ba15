"""Seed x config training sweeps: every run is ``scripts/train.py`` in its own process.

A sweep file (YAML, :class:`SweepConfig`) lists configs (names under ``configs/rl`` or
YAML paths) and seeds; :func:`run_sweep` trains every pair, on the local process pool
or as Ray tasks (:func:`pcbf_gym.benchmark.executors.run_tasks`), and returns each
run's ``summary.json``. Runs go to ``<out>/<config>_s<seed>``; a run whose
``summary.json`` exists is not trained again, so an interrupted sweep resumes.

On a Ray cluster every node needs this repository checked out at the same path (the
runs execute its ``scripts/train.py``) and pcbf_gym installed; the run folders are
written on the node that trains, so give ``out`` a path on a shared file system.

Example sweep file::

    configs: [ppo, ppo_lagrangian]
    seeds: [0, 1, 2]
    out: runs/safe_rl
    args: ["--timesteps", "500000"]
    cpus_per_run: 8
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pcbf_gym.benchmark.executors import run_tasks
from pcbf_gym.config import Config, NonNegativeInt, PositiveInt, load_yaml
from pcbf_gym.utils.checks import require

__all__ = ["SweepConfig", "load_sweep", "run_sweep", "sweep_runs"]

TRAIN_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "train.py"


@dataclass(frozen=True)
class SweepConfig(Config):
    """A seed x config sweep.

    Attributes:
        configs: Agent configs, names under ``configs/rl`` or YAML paths.
        seeds: Training seeds, each run with every config.
        out: Root folder of the run folders.
        args: Extra ``scripts/train.py`` arguments for every run (e.g. a budget).
        cpus_per_run: CPUs one run occupies (Ray reserves them; its envs use them).
    """

    configs: tuple[str, ...] = ("ppo",)
    seeds: tuple[NonNegativeInt, ...] = (0,)
    out: str = "runs/sweep"
    args: tuple[str, ...] = ()
    cpus_per_run: PositiveInt = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        require(len(self.configs) >= 1, "configs", self.configs, "at least one config")
        require(len(self.seeds) >= 1, "seeds", self.seeds, "at least one seed")
        require(len(set(self.seeds)) == len(self.seeds), "seeds", self.seeds, "distinct seeds")
        reserved = {"--config", "--seed", "--out"} & set(self.args)
        require(
            not reserved, "args", self.args, f"free of {sorted(reserved)} (the sweep sets them)"
        )


def load_sweep(path: str | Path) -> SweepConfig:
    """A :class:`SweepConfig` from a YAML file (unknown keys are errors)."""
    return load_yaml(SweepConfig, path)


def sweep_runs(sweep: SweepConfig) -> list[tuple[str, int, str, tuple[str, ...]]]:
    """Every run of the sweep: ``(config, seed, run folder, extra args)``."""
    return [
        (c, s, str(Path(sweep.out) / f"{Path(c).stem}_s{s}"), sweep.args)
        for c in sweep.configs
        for s in sweep.seeds
    ]


def _train(run: tuple[str, int, str, tuple[str, ...]]) -> dict[str, Any]:
    """One training run in a subprocess; its ``summary.json`` (or the failure)."""
    config, seed, out, args = run
    summary = Path(out) / "summary.json"
    if not summary.exists():
        cmd = [sys.executable, str(TRAIN_SCRIPT), "--config", config, "--seed", str(seed)]
        cmd += ["--out", out, "--no-progress", *args]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            return {"config": config, "seed": seed, "out": out, "error": res.stderr[-2000:]}
    return {"config": config, "seed": seed, "out": out, **json.loads(summary.read_text())}


def run_sweep(
    sweep: SweepConfig,
    executor: str = "pool",
    workers: int | None = None,
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Train every (config, seed) of ``sweep``; the summaries in run order.

    Args:
        sweep: The sweep.
        executor: ``"pool"`` (local processes) or ``"ray"``.
        workers: Runs at once on the pool (default: cores // cpus_per_run), or the
            CPUs of a local Ray instance.
        address: A Ray cluster to join (``executor="ray"``).

    Returns:
        One dict per run: ``config``, ``seed``, ``out`` and the run's ``summary.json``
        keys, or ``error`` (the end of its stderr) for a run that failed.
    """
    runs = sweep_runs(sweep)
    if workers is None and executor == "pool":
        from os import cpu_count

        workers = max(1, (cpu_count() or 1) // sweep.cpus_per_run)
    results = run_tasks(
        _train, runs, executor=executor, workers=workers, address=address,
        cpus_per_task=sweep.cpus_per_run,
    )  # fmt: skip
    by_out = {r["out"]: r for r in results}
    return [by_out[run[2]] for run in runs]
