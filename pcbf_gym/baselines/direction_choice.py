"""Baseline B's circulation-direction choice by closed-loop rollouts.

From the current body frame and the current cloud (held static), the closed loop
"SDF barrier + circulation CBF-QP" is rolled forward with Euler steps of 0.4 s (0.2 s
while the barrier value ``D`` is below 0.05 m) once for each ``Omega`` in
``{+S, -S, none}``. A rollout succeeds when it comes within 0.3 m of the goal, and fails
on an infeasible QP, on a deep penetration (the exact clearance to the sharp footprint
below ``-penetration``) or at the horizon. The shortest successful rollout wins; the
current direction is only abandoned for one whose rollout is shorter than 0.7 times
its own (or when its own fails). Baseline B's agent (``agents.circulation.CirculationAgent``)
re-plans this way every 1.5 s.

Choices (ours, configurable): the horizon (30 s of simulated time), the penetration
depth (0.05 m), and keeping the current direction when no rollout succeeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.baselines.circulation import CCW, CW, CirculationFilter
from pcbf_gym.baselines.sdf_barrier import SDFBarrier
from pcbf_gym.config import Config, Finite, Positive, PositiveInt
from pcbf_gym.utils.frames import to_body

__all__ = ["OMEGAS", "DirectionChoiceConfig", "Rollout", "choose_direction", "rollout"]

#: The candidate directions: counter-clockwise, clockwise, no circulation.
OMEGAS: tuple[int | None, ...] = (CCW, CW, None)


@dataclass(frozen=True)
class DirectionChoiceConfig(Config):
    """Rollout and switching rules (the baseline's published values unless marked choice).

    Attributes:
        dt: Euler step, s.
        dt_near: Euler step while ``D < near``, s.
        near: ``D`` under which ``dt_near`` applies, m.
        goal_tolerance: Distance to the goal that counts as success, m.
        penetration: Depth into the sharp footprint that counts as failure, m (choice).
        horizon: Longest simulated time of a rollout, s (choice).
        switch_ratio: Switch only to a rollout shorter than this times the current one.
        replan_period: Env steps between re-plans (15 steps of 0.1 s = 1.5 s).
    """

    dt: Positive = 0.4
    dt_near: Positive = 0.2
    near: Finite = 0.05
    goal_tolerance: Positive = 0.3
    penetration: Positive = 0.05
    horizon: Positive = 30.0
    switch_ratio: Positive = 0.7
    replan_period: PositiveInt = 15


@dataclass(frozen=True)
class Rollout:
    """One direction's rollout.

    Attributes:
        omega: The direction (``CCW``, ``CW`` or None).
        success: Whether it reached the goal.
        length: Path length driven, m.
        time: Simulated time, s.
        reason: ``"goal"``, ``"infeasible"``, ``"penetration"`` or ``"horizon"``.
    """

    omega: int | None
    success: bool
    length: float
    time: float
    reason: str


def rollout(
    points_b: NDArray[np.float64],
    goal_b: NDArray[np.float64],
    omega: int | None,
    barrier: SDFBarrier,
    qp: CirculationFilter,
    cfg: DirectionChoiceConfig,
) -> Rollout:
    """Roll the closed loop forward from the origin of B among the static ``points_b``.

    Args:
        points_b: ``(N, 3)`` cloud in the current body frame, m.
        goal_b: ``(2,)`` goal in the current body frame, m.
        omega: Direction to roll out.
        barrier: The SDF barrier.
        qp: The circulation CBF-QP.
        cfg: Rollout rules.
    """
    points_b = np.asarray(points_b, dtype=np.float64)
    if points_b.ndim != 2 or points_b.shape[1] != 3 or not np.isfinite(points_b).all():
        raise ValueError(f"points_b must be a finite (N, 3) cloud, got shape {points_b.shape}")
    goal = np.asarray(goal_b, dtype=np.float64)
    if goal.shape != (2,) or not np.isfinite(goal).all():
        raise ValueError(f"goal_b must be 2 finite coordinates in m, got {goal_b!r}")
    pose = np.zeros(3)
    length = t = 0.0
    while t < cfg.horizon:
        g = to_body(goal, pose)
        if math.hypot(g[0], g[1]) <= cfg.goal_tolerance:
            return Rollout(omega, True, length, t, "goal")
        r = barrier(to_body(points_b, pose))
        u, info = qp.solve(g, r, omega)
        if not info["feasible"]:
            return Rollout(omega, False, length, t, "infeasible")
        if getattr(r, "distance", r.h) < -cfg.penetration:
            return Rollout(omega, False, length, t, "penetration")
        step = cfg.dt_near if r.h < cfg.near else cfg.dt
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose += step * np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]])
        length += step * math.hypot(u[0], u[1])
        t += step
    return Rollout(omega, False, length, t, "horizon")


def choose_direction(
    current: int | None,
    points_b: NDArray[np.float64],
    goal_b: NDArray[np.float64],
    barrier: SDFBarrier,
    qp: CirculationFilter,
    cfg: DirectionChoiceConfig,
) -> tuple[int | None, dict[int | None, Rollout]]:
    """The direction to drive now, given the current one, and every rollout."""
    runs = {om: rollout(points_b, goal_b, om, barrier, qp, cfg) for om in OMEGAS}
    ok = [r for r in runs.values() if r.success]
    if not ok:
        return current, runs
    best = min(ok, key=lambda r: r.length)
    mine = runs[current]
    if mine.success and best.length >= cfg.switch_ratio * mine.length:
        return current, runs
    return best.omega, runs
