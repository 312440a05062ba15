#!/usr/bin/env python
"""Evaluate a trained model or a scripted agent on held-out Go2Nav worlds.

Each agent drives one episode in each of N held-out worlds (``world_id`` = the
config's ``eval.world_start`` + 0..N-1, never used in training), with the Vessel
safety filter on and/or off, through the run's wrapper stack (same observation,
same Mariner and waypoint settings). Per setting it reports:

| column | meaning |
| --- | --- |
| success | episodes that reached the goal without contact / episodes |
| collided | episodes with contact / episodes |
| contact steps | steps in contact, summed over episodes (``info["cost"]``) |
| interv. rate | filtered steps whose action the QP changed / filtered steps |
| mean du | mean ``|u_safe - u_ref|`` per filtered step |
| path m | mean driven path length of the successful episodes |
| time s | mean time to the goal of the successful episodes |
| min dist m | smallest robot-obstacle distance over all episodes |

and ``--json`` writes these plus every episode's row. ``--video DIR`` writes an MP4 of
each of the first ``--video-episodes`` episodes of each setting, through Gymnasium's
``RecordVideo`` (top-down camera, ``--video-size`` pixels; needs ``moviepy`` and MuJoCo
offscreen rendering, e.g. ``MUJOCO_GL=egl``), as
``DIR/<agent>_filter-<on|off>/eval-episode-<i>.mp4`` (episode ``i`` drives world
``world_start + i``).

Usage:
    python scripts/evaluate.py --model runs/ppo_f_s0                # final model, both
    python scripts/evaluate.py --model runs/ppo_f_s0/best/best_model.zip --filter off
    python scripts/evaluate.py --agent performance --mariner --n-worlds 50 --json perf.json
    python scripts/evaluate.py --model models/ppo_filter_s0 --filter on --n-worlds 2 --video v
    python scripts/evaluate.py --model runs/rsl_ppo_s0 --filter both    # an rsl_rl run

A run folder of ``scripts/train_rsl.py`` (it holds ``policy.pt`` and ``policy.json``)
is evaluated through its exported actor (:class:`agents.rsl.RslAgent`) with its
``config.yaml`` (an :class:`agents.rsl.RslPPOConfig`; ``--config`` names one too); its
``env``, ``filter`` and ``eval`` sections build the same single env as for an SB3 run.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents import Agent, PerformanceController
from agents.sb3 import (
    FINAL_MODEL,
    RUN_CONFIG,
    AgentConfig,
    SB3Agent,
    deep_merge,
    load_agent_config,
    make_env,
    override_config,
)
from pcbf_gym.benchmark.episode import drive_episode
from pcbf_gym.config import ConfigError, replace
from pcbf_gym.envs.config import OBS_MODES
from pcbf_gym.rl import SafetyStats
from pcbf_gym.utils.frames import path_length
from pcbf_gym.utils.logs import USER_ERRORS, configure_logging, user_error
from pcbf_gym.utils.optional import require_extra

SCRIPTED = {"performance": PerformanceController}
"""Scripted agents by ``--agent`` name."""
RSL_LAYOUT = "policy.json"
"""The file that marks an rsl_rl run folder (``agents.rsl.LAYOUT_FILE``)."""
SETTINGS = {"both": (True, False), "on": (True,), "off": (False,)}
COLUMNS = (
    ("success", "success_rate", "{:.0%}"),
    ("collided", "collision_rate", "{:.0%}"),
    ("contact steps", "contact_steps", "{:.0f}"),
    ("interv. rate", "intervention_rate", "{:.3f}"),
    ("mean du", "mean_intervention", "{:.3f}"),
    ("path m", "path_length", "{:.2f}"),
    ("time s", "time_to_goal", "{:.1f}"),
    ("min dist m", "min_obstacle_distance", "{:.2f}"),
)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--model", type=Path, help="a run directory or a saved model .zip")
    who.add_argument("--agent", choices=sorted(SCRIPTED), help="a scripted agent")
    p.add_argument(
        "--config",
        help="AgentConfig YAML or name (default: the run's config.yaml; scripted agents: "
        "the AgentConfig defaults, i.e. Go2Nav-v0 as registered)",
    )
    p.add_argument("--vecnormalize", type=Path, help="VecNormalize statistics of the model")
    p.add_argument("--filter", choices=sorted(SETTINGS), default="both", help="filter setting(s)")
    p.add_argument("--mariner", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--obs-mode", choices=OBS_MODES, help="observation mode (default: config's)")
    p.add_argument("--n-worlds", type=int, help="held-out worlds (default: eval.n_worlds)")
    p.add_argument("--world-start", type=int, help="first world id (default: eval.world_start)")
    p.add_argument("--max-episode-steps", type=int, help="episode limit (default: config's)")
    p.add_argument("--seed", type=int, default=0, help="reset seed of episode 0 (then +1)")
    p.add_argument("--stochastic", action="store_true", help="sample the policy's actions")
    p.add_argument("--json", type=Path, help="write the summaries and episodes here")
    p.add_argument("--video", type=Path, help="directory for MP4s of the first episodes")
    p.add_argument("--video-episodes", type=int, default=1, help="episodes per setting filmed")
    p.add_argument("--video-size", type=int, nargs=2, metavar=("W", "H"), help="frame size, pixels")
    p.add_argument("--quiet", action="store_true", help="no per-episode lines")
    return p.parse_args(argv)


def _run_config(model: Path) -> Path | None:
    for folder in (model.parent, model.parent.parent):
        if (folder / RUN_CONFIG).exists():
            return folder / RUN_CONFIG
    return None


def _is_rsl_run(model: Path | None) -> bool:
    """Whether ``model`` is a run folder of ``scripts/train_rsl.py`` (its actor's layout file)."""
    return model is not None and (model / RSL_LAYOUT).is_file()


def _rsl():
    return require_extra("agents.rsl", extra="rsl-rl", user="evaluate.py on an rsl_rl run")


def _load(args: argparse.Namespace) -> tuple[AgentConfig, Path | None]:
    """The run's (or ``--config``'s) config and the model path, before the switches."""
    if _is_rsl_run(args.model):
        rsl_cfg = _rsl().load_rsl_config(args.config or args.model / RUN_CONFIG)
        return rsl_cfg.agent_config(), args.model
    model = None
    if args.model is not None:
        model = args.model / FINAL_MODEL if args.model.is_dir() else args.model
        if not model.exists():
            raise FileNotFoundError(f"no model {model}")
    if args.config is not None:
        return load_agent_config(args.config), model
    if model is None:
        return AgentConfig(), None
    found = _run_config(model)
    if found is None:
        raise FileNotFoundError(f"no {RUN_CONFIG} beside {model} or one folder up; pass --config")
    return load_agent_config(found), model


def resolve(args: argparse.Namespace) -> tuple[AgentConfig, Path | None]:
    """The config and model path the arguments name."""
    cfg, model = _load(args)
    cfg = override_config(cfg, use_mariner=args.mariner, obs_mode=args.obs_mode)
    changes: dict[str, Any] = {}
    evals = {}
    if args.n_worlds is not None:
        evals["n_worlds"] = args.n_worlds
    if args.world_start is not None:
        evals["world_start"] = args.world_start
    if evals:
        changes["eval"] = evals
    if args.max_episode_steps is not None:
        changes["env"] = {"max_episode_steps": args.max_episode_steps}
    return (replace(cfg, **changes) if changes else cfg), model


def run_episode(agent: Agent, env: gym.Env, world_id: int, seed: int) -> dict[str, Any]:
    """One episode in world ``world_id``: its row of metrics."""
    stats = SafetyStats()
    ep = drive_episode(env, agent, seed=seed, options={"world_id": world_id}, on_step=stats.add)
    row = {
        "world_id": int(world_id),
        "success": ep.success,
        "collided": stats.collisions > 0,
        "contact_steps": stats.collisions,
        "steps": ep.steps,
        "time": ep.steps * ep.dt,
        "return": ep.reward,
        "path_length": path_length(ep.poses[:, :2]),
        "min_obstacle_distance": ep.min_obstacle_distance,
        "stats": stats,
    }
    return row


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate episode rows of one setting."""
    total = SafetyStats()
    for ep in episodes:
        total.merge(ep["stats"])
    done = [ep for ep in episodes if ep["success"]]
    safety = total.summary()
    return {
        "episodes": len(episodes),
        "success_rate": len(done) / len(episodes),
        "collision_rate": float(np.mean([ep["collided"] for ep in episodes])),
        "contact_steps": total.collisions,
        "intervention_rate": safety.get("intervention_rate"),
        "mean_intervention": safety.get("mean_intervention"),
        "min_h": safety.get("min_h"),
        "fallbacks": safety.get("fallbacks"),
        "filter_time_ms": safety.get("filter_time_ms"),
        "path_length": _mean([ep["path_length"] for ep in done]),
        "path_length_all": _mean([ep["path_length"] for ep in episodes]),
        "time_to_goal": _mean([ep["time"] for ep in done]),
        "mean_return": _mean([ep["return"] for ep in episodes]),
        "min_obstacle_distance": min(ep["min_obstacle_distance"] for ep in episodes),
    }


def format_table(name: str, summaries: dict[str, dict[str, Any]]) -> str:
    """A Markdown table: one row per setting."""
    head = ["agent", "filter", "episodes", *(c[0] for c in COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for setting, s in summaries.items():
        cells = [name, setting, str(s["episodes"])]
        for _, key, fmt in COLUMNS:
            v = s[key]
            cells.append("-" if v is None else fmt.format(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """Run every requested setting; the JSON-able result."""
    cfg, model = resolve(args)
    name = args.agent or str(model)
    render = "rgb_array" if args.video is not None else None
    if render is not None:
        view: dict[str, Any] = {"camera": "top"}
        if args.video_size is not None:
            view |= {"width": args.video_size[0], "height": args.video_size[1]}
        kwargs = deep_merge(cfg.env.kwargs, {"render": view})
        cfg = replace(cfg, env={"kwargs": kwargs})
    worlds = cfg.eval.world_ids
    result: dict[str, Any] = {"agent": name, "worlds": [worlds.start, worlds.stop], "settings": {}}
    summaries: dict[str, dict[str, Any]] = {}
    for use_filter in SETTINGS[args.filter]:
        setting = "on" if use_filter else "off"
        env = make_env(cfg, use_filter=use_filter, learner=False, render_mode=render)
        if render is not None:
            env = _record(env, args.video / f"{Path(name).stem}_filter-{setting}", args)
        agent = _agent(args, cfg, model, env)
        episodes = []
        for i, k in enumerate(worlds):
            ep = run_episode(agent, env, k, args.seed + i)
            episodes.append(ep)
            if not args.quiet:
                print(
                    f"filter {setting} world {k}: success={ep['success']} "
                    f"contact_steps={ep['contact_steps']:.0f} steps={ep['steps']} "
                    f"path={ep['path_length']:.2f} m"
                )
        env.close()
        summaries[setting] = summarise(episodes)
        rows = [{k: v for k, v in ep.items() if k != "stats"} for ep in episodes]
        for row, ep in zip(rows, episodes, strict=True):
            row.update({f"safety_{k}": v for k, v in ep["stats"].summary().items()})
        result["settings"][setting] = {"summary": summaries[setting], "episodes": rows}
    result["table"] = format_table(name, summaries)
    return result


def _agent(args: argparse.Namespace, cfg: AgentConfig, model: Path | None, env: gym.Env) -> Agent:
    """The agent the arguments name, for ``env`` (a learned one checked against its spaces)."""
    if args.agent is not None:
        return SCRIPTED[args.agent]()
    if _is_rsl_run(model):
        if args.stochastic:
            raise ConfigError("an exported rsl_rl actor gives its mean action: no --stochastic")
        agent = _rsl().RslAgent.load(model, env.action_space)
    else:
        agent = SB3Agent.load(
            model,
            cfg,
            env.action_space,
            vecnormalize_path=args.vecnormalize,
            deterministic=not args.stochastic,
        )
    _check_spaces(agent.model.observation_space, env.observation_space)
    return agent


def _check_spaces(trained: gym.Space, given: gym.Space) -> None:
    """Raise ConfigError if the env's observation differs from the model's."""
    if not isinstance(trained, gym.spaces.Dict) or not isinstance(given, gym.spaces.Dict):
        return
    shapes = {k: s.shape for k, s in trained.spaces.items()}
    now = {k: s.shape for k, s in given.spaces.items()}
    if shapes != now:
        raise ConfigError(
            f"the evaluation env observes {now} but the model was trained on {shapes}: "
            "keep the run's observation mode, LiDAR and Mariner settings"
        )


def _record(env: gym.Env, folder: Path, args: argparse.Namespace) -> gym.Env:
    """``env`` filmed by ``RecordVideo`` for its first ``--video-episodes`` episodes."""
    require_extra("moviepy", extra="viz", user="evaluate.py's --video (RecordVideo's encoder)")
    n = args.video_episodes
    return gym.wrappers.RecordVideo(
        env, str(folder), episode_trigger=lambda episode: episode < n, name_prefix="eval"
    )


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    args = parse_args(argv)
    try:
        result = evaluate(args)
    except USER_ERRORS as err:
        return user_error(err)
    print(result["table"])
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2, default=_json_default))
    return 0


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


if __name__ == "__main__":
    sys.exit(main())
