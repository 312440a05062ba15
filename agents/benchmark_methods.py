"""The benchmark's built-in methods, registered on import.

Each builds its wrapper stack and its agent for one world; the episode runner reads
``info["safety"]["filter_time"]`` (the CBF's time: barrier and QP) and, on update steps,
``info["mariner"]["plan_time"]`` (the local planner's time) from whatever the stack
reports, and the baselines' own timings from their agents (``Agent.timings``).

The library finds this module through the ``pcbf_gym.benchmark_methods`` entry point
(``pyproject.toml``), or by an explicit import / ``run_all(..., plugins=(__name__,))``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

import pcbf_gym  # noqa: F401  (registers the environments)
from agents.performance import PerformanceController
from pcbf_gym.benchmark.agent import Agent
from pcbf_gym.benchmark.registry import Method, register_method
from pcbf_gym.wrappers import MarinerSubgoal, VesselSafetyFilter

__all__ = ["DYNAMIC_METHODS", "speed_bound"]

DYNAMIC_METHODS = (
    "ours_robust", "ours_estimate", "ours_robust_half", "nmpc_ellipse_kf", "vo_shield",
)  # fmt: skip
"""The methods of the moving-obstacle study (``scripts/benchmark_dynamic.py``); on static
worlds ``ours_robust`` is ``ours``. ``scripts/benchmark.py`` leaves them out by default."""


def _env(env_kwargs: dict[str, Any]) -> gym.Env:
    return gym.make("pcbf_gym/Go2Nav-v0", **env_kwargs)


def _mariner(env: gym.Env, **mariner: Any) -> gym.Env:
    """Mariner's subgoal in place of the goal; the fused Warp CPU update (one launch)."""
    return MarinerSubgoal(env, mode="replace", backend="warp", mariner=mariner)


def _ours(order: int = 1, n_needles: int = 100, mariner: bool = True, vessel: bool = True):
    def build(env_kwargs: dict[str, Any]) -> tuple[gym.Env, Agent]:
        env = _env(env_kwargs)
        if mariner:
            env = _mariner(env, n_needles=n_needles)
        if vessel:
            env = VesselSafetyFilter(env, vessel={"order": order})
        return env, PerformanceController()

    return build


def speed_bound(env_kwargs: dict[str, Any]) -> float:
    """m/s, the fastest any obstacle of ``env_kwargs``' motion moves (0: static worlds).

    :attr:`~pcbf_gym.worlds.motion.MotionConfig.speed_bound` of the env's motion.
    """
    motion = env_kwargs.get("motion")
    if not motion:
        return 0.0
    from pcbf_gym.config import from_dict
    from pcbf_gym.worlds.motion import MotionConfig

    cfg = motion if isinstance(motion, MotionConfig) else from_dict(MotionConfig, motion)
    return float(cfg.speed_bound)


#: m/s, the error bound ``ours_estimate`` claims for its point-velocity estimates.
ESTIMATE_ERROR = 0.2


def _robust(estimate: bool = False, share: float = 1.0):
    """Ours with the obstacle-speed bound of the scenario's motion (static: ``ours``).

    Mariner's own bound must stay below its preview speed (1 m/s): it gets
    ``min(bound, 0.9)`` m/s; the filter, which keeps the robot safe, the whole bound.
    ``estimate``: each point's velocity is also estimated from the previous scan, and
    the filter charges it the smaller of the bound's worst case and the estimate's
    (``obstacle_velocity="estimate"``, error bound :data:`ESTIMATE_ERROR`).
    ``share``: the bound given is this share of the true top speed (below 1: a bound the
    obstacles break, to measure what a wrong bound costs).
    """

    def build(env_kwargs: dict[str, Any]) -> tuple[gym.Env, Agent]:
        bound = share * speed_bound(env_kwargs)
        env = _mariner(_env(env_kwargs), obstacle_speed=min(bound, 0.9))
        cfg: dict[str, Any] = {"obstacle_speed": bound}
        if estimate and bound > 0.0:  # static worlds: nothing to estimate
            cfg.update(obstacle_velocity="estimate", velocity_error=ESTIMATE_ERROR)
        return VesselSafetyFilter(env, config=cfg), PerformanceController()

    return build


def _tracked_nmpc(env_kwargs: dict[str, Any]) -> tuple[gym.Env, Agent]:
    """Baseline A with constant-velocity Kalman tracking of its ellipses."""
    from agents.nmpc import NMPCAgent
    from pcbf_gym.baselines.tracking import TrackerConfig

    return _env(env_kwargs), NMPCAgent(tracking=TrackerConfig())


def _vo(env_kwargs: dict[str, Any]) -> tuple[gym.Env, Agent]:
    """Mariner + the velocity-obstacle shield on tracked ellipses."""
    from agents.velocity_obstacle import VOAgent

    return _mariner(_env(env_kwargs)), VOAgent()


def _sdf(mariner: bool, circulation: bool, choice: str = "replan"):
    """Baseline B: its barrier under our filter (+ Mariner), or its own circulation QP."""

    def build(env_kwargs: dict[str, Any]) -> tuple[gym.Env, Agent]:
        from agents.circulation import CirculationAgent
        from pcbf_gym.baselines import SDFBarrier

        env = _env(env_kwargs)
        if circulation:
            return env, CirculationAgent(choice=choice)
        if mariner:
            env = _mariner(env)
        return VesselSafetyFilter(env, barrier=SDFBarrier()), PerformanceController()

    return build


def _ellipse(mariner: bool):
    """Baseline A: its ellipse CBF inside its own NMPC, or under our filter + Mariner."""

    def build(env_kwargs: dict[str, Any]) -> tuple[gym.Env, Agent]:
        from agents.nmpc import NMPCAgent
        from pcbf_gym.baselines import EllipseBarrier

        env = _env(env_kwargs)
        if not mariner:
            return env, NMPCAgent()
        env = _mariner(env)
        return VesselSafetyFilter(env, barrier=EllipseBarrier()), PerformanceController()

    return build


for _m in (
    Method("ours", _ours(), True, "Vessel + Mariner (complete)"),
    Method("vessel_only", _ours(mariner=False), False, "Vessel CBF-QP, no Mariner"),
    Method("mariner_only", _ours(vessel=False), True, "Mariner, no safety filter"),
    *(Method(f"ours_d{d}", _ours(order=d), True, f"complete, Vessel order d={d}") for d in (2, 4)),
    *(
        Method(f"ours_n{n}", _ours(n_needles=n), True, f"complete, {n} needles")
        for n in (20, 50, 200)
    ),
    Method("sdf_circulation", _sdf(False, True), False, "baseline B: SDF CBF + circulation"),
    Method(
        "sdf_circulation_simple",
        _sdf(False, True, "episode"),
        False,
        "baseline B, direction fixed by rollouts at the episode start",
    ),
    Method("mariner_sdf", _sdf(True, False), True, "Mariner + baseline B's SDF CBF"),
    Method("nmpc_ellipse", _ellipse(False), True, "baseline A: ellipse CBF in an NMPC"),
    Method("mariner_ellipse", _ellipse(True), True, "Mariner + baseline A's ellipse CBF"),
    Method("ours_robust", _robust(), True, "complete, with the motion's obstacle-speed bound"),
    Method("ours_estimate", _robust(estimate=True), True,
           "ours_robust with per-point velocity estimates"),
    Method("ours_robust_half", _robust(share=0.5), True,
           "ours_robust told half the true top speed (a broken bound)"),
    Method("nmpc_ellipse_kf", _tracked_nmpc, True, "baseline A with Kalman-tracked ellipses"),
    Method("vo_shield", _vo, True, "Mariner + velocity-obstacle shield on tracked ellipses"),
):
    register_method(_m)
