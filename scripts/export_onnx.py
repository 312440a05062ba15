#!/usr/bin/env python
"""Export a trained policy (SB3 or rsl_rl run folder) to ONNX for the robot.

The model takes the flat observation (``obs``, ``(batch, D)``) and gives the
deterministic action in the learner's range (``actions``); the observation normaliser
(``VecNormalize`` or rsl_rl's ``EmpiricalNormalization``) is folded in, and the model's
``metadata_props`` say how to build the observation and scale the action
(:mod:`pcbf_gym.deploy.policy_meta`). ``pcbf_gym.deploy.policy_stage.PolicyStage`` runs
it with onnxruntime. The export is checked: on ``--check N`` random observations of the
trained env, the ONNX output (onnxruntime) is compared with the torch policy's.

Usage:
    python scripts/export_onnx.py --model models/rsl_ppo_cuda_h100_s0
    python scripts/export_onnx.py --model models/ppo_filter_s0 --out ppo.onnx --check 256
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _reference(run: Path, obs: dict[str, np.ndarray]) -> np.ndarray:
    """The torch policy's deterministic actions (unclipped) for a batch of observations."""
    import torch

    from agents.export import load_rsl_actor, load_sb3_run
    from agents.rsl.agent import is_rsl_run

    with torch.no_grad():
        if is_rsl_run(run):
            _, policy, _ = load_rsl_actor(run)
            return policy.actor(policy.layout.flatten(obs)).numpy()
        model, norm, _ = load_sb3_run(run)
        if norm is not None and norm.norm_obs:
            obs = norm.normalize_obs(obs)
        tensor, _ = model.policy.obs_to_tensor(obs)
        return model.policy._predict(tensor, deterministic=True).numpy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True, type=Path, help="run folder (SB3 or rsl_rl)")
    parser.add_argument("--out", type=Path, help="the .onnx path (default: <model>/policy.onnx)")
    parser.add_argument("--check", type=int, default=64, help="observations compared (0: none)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import gymnasium as gym

    import pcbf_gym  # noqa: F401  (registers the envs)
    from agents.export import export_run
    from pcbf_gym.deploy.policy_stage import PolicyStage

    out = args.out or args.model / "policy.onnx"
    _, meta = export_run(args.model, out)
    report = {"onnx": str(out), "bytes": out.stat().st_size, "metadata": meta.to_props()}
    if args.check > 0:
        env = gym.make(f"pcbf_gym:{meta.env_id}", **meta.env_kwargs)
        env.observation_space.seed(args.seed)
        samples = [env.observation_space.sample() for _ in range(args.check)]
        env.close()
        # sampled Box entries span +-1e3 for the goal: draw goals a robot would see
        rng = np.random.default_rng(args.seed)
        for s in samples:
            s["goal"] = rng.uniform(-10.0, 10.0, 2).astype(np.float32)
        batch = {k: np.stack([s[k] for s in samples]) for k in samples[0]}
        stage = PolicyStage(out)
        got = np.stack([stage.act(meta.flatten(s)) for s in samples])
        diff = float(np.abs(got - _reference(args.model, batch)).max())
        report["check"] = {"observations": args.check, "max_abs_diff": diff}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
