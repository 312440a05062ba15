"""Sensor faults to test a safety stack against: wrappers that break the LiDAR on purpose.

:class:`FrozenScan` makes the scan hang (the stale-scan case of the filter's scan
watchdog, :mod:`pcbf_gym.wrappers.scan_watchdog`); a blind sensor needs no wrapper
(``lidar={"dropout_prob": 1.0}``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from pcbf_gym.utils import checks

__all__ = ["SCAN_KEYS", "FrozenScan"]

#: The ``info`` keys that describe the latest scan (cloud, its time, its invalid share).
SCAN_KEYS = ("points_b", "scan_time", "scan_invalid_fraction")


class FrozenScan(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A LiDAR driver that hangs: after ``after`` steps the scan stops changing.

    Sits between the env and the filter. From step ``after`` of an episode on, every
    ``info`` carries the cloud of that step again: the same ``info["points_b"]`` (with
    its old stamp), ``scan_time`` and ``scan_invalid_fraction``; the robot keeps moving.
    A reset clears the freeze.

    Args:
        env: A Go2Nav env (its ``info`` has the keys of :data:`SCAN_KEYS`).
        after: Steps (>= 1) before the scan freezes.
    """

    def __init__(self, env: gym.Env, after: int) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, after=after)
        gym.Wrapper.__init__(self, env)
        self.after = checks.integer("after", after, minimum=1)
        self._steps, self._frozen = 0, None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the env; the scan is live again."""
        self._steps, self._frozen = 0, None
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env; from step ``after`` on, report the frozen scan."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        if self._steps == self.after:
            self._frozen = {k: info[k] for k in SCAN_KEYS}
        if self._frozen is not None:
            info.update(self._frozen)
        return obs, reward, terminated, truncated, info
