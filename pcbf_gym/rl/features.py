"""Feature extractors for SB3's ``MultiInputPolicy`` on pcbf_gym's Dict observations.

:class:`PointNetExtractor` learns from the raw LiDAR cloud (``observation.mode =
"cloud"``: ``points`` ``(R, 3)`` m body frame with ``mask`` ``(R,)``): a small
PointNet. One MLP, shared by all points, lifts each point to ``point_layers[-1]``
features; a *masked* max-pool over the points gives the cloud's feature (invalid
rays take no part: their values never reach the output, and a cloud without a
valid point gives zeros). The other entries of the observation (``goal``,
``last_action``, Mariner's ``subgoal``, ...) are flattened, concatenated and passed
through a second small MLP; the two parts are concatenated.

Extractors are registered by name (:data:`FEATURES_EXTRACTORS`,
:func:`register_features_extractor`) so that configs can name them:
``policy_kwargs: {features_extractor_class: PointNetExtractor}``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
)
from torch import nn

from pcbf_gym.config import ConfigError

__all__ = [
    "ACTIVATIONS",
    "FEATURES_EXTRACTORS",
    "PointNetExtractor",
    "activation_class",
    "features_extractor_class",
    "register_features_extractor",
]

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "leaky_relu": nn.LeakyReLU,
}
"""Activation functions by config name."""


def activation_class(name: str) -> type[nn.Module]:
    """The ``torch.nn`` activation class called ``name`` (see :data:`ACTIVATIONS`).

    Raises:
        ConfigError: On an unknown name (the message lists the valid ones).
    """
    if name not in ACTIVATIONS:
        raise ConfigError(f"unknown activation {name!r}; valid: {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def _mlp(n_in: int, layers: Sequence[int], activation: type[nn.Module]) -> nn.Sequential:
    modules: list[nn.Module] = []
    for n_out in layers:
        modules += [nn.Linear(n_in, n_out), activation()]
        n_in = n_out
    return nn.Sequential(*modules)


def _widths(layers: Sequence[int], name: str) -> tuple[int, ...]:
    out = tuple(int(n) for n in layers)
    if not out or any(n < 1 for n in out) or any(n != v for n, v in zip(out, layers, strict=True)):
        raise ValueError(f"{name} must be a non-empty list of layer widths >= 1, got {layers!r}")
    return out


class PointNetExtractor(BaseFeaturesExtractor):
    """PointNet-style features of a masked point cloud plus the other Dict entries.

    Args:
        observation_space: A ``Dict`` with ``points_key`` (``Box`` of shape ``(R, D)``)
            and ``mask_key`` (``MultiBinary(R)`` or a ``(R,)`` ``Box``, 1 = valid).
        points_key: Observation key of the points.
        mask_key: Observation key of the validity mask.
        point_layers: Widths of the shared per-point MLP; the last is the cloud
            feature's size.
        vector_layers: Widths of the MLP over the other entries (unused if there are
            none).
        activation: Activation name (:data:`ACTIVATIONS`).
        point_scale: Points are divided by this (m) before the MLP; None: the largest
            finite ``|bound|`` of the points space (the LiDAR's reach), else 1.

    Raises:
        TypeError: If the space is not a Dict with the two keys of the right shapes.
        ValueError: On empty or non-positive layer widths or a bad ``point_scale``.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        points_key: str = "points",
        mask_key: str = "mask",
        point_layers: Sequence[int] = (64, 128),
        vector_layers: Sequence[int] = (64,),
        activation: str = "relu",
        point_scale: float | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise TypeError(f"PointNetExtractor needs a Dict observation, got {observation_space}")
        subs = observation_space.spaces
        missing = [k for k in (points_key, mask_key) if k not in subs]
        if missing:
            raise TypeError(
                f"PointNetExtractor needs the observation keys {missing} (observation.mode="
                f"'cloud'); the observation has {sorted(subs)}"
            )
        pts, mask = subs[points_key], subs[mask_key]
        if not isinstance(pts, spaces.Box) or len(pts.shape) != 2:
            raise TypeError(f"{points_key!r} must be a (R, D) Box, got {pts}")
        n_points = pts.shape[0]
        if get_flattened_obs_dim(mask) != n_points or isinstance(mask, spaces.Discrete):
            raise TypeError(f"{mask_key!r} must have one entry per point ({n_points}), got {mask}")
        point_layers = _widths(point_layers, "point_layers")
        vector_layers = _widths(vector_layers, "vector_layers")
        act = activation_class(activation)
        if point_scale is None:
            bound = np.abs(np.concatenate([pts.low.ravel(), pts.high.ravel()]))
            bound = bound[np.isfinite(bound)]
            point_scale = float(bound.max()) if bound.size and bound.max() > 0 else 1.0
        if not (np.isfinite(point_scale) and point_scale > 0):
            raise ValueError(f"point_scale must be a length > 0 m, got {point_scale!r}")
        self.vector_keys = tuple(sorted(k for k in subs if k not in (points_key, mask_key)))
        n_vector = sum(get_flattened_obs_dim(subs[k]) for k in self.vector_keys)
        features_dim = point_layers[-1] + (vector_layers[-1] if n_vector else 0)
        super().__init__(observation_space, features_dim)
        self.points_key, self.mask_key = points_key, mask_key
        self.point_scale = float(point_scale)
        self.point_net = _mlp(pts.shape[1], point_layers, act)
        self.vector_net = _mlp(n_vector, vector_layers, act) if n_vector else None

    def cloud_features(self, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``(B, F)`` masked max-pool of the per-point features (zeros if none valid).

        Args:
            points: ``(B, R, D)`` points, m.
            mask: ``(B, R)`` validity (> 0.5 = valid).
        """
        valid = mask.reshape(mask.shape[0], -1) > 0.5
        per_point = self.point_net(points / self.point_scale)
        per_point = per_point.masked_fill(~valid.unsqueeze(-1), -torch.inf)
        pooled = per_point.amax(dim=1)
        return torch.where(valid.any(dim=1, keepdim=True), pooled, torch.zeros_like(pooled))

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """``(B, features_dim)`` features of a batch of (preprocessed) observations."""
        cloud = self.cloud_features(observations[self.points_key], observations[self.mask_key])
        if self.vector_net is None:
            return cloud
        vector = torch.cat(
            [observations[k].reshape(cloud.shape[0], -1) for k in self.vector_keys], dim=1
        )
        return torch.cat([cloud, self.vector_net(vector)], dim=1)


FEATURES_EXTRACTORS: dict[str, type[BaseFeaturesExtractor]] = {
    "PointNetExtractor": PointNetExtractor,
    "CombinedExtractor": CombinedExtractor,
    "FlattenExtractor": FlattenExtractor,
}
"""Feature extractor classes by config name."""


def register_features_extractor(cls: type[BaseFeaturesExtractor], name: str | None = None) -> None:
    """Make ``cls`` available to configs as ``name`` (default: its class name).

    Raises:
        TypeError: If ``cls`` is not a ``BaseFeaturesExtractor`` subclass.
        ValueError: If another class is registered under that name.
    """
    if not (isinstance(cls, type) and issubclass(cls, BaseFeaturesExtractor)):
        raise TypeError(f"{cls!r} is not a BaseFeaturesExtractor subclass")
    name = name or cls.__name__
    if FEATURES_EXTRACTORS.get(name, cls) is not cls:
        raise ValueError(f"a different features extractor is registered as {name!r}")
    FEATURES_EXTRACTORS[name] = cls


def features_extractor_class(name: str) -> type[BaseFeaturesExtractor]:
    """The extractor class registered as ``name``.

    Raises:
        ConfigError: On an unknown name (the message lists the registered ones).
    """
    if name not in FEATURES_EXTRACTORS:
        raise ConfigError(
            f"unknown features extractor {name!r}; registered: {', '.join(FEATURES_EXTRACTORS)}"
        )
    return FEATURES_EXTRACTORS[name]
