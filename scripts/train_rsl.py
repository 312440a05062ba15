#!/usr/bin/env python
"""Train PPO through rsl_rl on the device-batched Go2Nav env (``configs/rl/rsl_ppo.yaml``).

The config (:class:`agents.rsl.RslPPOConfig`) sets the runner, PPO, the actor and
critic, the env and the batched Vessel filter; the switches below override it. All
``--num-envs`` worlds step in one ``Go2NavVecEnv`` call on ``--device``, the filter and
the learner run there as well. With ``env.rng: device`` (the GPU configs) the env, the
filter, the action rescale, the learner feedback and the rsl_rl adapter read nothing
back to the host during a step (episode tallies stay on the device; the log comes once
per iteration). The run folder gets:

- ``config.yaml``: the resolved config (``scripts/evaluate.py`` reads it back);
- ``policy.pt`` + ``policy.json``: the exported actor (TorchScript: observation
  normaliser, MLP, mean action) and its observation layout, which
  ``scripts/evaluate.py --model <run>`` drives the single env with;
- ``model_<it>.pt``: rsl_rl checkpoints (actor, critic, optimiser), every
  ``runner.save_interval`` iterations and at the end;
- TensorBoard events (``tensorboard --logdir <out>``): rsl_rl's losses, rewards and
  episode lengths, and the episodes' ``/episode/success``, ``/episode/collision``,
  ``/episode/contact_steps`` and ``/episode/intervention_rate``;
- ``summary.json``: env steps, wall time, steps per second, training episodes,
  successes and contacts, filter interventions, non-finite policy actions (a device env
  stops those envs for the step), and the success rate of the last 100 training episodes.

PyTorch and the BLAS run one thread (``OMP_NUM_THREADS`` overrides): on the 2-core development
VM, shared with other jobs, one PPO update took 0.55 s against 1.6 s on two threads.

Usage:
    python scripts/train_rsl.py --seed 0 --out runs/rsl_ppo_s0
    python scripts/train_rsl.py --device cuda --num-envs 4096 --iterations 5000 --max-minutes 9
    python scripts/train_rsl.py --num-envs 8 --iterations 3 --no-filter --out runs/smoke
    python scripts/evaluate.py --model runs/rsl_ppo_s0 --filter both
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy and torch load)
import torch

from agents.rsl import (
    RslPPOConfig,
    export_policy,
    load_rsl_config,
    make_rsl_vec_env,
    save_rsl_config,
)
from agents.sb3 import RUN_CONFIG
from pcbf_gym.config import replace
from pcbf_gym.utils.logs import USER_ERRORS, configure_logging, user_error
from pcbf_gym.utils.optional import require_extra

SUMMARY = "summary.json"
"""File name of the run's summary."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", default="rsl_ppo", help="YAML file or name under configs/rl")
    p.add_argument("--device", help="cpu | cuda | cuda:K (default: the config's)")
    p.add_argument("--num-envs", type=int, help="batched worlds (default: the config's)")
    p.add_argument("--iterations", type=int, help="learning iterations (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="seeds PyTorch and env i's first reset (+i)")
    p.add_argument(
        "--filter",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the Vessel safety filter (default: the config's)",
    )
    p.add_argument("--out", type=Path, help="run folder (default: runs/rsl_ppo_s<seed>)")
    p.add_argument(
        "--max-minutes",
        type=float,
        help="stop after the first checkpoint (every runner.save_interval iterations) past "
        "this wall time, minutes of learning (default: run all iterations)",
    )
    args = p.parse_args(argv)
    if args.max_minutes is not None and not args.max_minutes > 0:
        p.error(f"--max-minutes must be > 0, got {args.max_minutes}")
    return args


def resolve(args: argparse.Namespace) -> RslPPOConfig:
    """The config with the command-line overrides applied."""
    cfg = load_rsl_config(args.config)
    changes: dict[str, Any] = {}
    for name in ("device", "num_envs", "iterations"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    if args.filter is not None:
        changes["filter"] = {"enabled": args.filter}
    return replace(cfg, **changes) if changes else cfg


def train(
    cfg: RslPPOConfig, seed: int, out: Path, max_minutes: float | None = None
) -> dict[str, Any]:
    """Train ``cfg.iterations`` iterations (fewer past ``max_minutes``) into ``out``.

    Learning runs in chunks of ``runner.save_interval`` iterations (rsl_rl saves a
    checkpoint after each); past ``max_minutes`` of learning no new chunk starts.
    Returns the summary, also written to ``out``.
    """
    runners = require_extra("rsl_rl.runners", extra="rsl-rl", user="scripts/train_rsl.py")
    torch.manual_seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    save_rsl_config(cfg, out / RUN_CONFIG)
    venv = make_rsl_vec_env(cfg, seed)
    runner = runners.OnPolicyRunner(venv, cfg.train_cfg(), log_dir=str(out), device=cfg.device)
    runner.add_git_repo_to_log(__file__)
    start = time.perf_counter()
    done, chunk = 0, cfg.iterations if max_minutes is None else cfg.runner.save_interval
    while done < cfg.iterations:
        n = min(chunk, cfg.iterations - done)
        runner.learn(num_learning_iterations=n)
        done += n
        if max_minutes is not None and time.perf_counter() - start >= 60.0 * max_minutes:
            break
    wall = time.perf_counter() - start
    export_policy(runner, venv.layout, out)
    stats = venv.summary()
    venv.close()
    summary = {
        "device": cfg.device,
        "num_envs": cfg.num_envs,
        "iterations": done,
        "max_minutes": max_minutes,
        "seed": seed,
        "filter": cfg.filter.enabled,
        "wall_time_s": wall,
        "steps_per_s": stats["steps"] / wall,
        **stats,
    }
    (out / SUMMARY).write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    args = parse_args(argv)
    try:
        cfg = resolve(args)
    except USER_ERRORS as err:
        return user_error(err)
    out = args.out or Path("runs") / f"rsl_ppo_s{args.seed}"
    summary = train(cfg, args.seed, out, args.max_minutes)
    rate = summary["final_success_rate"]
    print(
        f"{summary['steps']} env steps in {summary['wall_time_s']:.1f} s "
        f"({summary['steps_per_s']:.0f} steps/s); {summary['episodes']} episodes, "
        f"{summary['collision_episodes']} with contact; success over the last "
        f"{summary['final_window']}: {'-' if rate is None else f'{rate:.0%}'} -> {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
