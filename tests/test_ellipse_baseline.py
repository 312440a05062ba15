"""Baseline A: ellipse fits, the ellipse barrier, the NMPC and its agent (BASELINES.md A)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import twist_finite_difference
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pcbf_gym.baselines import (
    Ellipse,
    EllipseBarrier,
    EllipseFitConfig,
    EllipseNMPC,
    NMPCConfig,
    fit_ellipse,
    fit_ellipses,
)
from pcbf_gym.baselines.ellipse_barrier import ellipse_h
from pcbf_gym.baselines.ellipse_fit import mvee
from pcbf_gym.cbf import Barrier, BarrierResult


def _on_ellipse(c, a, b, theta, n):
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    return np.asarray(c) + np.column_stack([a * np.cos(t), b * np.sin(t)]) @ r.T


def _boundary_distance(e: Ellipse, p: np.ndarray, n: int = 20000) -> float:
    return float(np.hypot(*(_on_ellipse(e.center, e.a, e.b, e.theta, n) - p).T).min())


# ------------------------------------------------------------------------ ellipse fits
def test_mvee_recovers_an_ellipse_from_its_boundary():
    pts = _on_ellipse((1.0, -2.0), 1.5, 0.4, 0.3, 60)
    c, shape = mvee(pts, tol=1e-9, max_iter=100000, backend="numpy")
    want = Ellipse(np.array([1.0, -2.0]), 1.5, 0.4, 0.3).shape
    np.testing.assert_allclose(c, (1.0, -2.0), atol=1e-5)
    np.testing.assert_allclose(shape, want, rtol=1e-4)


def test_mvee_backends_agree_and_batch_equals_single(rng):
    sets = [rng.normal(size=(n, 2)) * (2.0, 0.4) + rng.normal(size=2) for n in (4, 9, 30)]
    pad, ok = np.zeros((3, 30, 2)), np.zeros((3, 30), bool)
    for i, s in enumerate(sets):
        pad[i, -len(s) :], ok[i, -len(s) :] = s, True  # padding first: order must not matter
    c_np, a_np = mvee(pad, ok, backend="numpy")
    c_wp, a_wp = mvee(pad, ok, backend="warp")
    np.testing.assert_allclose(c_wp, c_np, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a_wp, a_np, rtol=1e-9)
    for i, s in enumerate(sets):
        c1, a1 = mvee(s, backend="numpy")
        np.testing.assert_allclose(c1, c_np[i], atol=1e-12)
        np.testing.assert_allclose(a1, a_np[i], rtol=1e-10)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 40),
    seed=st.integers(0, 2**31 - 1),
    squash=st.sampled_from([1.0, 0.1, 1e-6, 0.0]),
)
def test_fit_encloses_every_point_of_its_cluster(n, seed, squash):
    rng = np.random.default_rng(seed)
    pts = (
        rng.normal(size=(n, 2))
        * (1.0, squash)
        @ Rotation.from_euler("z", seed % 7).as_matrix()[:2, :2]
    )
    e = fit_ellipse(pts)
    assert e.contains(pts, slack=1e-9).all()
    assert e.a >= e.b >= EllipseFitConfig().min_axis - 1e-12


def test_collinear_cluster_is_a_thin_ellipse_along_the_segment():
    seg = np.column_stack([np.linspace(0, 2, 21), np.linspace(0, 1, 21)])
    e = fit_ellipse(seg)
    assert e.b == pytest.approx(0.1) and e.a == pytest.approx(math.hypot(2, 1) / 2)
    np.testing.assert_allclose(e.center, (1.0, 0.5))
    assert math.tan(e.theta) == pytest.approx(0.5)
    one = fit_ellipse(np.array([[3.0, 4.0]]))
    assert one.a == one.b == pytest.approx(0.1)


def test_a_shape_that_is_not_positive_definite_falls_back_to_the_segment(monkeypatch):
    from pcbf_gym.baselines import ellipse_fit

    # a thin hull whose Khachiyan shape ends (by round-off) with a negative eigenvalue
    def bad_mvee(pad, ok, *args):
        return pad.mean(axis=1), np.tile(np.diag([-1e-12, 4.0]), (len(pad), 1, 1))

    monkeypatch.setattr(ellipse_fit, "mvee", bad_mvee)
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1e-6], [1.0, -1e-6]])
    e = fit_ellipse(pts)
    assert math.isfinite(e.a) and e.b == pytest.approx(0.1)
    assert e.contains(pts).all()


def test_segmentation_drops_noise_and_wide_clusters(rng):
    a = rng.normal(size=(40, 2)) * 0.2 + (3.0, 0.0)
    b = rng.normal(size=(40, 2)) * 0.2 + (0.0, 4.0)
    wall = np.column_stack([np.linspace(-5, 5, 200), np.full(200, -3.0)])  # 10 m wide
    lone = np.array([[10.0, 10.0]])  # noise
    es = fit_ellipses(np.vstack([a, b, wall, lone]))
    assert len(es) == 2
    centres = sorted(tuple(e.center.round(0)) for e in es)
    assert centres == [(0.0, 4.0), (3.0, 0.0)]
    assert fit_ellipses(np.zeros((0, 2))) == []
    assert fit_ellipses(np.zeros((0, 3))) == []


def test_fit_ellipses_keeps_the_cluster_height():
    ring = np.column_stack([_on_ellipse((2, 0), 0.5, 0.3, 0, 30), np.full(30, 0.25)])
    (e,) = fit_ellipses(ring)
    assert e.z == pytest.approx(0.25)
    assert fit_ellipses(ring[:, :2])[0].z == 0.0


# ---------------------------------------------------------------------------- barrier
def test_h_is_a_lower_bound_on_the_clearance(rng):
    e = Ellipse(np.array([0.5, -0.2]), 1.2, 0.3, 0.7)
    (a11, a12), (_, a22) = e.shape
    for p in rng.uniform(-4, 4, size=(200, 2)):
        q = p - e.center
        if q @ e.shape @ q <= 1.0:
            continue  # inside
        h = ellipse_h(q[0], q[1], a11, a12, a22, e.b, 0.0)
        assert h <= _boundary_distance(e, p) + 1e-6


def test_grad_matches_finite_difference_of_the_robot_position(rng):
    e = Ellipse(np.array([2.0, 1.0]), 1.0, 0.4, -0.4)
    barrier = EllipseBarrier(robot_radius=0.3)
    for c in rng.uniform(-1, 1, size=(5, 2)):
        barrier_c = EllipseBarrier(robot_radius=0.3, center_b=(c[0], c[1], 0.0))
        r = barrier_c.evaluate((e,))
        for k in range(2):
            d = np.zeros(3)
            d[k] = 1e-6
            hp = EllipseBarrier(robot_radius=0.3, center_b=tuple(np.r_[c, 0] + d)).evaluate((e,)).h
            hm = EllipseBarrier(robot_radius=0.3, center_b=tuple(np.r_[c, 0] - d)).evaluate((e,)).h
            assert r.grad[k] == pytest.approx((hp - hm) / 2e-6, rel=1e-6, abs=1e-9)
    assert barrier.evaluate((e,)).grad[2] == 0.0  # disc centred on the yaw axis


@pytest.mark.parametrize("center_b", [(0.0, 0.0, 0.0), (0.15, -0.1, 0.0)])
def test_lie_derivative_matches_finite_difference_of_moved_clouds(center_b):
    """Move the cloud by the exact rigid motion and refit: dh/dt = Lg h for each twist."""
    blob = np.vstack(
        [_on_ellipse((2.0, 0.8), 0.6, 0.35, 0.5, 40), _on_ellipse((2.0, 0.8), 0.3, 0.1, 0.5, 10)]
    )
    p = np.column_stack([blob, np.full(len(blob), 0.25)])  # a ring LiDAR's plane
    barrier = EllipseBarrier(center_b=center_b, fit=EllipseFitConfig(tol=1e-12, max_iter=20000))
    r = barrier(p)
    assert len(r.ellipses) == 1
    eps = 1e-5
    fd = twist_finite_difference(barrier, p, eps)
    for k in range(6):
        assert r.grad_twist[k] == pytest.approx(fd[k], rel=1e-4, abs=1e-6), f"twist component {k}"
    np.testing.assert_allclose(r.grad, r.grad_twist[[0, 1, 5]])


def test_barrier_picks_the_critical_ellipse_and_satisfies_the_protocol():
    near = Ellipse(np.array([1.5, 0.0]), 0.5, 0.5, 0.0)
    far = Ellipse(np.array([-5.0, 0.0]), 0.5, 0.5, 0.0)
    r = EllipseBarrier().evaluate((far, near))
    assert r.index == 1 and r.h == pytest.approx(0.5 * (3 - 1) - 0.5)
    np.testing.assert_allclose(r.grad, (-1.0, 0.0, 0.0), atol=1e-9)
    assert isinstance(EllipseBarrier(), Barrier) and isinstance(r, BarrierResult)


def test_empty_cloud_is_an_open_field():
    r = EllipseBarrier()(np.zeros((0, 3)))
    assert r.h == math.inf and not r.grad.any() and not r.grad_twist.any() and r.index == -1


def test_bad_inputs():
    with pytest.raises(ValueError, match="shape"):
        EllipseBarrier()(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN or inf"):
        EllipseBarrier()(np.array([[1.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="robot_radius"):
        EllipseBarrier(robot_radius=0.0)
    with pytest.raises(ValueError, match="center_b"):
        EllipseBarrier(center_b=(0.0, 1.0))
    with pytest.raises(ValueError, match="eps"):
        EllipseFitConfig(eps=-1.0)
    with pytest.raises(ValueError, match="min_samples"):
        EllipseFitConfig(min_samples=0)
    with pytest.raises(ValueError, match="backend"):
        EllipseFitConfig(backend="cuda")
    with pytest.raises(ValueError, match="shape"):
        fit_ellipse(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="NaN"):
        fit_ellipses(np.array([[np.inf, 0.0]]))


# ------------------------------------------------------------------------------- NMPC
def test_open_field_drives_toward_the_goal_within_bounds():
    mpc = EllipseNMPC()
    u, info = mpc.solve(np.array([5.0, 0.0]), ())
    assert info.success and 0.8 * mpc.config.v_ref < u[0] <= mpc.config.v_max and abs(u[1]) < 1e-3
    u, info = mpc.solve(np.array([0.0, 5.0]), ())
    assert info.success and u[1] > 0.5  # turns left toward a goal on the left
    assert mpc.config.v_min - 1e-6 <= u[0] <= mpc.config.v_max + 1e-6


def test_plan_keeps_the_discrete_time_cbf_condition():
    cfg = NMPCConfig()
    mpc = EllipseNMPC(cfg)
    e = Ellipse(np.array([2.0, 0.1]), 0.6, 0.4, 0.2)
    _, info = mpc.solve(np.array([6.0, 0.0]), (e,))
    assert info.success and info.n_obstacles == 1
    (a11, a12), (_, a22) = e.shape
    q = info.plan[:, :2] - e.center
    h = ellipse_h(q[:, 0], q[:, 1], a11, a12, a22, e.b, cfg.robot_radius)
    # rows for k = 0..N-2 (A.4): the last step of the plan is not constrained
    assert (h[1:-1] >= (1 - cfg.gamma) * h[:-2] - 1e-6).all()
    assert h[:-1].min() > 0 and abs(info.plan[-1, 1]) > 0.1  # goes around, not through


def test_passed_obstacles_are_skipped():
    behind = Ellipse(np.array([-3.0, 0.0]), 0.5, 0.5, 0.0)
    _, info = EllipseNMPC().solve(np.array([5.0, 0.0]), (behind,))
    assert info.n_obstacles == 0
    beside = Ellipse(np.array([-0.3, 1.2]), 0.6, 0.6, 0.0)  # reaches ahead of the robot
    _, info = EllipseNMPC().solve(np.array([5.0, 0.0]), (beside,))
    assert info.n_obstacles == 1


def test_failed_solves_fall_back_to_the_shifted_plan_then_stop():
    mpc = EllipseNMPC()
    _, ok = mpc.solve(np.array([5.0, 0.0]), ())
    assert ok.success
    starved = EllipseNMPC(max_iter=2)  # IPOPT cannot converge in 2 iterations
    starved._x_prev, starved._u_prev = mpc._x_prev.copy(), mpc._u_prev.copy()
    for k in range(1, mpc.config.horizon):
        u, info = starved.solve(np.array([5.0, 0.0]), ())
        assert info.status == "shifted" and not info.success
        np.testing.assert_array_equal(u, mpc._u_prev[k])
    u, info = starved.solve(np.array([5.0, 0.0]), ())
    assert info.status == "stopped" and not u.any()


def test_nmpc_config_is_validated():
    with pytest.raises(ValueError, match="gamma"):
        NMPCConfig(gamma=0.0)
    with pytest.raises(ValueError, match="horizon"):
        NMPCConfig(horizon=1)
    with pytest.raises(ValueError, match="v_min"):
        NMPCConfig(v_min=2.0)
    with pytest.raises(ValueError, match="goal_b"):
        EllipseNMPC().solve(np.array([np.nan, 0.0]), ())


# ----------------------------------------------------------- closed loop, one obstacle
def _single_obstacle_world():
    from pcbf_gym.worlds import Box, World

    box = Box(center=(3.0, 0.15), half_size=(0.5, 0.5))
    return World(obstacles=(box,), start=(0.0, 0.0, 0.0), goal=(6.0, 0.0))


@pytest.mark.parametrize(
    "method", ["nmpc_ellipse", "mariner_ellipse", "sdf_circulation", "mariner_sdf"]
)
def test_each_baseline_passes_a_single_obstacle_without_contact(method):
    import agents.benchmark_methods  # noqa: F401  (registers the methods)
    from pcbf_gym.benchmark.registry import get_method

    env, agent = get_method(method).build({"lidar": {"n_rays": 512}})
    obs, info = env.reset(seed=0, options={"world": _single_obstacle_world()})
    agent.reset(env)
    for _ in range(300):
        obs, _, term, _, info = env.step(agent.act(obs))
        assert not info["collision"]
        if term:
            break
    assert info["success"]
    env.close()


def test_mvee_rejects_bad_sets():
    with pytest.raises(ValueError, match="shape"):
        mvee(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="valid must have shape"):
        mvee(np.zeros((2, 5, 2)), np.ones((2, 4), bool))
    with pytest.raises(ValueError, match="at least 3"):
        mvee(np.random.default_rng(0).normal(size=(1, 5, 2)), np.array([[1, 1, 0, 0, 0]], bool))
    with pytest.raises(ValueError, match="NaN"):
        mvee(np.array([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]]))
