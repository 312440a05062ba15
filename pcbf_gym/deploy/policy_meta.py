"""What an exported policy's ONNX model says about itself: its ``metadata_props``.

An ONNX policy of :mod:`pcbf_gym.deploy.onnx_export` has one input, ``obs`` ``(B, D)``
float32, and one output, ``actions`` ``(B, A)`` float32: the deterministic action (the
mean of the policy's action distribution; SAC's squashed mean) in the learner's
normalised range, the observation normaliser folded in. :class:`PolicyMetadata` is what
the robot needs to feed and read it, stored as string pairs in the model's
``metadata_props`` (JSON values under ``pcbf_gym.*`` keys):

- the observation layout: the Dict observation's entries as one flat vector, the keys
  sorted by name, each entry row-major, booleans as 0/1 (the order of
  :class:`pcbf_gym.rl.rsl_vec.ObservationLayout`, which rsl_rl policies were trained
  on; SB3 policies are exported through the same order);
- the action scaling: clip the output into ``action_range`` and map it linearly onto
  the physical box ``[action_low, action_high]`` (``(vx, vy, yaw_rate)``, m/s, m/s,
  rad/s, body frame), as :class:`agents.sb3.SB3Agent` does;
- the env the policy was trained in (``env_id``, ``env_kwargs``): the stage on the robot
  builds the same observation from it (:class:`pcbf_gym.deploy.policy_stage.PolicyStage`);
- where it came from (``source``) and which normaliser was folded in (``normalizer``).

This module needs only numpy (the robot reads the pairs through onnxruntime).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pcbf_gym.utils.checks import integer, require

__all__ = ["FORMAT", "INPUT_NAME", "OUTPUT_NAME", "PolicyMetadata"]

FORMAT = "pcbf_gym.policy/1"
"""The format tag of the metadata (``pcbf_gym.format``)."""
INPUT_NAME = "obs"
"""The ONNX input: ``(B, D)`` float32 flat observations."""
OUTPUT_NAME = "actions"
"""The ONNX output: ``(B, A)`` float32 actions in ``action_range``."""

_PREFIX = "pcbf_gym."
_FIELDS = (
    "format",
    "observation_layout",
    "observation_size",
    "action_range",
    "action_low",
    "action_high",
    "source",
    "normalizer",
    "env_id",
    "env_kwargs",
)


def _layout(value: Any) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """``{key: shape}`` or ``[(key, shape), ...]`` as sorted ``((key, shape), ...)``."""
    pairs = list(value.items()) if isinstance(value, Mapping) else list(value)
    out: dict[str, tuple[int, ...]] = {}
    for pair in pairs:
        require(
            isinstance(pair, Sequence) and len(pair) == 2 and isinstance(pair[0], str),
            "layout",
            value,
            "{key: shape} or [(key, shape), ...] with string keys",
        )
        key, shape = pair
        require(key not in out, "layout", value, "distinct keys")
        dims = tuple(shape) if isinstance(shape, Sequence) else ()
        require(len(dims) > 0, f"layout[{key!r}]", shape, "a shape of integers >= 1")
        out[key] = tuple(integer(f"layout[{key!r}]", d, minimum=1) for d in dims)
    require(len(out) > 0, "layout", value, "at least one entry")
    return tuple((k, out[k]) for k in sorted(out))


@dataclass(frozen=True)
class PolicyMetadata:
    """How to feed an exported policy and read its actions.

    Attributes:
        layout: ``((key, shape), ...)`` of the observation's entries, sorted by key (a
            mapping or unsorted pairs are sorted on construction).
        action_low: Physical action box's lower corner, e.g. ``(vx, vy, yaw_rate)`` in
            m/s, m/s, rad/s.
        action_high: Its upper corner (same length, each entry > ``action_low``'s).
        action_range: ``(low, high)`` of the model's output (the learner's range).
        source: Where the policy came from (free text, e.g. ``"sb3:PPO models/x"``).
        normalizer: The observation normaliser folded into the model (free text;
            ``"none"`` if none).
        env_id: The Gymnasium id of the env the policy was trained in.
        env_kwargs: That env's keyword arguments (JSON-serialisable).

    Raises:
        ValueError: On an empty or malformed layout, a bad action box or range, or
            ``env_kwargs`` that JSON cannot hold.
    """

    layout: tuple[tuple[str, tuple[int, ...]], ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    action_range: tuple[float, float] = (-1.0, 1.0)
    source: str = ""
    normalizer: str = "none"
    env_id: str = "pcbf_gym/Go2Nav-v0"
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "layout", _layout(self.layout))
        low = tuple(float(v) for v in np.ravel(self.action_low))
        high = tuple(float(v) for v in np.ravel(self.action_high))
        require(
            len(low) == len(high) > 0
            and all(
                math.isfinite(a) and math.isfinite(b) and a < b
                for a, b in zip(low, high, strict=False)
            ),
            "action_low/action_high",
            (self.action_low, self.action_high),
            "finite boxes of one length with low < high",
        )
        set_(self, "action_low", low)
        set_(self, "action_high", high)
        lo, hi = (float(v) for v in self.action_range)
        require(
            math.isfinite(lo) and math.isfinite(hi) and lo < hi,
            "action_range",
            self.action_range,
            "finite (low, high) with low < high",
        )
        set_(self, "action_range", (lo, hi))
        for name in ("source", "normalizer", "env_id"):
            require(isinstance(getattr(self, name), str), name, getattr(self, name), "a string")
        require(isinstance(self.env_kwargs, Mapping), "env_kwargs", self.env_kwargs, "a mapping")
        try:
            kwargs = json.loads(json.dumps(dict(self.env_kwargs)))
        except (TypeError, ValueError) as err:
            raise ValueError(f"env_kwargs must be JSON-serialisable: {err}") from err
        set_(self, "env_kwargs", kwargs)

    @property
    def observation_size(self) -> int:
        """``D``, the flat observation's length."""
        return sum(int(np.prod(s)) for _, s in self.layout)

    @property
    def action_size(self) -> int:
        """``A``, the action's length."""
        return len(self.action_low)

    def flatten(self, obs: Mapping[str, Any]) -> np.ndarray:
        """``(D,)`` float32: one observation dict in the layout's order.

        Raises:
            ValueError: If an entry is missing, has the wrong shape or is not finite.
        """
        require(isinstance(obs, Mapping), "obs", type(obs).__name__, "an observation dict")
        missing = [k for k, _ in self.layout if k not in obs]
        require(not missing, "obs", sorted(obs), f"the keys {[k for k, _ in self.layout]}")
        parts = []
        for key, shape in self.layout:
            part = np.asarray(obs[key])
            require(part.shape == shape, f"obs[{key!r}].shape", part.shape, str(shape))
            part = part.astype(np.float32).reshape(-1)
            require(bool(np.isfinite(part).all()), f"obs[{key!r}]", "non-finite", "finite")
            parts.append(part)
        return np.concatenate(parts)

    def scale_action(self, action: Any) -> np.ndarray:
        """The physical command for one model output: clip to ``action_range``, rescale.

        Args:
            action: ``(A,)`` model output.

        Returns:
            ``(A,)`` float64 in ``[action_low, action_high]``.

        Raises:
            ValueError: If ``action`` has the wrong shape or is not finite.
        """
        a = np.asarray(action, dtype=np.float64)
        require(a.shape == (self.action_size,), "action.shape", a.shape, f"({self.action_size},)")
        require(bool(np.isfinite(a).all()), "action", a.tolist(), "finite values")
        lo, hi = self.action_range
        unit = (np.clip(a, lo, hi) - lo) / (hi - lo)
        low, high = np.array(self.action_low), np.array(self.action_high)
        return low + (high - low) * unit

    def to_props(self) -> dict[str, str]:
        """The ``metadata_props`` pairs (``pcbf_gym.<field>`` -> JSON)."""
        values = {
            "format": FORMAT,
            "observation_layout": [[k, list(s)] for k, s in self.layout],
            "observation_size": self.observation_size,
            "action_range": list(self.action_range),
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
            "source": self.source,
            "normalizer": self.normalizer,
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
        }
        return {_PREFIX + k: json.dumps(values[k]) for k in _FIELDS}

    @classmethod
    def from_props(cls, props: Mapping[str, str]) -> PolicyMetadata:
        """Read :meth:`to_props`'s pairs (e.g. onnxruntime's ``custom_metadata_map``).

        Raises:
            ValueError: If a pair is missing or malformed, the format is not
                :data:`FORMAT`, or the stated size disagrees with the layout.
        """
        require(isinstance(props, Mapping), "props", type(props).__name__, "a mapping")
        missing = [_PREFIX + k for k in _FIELDS if _PREFIX + k not in props]
        if missing:
            raise ValueError(
                f"the model's metadata lacks {missing}: not a policy exported by "
                "pcbf_gym.deploy.onnx_export"
            )
        try:
            v = {k: json.loads(props[_PREFIX + k]) for k in _FIELDS}
        except (TypeError, ValueError) as err:
            raise ValueError(f"the model's pcbf_gym metadata is not JSON: {err}") from err
        require(v["format"] == FORMAT, _PREFIX + "format", v["format"], repr(FORMAT))
        meta = cls(
            layout=[tuple(p) for p in v["observation_layout"]],
            action_low=v["action_low"],
            action_high=v["action_high"],
            action_range=tuple(v["action_range"]),
            source=v["source"],
            normalizer=v["normalizer"],
            env_id=v["env_id"],
            env_kwargs=v["env_kwargs"],
        )
        require(
            v["observation_size"] == meta.observation_size,
            _PREFIX + "observation_size",
            v["observation_size"],
            f"the layout's size {meta.observation_size}",
        )
        return meta
