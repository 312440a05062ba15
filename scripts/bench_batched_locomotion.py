#!/usr/bin/env python
"""Throughput of the batched locomotion task (MuJoCo Warp), with and without CUDA graphs.

For each ``--num-envs``, steps :class:`~pcbf_gym.locomotion.batched.BatchedLocomotion`
with random actions and reports env steps per second (one env step = one 50 Hz control
step = ``substeps`` physics steps): MuJoCo Warp with plain launches and, on CUDA, with
the captured graph (their ratio in ``speedup``); with ``--rollout-threads K``, also
MuJoCo's C rollout on ``K`` CPU threads (its ratio to the plain MuJoCo Warp row in
``rollout_speedup``). Table to stdout, ``--json`` for machines.

Usage:
    python scripts/bench_batched_locomotion.py --device cuda:0 --num-envs 1024 4096
    python scripts/bench_batched_locomotion.py --device cpu --num-envs 4 --steps 5
"""

from __future__ import annotations

import argparse
import sys
import time

import torch

from pcbf_gym.locomotion.batched import BatchedLocomotion
from pcbf_gym.utils.bench import machine_info, print_table, write_json
from pcbf_gym.utils.logs import configure_logging


def rate(num_envs: int, steps: int, **kwargs: object) -> float:
    """Env steps per second over ``steps`` control steps, after 3 warm-up steps."""
    env = BatchedLocomotion(num_envs, **kwargs)
    gen = torch.Generator(device=env.tdev).manual_seed(0)

    def run(k: int) -> None:
        for _ in range(k):
            a = torch.rand((num_envs, 12), generator=gen, device=env.tdev) * 2 - 1
            env.step(a, validate=False)
        if env.tdev.type == "cuda":
            torch.cuda.synchronize(env.tdev)

    run(3)
    t0 = time.perf_counter()
    run(steps)
    return num_envs * steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096])
    p.add_argument("--steps", type=int, default=50, help="timed control steps")
    p.add_argument("--rollout-threads", type=int, default=0, help="also time the C rollout")
    p.add_argument("--json", help="also write results as JSON ('-' = stdout)")
    args = p.parse_args(argv)
    if args.steps < 1 or min(args.num_envs) < 1 or args.rollout_threads < 0:
        print("--steps and --num-envs must be >= 1, --rollout-threads >= 0", file=sys.stderr)
        return 2
    cuda = args.device.startswith("cuda")
    rows = []
    for n in args.num_envs:
        plain = rate(n, args.steps, device=args.device, graph=False)
        graph = rate(n, args.steps, device=args.device, graph=True) if cuda else None
        threads = args.rollout_threads
        roll = rate(n, args.steps, physics="rollout", threads=threads) if threads else None
        rows.append(
            {
                "num_envs": n,
                "plain_steps_per_s": plain,
                "graph_steps_per_s": graph,
                "speedup": graph / plain if graph else None,
                "rollout_threads": threads or None,
                "rollout_steps_per_s": roll,
                "rollout_speedup": roll / plain if roll else None,
            }
        )
    print_table(rows, list(rows[0]), f"BatchedLocomotion on {args.device}")
    if args.json:
        info = machine_info()
        if cuda:
            info["gpu"] = torch.cuda.get_device_name(torch.device(args.device))
        write_json(args.json, {"machine": info, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
