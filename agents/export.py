"""A training run folder's policy as an ONNX model for the robot.

The run-specific half of :mod:`pcbf_gym.deploy.onnx_export`: read a run's config and
files, rebuild what the library exports, and fill in its metadata.

- An SB3 run (``scripts/train.py``: ``config.yaml``, ``final_model.zip``, and
  ``vecnormalize.pkl`` when the config normalises): the model's policy with the
  ``VecNormalize`` statistics (:func:`~pcbf_gym.deploy.onnx_export.sb3_policy_module`).
- An rsl_rl run (``scripts/train_rsl.py``: ``config.yaml``, ``policy.pt``,
  ``policy.json``): the TorchScript actor's weights loaded into a fresh rsl_rl
  ``MLPModel`` of the config's shape, exported through its ``as_onnx()``
  (:func:`~pcbf_gym.deploy.onnx_export.rsl_actor_module`); :func:`load_rsl_actor`
  checks that the rebuilt actor gives the TorchScript file's actions.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

from agents.sb3.config import FINAL_MODEL, RUN_CONFIG, VECNORMALIZE, AgentConfig
from pcbf_gym.config import from_dict
from pcbf_gym.deploy.onnx_export import export_onnx, rsl_actor_module, sb3_policy_module
from pcbf_gym.deploy.policy_meta import PolicyMetadata
from pcbf_gym.envs.config import Go2NavConfig

__all__ = ["export_run", "load_rsl_actor", "load_sb3_run", "run_metadata"]


def run_metadata(cfg: AgentConfig, layout: Any, source: str, normalizer: str) -> PolicyMetadata:
    """The metadata of a policy trained in ``cfg``'s env (its physical action box).

    Args:
        cfg: The run's SB3 config (an rsl_rl run's ``agent_config()``).
        layout: ``{key: shape}`` of the policy's observation.
        source: Where the policy comes from.
        normalizer: The normaliser folded in.
    """
    kwargs = cfg.env.make_kwargs()
    env_cfg = from_dict(Go2NavConfig, kwargs)
    from agents.sb3.factories import LEARNER_ACTION_RANGE

    return PolicyMetadata(
        layout=layout,
        action_low=env_cfg.action_low,
        action_high=env_cfg.action_high,
        action_range=LEARNER_ACTION_RANGE,
        source=source,
        normalizer=normalizer,
        env_id=cfg.env.registered_id,
        env_kwargs=kwargs,
    )


def load_sb3_run(run: str | Path) -> tuple[Any, Any, AgentConfig]:
    """``(model, VecNormalize or None, config)`` of an SB3 run folder (on the CPU).

    Raises:
        FileNotFoundError: If the config, model or needed statistics are missing.
    """
    from agents.sb3.algorithms import algorithm_class
    from agents.sb3.config import load_agent_config

    run = Path(run)
    for name in (RUN_CONFIG, FINAL_MODEL):
        if not (run / name).is_file():
            raise FileNotFoundError(f"{run} holds no {name} (an SB3 run folder)")
    cfg = load_agent_config(run / RUN_CONFIG)
    model = algorithm_class(cfg.algo).load(run / FINAL_MODEL, device="cpu")
    normalizer = None
    if cfg.normalize.enabled:
        stats = run / VECNORMALIZE
        if not stats.is_file():
            raise FileNotFoundError(f"the run normalises observations but {stats} is missing")
        with stats.open("rb") as f:
            normalizer = pickle.load(f)  # the run's own statistics
        normalizer.training = False
    return model, normalizer, cfg


def load_rsl_actor(run: str | Path) -> tuple[Any, Any, Any]:
    """``(MLPModel actor, RslPolicy of the TorchScript file, RslPPOConfig)`` of an rsl_rl run.

    Raises:
        FileNotFoundError: If the run lacks its files.
        ValueError: If the TorchScript weights do not fit the config's actor, or the
            rebuilt actor's actions differ from the file's.
    """
    import torch
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    from agents.rsl.agent import load_policy
    from agents.rsl.config import load_rsl_config
    from pcbf_gym.rl.rsl_vec import POLICY_GROUP

    run = Path(run)
    if not (run / RUN_CONFIG).is_file():
        raise FileNotFoundError(f"{run} holds no {RUN_CONFIG} (an rsl_rl run folder)")
    policy = load_policy(run)
    cfg = load_rsl_config(run / RUN_CONFIG)
    actor_cfg = dict(cfg.train_cfg()["actor"])
    actor_cfg.pop("class_name")
    dim = policy.layout.dim
    obs = TensorDict({POLICY_GROUP: torch.zeros(1, dim)}, batch_size=[1])
    # the action size is the TorchScript head's output width
    state = policy.actor.state_dict()
    heads = [k for k in state if k.startswith("mlp.") and k.endswith(".weight")]
    out_dim = int(state[max(heads, key=lambda k: int(k.split(".")[1]))].shape[0])
    actor = MLPModel(obs, {"actor": [POLICY_GROUP]}, "actor", out_dim, **actor_cfg)
    result = actor.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith("distribution.")]
    if result.unexpected_keys or missing:
        raise ValueError(
            f"{run / 'policy.pt'} does not fit the config's actor: unexpected "
            f"{result.unexpected_keys}, missing {missing}"
        )
    actor.eval()
    x = torch.randn(64, dim, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        diff = float((actor.as_onnx()(x) - policy.actor(x)).abs().max())
    if diff > 1e-6:
        raise ValueError(f"the rebuilt actor differs from {run / 'policy.pt'} by {diff:.3g}")
    return actor, policy, cfg


def export_run(run: str | Path, out: str | Path | None = None) -> tuple[Any, PolicyMetadata]:
    """Export the policy of run folder ``run`` (SB3 or rsl_rl) to ONNX.

    Args:
        run: The run folder.
        out: The ``.onnx`` path; None: ``<run>/policy.onnx``.

    Returns:
        ``(onnx.ModelProto, metadata)``.
    """
    from agents.rsl.agent import is_rsl_run

    run = Path(run)
    out = run / "policy.onnx" if out is None else Path(out)
    if is_rsl_run(run):
        actor, policy, cfg = load_rsl_actor(run)
        norm = "EmpiricalNormalization" if cfg.policy.obs_normalization else "none"
        meta = run_metadata(
            cfg.agent_config(), policy.layout.shapes, f"rsl_rl:MLPModel {run}", norm
        )
        module = rsl_actor_module(actor)
    else:
        model, normalizer, cfg = load_sb3_run(run)
        layout = {k: s.shape for k, s in model.policy.observation_space.spaces.items()}
        norm = "VecNormalize" if normalizer is not None and normalizer.norm_obs else "none"
        meta = run_metadata(cfg, layout, f"sb3:{cfg.algo} {run}", norm)
        module = sb3_policy_module(model.policy, meta, normalizer)
    return export_onnx(module, meta, out), meta
