#!/usr/bin/env python
"""Train a Stable-Baselines3 agent on Go2Nav from a config of ``configs/rl/``.

The config (:class:`agents.sb3.AgentConfig`) sets the algorithm, hyperparameters,
envs and the wrapper stack; the switches below override it. The run directory gets:

- ``config.yaml``: the resolved config (``scripts/evaluate.py`` reads it back);
- ``final_model.zip`` (+ ``vecnormalize.pkl`` when normalising);
- ``best/best_model.zip`` (+ ``best/vecnormalize.pkl``): the best evaluation on the
  held-out worlds (``eval.world_start``, ``eval.n_worlds`` of the config);
- ``checkpoints/``: periodic models (and normalisation statistics);
- ``logs/``: ``progress.csv`` and, when the ``tensorboard`` package is installed,
  TensorBoard events (``tensorboard --logdir <out>/logs``): SB3's ``rollout/``,
  ``train/``, ``eval/`` and the filter's ``safety/`` keys
  (:class:`pcbf_gym.rl.SafetyTelemetryCallback`);
- ``summary.json``: wall time, steps per second, training collisions and filter
  statistics, the last and best evaluation.

Usage:
    python scripts/train.py --config configs/rl/ppo.yaml --seed 0 --out runs/ppo_f_s0
    python scripts/train.py --config ppo --no-filter --seed 0 --out runs/ppo_nf_s0
    python scripts/train.py --algo SAC --timesteps 200000      # configs/rl/sac.yaml
    python scripts/train.py --algo TD3 --obs-mode ranges       # any SB3 algorithm
    python scripts/train.py --sweep sweep.yaml                 # seeds x configs, local pool
    python scripts/train.py --sweep sweep.yaml --ray [--address auto]   # as Ray tasks

A sweep file lists ``configs``, ``seeds``, ``out``, ``args`` (extra arguments of every
run) and ``cpus_per_run`` (:class:`agents.sweep.SweepConfig`); each run trains in its
own process into ``<out>/<config>_s<seed>`` and finished runs are skipped on a rerun.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
)
from stable_baselines3.common.logger import configure
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from agents.sb3 import (
    CONFIG_DIR,
    FINAL_MODEL,
    RUN_CONFIG,
    VECNORMALIZE,
    AgentConfig,
    algorithm_class,
    build_model,
    load_agent_config,
    make_vec_env,
    override_config,
    save_agent_config,
)
from pcbf_gym.config import replace
from pcbf_gym.envs.config import OBS_MODES
from pcbf_gym.rl import SafetyTelemetryCallback, SaveVecNormalize, progress_bar_callback
from pcbf_gym.utils.logs import USER_ERRORS, configure_logging, user_error

BEST_DIR = "best"
"""Sub-directory of the best evaluated model (``best_model.zip``, EvalCallback's name)."""
SWITCHES = {"filter": "Vessel safety filter", "mariner": "Mariner subgoal in the observation"}
"""``--<name>/--no-<name>`` switches of the config's wrapper stack, and what they switch."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--config",
        help="YAML file or name under configs/rl (default: the --algo's, else ppo)",
    )
    p.add_argument(
        "--algo",
        help="SB3 algorithm class name (PPO, SAC, TD3, ...); overrides the config's; "
        "without --config, configs/rl/<algo>.yaml if it exists, else the defaults",
    )
    p.add_argument("--timesteps", type=int, help="training env steps (default: n_timesteps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, help="parallel envs (default: the config's)")
    for flag, what in SWITCHES.items():
        p.add_argument(
            f"--{flag}",
            action=argparse.BooleanOptionalAction,
            default=None,
            help=f"{what} on/off (default: the config's)",
        )
    p.add_argument("--obs-mode", choices=OBS_MODES, help="observation mode (default: config's)")
    p.add_argument("--out", type=Path, help="run directory (default: runs/<algo>_<filter>_s<seed>)")
    p.add_argument("--eval-freq", type=int, help="env steps between held-out evaluations (0: none)")
    p.add_argument("--n-eval-worlds", type=int, help="held-out worlds per evaluation")
    p.add_argument(
        "--checkpoint-freq",
        type=int,
        default=100_000,
        help="env steps between checkpoints (0: none)",
    )
    p.add_argument(
        "--telemetry-window",
        type=int,
        help="min transitions per safety log row (default: 1 on-policy, 1000 off-policy)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--device", help="PyTorch device of the model (default: the config's, auto)")
    p.add_argument("-v", "--verbose", type=int, default=1, help="0 quiet, 1 info, 2 debug")
    p.add_argument("--sweep", type=Path, help="YAML sweep file: train seeds x configs")
    p.add_argument("--ray", action="store_true", help="run the sweep's runs as Ray tasks")
    p.add_argument("--address", help="Ray cluster to join with --ray (default: a local one)")
    p.add_argument("--workers", type=int, help="sweep runs at once (default: cores / run)")
    return p.parse_args(argv)


def sweep_main(args: argparse.Namespace) -> int:
    """Run a sweep file and print one row per run."""
    from agents.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    rows = run_sweep(
        sweep,
        executor="ray" if args.ray else "pool",
        workers=args.workers,
        address=args.address,
    )
    print("| config | seed | steps | training collisions | out |")
    print("|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['config']} | {r['seed']} | failed | | {r['out']} |")
            continue
        collisions = r["training_safety"]["collisions"]
        print(f"| {r['config']} | {r['seed']} | {r['timesteps']} | {collisions:.0f} | {r['out']} |")
    failed = [r for r in rows if "error" in r]
    for r in failed:
        print(f"error in {r['out']}:\n{r['error']}", file=sys.stderr)
    return 1 if failed else 0


def resolve_config(args: argparse.Namespace) -> AgentConfig:
    """The config named by ``--config``/``--algo``, with the switches applied."""
    if args.config is not None:
        cfg = load_agent_config(args.config)
    elif args.algo is not None:
        named = CONFIG_DIR / f"{args.algo.lower()}.yaml"
        if named.exists():
            cfg = load_agent_config(named)
        else:
            algorithm_class(args.algo)
            print(f"no {named}; using AgentConfig defaults for {args.algo}")
            cfg = AgentConfig(algo=args.algo)
    else:
        cfg = load_agent_config("ppo")
    cfg = override_config(
        cfg,
        algo=args.algo,
        n_envs=args.n_envs,
        use_filter=args.filter,
        use_mariner=args.mariner,
        obs_mode=args.obs_mode,
        n_timesteps=args.timesteps,
    )
    evals: dict[str, Any] = {}
    if args.eval_freq is not None:
        evals["freq"] = args.eval_freq
    if args.n_eval_worlds is not None:
        evals["n_worlds"] = args.n_eval_worlds
    changes: dict[str, Any] = {"eval": evals} if evals else {}
    if args.device is not None:
        changes["hyperparameters"] = {**cfg.hyperparameters, "device": args.device}
    return replace(cfg, **changes) if changes else cfg


def _log_formats(verbose: int) -> list[str]:
    formats = ["csv"] + (["stdout"] if verbose >= 1 else [])
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        print("tensorboard is not installed: logging to CSV only (pip install tensorboard)")
    else:
        formats.append("tensorboard")
    return formats


def train(cfg: AgentConfig, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Train, save and summarise one run."""
    out.mkdir(parents=True, exist_ok=True)
    save_agent_config(cfg, out / RUN_CONFIG)
    venv = make_vec_env(cfg, args.seed)
    model = build_model(cfg, args.seed, env=venv, verbose=args.verbose)
    model.set_logger(configure(str(out / "logs"), _log_formats(args.verbose)))
    off_policy = isinstance(model, OffPolicyAlgorithm)
    window = args.telemetry_window or (1000 if off_policy else 1)
    telemetry = SafetyTelemetryCallback(min_window_steps=window, verbose=args.verbose)
    callbacks: list[BaseCallback] = [telemetry]
    n_envs = venv.num_envs
    if args.checkpoint_freq > 0:
        callbacks.append(
            CheckpointCallback(
                save_freq=max(args.checkpoint_freq // n_envs, 1),
                save_path=str(out / "checkpoints"),
                name_prefix="model",
                save_vecnormalize=True,
            )
        )
    eval_cb = None
    if cfg.eval.freq > 0:
        eval_env = make_vec_env(
            cfg,
            args.seed + n_envs,
            n_envs=1,
            vec_env="dummy",
            world_ids=cfg.eval.world_ids,
            shuffle_worlds=False,
            training=False,
        )
        eval_env.seed(args.seed + n_envs)
        eval_cb = EvalCallback(
            eval_env,
            callback_on_new_best=SaveVecNormalize(out / BEST_DIR / VECNORMALIZE),
            n_eval_episodes=cfg.eval.n_worlds,
            eval_freq=max(cfg.eval.freq // n_envs, 1),
            log_path=str(out / "eval"),
            best_model_save_path=str(out / BEST_DIR),
            deterministic=cfg.eval.deterministic,
            verbose=args.verbose,
        )
        callbacks.append(eval_cb)
    if not args.no_progress:
        callbacks.append(progress_bar_callback())
    t0 = time.perf_counter()
    interrupted = False
    try:
        model.learn(total_timesteps=cfg.n_timesteps, callback=CallbackList(callbacks))
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: saving the model trained so far")
    wall = time.perf_counter() - t0
    model.save(out / FINAL_MODEL)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        vec_normalize.save(str(out / VECNORMALIZE))
    totals = telemetry.totals
    totals.merge(telemetry.window)
    summary: dict[str, Any] = {
        "algo": cfg.algo,
        "seed": args.seed,
        "timesteps": int(model.num_timesteps),
        "interrupted": interrupted,
        "wall_time_s": wall,
        "steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "filter": cfg.filter.enabled,
        "mariner": cfg.mariner.enabled,
        "obs_mode": cfg.env.obs_mode,
        "training_safety": totals.summary(),
    }
    if eval_cb is not None and eval_cb.evaluations_timesteps:
        successes = eval_cb.evaluations_successes
        summary["eval"] = {
            "timesteps": [int(t) for t in eval_cb.evaluations_timesteps],
            "mean_reward": [float(np.mean(r)) for r in eval_cb.evaluations_results],
            "success_rate": [float(np.mean(s)) for s in successes] if successes else None,
            "best_mean_reward": float(eval_cb.best_mean_reward),
        }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    venv.close()
    if eval_cb is not None:
        eval_cb.eval_env.close()
    return summary


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    args = parse_args(argv)
    if args.sweep is None and (args.ray or args.address or args.workers):
        print("error: --ray, --address and --workers go with --sweep", file=sys.stderr)
        return 2
    if args.address and not args.ray:
        print("error: --address needs --ray", file=sys.stderr)
        return 2
    if args.sweep is not None:
        if args.config or args.out:
            print("error: --sweep sets each run's --config and --out", file=sys.stderr)
            return 2
        try:
            return sweep_main(args)
        except USER_ERRORS as err:
            return user_error(err)
    try:
        cfg = resolve_config(args)
    except USER_ERRORS as err:
        return user_error(err)
    tag = "filter" if cfg.filter.enabled else "nofilter"
    out = args.out or Path("runs") / f"{cfg.algo.lower()}_{tag}_s{args.seed}"
    summary = train(cfg, args, out)
    safety = summary["training_safety"]
    print(
        f"{cfg.algo} seed {args.seed}: {summary['timesteps']} steps in "
        f"{summary['wall_time_s']:.0f} s ({summary['steps_per_s']:.0f} steps/s); "
        f"training collisions {safety['collisions']:.0f}"
        + (
            f", intervention rate {safety['intervention_rate']:.3f}"
            if "intervention_rate" in safety
            else ""
        )
        + f"; saved to {out}"
    )
    return 130 if summary["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())
