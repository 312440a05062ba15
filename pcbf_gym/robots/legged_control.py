"""How a legged Go2 runs a locomotion policy: rates, motors, command ramp, fall test.

:class:`LeggedControlConfig` is the policy-facing part of a locomotion task: what a
policy trained on it expects of the robot that runs it (the policy and physics rates,
the PD gains and action scale, the command acceleration limits) and when the robot
counts as fallen. The locomotion task (:class:`~pcbf_gym.locomotion.config.LocomotionConfig`)
and the navigation env's legged body (:class:`~pcbf_gym.robots.legged.LeggedBody`) both
run on it, so that a policy sees the same robot in training and in navigation.

:func:`ramp_command` and :func:`fallen` work on numpy and torch arrays alike, with any
leading batch shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from pcbf_gym.config import Config, NonNegative, Positive
from pcbf_gym.utils.checks import require

__all__ = ["LeggedControlConfig", "fallen", "ramp_command"]


@dataclass(frozen=True)
class LeggedControlConfig(Config):
    """The policy-facing part of a locomotion task (the defaults are the shipped policy's).

    Attributes:
        control_dt: Policy period, s (50 Hz).
        sim_dt: Physics step, s (``control_dt`` must be a whole multiple of it).
        action_scale: Joint-target offset per unit action, rad.
        kp: Stiffness of the PD motors, N m/rad.
        kd: Damping of the PD motors, N m s/rad.
        fall_height: A trunk lower than this has fallen, m.
        fall_tilt: A trunk tilted more than this has fallen, rad.
        max_lin_accel: The command the policy sees moves toward its target by at most
            this much per second in ``vx`` and in ``vy``, m/s^2 (0: no limit).
        max_yaw_accel: The same for ``wz``, rad/s^2.
    """

    control_dt: Positive = 0.02
    sim_dt: Positive = 0.005
    action_scale: Positive = 0.5
    kp: Positive = 40.0
    kd: NonNegative = 1.0
    fall_height: Positive = 0.15
    fall_tilt: Positive = 1.0
    max_lin_accel: NonNegative = 3.0
    max_yaw_accel: NonNegative = 6.0

    def __post_init__(self) -> None:
        super().__post_init__()
        ratio = self.control_dt / self.sim_dt
        require(abs(ratio - round(ratio)) < 1e-9, "control_dt", self.control_dt,
                "a whole multiple of sim_dt")  # fmt: skip

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt / self.sim_dt)

    @property
    def command_step_limit(self) -> np.ndarray:
        """(3,) largest change of the command per control step (m/s, m/s, rad/s); inf: none."""
        acc = np.array([self.max_lin_accel, self.max_lin_accel, self.max_yaw_accel])
        return np.where(acc > 0, acc * self.control_dt, np.inf)


def fallen(height: Any, gravity_b_z: Any, fall_height: float, fall_tilt: float) -> Any:
    """Whether the trunk is below ``fall_height`` (m) or tilted beyond ``fall_tilt`` (rad).

    ``gravity_b_z`` is gravity's z in the trunk frame (-1 upright): the tilt exceeds
    ``fall_tilt`` exactly when ``-gravity_b_z < cos(fall_tilt)``.
    """
    return (height < fall_height) | (-gravity_b_z < math.cos(fall_tilt))


def ramp_command(command: Any, target: Any, step_limit: Any, xp: ModuleType = np) -> Any:
    """Move ``command`` toward ``target`` by at most ``step_limit`` per component.

    Args:
        command: ``(..., 3)`` current command (vx m/s, vy m/s, wz rad/s).
        target: ``(..., 3)`` where it goes, same units.
        step_limit: ``(3,)`` largest change per call (``inf``: jump to the target), of the
            array type of ``command`` (see :attr:`LeggedControlConfig.command_step_limit`).
        xp: ``numpy`` or ``torch``.

    Returns:
        The next command, ``(..., 3)``.
    """
    return command + xp.clip(target - command, -step_limit, step_limit)
