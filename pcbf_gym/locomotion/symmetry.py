"""The Go2's left-right mirror symmetry, as index maps on observations and actions.

Reflecting the world in the trunk's x-z plane (y -> -y) maps a Go2 state onto another
valid Go2 state: the left and right legs swap (FR <-> FL, RR <-> RL), a hip (abduction,
axis x) angle changes sign while thigh and calf (axis y) angles keep theirs, vectors
flip their y component and pseudo-vectors (angular velocities) their x and z. A policy
that respects the symmetry satisfies ``pi(mirror(obs)) = mirror(pi(obs))``; without it
nothing stops PPO from learning a lopsided gait that yaws while walking straight.
:class:`~pcbf_gym.locomotion.ppo.PPOTrainer` penalises the difference (its
``symmetry_coef``), the mirror loss of Mittal et al., "Symmetry Considerations for
Learning Task Symmetric Robot Policies" (ICRA 2024).

Each map is a pair ``(perm, sign)`` with ``mirror(x)[..., i] = sign[i] * x[..., perm[i]]``;
every map is an involution (applying it twice is the identity).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pcbf_gym.locomotion.terms import CRITIC_LAYOUT
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.legged_policy import OBS_LAYOUT

__all__ = ["GO2_MIRROR", "Mirror", "MirrorMap", "joint_mirror", "layout_mirror"]

#: Sign pattern of each 3-vector piece under y -> -y.
_VECTOR_SIGNS: dict[str, tuple[float, float, float]] = {
    "ang_vel_b": (-1.0, 1.0, -1.0),  # a pseudo-vector
    "gravity_b": (1.0, -1.0, 1.0),
    "lin_vel_b": (1.0, -1.0, 1.0),
    "command": (1.0, -1.0, -1.0),  # (vx, vy, wz)
}
#: Pieces of 12 values in :data:`~pcbf_gym.robots.go2_constants.JOINT_NAMES` order.
_JOINT_PIECES = frozenset({"joint_pos", "joint_vel", "last_action"})
#: Pieces that the reflection leaves alone.
_SCALAR_PIECES = frozenset({"height_err"})
_LEG_SWAP = {"FR": "FL", "FL": "FR", "RR": "RL", "RL": "RR"}


@dataclass(frozen=True)
class MirrorMap:
    """``mirror(x)[..., i] = sign[i] * x[..., perm[i]]`` (see the module docstring).

    Attributes:
        perm: ``(k,)`` int64 source index of each output entry.
        sign: ``(k,)`` float32 +-1 factors.
    """

    perm: np.ndarray
    sign: np.ndarray
    _torch: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        k = self.perm.shape[0]
        if self.perm.shape != (k,) or self.sign.shape != (k,):
            raise ValueError(
                f"perm and sign must both be (k,), got {self.perm.shape}, {self.sign.shape}"
            )
        if sorted(self.perm.tolist()) != list(range(k)):
            raise ValueError(f"perm must be a permutation of 0..{k - 1}, got {self.perm.tolist()}")
        if not np.all(np.abs(self.sign) == 1.0):
            raise ValueError(f"sign must be +-1, got {self.sign.tolist()}")

    def __call__(self, x: Any) -> Any:
        """Mirror ``(..., k)`` values (numpy array or torch tensor, on any device)."""
        perm, sign = self._maps(x)
        return x[..., perm] * sign

    def permute(self, x: Any) -> Any:
        """Only swap the entries of ``(..., k)`` values (for magnitudes such as stds)."""
        return x[..., self._maps(x)[0]]

    def _maps(self, x: Any) -> tuple[Any, Any]:
        """``perm`` and ``sign`` as arrays of ``x``'s kind, made once per torch device."""
        if x.shape[-1] != self.perm.shape[0]:
            raise ValueError(
                f"expected (..., {self.perm.shape[0]}) values, got shape {tuple(x.shape)}"
            )
        if isinstance(x, np.ndarray):
            return self.perm, self.sign
        key = (x.device, x.dtype)
        if key not in self._torch:  # no host-to-device copy on each training step
            import torch

            perm = torch.as_tensor(self.perm, device=x.device)
            self._torch[key] = (perm, torch.as_tensor(self.sign, device=x.device, dtype=x.dtype))
        return self._torch[key]


def joint_mirror() -> MirrorMap:
    """The map of a 12-vector of joint values (angles, velocities or actions)."""
    index = {name: i for i, name in enumerate(C.JOINT_NAMES)}
    perm, sign = [], []
    for name in C.JOINT_NAMES:
        leg, joint = name.split("_")
        perm.append(index[f"{_LEG_SWAP[leg]}_{joint}"])
        sign.append(-1.0 if joint == "hip" else 1.0)
    return MirrorMap(np.array(perm, dtype=np.int64), np.array(sign, dtype=np.float32))


def layout_mirror(layout: tuple[tuple[str, int], ...]) -> MirrorMap:
    """The map of a vector made of named pieces, e.g. the policy's ``OBS_LAYOUT``.

    Raises:
        ValueError: A piece whose reflection is not known, or of an unexpected size.
    """
    joints = joint_mirror()
    perm: list[np.ndarray] = []
    sign: list[np.ndarray] = []
    start = 0
    for name, size in layout:
        if name in _VECTOR_SIGNS and size == 3:
            p, s = np.arange(3), np.array(_VECTOR_SIGNS[name])
        elif name in _JOINT_PIECES and size == 12:
            p, s = joints.perm, joints.sign
        elif name in _SCALAR_PIECES:
            p, s = np.arange(size), np.ones(size)
        else:
            raise ValueError(f"no mirror rule for observation piece {name!r} of size {size}")
        perm.append(p + start)
        sign.append(s)
        start += size
    return MirrorMap(np.concatenate(perm).astype(np.int64), np.concatenate(sign).astype(np.float32))


@dataclass(frozen=True)
class Mirror:
    """The mirror maps of one task's actor observations, critic observations and actions."""

    obs: MirrorMap
    critic_obs: MirrorMap
    action: MirrorMap


#: The locomotion task's maps (:data:`~pcbf_gym.robots.legged_policy.OBS_LAYOUT`,
#: :data:`~.terms.CRITIC_LAYOUT`, 12 joint actions).
GO2_MIRROR = Mirror(layout_mirror(OBS_LAYOUT), layout_mirror(CRITIC_LAYOUT), joint_mirror())
