"""The kinematic Go2's motion for N envs at once (torch, float64, on the env's device).

The formulas of :mod:`pcbf_gym.robots.kinematic` (whose module docstring derives them):
its :func:`~pcbf_gym.robots.kinematic.arc_end_pose` on torch tensors (with
``torch.sinc``, equal to its series to float64 rounding), and the first-order velocity
lag integrated over substeps of the mean lagged velocity. Tests check that
:func:`arc_step_batch` and :func:`apply_batch` agree with
:func:`~pcbf_gym.robots.kinematic.arc_step` and
:meth:`~pcbf_gym.robots.kinematic.KinematicBody.apply` to float64 rounding.
"""

from __future__ import annotations

import math

import torch

from pcbf_gym.robots.kinematic import (
    KinematicBodyConfig,
    arc_end_pose,
    lag_schedule,
)
from pcbf_gym.utils.frames import wrap_angle

__all__ = ["apply_batch", "arc_step_batch"]


def _sinc(x: torch.Tensor) -> torch.Tensor:
    # torch's sinc is sin(pi t)/(pi t), 1 at 0: two kernels instead of a masked series
    # (below SINC_SERIES_BELOW the two forms differ by x^4/120 < 1e-17)
    return torch.sinc(x * (1.0 / math.pi))


def arc_step_batch(pose: torch.Tensor, velocity_b: torch.Tensor, dt: float) -> torch.Tensor:
    """Exact arc step of N poses (:func:`~pcbf_gym.robots.kinematic.arc_end_pose`), yaw unwrapped.

    Args:
        pose: ``(N, 3)`` float64 (x m, y m, yaw rad), world frame.
        velocity_b: ``(N, 3)`` float64 (vx m/s, vy m/s, wz rad/s), body frame, held over ``dt``.
        dt: Duration, s (>= 0).

    Returns:
        ``(N, 3)`` float64 end poses, world frame (yaw not wrapped).
    """
    end = arc_end_pose(
        *pose.unbind(-1), *velocity_b.unbind(-1), dt, sinc=_sinc, cos=torch.cos, sin=torch.sin
    )
    return torch.stack(end, -1)


def apply_batch(
    config: KinematicBodyConfig,
    pose: torch.Tensor,
    velocity_b: torch.Tensor,
    command_b: torch.Tensor,
    duration: float,
) -> None:
    """Advance N kinematic bodies over one period, in place (lag as configured).

    Args:
        config: The body (``tau``, ``lag_substep``; command noise is the caller's).
        pose: ``(N, 3)`` float64 (x, y, yaw), world frame; updated, yaw wrapped.
        velocity_b: ``(N, 3)`` float64 applied velocity, body frame; updated.
        command_b: ``(N, 3)`` float64 (noisy) command, body frame.
        duration: Period, s (>= 0).
    """
    if config.tau == 0.0:
        end = arc_step_batch(pose, command_b, duration)
        velocity_b.copy_(command_b)
    else:
        n, h, decay, mean_gain = lag_schedule(config, duration)
        end, v = pose, velocity_b.clone()
        for _ in range(n):
            end = arc_step_batch(end, command_b + (v - command_b) * mean_gain, h)
            v = command_b + (v - command_b) * decay
        velocity_b.copy_(v)
    pose[:, :2] = end[:, :2]
    pose[:, 2] = wrap_angle(end[:, 2])
