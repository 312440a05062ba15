"""A trained locomotion policy, run with numpy (no torch, no GPU).

The ``.npz`` written by :meth:`~pcbf_gym.locomotion.ppo.PPOTrainer.export` holds the
observation normaliser and the actor's layers; :class:`LocomotionPolicy` maps a
``(45,)`` observation of :class:`~pcbf_gym.locomotion.env.Go2LocomotionEnv` to the
``(12,)`` mean action (deterministic), ELU between layers as in training.
:func:`packaged_policy_path` is the policy trained by this project that ships inside the
package (``docs/locomotion.md`` says how it was trained and how well it tracks).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["LocomotionPolicy", "packaged_policy_path"]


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
        x = np.clip((x - self.mean) / self.std, -5.0, 5.0)
        for k, (w, b) in enumerate(self.layers):
            x = w @ x + b
            if k < len(self.layers) - 1:
                x = np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))  # ELU
        return np.clip(x, -1.0, 1.0).astype(np.float32)
