"""``ActionCheck``: the batched env's commands, checked, clipped and masked on the device.

A step's raw actions become the commands the bodies apply: an ``(N, 3)`` float64 tensor on
the env's device (a float64 tensor there is used without a copy), clipped into the
action box, zero for envs that do not step (they autoreset) and for non-finite rows.
What the step may read on the host is the config's choice: ``action_mode="raise"`` and
``rng="host"`` read the flags there to raise on bad rows; otherwise nothing leaves the
device and the flags go into ``info``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

__all__ = ["ActionCheck"]


class ActionCheck:
    """The batched step's action check (see the module docstring).

    Args:
        num_envs: N.
        low, high: ``(3,)`` action bounds (vx m/s, vy m/s, wz rad/s).
        device: The env's device.
        raise_outside: Raise on a stepping env's action outside the bounds
            (``action_mode="raise"``) instead of clipping it.
        raise_nonfinite: Raise on a non-finite row (``rng="host"`` or ``raise_outside``)
            instead of stopping that env.
    """

    def __init__(
        self, num_envs: int, low: Sequence[float], high: Sequence[float],
        device: torch.device, raise_outside: bool, raise_nonfinite: bool,
    ) -> None:  # fmt: skip
        self.num_envs, self.device = int(num_envs), device
        self._bounds = (tuple(low), tuple(high))
        self._low = torch.tensor(low, dtype=torch.float64, device=device)
        self._high = torch.tensor(high, dtype=torch.float64, device=device)
        self._raise_outside, self._raise_nonfinite = raise_outside, raise_nonfinite

    def __call__(
        self, actions: Any, stepping: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(u, clipped, nonfinite)``: the ``(N, 3)`` commands and ``(N,)`` flags of the raw rows.

        Args:
            actions: ``(N, 3)`` numpy, torch or nested lists.
            stepping: ``(N,)`` bool, the envs that step.

        Raises:
            ValueError: On a wrong shape, and on the rows the constructor says to raise on.
        """
        u = torch.as_tensor(actions, dtype=torch.float64, device=self.device)
        if u.shape != (self.num_envs, 3):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 3) (vx, vy, wz), got {tuple(u.shape)}"
            )
        finite = torch.isfinite(u).all(dim=1)
        if self._raise_nonfinite and not bool(finite.all()):
            bad = torch.nonzero(~finite).flatten().tolist()
            raise ValueError(f"actions must be finite; envs {bad} are not")
        outside = ((u < self._low) | (u > self._high)).any(dim=1)
        if self._raise_outside and bool((outside & stepping).any()):
            bad = torch.nonzero(outside & stepping).flatten().tolist()
            low, high = self._bounds
            raise ValueError(f"actions of envs {bad} lie outside the limits {low}..{high}")
        keep = (stepping & finite)[:, None]
        u = torch.where(keep, torch.clamp(torch.nan_to_num(u), self._low, self._high), 0.0)
        return u, outside & finite, ~finite
