"""Trained policies as ONNX models: normaliser folded in, deterministic action, metadata.

The robot runs the policy with onnxruntime, without PyTorch, Stable-Baselines3 or
rsl_rl. Each export is a ``torch.nn.Module`` from one flat ``(B, D)`` float32
observation (:class:`~pcbf_gym.deploy.policy_meta.PolicyMetadata`'s layout) to the
``(B, A)`` deterministic action in the learner's range, traced by PyTorch's
``torch.export``-based ONNX exporter (opset 18), with the metadata in the model's
``metadata_props``:

- :func:`sb3_policy_module`: an SB3 ``ActorCriticPolicy`` (PPO, A2C: the Gaussian's
  mean) or ``SACPolicy`` (the squashed mean, ``tanh(mu)``), with ``VecNormalize``'s
  observation statistics folded in (``clip((x - mean) / sqrt(var + eps), -c, c)`` on
  its keys). Any features extractor the exporter can trace works (the
  :class:`~pcbf_gym.rl.features.PointNetExtractor` included).
- :func:`rsl_actor_module`: an rsl_rl 6.1 actor (``MLPModel``) through its own
  ``as_onnx()`` copy: ``EmpiricalNormalization``, the MLP and the distribution's
  deterministic output.
- :func:`export_onnx`: traces a module, checks the model, writes the metadata.
- :func:`read_metadata`: the metadata of a saved model.

Loading a training run (its config, files and env) is the consumer's job
(``scripts/export_onnx.py``, ``agents.export``). This module needs PyTorch, ONNX and
onnxscript (the ``deploy`` extra, plus ``rl`` for SB3 policies).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pcbf_gym.deploy.policy_meta import INPUT_NAME, OUTPUT_NAME, PolicyMetadata
from pcbf_gym.utils.checks import require
from pcbf_gym.utils.optional import missing_extra, require_extra

try:
    import onnx
    import torch
    from torch import nn
except ImportError as err:
    raise missing_extra(err, extra="deploy", user="pcbf_gym.deploy.onnx_export") from err

__all__ = [
    "OPSET",
    "FlatObservationPolicy",
    "export_onnx",
    "read_metadata",
    "rsl_actor_module",
    "sb3_policy_module",
]

OPSET = 18
"""The ONNX opset of the exports (onnxruntime >= 1.14 runs it)."""


class FlatObservationPolicy(nn.Module):
    """An SB3 policy's deterministic action from flat observations, normaliser folded in.

    Splits ``(B, D)`` into the layout's entries, normalises the ``VecNormalize`` keys
    with the training statistics, and returns the policy's deterministic action:
    ``action_net(mlp_extractor.forward_actor(features))`` for an ``ActorCriticPolicy``
    (the Gaussian's mean, unclipped), ``tanh(mu(latent_pi(features)))`` for a
    ``SACPolicy``.

    Args:
        policy: The SB3 policy (``model.policy``); put in eval mode.
        meta: The export's metadata (its layout must match the policy's Dict space).
        stats: ``{key: (mean, var)}`` of the normalised entries (arrays of the entry's
            shape); empty for none.
        epsilon: ``VecNormalize.epsilon``.
        clip_obs: ``VecNormalize.clip_obs``.
    """

    def __init__(
        self,
        policy: Any,
        meta: PolicyMetadata,
        stats: Mapping[str, tuple[np.ndarray, np.ndarray]],
        epsilon: float,
        clip_obs: float,
    ) -> None:
        super().__init__()
        from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
        from stable_baselines3.sac.policies import SACPolicy

        # the base class's feature extraction: ActorCriticPolicy's own returns a pair
        # when actor and critic have separate extractors
        self._extract = BaseModel.extract_features

        if isinstance(policy, ActorCriticPolicy):
            self.kind = "actor_critic"
        elif isinstance(policy, SACPolicy):
            self.kind = "sac"
        else:
            raise TypeError(
                "policy must be an SB3 ActorCriticPolicy (PPO, A2C) or SACPolicy, got "
                f"{type(policy).__name__}"
            )
        self.policy = policy.eval()
        self.keys = [k for k, _ in meta.layout]
        self.shapes = [s for _, s in meta.layout]
        self.sizes = [int(np.prod(s)) for s in self.shapes]
        self.normalized = [k in stats for k in self.keys]
        for key, shape in meta.layout:
            if key in stats:
                mean, var = (np.asarray(a, np.float64) for a in stats[key])
                require(mean.shape == shape == var.shape, f"stats[{key!r}]", mean.shape, str(shape))
                inv_std = 1.0 / np.sqrt(var + float(epsilon))
                f32 = torch.float32
                self.register_buffer(f"mean_{key}", torch.as_tensor(mean, dtype=f32))
                self.register_buffer(f"inv_std_{key}", torch.as_tensor(inv_std, dtype=f32))
        self.clip_obs = float(clip_obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, A)`` deterministic actions of ``(B, D)`` flat observations."""
        parts = torch.split(obs, self.sizes, dim=1)
        entries = {}
        for key, shape, part, norm in zip(
            self.keys, self.shapes, parts, self.normalized, strict=True
        ):
            x = part.reshape(-1, *shape)
            if norm:
                x = (x - getattr(self, f"mean_{key}")) * getattr(self, f"inv_std_{key}")
                x = torch.clamp(x, -self.clip_obs, self.clip_obs)
            entries[key] = x
        if self.kind == "actor_critic":
            p = self.policy
            features = self._extract(p, entries, p.pi_features_extractor)
            return p.action_net(p.mlp_extractor.forward_actor(features))
        actor = self.policy.actor
        features = self._extract(actor, entries, actor.features_extractor)
        return torch.tanh(actor.mu(actor.latent_pi(features)))


def _vecnormalize_stats(
    normalizer: Any, keys: list[str]
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], float, float]:
    """``({key: (mean, var)}, epsilon, clip_obs)`` of a ``VecNormalize``."""
    from stable_baselines3.common.vec_env import VecNormalize

    require(
        isinstance(normalizer, VecNormalize),
        "normalizer",
        type(normalizer).__name__,
        "a VecNormalize (or None)",
    )
    if not normalizer.norm_obs:
        return {}, float(normalizer.epsilon), float(normalizer.clip_obs)
    rms = normalizer.obs_rms
    require(isinstance(rms, dict), "normalizer.obs_rms", type(rms).__name__, "per-key statistics")
    norm_keys = list(normalizer.norm_obs_keys)
    unknown = sorted(set(norm_keys) - set(keys))
    require(not unknown, "normalizer.norm_obs_keys", norm_keys, f"keys of the layout {keys}")
    stats = {k: (np.asarray(rms[k].mean), np.asarray(rms[k].var)) for k in norm_keys}
    return stats, float(normalizer.epsilon), float(normalizer.clip_obs)


def sb3_policy_module(
    policy: Any, meta: PolicyMetadata, normalizer: Any | None = None
) -> FlatObservationPolicy:
    """The exportable module of an SB3 policy on a Dict observation.

    Args:
        policy: ``model.policy`` of a PPO/A2C (``ActorCriticPolicy``) or SAC model.
        meta: The metadata to export with; its layout must equal the policy's
            observation space (``{key: shape}`` of its ``Dict``).
        normalizer: The training run's ``VecNormalize`` (its observation statistics are
            folded in), or None.

    Returns:
        A :class:`FlatObservationPolicy` (eval mode).

    Raises:
        TypeError: If the policy is of another kind or its space is not a Dict.
        ValueError: If the layout or the normaliser's keys disagree with the policy.
    """
    require_extra("stable_baselines3", extra="rl", user="sb3_policy_module")
    require(isinstance(meta, PolicyMetadata), "meta", type(meta).__name__, "a PolicyMetadata")
    space = getattr(policy, "observation_space", None)
    spaces = getattr(space, "spaces", None)
    if not isinstance(spaces, Mapping):
        raise TypeError(f"the policy's observation space must be a Dict, got {space}")
    have = dict(_layout_of(spaces))
    require(have == dict(meta.layout), "meta.layout", dict(meta.layout), f"the policy's {have}")
    keys = [k for k, _ in meta.layout]
    stats, eps, clip = (
        ({}, 1e-8, np.inf) if normalizer is None else _vecnormalize_stats(normalizer, keys)
    )
    return FlatObservationPolicy(policy, meta, stats, eps, clip).eval()


def _layout_of(spaces: Mapping[str, Any]) -> list[tuple[str, tuple[int, ...]]]:
    return [(k, tuple(int(d) for d in s.shape)) for k, s in spaces.items()]


def rsl_actor_module(actor: Any) -> nn.Module:
    """The exportable module of an rsl_rl 6.1 actor: its ``as_onnx()`` copy, eval mode.

    That copy holds the actor's observation normaliser (``EmpiricalNormalization``:
    ``(x - mean) / (std + eps)``, or identity), its MLP and its distribution's
    deterministic output (the Gaussian's mean), and maps ``(B, D)`` to ``(B, A)``.

    Args:
        actor: An rsl_rl model with ``as_onnx`` (e.g. ``rsl_rl.models.MLPModel``), not
            recurrent.

    Raises:
        TypeError: If ``actor`` has no ``as_onnx`` or is recurrent.
    """
    if not callable(getattr(actor, "as_onnx", None)):
        raise TypeError(
            f"actor must be an rsl_rl model with as_onnx() (MLPModel), got {type(actor).__name__}"
        )
    if getattr(actor, "is_recurrent", False):
        raise TypeError("recurrent rsl_rl actors are not supported (their state is an input)")
    module = actor.as_onnx()
    module.to("cpu")
    return module.eval()


def export_onnx(
    module: nn.Module, meta: PolicyMetadata, path: str | Path | None = None
) -> onnx.ModelProto:
    """Trace ``module`` to ONNX with ``meta`` in its ``metadata_props``.

    Args:
        module: Maps ``(B, D)`` float32 to ``(B, A)`` (``D = meta.observation_size``,
            ``A = meta.action_size``); a ``torch.nn.Module`` in eval mode on the CPU
            (not TorchScript).
        meta: The metadata.
        path: Where to save the model (``.onnx``); None: only return it.

    Returns:
        The checked model: input :data:`~pcbf_gym.deploy.policy_meta.INPUT_NAME`
        ``(batch, D)``, output :data:`~pcbf_gym.deploy.policy_meta.OUTPUT_NAME`
        ``(batch, A)``, dynamic batch.

    Raises:
        TypeError: If ``module`` is not an eager ``torch.nn.Module``.
        ValueError: If its output's shape is not ``(B, A)``.
    """
    if not isinstance(module, nn.Module) or isinstance(module, torch.jit.ScriptModule):
        raise TypeError(
            "module must be an eager torch.nn.Module (not TorchScript), got "
            f"{type(module).__name__}"
        )
    require(isinstance(meta, PolicyMetadata), "meta", type(meta).__name__, "a PolicyMetadata")
    require_extra("onnxscript", extra="deploy", user="export_onnx")
    module = module.eval()
    example = torch.zeros(2, meta.observation_size)
    with torch.no_grad():
        out = module(example)
    require(
        tuple(out.shape) == (2, meta.action_size),
        "module output shape",
        tuple(out.shape),
        f"(2, {meta.action_size}) for a (2, {meta.observation_size}) input",
    )
    program = torch.onnx.export(
        module,
        (example,),
        dynamo=True,
        opset_version=OPSET,
        input_names=[INPUT_NAME],
        output_names=[OUTPUT_NAME],
        dynamic_shapes=({0: torch.export.Dim("batch", min=1)},),
        verbose=False,
    )
    model = program.model_proto
    del model.metadata_props[:]
    for key, value in meta.to_props().items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        onnx.save_model(model, str(path))
    return model


def read_metadata(model: str | Path | onnx.ModelProto) -> PolicyMetadata:
    """The :class:`~pcbf_gym.deploy.policy_meta.PolicyMetadata` of a saved or loaded model.

    Raises:
        FileNotFoundError: If ``model`` is a path that does not exist.
        ValueError: If the model carries no (or malformed) pcbf_gym metadata.
    """
    if isinstance(model, (str, Path)):
        if not Path(model).is_file():
            raise FileNotFoundError(f"no ONNX model {model}")
        model = onnx.load_model(str(model), load_external_data=False)
    require(isinstance(model, onnx.ModelProto), "model", type(model).__name__, "an ONNX model")
    return PolicyMetadata.from_props({p.key: p.value for p in model.metadata_props})
