"""A trained rsl_rl policy as an :class:`~agents.base.Agent`, and its files in a run folder.

A run of ``scripts/train_rsl.py`` holds the exported actor (:data:`POLICY_FILE`,
TorchScript: observation normaliser, MLP, mean action) and its observation layout
(:data:`LAYOUT_FILE`, JSON: the flat vector's entries and shapes, the action range).
:class:`RslAgent` flattens one env's dict observation the same way
(:class:`~pcbf_gym.rl.rsl_vec.ObservationLayout`), calls the actor and maps its action
from ``[-1, 1]`` to the physical box, so it drives the single env
(:func:`agents.sb3.make_env` ``(cfg, learner=False)``, filter on or off) like any agent.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents.sb3.agent import SB3Agent
from agents.sb3.factories import LEARNER_ACTION_RANGE
from pcbf_gym.rl.rsl_vec import ObservationLayout, RslPolicy

__all__ = ["LAYOUT_FILE", "POLICY_FILE", "RslAgent", "export_policy", "is_rsl_run", "load_policy"]

POLICY_FILE = "policy.pt"
"""The exported actor (TorchScript) in a run folder."""
LAYOUT_FILE = "policy.json"
"""The actor's observation layout and action range (JSON) beside it."""


def is_rsl_run(path: str | Path) -> bool:
    """Whether ``path`` is a folder holding an exported rsl_rl policy and its layout."""
    path = Path(path)
    return path.is_dir() and (path / POLICY_FILE).is_file() and (path / LAYOUT_FILE).is_file()


def export_policy(runner: Any, layout: ObservationLayout, out: str | Path) -> Path:
    """Write the runner's actor (:data:`POLICY_FILE`) and its layout (:data:`LAYOUT_FILE`).

    Args:
        runner: A trained ``rsl_rl.runners.OnPolicyRunner``.
        layout: The observation layout the runner's env flattened with.
        out: The run folder (created if needed).

    Returns:
        The actor's path.
    """
    out = Path(out)
    runner.export_policy_to_jit(str(out), POLICY_FILE)
    meta = {"observation": layout.to_dict(), "action_range": list(LEARNER_ACTION_RANGE)}
    (out / LAYOUT_FILE).write_text(json.dumps(meta, indent=2))
    return out / POLICY_FILE


def load_policy(run: str | Path) -> RslPolicy:
    """The exported actor of run folder ``run`` with its layout.

    Raises:
        FileNotFoundError: If the folder lacks :data:`POLICY_FILE` or :data:`LAYOUT_FILE`.
    """
    run = Path(run)
    if not is_rsl_run(run):
        raise FileNotFoundError(f"{run} holds no {POLICY_FILE} + {LAYOUT_FILE} (an rsl_rl run)")
    meta = json.loads((run / LAYOUT_FILE).read_text())
    layout = ObservationLayout(meta["observation"])
    return RslPolicy.load(str(run / POLICY_FILE), layout, tuple(meta["action_range"]))


class RslAgent(SB3Agent):
    """An exported rsl_rl actor as an agent: physical commands from raw observations.

    :class:`~agents.sb3.SB3Agent`'s action mapping (clip to ``[-1, 1]``, rescale to the
    env's action box) around an :class:`~pcbf_gym.rl.rsl_vec.RslPolicy`; the actor's
    own normaliser stands for ``VecNormalize``.

    Args:
        policy: The actor and its layout.
        action_space: The physical action ``Box`` (the env's).
    """

    def __init__(self, policy: RslPolicy, action_space: gym.spaces.Box) -> None:
        super().__init__(policy, action_space, obs_normalizer=None, deterministic=True)  # type: ignore[arg-type]

    @classmethod
    def load(cls, run: str | Path, action_space: gym.spaces.Box) -> RslAgent:  # type: ignore[override]
        """The agent of run folder ``run`` (see :func:`load_policy`)."""
        return cls(load_policy(run), action_space)
