#!/usr/bin/env python
"""Train the Go2 velocity-tracking policy with PPO on MuJoCo Warp (GPU), resumably.

Runs :class:`~pcbf_gym.locomotion.ppo.PPOTrainer` on
:class:`~pcbf_gym.locomotion.batched.BatchedLocomotion` until ``--iterations`` in total
or ``--minutes`` of wall time in this call, whichever comes first; it then writes
``<out>/checkpoint.pt`` (resume with the same command: an existing checkpoint is
continued) and ``<out>/policy.npz`` (numpy inference, what the package ships), both
also every ``--save-every`` iterations (``--keep-policies`` keeps each of those
policies under its iteration's name), and appends
one JSON line per iteration to ``<out>/log.jsonl`` (a resumption first drops the rows
of iterations past its checkpoint).

Usage:
    python scripts/train_locomotion.py --device cuda:0 --num-envs 4096 --minutes 9
    python scripts/train_locomotion.py --physics rollout --threads 16 --num-envs 1024
    python scripts/train_locomotion.py --device cpu --num-envs 8 --iterations 2   # smoke
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import torch

from pcbf_gym.config import ConfigError, config_path, load_yaml
from pcbf_gym.locomotion import LocomotionConfig
from pcbf_gym.locomotion.batched import BatchedLocomotion
from pcbf_gym.locomotion.physics import PHYSICS
from pcbf_gym.locomotion.ppo import PPOConfig, PPOTrainer
from pcbf_gym.utils.logs import configure_logging

ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", type=Path, default=config_path("locomotion.yaml"))
    p.add_argument("--device", default="cuda:0", help="Warp/torch device: cuda:N or cpu")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--iterations", type=int, default=1500, help="total PPO iterations")
    p.add_argument("--minutes", type=float, default=9.0, help="wall-time budget of this call")
    p.add_argument("--save-every", type=int, default=50, help="iterations between checkpoints")
    p.add_argument(
        "--keep-policies",
        action="store_true",
        help="at each save also keep <out>/policy_itNNNNN.npz (to pick the best afterwards)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--graph",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="on CUDA, replay the physics as a CUDA graph (5x faster; --no-graph: plain launches)",
    )
    p.add_argument(
        "--physics",
        choices=PHYSICS,
        default="warp",
        help="MuJoCo Warp on --device, or MuJoCo's threaded rollout on CPU cores",
    )
    p.add_argument("--threads", type=int, default=1, help="CPU threads of --physics rollout")
    ppo_floats = {  # PPOConfig fields, which may change between resumed calls
        "entropy_coef": "entropy bonus of the PPO loss (may change between resumed calls)",
        "max_std": "upper bound of the action std (a resumed run is clamped to it; a new one "
        "starts at the smaller of it and the default initial std)",
        "symmetry_coef": "weight of the left-right mirror loss (0: off)",
    }
    for field, text in ppo_floats.items():
        flag = "--" + field.replace("_", "-")
        p.add_argument(flag, type=float, default=getattr(PPOConfig, field), help=text)
    p.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=list(PPOConfig.hidden),
        help="hidden layer sizes of actor and critic (a resumed run must use its own)",
    )
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "locomotion")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    args = parse_args(argv)
    if args.num_envs < 1 or args.iterations < 1 or args.minutes <= 0:
        print("--num-envs and --iterations must be >= 1 and --minutes > 0", file=sys.stderr)
        return 2
    try:
        init_std = min(PPOConfig.init_std, args.max_std)  # a fresh run starts within it
        ppo = PPOConfig(
            entropy_coef=args.entropy_coef,
            init_std=init_std,
            max_std=args.max_std,
            symmetry_coef=args.symmetry_coef,
            hidden=tuple(args.hidden),
        )
    except ConfigError as e:
        print(f"PPO options: {e}", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    task = load_yaml(LocomotionConfig, args.config)
    env = BatchedLocomotion(
        args.num_envs,
        task,
        device=args.device,
        seed=args.seed,
        graph=args.graph,
        physics=args.physics,
        threads=args.threads,
    )
    trainer = PPOTrainer(env, ppo, seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    ckpt = args.out / "checkpoint.pt"
    if ckpt.exists():
        try:
            trainer.load(ckpt)
        except ConfigError as e:
            print(f"cannot resume: {e}", file=sys.stderr)
            return 2
        print(f"resumed at iteration {trainer.iteration} ({trainer.env_steps} env steps)")
    drop_rows_after(args.out / "log.jsonl", trainer.iteration)
    with open(args.out / "log.jsonl", "a") as log:
        while trainer.iteration < args.iterations:
            stats = trainer.iterate()
            log.write(json.dumps(stats) + "\n")
            log.flush()  # a run killed at its time limit keeps every finished row
            if trainer.iteration % 10 == 0 or trainer.iteration == 1:
                rate = args.num_envs * trainer.cfg.steps_per_env / stats["seconds"]
                print(
                    f"it {stats['iteration']:5d}  steps {stats['env_steps']:>11,d}  "
                    f"reward {stats['mean_reward']:+.4f}  "
                    f"track {stats['terms'].get('tracking_lin_vel', 0.0):.4f}  "
                    f"kl {stats['kl']:.4f}  "
                    f"std {stats['std']:.3f}  cmd x{stats['command_scale']:.2f}  "
                    f"{rate:,.0f} steps/s",
                    flush=True,
                )
            if trainer.iteration % args.save_every == 0:
                save(trainer, args, env)
            if time.perf_counter() - t_start > 60.0 * args.minutes:
                break
    save(trainer, args, env)
    print(f"saved {ckpt} and {args.out / 'policy.npz'} at iteration {trainer.iteration}")
    return 0


def drop_rows_after(log: Path, iteration: int) -> None:
    """Remove the rows of iterations after ``iteration``, and a row cut off mid-write.

    A run stopped between checkpoints logged iterations that its resumption runs
    again; without this they would appear twice.
    """
    if not log.exists():
        return
    lines = log.read_text().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):  # cut off mid-write by a kill
        lines = lines[:-1]
    kept = [ln for ln in lines if json.loads(ln)["iteration"] <= iteration]
    log.write_text("".join(kept))


def save(trainer: PPOTrainer, args: argparse.Namespace, env: BatchedLocomotion) -> None:
    """Checkpoint, and the policy exported as of now (evaluable while training goes on)."""
    trainer.save(args.out / "checkpoint.pt")
    meta = {
        "iteration": trainer.iteration,
        "env_steps": trainer.env_steps,
        "num_envs": args.num_envs,
        "device": str(torch.device(env.tdev)),
        "config": str(args.config.name),
    }
    trainer.export(args.out / "policy.npz", meta)
    if args.keep_policies:
        shutil.copyfile(args.out / "policy.npz", args.out / f"policy_it{trainer.iteration:05d}.npz")


if __name__ == "__main__":
    sys.exit(main())
