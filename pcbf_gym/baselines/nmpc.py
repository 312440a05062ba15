"""Baseline A's controller: a nonlinear MPC with discrete-time ellipse CBF constraints.

After Jian et al. (ICRA 2023), solved with CasADi + IPOPT. Everything is
in the body frame B of the current step: the robot starts at the origin with heading 0.

- Unicycle ``x_{k+1} = x_k + T (v cos th, v sin th, w)``, ``T = 0.1`` s, horizon
  ``N = 25``; decision variables ``x_0..x_N`` (multiple shooting) and ``u_0..u_{N-1}``.
- For every active obstacle slot and ``k = 0..N-2``:
  ``h_{k+1}(p_{k+1}) >= (1 - gamma) h_k(p_k)``, ``gamma = 0.3``, with ``h_k`` baseline A's
  ellipse barrier (:func:`~pcbf_gym.baselines.ellipse_barrier.ellipse_h`) of the ellipse
  centred at its predicted ``c_k = c + v k T`` (``v = 0``, the default: static ellipses;
  a tracked ellipse's ``v`` comes from :class:`~pcbf_gym.baselines.tracking.EllipseTracker`).
- Cost ``sum_k 0.1 e_k^T Q_k e_k + sum_k u_k^T R u_k + e_N^T Q_f e_N`` with
  ``Q_k = diag(1 + 0.05k, 1 + 0.05k, 0.02 + 0.005k)``, ``R = diag(0.1, 0.02)``,
  ``Q_f = 5 diag(1, 1, 0.02)``; ``e_k`` is the state minus the reference.
- Bounds ``v in [v_min, v_max]`` (``[v_min_near_goal, v_max]`` within
  ``near_goal`` m of the goal), ``|w| <= w_max``.

The NLP is built once per configuration with a fixed number of obstacle slots
(``max_obstacles``); each slot's ellipse and an on/off flag are parameters, so a solve
only updates numbers. A solve is warm-started from the previous solution shifted by one
step. Safeguards (A.5): when IPOPT fails, the previous solution shifted by one more step
is used; when none is left, the command is zero.

Choices (ours, configurable): ``max_obstacles = 12`` slots, filled with the obstacles
of smallest ``h`` at the start; an obstacle counts as "already passed toward the goal"
(and is skipped) when the whole ellipse, widened by ``r_s``, lies behind the robot along
the direction to the goal (a moving one never is: it may come back); the straight-line
reference advances ``v_ref T`` per step.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.baselines.ellipse_barrier import ellipse_h
from pcbf_gym.baselines.ellipse_fit import Ellipse
from pcbf_gym.config import Config, Finite, Positive, coerce, require
from pcbf_gym.utils.frames import to_body
from pcbf_gym.utils.optional import require_extra

__all__ = ["EllipseNMPC", "NMPCConfig", "NMPCInfo"]

#: Parameters per obstacle slot: centre x, y; shape a11, a12, a22; minor axis b; on/off;
#: centre velocity vx, vy (m/s, frame B).
_SLOT = 9
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class NMPCConfig(Config):
    """Baseline A's NMPC (defaults: the baseline's published values).

    Attributes:
        dt: Step ``T``, s.
        horizon: ``N`` steps.
        gamma: Discrete-time CBF decay, in (0, 1].
        robot_radius: Disc radius ``r_s``, m.
        v_min, v_max: Forward speed bounds, m/s.
        v_min_near_goal: Lower speed bound within ``near_goal`` of the goal, m/s.
        near_goal: Distance to the goal under which ``v_min_near_goal`` applies, m.
        w_max: Yaw-rate bound, rad/s.
        v_ref: Speed at which the straight-line reference advances, m/s (choice).
        max_obstacles: Obstacle slots of the NLP (choice).
        max_iter: IPOPT iteration cap.
        acceptable_tol: IPOPT acceptable tolerance.
    """

    dt: Positive = 0.1
    horizon: int = 25
    gamma: float = 0.3
    robot_radius: Positive = 0.5
    v_min: Finite = 0.1
    v_max: Positive = 1.2
    v_min_near_goal: Finite = -0.1
    near_goal: Positive = 1.0
    w_max: Positive = 1.2
    v_ref: Positive = 1.0
    max_obstacles: int = 12
    max_iter: int = 2000
    acceptable_tol: Positive = 1e-3

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("horizon", "max_obstacles", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
        if not 0.0 < float(self.gamma) <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        for name in ("v_min", "v_min_near_goal"):
            v = getattr(self, name)
            require(v < self.v_max, name, v, f"< v_max = {self.v_max}")


@dataclass
class NMPCInfo:
    """One solve.

    Attributes:
        status: IPOPT's return status, or ``"shifted"`` / ``"stopped"`` for a safeguard.
        success: Whether IPOPT converged (acceptable level included).
        solve_time: Wall time of the solve, s.
        n_obstacles: Obstacles given to the NLP (after skipping passed ones).
        plan: ``(N + 1, 3)`` predicted states ``(x, y, th)`` in B, or the shifted plan.
    """

    status: str
    success: bool
    solve_time: float
    n_obstacles: int
    plan: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))


@functools.lru_cache(maxsize=8)
def _build_solver(cfg: NMPCConfig) -> Any:
    """The IPOPT solver of the NLP for ``cfg`` (built once per configuration)."""
    ca = require_extra("casadi", extra="baselines", user="baseline A's NMPC")
    n, m, dt = cfg.horizon, cfg.max_obstacles, cfg.dt
    x = ca.SX.sym("x", 3, n + 1)
    u = ca.SX.sym("u", 2, n)
    ref = ca.SX.sym("ref", 3, n + 1)
    obs = ca.SX.sym("obs", _SLOT, m)
    x0 = ca.SX.sym("x0", 3)
    cost = 0
    g = [x[:, 0] - x0]
    for k in range(n):
        xk, uk = x[:, k], u[:, k]
        step = ca.vertcat(uk[0] * ca.cos(xk[2]), uk[0] * ca.sin(xk[2]), uk[1])
        g.append(x[:, k + 1] - (xk + dt * step))
        cost += 0.1 * uk[0] ** 2 + 0.02 * uk[1] ** 2
        if k > 0:
            e = xk - ref[:, k]
            q = (1 + 0.05 * k, 1 + 0.05 * k, 0.02 + 0.005 * k)
            cost += 0.1 * (q[0] * e[0] ** 2 + q[1] * e[1] ** 2 + q[2] * e[2] ** 2)
    e = x[:, n] - ref[:, n]
    cost += 5.0 * (e[0] ** 2 + e[1] ** 2 + 0.02 * e[2] ** 2)

    def h(j: int, k: int) -> Any:
        o = obs[:, j]
        cx, cy = o[0] + o[7] * (k * dt), o[1] + o[8] * (k * dt)  # c_k = c + v k T
        return ellipse_h(
            x[0, k] - cx, x[1, k] - cy, o[2], o[3], o[4], o[5], cfg.robot_radius, ca.sqrt
        )

    for j in range(m):
        for k in range(n - 1):
            g.append(obs[6, j] * (h(j, k + 1) - (1.0 - cfg.gamma) * h(j, k)))
    nlp = {
        "x": ca.vertcat(ca.vec(x), ca.vec(u)),
        "p": ca.vertcat(x0, ca.vec(ref), ca.vec(obs)),
        "f": cost,
        "g": ca.vertcat(*g),
    }
    opts = {
        "expand": True,
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": cfg.max_iter,
        "ipopt.acceptable_tol": cfg.acceptable_tol,
    }
    return ca.nlpsol("nmpc", "ipopt", nlp, opts)


class EllipseNMPC:
    """Baseline A's NMPC (see the module docstring).

    Args:
        config: An :class:`NMPCConfig`, or None for the defaults; keyword arguments
            override its fields.
    """

    def __init__(self, config: NMPCConfig | None = None, **overrides: Any) -> None:
        self.config = coerce(NMPCConfig, config, overrides)
        try:
            self._solver = _build_solver(self.config)
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError("baseline A needs CasADi: pip install 'pcbf-gym[baselines]'") from exc
        n, m = self.config.horizon, self.config.max_obstacles
        self._n_eq = 3 * (n + 1)
        self._lbg = np.zeros(self._n_eq + m * (n - 1))
        self._ubg = np.concatenate([np.zeros(self._n_eq), np.full(m * (n - 1), np.inf)])
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the fallback plan (call at every episode start)."""
        self._x_prev: NDArray[np.float64] | None = None
        self._u_prev: NDArray[np.float64] | None = None
        self._shift = 0

    def reference(self, goal_b: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N + 1, 3)`` straight-line reference from the origin toward ``goal_b``."""
        cfg = self.config
        dist = float(np.hypot(*goal_b))
        heading = math.atan2(goal_b[1], goal_b[0]) if dist > 0 else 0.0
        s = np.minimum(np.arange(cfg.horizon + 1) * cfg.v_ref * cfg.dt, dist)
        return np.column_stack(
            [s * math.cos(heading), s * math.sin(heading), np.full_like(s, heading)]
        )

    def _slots(
        self, goal_b: NDArray[np.float64], ellipses: tuple[Ellipse, ...], vel: NDArray
    ) -> tuple[NDArray, int]:
        cfg = self.config
        dist = float(np.hypot(*goal_b))
        ahead = goal_b / dist if dist > 0 else np.array([1.0, 0.0])
        keep = [
            (e, v)
            for e, v in zip(ellipses, vel, strict=True)
            if v.any() or float(e.center @ ahead) + e.support(ahead) + cfg.robot_radius >= 0.0
        ]
        hs = [
            ellipse_h(
                -e.center[0], -e.center[1], *e.shape.ravel()[[0, 1, 3]], e.b, cfg.robot_radius
            )
            for e, _ in keep
        ]
        keep = [keep[i] for i in np.argsort(hs)[: cfg.max_obstacles]]
        slots = np.zeros((cfg.max_obstacles, _SLOT))
        slots[:, 5] = 1.0  # inactive slots still need a well-defined (unused) ellipse
        slots[:, 2] = slots[:, 4] = 1.0
        for i, (e, v) in enumerate(keep):
            a = e.shape
            slots[i] = (e.center[0], e.center[1], a[0, 0], a[0, 1], a[1, 1], e.b, 1.0, v[0], v[1])
        return slots, len(keep)

    def _initial_guess(self) -> NDArray[np.float64]:
        """Warm start: the previous plan shifted by one step, in the new body frame.

        Without one (first step, or after a stop), the slowest straight rollout
        ``u = (max(v_min, 0), 0)``: dynamically consistent and, since it barely moves,
        feasible for the CBF rows unless an obstacle is already within reach; a
        straight line to the goal through the obstacles often leaves IPOPT stuck in
        local infeasibility (choice).
        """
        n, cfg = self.config.horizon, self.config
        if self._x_prev is None:
            v = max(cfg.v_min, 0.0)
            xs = np.zeros((n + 1, 3))
            xs[:, 0] = v * cfg.dt * np.arange(n + 1)
            us = np.tile([v, 0.0], (n, 1))
        else:
            origin = self._x_prev[1]
            xs = to_body(np.vstack([self._x_prev[1:], self._x_prev[-1:]]), origin)
            xs[:, 2] -= origin[2]
            us = np.vstack([self._u_prev[1:], self._u_prev[-1:]])
        return np.concatenate([xs.ravel(), us.ravel()])

    def solve(
        self,
        goal_b: NDArray[np.float64],
        ellipses: tuple[Ellipse, ...],
        velocities: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NMPCInfo]:
        """The command ``(v, w)`` (m/s, rad/s) for the current step.

        Args:
            goal_b: ``(2,)`` goal in the body frame, m.
            ellipses: Obstacle ellipses in the body frame.
            velocities: ``(len(ellipses), 2)`` velocity of each ellipse's centre, m/s,
                in this step's body frame (the centre at step ``k`` is ``c + v k T``);
                None: all static.

        Returns:
            ``(2,)`` command and an :class:`NMPCInfo`.
        """
        goal_b = np.asarray(goal_b, dtype=np.float64)
        if goal_b.shape != (2,) or not np.isfinite(goal_b).all():
            raise ValueError(f"goal_b must be 2 finite coordinates in m, got {goal_b!r}")
        if velocities is None:
            vel = np.zeros((len(ellipses), 2))
        else:
            vel = np.asarray(velocities, dtype=np.float64)
            if vel.shape != (len(ellipses), 2) or not np.isfinite(vel).all():
                raise ValueError(
                    f"velocities must be a finite ({len(ellipses)}, 2) array in m/s, "
                    f"got shape {vel.shape}"
                )
        cfg = self.config
        t0 = time.perf_counter()
        ref = self.reference(goal_b)
        slots, n_obs = self._slots(goal_b, ellipses, vel)
        p = np.concatenate([np.zeros(3), ref.ravel(), slots.ravel()])  # CasADi vec: column-major
        n = cfg.horizon
        v_lo = cfg.v_min_near_goal if np.hypot(*goal_b) < cfg.near_goal else cfg.v_min
        lbx = np.concatenate([np.full(3 * (n + 1), -np.inf), np.tile([v_lo, -cfg.w_max], n)])
        ubx = np.concatenate([np.full(3 * (n + 1), np.inf), np.tile([cfg.v_max, cfg.w_max], n)])
        x_init = self._initial_guess()
        sol = self._solver(x0=x_init, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg)
        status = self._solver.stats()["return_status"]
        z = np.asarray(sol["x"]).ravel()
        if status in _SUCCESS:
            self._x_prev = z[: 3 * (n + 1)].reshape(n + 1, 3)
            self._u_prev = z[3 * (n + 1) :].reshape(n, 2)
            self._shift = 0
            u, plan, ok = self._u_prev[0].copy(), self._x_prev, True
        else:
            u, plan, status, ok = self._fallback(status)
        info = NMPCInfo(status, ok, time.perf_counter() - t0, n_obs, plan)
        return u, info

    def _fallback(self, status: str) -> tuple[NDArray, NDArray, str, bool]:
        """A.5: the previous solution shifted by one more step, or a stop."""
        self._shift += 1
        if self._u_prev is None or self._shift >= len(self._u_prev):
            self._x_prev = self._u_prev = None
            return np.zeros(2), np.zeros((0, 3)), "stopped", False
        return self._u_prev[self._shift].copy(), self._x_prev[self._shift :], "shifted", False
