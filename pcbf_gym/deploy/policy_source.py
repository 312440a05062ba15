"""A policy as the node's command source: goal, pose and cloud in, the filter's input out.

:class:`PolicySource` keeps the latest goal, pose (for a world-frame goal) and
sensor-frame cloud a node received, and on every new cloud (the trained env's step: one
scan, one action) runs the :class:`~pcbf_gym.deploy.policy_stage.PolicyStage` on them
with the filter's previous output as ``last_action``; a new goal or pose takes effect at
the next cloud. The command it returns carries the time its inputs
were fresh (the older of the goal's and the pose's arrival): passed to
:meth:`FilterCore.step <pcbf_gym.deploy.core.FilterCore.step>` as ``command_time``, the
core's ``command_timeout`` then runs from the goal (and pose), so a goal or pose that
stops arriving stops the robot T after its last sample, as a silent command topic does.

Transport-free (the node feeds it); needs onnxruntime (the ``deploy`` extra).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from pcbf_gym.deploy.config import CoreConfig, PolicyConfig
from pcbf_gym.deploy.policy_stage import PolicyStage
from pcbf_gym.utils.checks import finite, finite_vector, require

__all__ = ["PolicySource", "check_policy"]

log = logging.getLogger("pcbf_gym.deploy.policy_source")

#: A command that the core rejects as ``invalid_command`` (a policy that failed).
_INVALID = (math.nan, math.nan, math.nan)


def check_policy(stage: PolicyStage, core: CoreConfig, scan_period_tol: float) -> None:
    """Check a loaded policy against the robot's LiDAR and command box.

    Args:
        stage: The loaded policy.
        core: The node's core config (its LiDAR period and command box).
        scan_period_tol: The largest relative difference allowed between the trained
            env's step (one scan per ``control_dt``) and ``core.scan_period``.

    Raises:
        ValueError: If the policy does not command ``(vx, vy, yaw_rate)``, was trained on
            scans at another period, or asks for commands outside the core's box.
    """
    meta, env = stage.meta, stage.env_config
    require(meta.action_size == 3, "policy actions", meta.action_size, "3: (vx, vy, yaw_rate)")
    trained = float(env.control_dt)
    require(
        abs(trained - core.scan_period) <= scan_period_tol * core.scan_period,
        "core.scan_period",
        core.scan_period,
        f"the policy's LiDAR period: its env stepped (one scan each) every {trained:g} s "
        f"(policy.scan_period_tol {scan_period_tol:g})",
    )
    low, high = np.asarray(meta.action_low), np.asarray(meta.action_high)
    require(
        bool((low >= np.asarray(core.command_low)).all())
        and bool((high <= np.asarray(core.command_high)).all()),
        "policy action box",
        (low.tolist(), high.tolist()),
        f"inside core.command_low/high {core.command_low}/{core.command_high} (the core would "
        "clip the policy's commands)",
    )


class PolicySource:
    """The latest goal, pose and cloud, and the policy's command on them.

    Args:
        config: The node's :class:`~pcbf_gym.deploy.config.PolicyConfig`.
        core: The node's :class:`~pcbf_gym.deploy.config.CoreConfig` (the cloud's
            sensor-to-body transform, frame, LiDAR period, command box and T).

    Raises:
        FileNotFoundError: If the model is missing.
        ValueError: If the model's metadata does not fit the robot (:func:`check_policy`).
    """

    def __init__(self, config: PolicyConfig, core: CoreConfig) -> None:
        require(isinstance(config, PolicyConfig), "config", type(config).__name__, "a PolicyConfig")
        require(isinstance(core, CoreConfig), "core", type(core).__name__, "a CoreConfig")
        self.config, self.core = config, core
        self.stage = PolicyStage(
            config.model,
            sensor_to_body=core.sensor_to_body,
            max_ray_angle_deg=config.max_ray_angle_deg,
        )
        check_policy(self.stage, core, config.scan_period_tol)
        self.goal: tuple[float, float] | None = None
        """The latest goal, m, in ``config.goal_frame``."""
        self.pose: tuple[float, float, float] | None = None
        """The latest pose ``(x, y, yaw)`` (world-frame goals only)."""
        self.cloud: np.ndarray | None = None
        """The latest ``(N, 3)`` sensor-frame cloud."""
        self._goal_time = self._pose_time = math.nan

    @property
    def world(self) -> bool:
        """Whether goals are in the world frame (a pose is needed)."""
        return self.config.goal_frame == "world"

    def fresh_since(self) -> float:
        """s, node clock: when the inputs of the next command were fresh (nan: never)."""
        if self.goal is None or (self.world and self.pose is None):
            return math.nan
        return min(self._goal_time, self._pose_time) if self.world else self._goal_time

    def step(
        self,
        now: float,
        last_action: Any,
        *,
        cloud: Any = None,
        goal: Any = None,
        pose: Any = None,
    ) -> tuple[tuple[float, float, float] | None, float | None]:
        """Take the new inputs; the command to give the core now and its time.

        Args:
            now: s, the node's clock.
            last_action: ``(3,)`` the filter's previous output (fed back to the policy).
            cloud: A new ``(N, 3)`` sensor-frame cloud (accepted frame), or None.
            goal: A new goal ``(x, y)``, m, in ``config.goal_frame``, or None.
            pose: A new pose ``(x, y, yaw)`` (m, m, rad), or None.

        Returns:
            ``(command, command_time)``: the policy's ``(vx, vy, yaw_rate)`` and when its
            goal (and pose) arrived; ``(None, None)`` without a new cloud, when an input is
            missing, or the goal (or pose) is older than ``core.command_timeout`` (the
            core then stops on its own timeout). A policy that fails on its inputs gives
            a NaN command (the core's ``invalid_command``), logged.

        Raises:
            ValueError: On a non-finite ``now``, or a goal or pose that is not finite
                (the node's decoders give finite numbers or drop the sample).
        """
        now = finite("now", now)
        if goal is not None:
            self.goal = tuple(finite_vector("goal", goal, 2, "m"))
            self._goal_time = now
        if pose is not None and self.world:
            self.pose = tuple(finite_vector("pose", pose, 3, "m, m, rad"))
            self._pose_time = now
        if cloud is not None:
            self.cloud = np.asarray(cloud)
        since = self.fresh_since()
        if cloud is None or math.isnan(since):
            return None, None
        if now - since > self.core.command_timeout:
            return None, None
        try:
            u = self.stage.command(
                self.cloud,
                self.goal,
                frame=self.config.goal_frame,
                pose=self.pose if self.world else None,
                last_action=last_action,
            )
        except ValueError as err:
            log.warning("policy failed on its inputs: %s", err)
            return _INVALID, since
        return u, since
