"""Baseline B's CBF-QP with circulation, for a given direction.

Body frame B (x forward, y left; the robot at the origin), ``u = (v, w)`` with
``v = (vx, vy)`` the planar body velocity (m/s) and ``w = wz`` the yaw rate (rad/s):

    minimise   ||v - v_d||^2 + c_w w^2 + (k_psi * lat - w)^2
    subject to grad_p H . v + dH/dtheta * w >= -alpha (D - m)           ("cbf")
               (Omega grad_p H) . v >= beta_max (1 - D / d_beta)         ("circulation")

- ``v_d = -k_g (p - p_goal) = k_g * goal_b`` (the goal in B; the robot is the origin).
- ``D`` = the barrier value used as the distance: ``barrier_result.h`` (for
  :class:`~pcbf_gym.baselines.SDFBarrier` in its ``"faithful"`` mode the hard-min signed
  distance minus its offset, in m). ``c_w = clamp(D, 0, 3)``, ``alpha = 1`` if
  ``D > m`` else 6, ``m = 0.05`` m.
- ``(grad_p H, dH/dtheta) = barrier_result.grad``: ``Lg h`` for ``u = (vx, vy, wz)`` is
  exactly the robot-position gradient and the yaw derivative in B (points move as
  ``dp/dt = -v - w x p``).
- ``Omega`` in ``{+S, -S, none}`` with ``S = [[0, -1], [1, 0]]``: ``omega = CCW (+1)``,
  ``CW (-1)`` or ``None``. ``grad_p H`` points away from the obstacle, so ``+S grad_p H``
  is the counter-clockwise tangent around it.
- **Reading of "lateral_velocity"** (``lateral="desired"``, default): the body-frame
  lateral component ``v_d[1] = k_g goal_b[1]`` of the desired velocity, so the term is a
  heading controller toward the goal, ``w -> k_psi v_d[1] / (1 + c_w)``, and the cost
  is a weighted distance to the reference ``(v_d, w_d)``. ``lateral="command"`` uses the
  QP's own ``vy`` (a decision variable: the heading follows the direction of travel);
  the cost stays positive definite, but it couples ``vy`` and ``w`` and damps lateral
  motion in the open field (with ``c_w = 3``, ``vy = v_d[1] / 13``), so that a goal to
  the side is approached far more slowly (checked in a kinematic closed loop).

**Solver: closed form.** The cost is ``(u - u_ref)^T W (u - u_ref) + const`` with
``W`` positive definite (:meth:`CirculationFilter.objective`), and there are at most two
rows, so the unique KKT point is found by enumerating the active sets
``{}, {cbf}, {circulation}, {cbf, circulation}``: for active rows ``A_S``,
``u = u_ref + W^-1 A_S^T lam`` with ``(A_S W^-1 A_S^T) lam = l_S - A_S u_ref``; the first
set with ``lam >= 0`` whose ``u`` satisfies every row is the optimum (strict convexity:
KKT is necessary and sufficient, the optimum unique). The rows are orthogonal in ``v``,
so the pair is independent, and the QP feasible, whenever ``grad_p H != 0``.

**Infeasible rows.** A zero row with a positive right-hand side cannot hold: a zero
``grad_p H`` with ``D < d_beta`` drops the circulation row (the action then solves the
QP without it); a zero ``Lg h`` with ``D < m`` stops the robot (``u = 0``). Either sets
``info["feasible"] = False`` (B.4 counts a rollout with an infeasible QP as a failure).

**Limits.** After the QP, ``v`` is scaled to ``||v|| <= v_max`` and ``w`` clipped to
``|w| <= w_max``; ``info["clip_broke"]`` names every row the clipped action violates
although the QP action met it.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.config import Config, Finite, NonNegative, Positive, coerce
from pcbf_gym.utils.checks import finite_vector, require

__all__ = ["CCW", "CW", "LATERAL_MODES", "CirculationConfig", "CirculationFilter"]

#: ``omega`` for ``Omega = +S``: counter-clockwise around the obstacle.
CCW = 1
#: ``omega`` for ``Omega = -S``: clockwise.
CW = -1
#: What "lateral_velocity" is (see the module docstring).
LateralMode = Literal["command", "desired"]
LATERAL_MODES: tuple[str, ...] = typing.get_args(LateralMode)

#: ``a^T W^-1 a`` below this counts as a zero constraint row.
_TINY = 1e-12


@dataclass(frozen=True)
class CirculationConfig(Config):
    """Gains and limits of the circulation CBF-QP (defaults: the baseline's published values).

    Attributes:
        k_g: Goal gain of ``v_d = k_g * goal_b``, 1/s (> 0).
        k_psi: Heading gain of ``(k_psi * lat - w)^2``, rad/m (>= 0).
        c_w_min: Lower clamp of the yaw weight ``c_w = clamp(D, c_w_min, c_w_max)``.
        c_w_max: Upper clamp of ``c_w`` (>= c_w_min).
        margin: ``m`` of the CBF row ``-alpha (D - m)``, units of ``D`` (m).
        alpha_far: ``alpha`` where ``D > m``, 1/s (> 0).
        alpha_near: ``alpha`` where ``D <= m``, 1/s (> 0).
        beta_max: Circulation strength ``beta_max``, units of ``grad_p H . v`` (> 0).
        d_beta: Circulation range: the row's right-hand side is positive for
            ``D < d_beta``, units of ``D`` (> 0).
        v_max: Limit of ``||(vx, vy)||`` after the QP, m/s (> 0). Default: the Go2Nav
            action bound 1 m/s (choice).
        w_max: Limit of ``|wz|`` after the QP, rad/s (> 0). Default: Go2Nav's 2 rad/s.
        lateral: One of :data:`LATERAL_MODES`.
        tol: Relative tolerance of the feasibility checks (> 0).
    """

    k_g: Positive = 0.4
    k_psi: NonNegative = 4.0
    c_w_min: NonNegative = 0.0
    c_w_max: Finite = 3.0
    margin: Finite = 0.05
    alpha_far: Positive = 1.0
    alpha_near: Positive = 6.0
    beta_max: Positive = 1.25
    d_beta: Positive = 0.10
    v_max: Positive = 1.0
    w_max: Positive = 2.0
    lateral: LateralMode = "desired"
    tol: Positive = 1e-9

    def __post_init__(self) -> None:
        super().__post_init__()
        require(
            self.c_w_max >= self.c_w_min, "c_w_max", self.c_w_max, f">= c_w_min = {self.c_w_min}"
        )


def _vector(name: str, value: Any, n: int) -> NDArray[np.float64]:
    """``value`` as a finite ``(n,)`` float64 array (the toolkit's check)."""
    return np.array(finite_vector(name, value, n), dtype=np.float64)


def _distance(value: Any) -> float:
    try:
        d = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"barrier value h (D) must be a number, got {value!r}") from err
    if math.isnan(d) or d == -math.inf:
        raise ValueError(f"barrier value h (D) must be a number or +inf, got {d}")
    return d


class CirculationFilter:
    """Baseline B's CBF-QP with circulation (see the module docstring).

    Args:
        config: A :class:`CirculationConfig`, or None for the defaults; keyword arguments
            override its fields (``CirculationFilter(k_g=0.5)``).

    Raises:
        ValueError: On any invalid parameter, naming it.

    Example:
        >>> import numpy as np
        >>> from pcbf_gym.baselines import CCW, CirculationFilter, SDFBarrier
        >>> f = CirculationFilter()
        >>> r = SDFBarrier()(np.array([[0.95, 0.0, 0.0]]))  # D = 0.45 - 0.4 = 0.05 m
        >>> u, info = f.solve(np.array([3.0, 0.0]), r, CCW)
        >>> info["active"], bool(u[1] < 0)  # stopped ahead, sidestepping to the right
        (('cbf', 'circulation'), True)
    """

    def __init__(self, config: CirculationConfig | None = None, **overrides: Any) -> None:
        self.config = coerce(CirculationConfig, config, overrides)

    def __repr__(self) -> str:
        return f"CirculationFilter({self.config})"

    def objective(
        self, goal_b: Any, distance: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The QP cost as ``(u - u_ref)^T W (u - u_ref) + const``.

        Args:
            goal_b: ``(2,)`` goal position in the body frame, m.
            distance: ``D`` (sets ``c_w``); ``+inf`` is allowed.

        Returns:
            ``W``: ``(3, 3)`` symmetric positive definite; ``u_ref``: ``(3,)`` the
            unconstrained optimum ``(vx, vy, wz)``.
        """
        goal = _vector("goal_b", goal_b, 2)
        d = _distance(distance)
        return self._objective(self.config.k_g * goal, d)

    def _objective(
        self, v_d: NDArray[np.float64], d: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        c = self.config
        c_w = min(max(d, c.c_w_min), c.c_w_max)
        k = c.k_psi
        if c.lateral == "command":
            # (vx - vdx)^2 + (vy - vdy)^2 + c_w w^2 + (k vy - w)^2
            w_mat = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 + k * k, -k], [0.0, -k, c_w + 1.0]])
            lin = np.array([v_d[0], v_d[1], 0.0])
        else:
            # (vx - vdx)^2 + (vy - vdy)^2 + c_w w^2 + (k vdy - w)^2
            w_mat = np.diag([1.0, 1.0, c_w + 1.0])
            lin = np.array([v_d[0], v_d[1], k * v_d[1]])
        return w_mat, np.linalg.solve(w_mat, lin)

    def solve(
        self, goal_b: Any, barrier_result: Any, omega: int | None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """One command from the goal, the barrier and the circulation direction.

        Args:
            goal_b: ``(2,)`` goal position in the body frame, m.
            barrier_result: Anything with ``h`` (used as ``D``; ``+inf`` = open field,
                no rows) and ``grad`` (``(3,)`` Lg h for ``(vx, vy, wz)``), e.g. a
                :class:`~pcbf_gym.baselines.SDFBarrierResult`.
            omega: :data:`CCW` (``+S``), :data:`CW` (``-S``) or None (no circulation
                row: a plain CBF-QP with this cost).

        Returns:
            ``u``: ``(3,)`` float64 ``(vx, vy, wz)`` after clipping to the limits;
            ``info``: dict with ``D``, ``alpha``, ``c_w``, ``v_d`` (2,), ``omega``,
            ``u_qp`` (3,, before clipping), ``active`` (names of the binding rows),
            ``feasible``, ``dropped`` (rows dropped as infeasible), ``status``
            (``"solved"`` or ``"infeasible"``: the stop action), ``margins`` and
            ``margins_clipped`` (``{row: a.u - l}`` at ``u_qp`` and at ``u``),
            ``clipped`` and ``clip_broke`` (rows the clip violated).

        Raises:
            ValueError: On a wrongly shaped or non-finite goal or gradient, a NaN or
                ``-inf`` ``h``, or an ``omega`` not in ``{CCW, CW, None}``.
        """
        c = self.config
        goal = _vector("goal_b", goal_b, 2)
        if not (hasattr(barrier_result, "h") and hasattr(barrier_result, "grad")):
            raise ValueError(f"barrier_result needs h and grad, got {barrier_result!r}")
        d = _distance(barrier_result.h)
        grad = _vector("barrier_result.grad", barrier_result.grad, 3)
        if omega is not None and (isinstance(omega, bool) or omega not in (CCW, CW)):
            raise ValueError(f"omega must be CCW (+1), CW (-1) or None, got {omega!r}")
        v_d = c.k_g * goal
        w_mat, u_ref = self._objective(v_d, d)
        w_inv = np.linalg.inv(w_mat)
        alpha = c.alpha_far if d > c.margin else c.alpha_near
        rows: dict[str, tuple[NDArray[np.float64], float]] = {}
        if d != math.inf:
            rows["cbf"] = (grad, -alpha * (d - c.margin))
            if omega is not None:
                tangent = omega * np.array([-grad[1], grad[0], 0.0])  # Omega grad_p H
                rows["circulation"] = (tangent, c.beta_max * (1.0 - d / c.d_beta))
        dropped = tuple(
            name for name, (a, rhs) in rows.items() if a.dot(w_inv).dot(a) <= _TINY and rhs > 0
        )
        info: dict[str, Any] = {
            "D": d,
            "alpha": alpha,
            "c_w": min(max(d, c.c_w_min), c.c_w_max),
            "v_d": v_d,
            "omega": omega,
            "feasible": not dropped,
            "dropped": dropped,
        }
        if "cbf" in dropped:
            u_qp, active, status = np.zeros(3), (), "infeasible"
        else:
            live = {n: r for n, r in rows.items() if n not in dropped}
            # A zero row left here has rhs <= 0: it always holds and never binds.
            live = {n: (a, rhs) for n, (a, rhs) in live.items() if a.dot(w_inv).dot(a) > _TINY}
            u_qp, active = self._active_set(u_ref, w_inv, live)
            status = "solved"
        u = u_qp.copy()
        speed = math.hypot(u[0], u[1])
        if speed > c.v_max:
            u[:2] *= c.v_max / speed
        u[2] = min(max(u[2], -c.w_max), c.w_max)
        margins = {n: float(a.dot(u_qp)) - rhs for n, (a, rhs) in rows.items()}
        margins_clipped = {n: float(a.dot(u)) - rhs for n, (a, rhs) in rows.items()}
        slack = {n: self._slack(a, rhs, u_qp) for n, (a, rhs) in rows.items()}
        info.update(
            u_qp=u_qp,
            active=active,
            status=status,
            margins=margins,
            margins_clipped=margins_clipped,
            clipped=bool(np.any(u != u_qp)),
            clip_broke=tuple(
                n for n in rows if margins[n] >= -slack[n] and margins_clipped[n] < -slack[n]
            ),
        )
        return u, info

    def _slack(self, a: NDArray[np.float64], rhs: float, u: NDArray[np.float64]) -> float:
        return self.config.tol * (1.0 + abs(rhs) + float(np.abs(a).dot(np.abs(u))))

    def _active_set(
        self,
        u_ref: NDArray[np.float64],
        w_inv: NDArray[np.float64],
        rows: dict[str, tuple[NDArray[np.float64], float]],
    ) -> tuple[NDArray[np.float64], tuple[str, ...]]:
        """Exact QP optimum by active-set enumeration (see the module docstring)."""
        names = list(rows)
        subsets: list[tuple[str, ...]] = [()]
        subsets += [(n,) for n in names]
        if len(names) == 2:
            subsets.append(tuple(names))
        tol = self.config.tol
        best: tuple[float, NDArray[np.float64], tuple[str, ...]] | None = None
        for subset in subsets:
            if subset:
                a_s = np.array([rows[n][0] for n in subset])
                l_s = np.array([rows[n][1] for n in subset])
                w_a = w_inv.dot(a_s.T)
                try:
                    lam = np.linalg.solve(a_s.dot(w_a), l_s - a_s.dot(u_ref))
                except np.linalg.LinAlgError:
                    continue
                if (lam < -tol * (1.0 + np.abs(lam).max())).any():
                    continue
                u = u_ref + w_a.dot(lam)
            else:
                u = u_ref
            # Largest violation beyond the tolerance (<= 0: every row holds).
            worst = max(
                (rhs - float(a.dot(u)) - self._slack(a, rhs, u) for a, rhs in rows.values()),
                default=0.0,
            )
            if worst <= 0:
                return u, tuple(n for n in subset if n)
            if best is None or worst < best[0]:
                best = (worst, u, subset)
        # Only reachable through round-off at a degenerate vertex: least-violating KKT set
        # (the empty set always yields a candidate, so best is set).
        return best[1], best[2]  # type: ignore[index]
