"""``Agent``: the interface every policy (scripted or learned) implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Agent"]


class Agent(ABC):
    """A policy from observations to body-frame velocity commands.

    Subclasses implement ``act``; stateful agents also override ``reset``, which the
    caller invokes at the start of every episode.
    """

    @abstractmethod
    def act(self, obs: Mapping[str, Any]) -> NDArray[np.float32]:
        """Command for one observation.

        Args:
            obs: The environment's observation dict (body-frame quantities).

        Returns:
            (3,) float32 ``(vx, vy, wz)``: body-frame linear velocity, m/s, and yaw rate,
            rad/s (counter-clockwise positive).
        """

    def reset(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Forget per-episode state (no-op for stateless agents)."""

    def __call__(self, obs: Mapping[str, Any]) -> NDArray[np.float32]:
        """Alias of ``act``."""
        return self.act(obs)
