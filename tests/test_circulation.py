from __future__ import annotations

import math
from dataclasses import dataclass

import hypothesis.strategies as st
import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings

from pcbf_gym.baselines import CCW, CW, CirculationConfig, CirculationFilter, SDFBarrier
from pcbf_gym.cbf import CBFQP


@dataclass
class _Result:
    """A minimal barrier result: D and Lg h for (vx, vy, wz)."""

    h: float
    grad: np.ndarray


S = np.array([[0.0, -1.0], [1.0, 0.0]])

coord = st.floats(-3.0, 3.0, allow_nan=False)
grads = st.tuples(coord, coord, coord).map(np.array)
goals = st.tuples(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0)).map(np.array)
distances = st.floats(-0.5, 2.0, allow_nan=False)
omegas = st.sampled_from([CCW, CW, None])
laterals = st.sampled_from(["command", "desired"])


def _rows(cfg: CirculationConfig, grad, d, omega):
    """The two constraint rows A u >= l, written independently from BASELINES.md B.3."""
    alpha = 1.0 if d > cfg.margin else 6.0
    rows = [(np.asarray(grad, float), -alpha * (d - cfg.margin))]
    if omega is not None:
        tangent = (omega * S) @ np.asarray(grad[:2], float)
        rows.append((np.r_[tangent, 0.0], cfg.beta_max * (1.0 - d / cfg.d_beta)))
    return rows


def _cost(u, v_d, d, lateral, k_psi=4.0):
    c_w = min(max(d, 0.0), 3.0)
    lat = u[1] if lateral == "command" else v_d[1]
    return float(np.sum((u[:2] - v_d) ** 2) + c_w * u[2] ** 2 + (k_psi * lat - u[2]) ** 2)


def _osqp_optimum(w_mat, u_ref, rows):
    a = sp.csc_matrix(np.array([r[0] for r in rows]))
    lo = np.array([r[1] for r in rows])
    solver = osqp.OSQP()
    solver.setup(
        sp.csc_matrix(np.triu(2 * w_mat)),
        -2 * w_mat @ u_ref,
        a,
        lo,
        np.full(len(rows), np.inf),
        verbose=False,
        eps_abs=1e-10,
        eps_rel=1e-10,
        max_iter=20000,
        polishing=True,
    )
    return solver.solve(raise_error=False).x


@settings(max_examples=300, deadline=None)
@given(grad=grads, goal=goals, d=distances, omega=omegas, lateral=laterals)
def test_rows_hold_and_solution_is_optimal(grad, goal, d, omega, lateral):
    assume(math.hypot(grad[0], grad[1]) > 1e-2)  # grad_p H != 0: always feasible
    f = CirculationFilter(lateral=lateral)
    u, info = f.solve(goal, _Result(d, grad), omega)
    assert info["feasible"] and info["status"] == "solved" and not info["dropped"]
    u_qp = info["u_qp"]
    rows = _rows(f.config, grad, d, omega)
    for a, lo in rows:
        assert a @ u_qp >= lo - 1e-8 * (1 + abs(lo) + np.abs(a) @ np.abs(u_qp))
    assert set(info["margins"]) == ({"cbf", "circulation"} if omega else {"cbf"})
    # optimal: no worse than an independent OSQP solve of the same QP
    v_d = 0.4 * goal
    w_mat, u_ref = f.objective(goal, d)
    # the objective really is the B.3 cost up to a constant
    probe = np.array([0.3, -0.2, 0.7])
    assert _cost(probe, v_d, d, lateral) - _cost(u_ref, v_d, d, lateral) == pytest.approx(
        (probe - u_ref) @ w_mat @ (probe - u_ref), rel=1e-9, abs=1e-9
    )
    x = _osqp_optimum(w_mat, u_ref, rows)
    j_ours, j_osqp = _cost(u_qp, v_d, d, lateral), _cost(x, v_d, d, lateral)
    assert j_ours <= j_osqp + 1e-6 * (1 + abs(j_osqp))
    np.testing.assert_allclose(u_qp, x, atol=1e-4 * (1 + np.abs(x).max()))
    # limits after clipping
    assert math.hypot(u[0], u[1]) <= 1.0 + 1e-12 and abs(u[2]) <= 2.0
    assert info["clipped"] == bool(np.any(u != u_qp))


@settings(max_examples=200, deadline=None)
@given(grad=grads, goal=goals, d=distances, lateral=laterals)
def test_no_circulation_is_a_plain_cbf_qp(grad, goal, d, lateral):
    assume(np.abs(grad).max() > 1e-3)
    f = CirculationFilter(lateral=lateral)
    _, info = f.solve(goal, _Result(d, grad), None)
    w_mat, u_ref = f.objective(goal, d)
    alpha = 1.0 if d > 0.05 else 6.0
    qp = CBFQP(gamma=alpha, weights=tuple(map(tuple, w_mat)), method="closed_form")
    u_plain, qp_info = qp.solve(u_ref, d - 0.05, grad)
    np.testing.assert_allclose(info["u_qp"], u_plain, rtol=1e-8, atol=1e-9)
    assert (info["active"] == ("cbf",)) == (qp_info.status == "closed_form")


def _simulate(omega, seconds=12.0, dt=0.02, lateral="desired"):
    """Kinematic closed loop around one point obstacle at (2, 0) toward a goal at (4.5, 0).

    World frame: pose (px, py, psi), d(px, py)/dt = R(psi) (vx, vy), dpsi/dt = wz; the
    obstacle is a single LiDAR point at the ring's height.
    """
    barrier, filt = SDFBarrier(), CirculationFilter(lateral=lateral)
    pose = np.zeros(3)
    obstacle, goal = np.array([2.0, 0.0]), np.array([4.5, 0.0])
    path, clearance = [], math.inf
    for _ in range(int(seconds / dt)):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, -s], [s, c]])
        ob = rot.T @ (obstacle - pose[:2])
        r = barrier(np.array([[ob[0], ob[1], 0.25]]))
        clearance = min(clearance, r.distance)
        u, info = filt.solve(rot.T @ (goal - pose[:2]), r, omega)
        assert info["feasible"]
        pose[:2] += rot @ u[:2] * dt
        pose[2] += u[2] * dt
        path.append(pose.copy())
    path = np.array(path)
    rel = path[:, :2] - obstacle
    phi = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))  # robot's bearing from the obstacle
    return path, phi, clearance, float(np.hypot(*(path[-1, :2] - goal)))


@pytest.mark.parametrize("lateral", ["desired", "command"])
def test_plus_s_circulates_counter_clockwise(lateral):
    path, phi, clearance, to_goal = _simulate(CCW, lateral=lateral)
    assert phi[-1] - phi[0] > 0.75 * math.pi  # from the west side, CCW: via the south
    assert np.all(np.diff(phi) > -1e-9)  # bearing never turns back
    assert path[:, 1].min() < -0.5 and path[:, 1].max() < 1e-9
    assert clearance > 0.0 and to_goal < 1.0


def test_minus_s_circulates_clockwise_and_none_deadlocks():
    path, phi, clearance, to_goal = _simulate(CW)
    assert phi[-1] - phi[0] < -0.75 * math.pi and path[:, 1].max() > 0.5
    assert clearance > 0.0 and to_goal < 1.0
    path, phi, clearance, to_goal = _simulate(None)
    assert abs(phi[-1] - phi[0]) < 1e-6 and path[-1, 0] < 2.0  # stuck in front
    assert clearance > 0.0 and to_goal > 2.0


def test_side_step_direction_for_an_obstacle_ahead():
    r = SDFBarrier()(np.array([[0.95, 0.0, 0.0]]))  # D = 0.05: CBF row binds
    u_ccw, info = CirculationFilter().solve(np.array([3.0, 0.0]), r, CCW)
    assert info["active"] == ("cbf", "circulation") and info["alpha"] == 6.0
    assert u_ccw[1] < 0  # CCW around an obstacle ahead: pass it on its right (our -y)
    u_cw, _ = CirculationFilter().solve(np.array([3.0, 0.0]), r, CW)
    assert u_cw[1] > 0 and u_cw[0] == pytest.approx(u_ccw[0])
    assert u_ccw[0] <= 1e-9  # may not approach: grad . u >= 0 at D = m


def test_gains_follow_distance():
    f = CirculationFilter()
    grad = np.array([-1.0, 0.0, 0.0])
    for d, alpha, c_w in ((0.5, 1.0, 0.5), (0.05, 6.0, 0.05), (-0.2, 6.0, 0.0), (7.0, 1.0, 3.0)):
        _, info = f.solve(np.array([1.0, 0.0]), _Result(d, grad), CCW)
        assert info["alpha"] == alpha and info["c_w"] == c_w and info["D"] == d


def test_open_field_has_no_rows():
    f = CirculationFilter()
    goal = np.array([1.0, 0.5])
    u, info = f.solve(goal, _Result(math.inf, np.zeros(3)), CCW)
    _, u_ref = f.objective(goal, math.inf)
    np.testing.assert_allclose(info["u_qp"], u_ref)
    assert info["margins"] == {} and info["active"] == () and info["feasible"]
    # desired (default): v = v_d, w = k_psi v_d,y / (1 + c_w), c_w = 3
    np.testing.assert_allclose(u_ref, [0.4, 0.2, 4 * 0.2 / 4.0], rtol=1e-12)
    np.testing.assert_allclose(u, [0.4, 0.2, 0.2], rtol=1e-12)
    # command: (vy - 0.2)^2 + 3 w^2 + (4 vy - w)^2 -> w = vy = 0.2 / 13
    _, u_ref = CirculationFilter(lateral="command").objective(goal, math.inf)
    np.testing.assert_allclose(u_ref, [0.4, 0.2 / 13, 0.2 / 13], rtol=1e-12)


def test_clip_reports_broken_rows():
    # D = 0: the circulation row needs a tangential speed of 1.25 m/s > v_max = 1.
    r = _Result(0.0, np.array([-1.0, 0.0, 0.0]))
    u, info = CirculationFilter().solve(np.array([4.0, 0.0]), r, CCW)
    assert info["margins"]["circulation"] >= -1e-9
    assert info["clipped"] and "circulation" in info["clip_broke"]
    assert math.hypot(u[0], u[1]) == pytest.approx(1.0)
    assert info["margins_clipped"]["circulation"] < 0
    # a larger limit keeps the row
    u, info = CirculationFilter(v_max=2.0).solve(np.array([4.0, 0.0]), r, CCW)
    assert "circulation" not in info["clip_broke"]


def test_infeasible_rows_are_reported():
    f = CirculationFilter()
    goal = np.array([2.0, 0.0])
    # zero planar gradient, D < d_beta: the circulation row cannot hold -> dropped
    u, info = f.solve(goal, _Result(0.02, np.array([0.0, 0.0, 0.5])), CCW)
    assert not info["feasible"] and info["dropped"] == ("circulation",)
    assert info["status"] == "solved"
    assert 0.5 * info["u_qp"][2] >= -6.0 * (0.02 - 0.05) - 1e-9
    # zero gradient inside the margin: nothing can raise h -> stop
    u, info = f.solve(goal, _Result(-0.1, np.zeros(3)), None)
    assert not info["feasible"] and info["status"] == "infeasible"
    assert not u.any() and info["dropped"] == ("cbf",)
    # zero gradient outside the margin: the row holds trivially
    u, info = f.solve(goal, _Result(0.5, np.zeros(3)), CCW)
    assert info["feasible"] and info["active"] == ()


def test_bad_inputs():
    f = CirculationFilter()
    ok = _Result(0.5, np.array([-1.0, 0.0, 0.0]))
    for goal in (np.zeros(3), np.zeros((1, 2)), np.array([np.nan, 0.0]), "ab"):
        with pytest.raises(ValueError, match="goal_b"):
            f.solve(goal, ok, CCW)
    for grad in (np.zeros(2), np.array([np.inf, 0.0, 0.0])):
        with pytest.raises(ValueError, match="grad"):
            f.solve(np.zeros(2), _Result(0.5, grad), CCW)
    for h in (math.nan, -math.inf, None):
        with pytest.raises(ValueError, match="h"):
            f.solve(np.zeros(2), _Result(h, ok.grad), CCW)
    for omega in (2, 0, True, "ccw", 0.5):
        with pytest.raises(ValueError, match="omega"):
            f.solve(np.zeros(2), ok, omega)
    with pytest.raises(ValueError, match="barrier_result"):
        f.solve(np.zeros(2), object(), CCW)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"k_g": 0.0}, "k_g"),
        ({"k_psi": -1.0}, "k_psi"),
        ({"c_w_min": -0.1}, "c_w_min"),
        ({"c_w_max": -1.0}, "c_w_max"),
        ({"margin": math.nan}, "margin"),
        ({"alpha_far": 0.0}, "alpha_far"),
        ({"alpha_near": -6.0}, "alpha_near"),
        ({"beta_max": math.inf}, "beta_max"),
        ({"d_beta": 0.0}, "d_beta"),
        ({"v_max": -1.0}, "v_max"),
        ({"w_max": True}, "w_max"),
        ({"lateral": "sideways"}, "lateral"),
        ({"tol": 0.0}, "tol"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CirculationConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        CirculationFilter(**kwargs)


# --------------------------------------------------------- direction choice (B.4)
def _wall_cloud(y0: float, y1: float, x: float = 2.0, n: int = 60) -> np.ndarray:
    """A straight row of points across the path at ``x`` (ring height 0.25 m)."""
    y = np.linspace(y0, y1, n)
    return np.column_stack([np.full(n, x), y, np.full(n, 0.25)])


def test_open_field_rollout_goes_straight_to_the_goal():
    from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig, rollout

    r = rollout(
        np.zeros((0, 3)),
        np.array([4.0, 0.0]),
        CCW,
        SDFBarrier(),
        CirculationFilter(),
        DirectionChoiceConfig(),
    )
    assert r.success and r.reason == "goal"
    assert 3.7 - 1e-9 <= r.length <= 4.0  # stops within 0.3 m of the goal


def test_rollouts_pick_the_short_way_around_and_none_deadlocks():
    from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig, choose_direction

    args = (np.array([5.0, 0.0]), SDFBarrier(), CirculationFilter(), DirectionChoiceConfig())
    omega, runs = choose_direction(None, _wall_cloud(-1.2, 1.2), *args)
    assert not runs[None].success and runs[None].reason == "horizon"  # stuck at the wall
    assert runs[CCW].success and runs[CW].success and omega in (CCW, CW)
    # a wall sticking out far to the left: go right, counter-clockwise around it (+S)
    cloud = _wall_cloud(-0.4, 3.0)
    omega, runs = choose_direction(CW, cloud, *args)
    assert runs[CCW].length < 0.7 * runs[CW].length and omega == CCW
    omega, _ = choose_direction(CCW, cloud * (1, -1, 1), *args)
    assert omega == CW


def test_switch_needs_a_clearly_shorter_rollout():
    from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig, choose_direction

    cloud = _wall_cloud(-0.4, 3.0)
    args = (cloud, np.array([5.0, 0.0]), SDFBarrier(), CirculationFilter())
    _, runs = choose_direction(CW, *args, DirectionChoiceConfig())
    ratio = runs[CCW].length / runs[CW].length
    assert ratio < 1.0
    keep, _ = choose_direction(CW, *args, DirectionChoiceConfig(switch_ratio=ratio * 0.99))
    switch, _ = choose_direction(CW, *args, DirectionChoiceConfig(switch_ratio=ratio * 1.01))
    assert keep == CW and switch == CCW


def test_replanning_agent_replans_on_its_period():
    import gymnasium as gym

    from agents.circulation import CirculationAgent
    from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig

    env = gym.make("pcbf_gym/Go2NavWall-v0", lidar={"n_rays": 256})
    agent = CirculationAgent(rollouts=DirectionChoiceConfig(replan_period=5))
    obs, _ = env.reset(seed=0)
    agent.reset(env)
    times = []
    for _ in range(11):
        agent.last_choice_time = math.nan
        obs, *_ = env.step(agent.act(obs))
        times.append(not math.isnan(agent.last_choice_time))
    assert times == [k % 5 == 0 for k in range(11)]
    assert agent.omega in (CCW, CW, None)


def test_direction_choice_config_and_agent_are_validated():
    from agents.circulation import CirculationAgent
    from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig

    with pytest.raises(ValueError, match="dt"):
        DirectionChoiceConfig(dt=0.0)
    with pytest.raises(ValueError, match="replan_period"):
        DirectionChoiceConfig(replan_period=0)
    with pytest.raises(ValueError, match="choice"):
        CirculationAgent(choice="sometimes")


def test_rollout_rejects_bad_clouds_and_goals():
    from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig, rollout

    args = (CCW, SDFBarrier(), CirculationFilter(), DirectionChoiceConfig())
    with pytest.raises(ValueError, match="points_b"):
        rollout(np.zeros((3, 2)), np.array([1.0, 0.0]), *args)
    with pytest.raises(ValueError, match="goal_b"):
        rollout(np.zeros((0, 3)), np.array([np.inf, 0.0]), *args)
