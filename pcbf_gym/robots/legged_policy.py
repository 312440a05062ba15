"""A legged Go2's locomotion policy: what it observes and how an exported one runs.

:func:`observation` lays out the ``(45,)`` policy observation (:data:`OBS_LAYOUT`,
written once for numpy and torch); :func:`policy_observation` reads it off one MuJoCo
robot. :class:`LocomotionPolicy` runs a policy exported by
:meth:`~pcbf_gym.locomotion.ppo.PPOTrainer.export` with numpy (no torch, no GPU): the
``.npz`` holds the observation normaliser and the actor's layers, and the policy maps
an observation to the ``(12,)`` mean action (deterministic), ELU between layers as in
training. :func:`packaged_policy_path` is the policy trained by this project that ships
inside the package (``docs/locomotion.md`` says how it was trained and how well it
tracks).

Frames: ``_b`` quantities are in the trunk (base) frame B (x forward, y left, z up).
Every 12-vector is in :data:`~pcbf_gym.robots.go2_constants.JOINT_NAMES` order.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pcbf_gym.robots import go2_constants as C

__all__ = [
    "OBS_LAYOUT",
    "OBS_NOISE",
    "OBS_SCALES",
    "OBS_SIZE",
    "LocomotionPolicy",
    "observation",
    "packaged_policy_path",
    "policy_forward",
    "policy_observation",
    "trunk_state",
]

#: Observation pieces and their sizes, in order (45 values in all).
OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("ang_vel_b", 3),
    ("gravity_b", 3),
    ("command", 3),
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("last_action", 12),
)
#: Size of the policy observation.
OBS_SIZE: int = sum(n for _, n in OBS_LAYOUT)
#: Multipliers that bring each piece to order one.
OBS_SCALES: dict[str, float] = {"ang_vel_b": 0.25, "joint_vel": 0.05}
#: Half widths of the uniform observation noise at ``obs_noise = 1`` (unscaled units).
OBS_NOISE: dict[str, float] = {
    "ang_vel_b": 0.2,
    "gravity_b": 0.05,
    "joint_pos": 0.01,
    "joint_vel": 1.5,
}

_STANDING = np.asarray(C.STANDING_LEG_QPOS)


def observation(parts: dict[str, Any], xp: ModuleType = np) -> Any:
    """Concatenate the scaled pieces of :data:`OBS_LAYOUT` into ``(..., 45)``.

    Args:
        parts: Each piece with shape ``(..., size)``: ``ang_vel_b`` rad/s, ``gravity_b``
            (unit vector), ``command`` (vx, vy, wz), ``joint_pos`` offset from the
            standing pose, rad, ``joint_vel`` rad/s, ``last_action``.
        xp: The array module (numpy or torch).
    """
    return xp.concatenate([parts[k] * OBS_SCALES.get(k, 1.0) for k, _ in OBS_LAYOUT], -1)


def trunk_state(data: mujoco.MjData, trunk: int) -> dict[str, np.ndarray]:
    """What the reward and observation terms read of a legged Go2 (one robot).

    Returns ``lin_vel_b``, ``ang_vel_b`` (trunk frame B), ``gravity_b``, ``height`` (m),
    ``torques`` (12,) N m and ``joint_vel`` (12,) rad/s; the robot's free joint must be
    the model's first joint (qpos 0-6, qvel 0-5).
    """
    rot = data.xmat[trunk].reshape(3, 3)  # B -> world
    return {
        "lin_vel_b": rot.T @ data.qvel[:3],
        "ang_vel_b": data.qvel[3:6].copy(),  # a free joint's angular velocity is in B
        "gravity_b": rot.T @ np.array([0.0, 0.0, -1.0]),
        "height": float(data.qpos[2]),
        "torques": data.actuator_force.copy(),
        "joint_vel": data.qvel[6:18].copy(),
    }


def policy_observation(
    data: mujoco.MjData,
    trunk: int,
    command: np.ndarray,
    last_action: np.ndarray,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The ``(45,)`` float32 policy observation of one robot (optionally noisy).

    Args:
        data: The robot's MuJoCo data (free joint first, as in :func:`trunk_state`).
        trunk: Body id of the trunk.
        command: ``(3,)`` command the policy sees (vx m/s, vy m/s, wz rad/s; B).
        last_action: ``(12,)`` the policy's previous action.
        noise: Scale of the uniform noise of :data:`OBS_NOISE` (0: none).
        rng: Source of the noise (none: no noise).
    """
    s = trunk_state(data, trunk)
    parts = {
        "ang_vel_b": s["ang_vel_b"],
        "gravity_b": s["gravity_b"],
        "command": np.asarray(command, dtype=np.float64),
        "joint_pos": data.qpos[7:19] - _STANDING,
        "joint_vel": s["joint_vel"],
        "last_action": last_action,
    }
    if noise > 0 and rng is not None:
        for k, h in OBS_NOISE.items():
            parts[k] = parts[k] + rng.uniform(-h * noise, h * noise, parts[k].shape)
    return observation(parts).astype(np.float32)


def packaged_policy_path() -> Path:
    """The ``.npz`` of the locomotion policy shipped in ``pcbf_gym/assets``."""
    return Path(str(resources.files("pcbf_gym") / "assets" / "go2_locomotion_policy.npz"))


class LocomotionPolicy:
    """Deterministic numpy inference of an exported policy.

    Args:
        path: The ``.npz`` file.

    Raises:
        ValueError: If the file does not hold an exported policy.
    """

    def __init__(self, path: str | Path) -> None:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            if not {"obs_mean", "obs_var", "n_layers"} <= keys:
                raise ValueError(
                    f"{path} is not an exported locomotion policy (keys {sorted(keys)})"
                )
            n = int(z["n_layers"])
            self.layers = [
                (z[f"w{k}"].astype(np.float64), z[f"b{k}"].astype(np.float64)) for k in range(n)
            ]
            self.mean = z["obs_mean"].astype(np.float64)
            self.std = np.sqrt(z["obs_var"].astype(np.float64) + 1e-8)
            self.metadata = str(z["metadata"]) if "metadata" in keys else ""

    @property
    def n_obs(self) -> int:
        """Observation size."""
        return self.mean.shape[0]

    def act(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """``(12,)`` float32 action in ``[-1, 1]`` for a ``(n_obs,)`` observation."""
        x = np.asarray(obs, dtype=np.float64)
        if x.shape != (self.n_obs,) or not np.isfinite(x).all():
            raise ValueError(f"obs must be {self.n_obs} finite numbers, got shape {x.shape}")
        return policy_forward(x, self.mean, self.std, self.layers).astype(np.float32)


def policy_forward(
    obs: Any, mean: Any, std: Any, layers: list[tuple[Any, Any]], xp: ModuleType = np
) -> Any:
    """The exported policy's mean action, unchecked: ``(..., n_obs)`` -> ``(..., 12)`` in [-1, 1].

    Normalise (clipped to +-5 std), then the layers with ELU between them, as in
    training. ``mean``/``std`` are ``(n_obs,)``; each layer is ``(w (out, in), b (out,))``;
    all of the array type of ``obs`` (``xp``: numpy or torch; float64 for
    :class:`LocomotionPolicy`'s exact results).
    """
    x = xp.clip((obs - mean) / std, -5.0, 5.0)
    for k, (w, b) in enumerate(layers):
        x = x @ w.T + b
        if k < len(layers) - 1:
            x = xp.where(x > 0, x, xp.expm1(xp.clip(x, None, 0.0)))  # ELU
    return xp.clip(x, -1.0, 1.0)
