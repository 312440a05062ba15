"""Points that move: the robust CBF row, its escape, the motion margin and estimates.

The Vessel's ``motion_cost`` is checked against finite differences of ``h`` in the
points' positions and against a brute-force worst case over sampled point velocities
(random and adversarial), on both backends; the filter with the bound keeps a closed
loop among approaching points safe where the static filter does not.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium import spaces

from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, CBFQPConfig, Vessel, VesselConfig
from pcbf_gym.cbf.moving import check_escape, escape_speeds, estimate_point_velocities
from pcbf_gym.cbf.qp import robust_row
from pcbf_gym.config import ConfigError
from pcbf_gym.robots.kinematic import arc_step
from pcbf_gym.utils.frames import to_body, to_world
from pcbf_gym.wrappers.safety_filter import SafetyFilterConfig, SafetyFilterCore

# a soft softmin: every point weighs in, and finite differences resolve it
SMOOTH = {"delta": 0.5, "beta": 1.5, "softmin": "sum"}
BOX = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))


def _cloud(rng: np.random.Generator, n: int = 12) -> np.ndarray:
    """Points 0.6-1.4 m around the robot, near the Vessel centre's height."""
    ang = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(0.6, 1.4, n)
    return np.stack((r * np.cos(ang), r * np.sin(ang), rng.uniform(0.0, 0.2, n)), 1)


def _unit(x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` scaled to norm 1 (zero rows stay zero)."""
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return np.divide(x, norm, out=np.zeros_like(x), where=norm > 0.0)


def _point_grads(vessel: Vessel, p: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """``dh/dp_i`` of every point by central differences, ``(N, 3)``."""
    g = np.zeros_like(p)
    for i in range(len(p)):
        for k in range(3):
            hi, lo = p.copy(), p.copy()
            hi[i, k] += eps
            lo[i, k] -= eps
            g[i, k] = (vessel(hi).h - vessel(lo).h) / (2 * eps)
    return g


@pytest.mark.parametrize("order", [1, 2])
def test_motion_cost_is_speed_times_the_point_gradient_norms(order):
    rng = np.random.default_rng(order)
    vessel = Vessel(order=order, center_b=(0.05, 0.0, 0.1), obstacle_speed=0.7, **SMOOTH)
    p = _cloud(rng)
    fd = _point_grads(vessel, p)
    expected = 0.7 * np.linalg.norm(fd, axis=1).sum()
    assert vessel(p).motion_cost == pytest.approx(expected, rel=1e-6)
    assert Vessel(order=order, center_b=(0.05, 0.0, 0.1), **SMOOTH)(p).motion_cost == 0.0


def test_no_sampled_velocity_is_worse_than_the_bound_and_the_adversary_attains_it():
    rng = np.random.default_rng(3)
    speed = 0.5
    vessel = Vessel(obstacle_speed=speed, **SMOOTH)
    p = _cloud(rng)
    cost = vessel(p).motion_cost
    grads = _point_grads(vessel, p)
    eps = 1e-6

    def rate(pdot: np.ndarray) -> float:  # dh/dt of the points' own motion alone
        return (vessel(p + eps * pdot).h - vessel(p - eps * pdot).h) / (2 * eps)

    for _ in range(200):
        pdot = speed * _unit(rng.normal(size=p.shape))
        assert rate(pdot) >= -cost - 1e-7
    for _ in range(50):  # near the adversary: each point's direction perturbed a little
        pdot = speed * _unit(-_unit(grads) + 0.2 * rng.normal(size=p.shape))
        assert rate(pdot) >= -cost - 1e-7
    adversary = -speed * _unit(grads)
    assert rate(adversary) == pytest.approx(-cost, rel=1e-6)


def test_the_bound_holds_for_world_points_seen_from_a_moving_rotated_robot():
    """The frames: world points moving at |pdot| <= v, the robot on an arc at yaw psi."""
    rng = np.random.default_rng(4)
    speed, pose, u = 0.6, np.array([1.0, -2.0, 0.8]), np.array([0.4, -0.2, 0.9])
    vessel = Vessel(obstacle_speed=speed, center_b=(0.0, 0.0, 0.1), **SMOOTH)
    world = to_world(_cloud(rng), pose)
    r = vessel(to_body(world, pose))
    eps = 1e-6

    def h_at(t: float, pdot_w: np.ndarray) -> float:
        return vessel(to_body(world + t * pdot_w, arc_step(pose, u, t))).h

    def rate(pdot_w: np.ndarray) -> float:  # one-sided, second order (arcs run forward)
        return (4 * h_at(eps, pdot_w) - h_at(2 * eps, pdot_w) - 3 * h_at(0.0, pdot_w)) / (2 * eps)

    assert rate(np.zeros_like(world)) == pytest.approx(r.grad @ u, rel=1e-6)
    for _ in range(100):
        d = rng.normal(size=world.shape)
        d[:, 2] *= 0.0 if _ % 2 else 1.0
        pdot = speed * _unit(d)
        assert rate(pdot) >= r.grad @ u - r.motion_cost - 1e-7
    grads_b = _point_grads(vessel, to_body(world, pose))
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    adversary = -speed * _unit(grads_b) @ rot.T
    assert rate(adversary) == pytest.approx(r.grad @ u - r.motion_cost, rel=1e-5)


@pytest.mark.parametrize("order", [1, 4])
def test_numpy_and_warp_agree_on_motion_cost_and_the_robust_qp(order):
    rng = np.random.default_rng(5)
    b, n = 6, 40
    pts = np.concatenate([_cloud(rng, n)[None] for _ in range(b)]).astype(np.float32)
    pts[0] *= 0.4  # inside the Vessel: an infeasible robust row, the escape
    mask = rng.random((b, n)) > 0.2
    mask[5] = False  # an empty cloud
    u_ref = np.tile(np.float32([1.0, 0.3, 1.0]), (b, 1))
    cfg = {"order": order, "center_b": (0.0, 0.0, 0.1), "obstacle_speed": 0.4}
    out = {}
    for backend in ("numpy", "warp"):
        vessel = Vessel(**cfg, backend=backend)
        res = vessel.batch(pts, mask)
        single = [vessel(pts[i][mask[i]]).motion_cost for i in range(b)]
        filt = BatchSafetyFilter(vessel, CBFQP(lower=BOX[0], upper=BOX[1]))(pts, u_ref, mask)
        out[backend] = (np.asarray(res.motion_cost, np.float64), np.array(single), filt)
    cost_np, single_np, f_np = out["numpy"]
    cost_wp, single_wp, f_wp = out["warp"]
    assert cost_np[5] == 0.0 and (cost_np[:5] > 0).all()
    np.testing.assert_allclose(cost_wp, cost_np, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(single_np, cost_np, rtol=1e-10)
    np.testing.assert_allclose(single_wp, cost_np, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(f_wp.u), f_np.u, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(f_wp.escape), f_np.escape)
    assert f_np.escape[0] and not f_np.escape[5]


def test_a_zero_bound_is_todays_filter():
    rng = np.random.default_rng(6)
    pts = np.concatenate([_cloud(rng, 30)[None] for _ in range(4)]).astype(np.float32)
    u_ref = np.tile(np.float32([1.0, 0.0, 2.0]), (4, 1))
    qp = CBFQP(lower=BOX[0], upper=BOX[1])
    for backend in ("numpy", "warp"):
        today = BatchSafetyFilter(Vessel(backend=backend), qp)(pts, u_ref)
        zero = BatchSafetyFilter(Vessel(backend=backend, obstacle_speed=0.0), qp)(pts, u_ref)
        moving = BatchSafetyFilter(Vessel(backend=backend, obstacle_speed=0.3), qp)(pts, u_ref)
        for field in ("h", "h_min", "grad", "index"):  # the Vessel ignores the bound
            a, b = getattr(today.vessel, field), getattr(moving.vessel, field)
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(today.u), np.asarray(zero.u))
        assert not np.asarray(zero.escape).any()
        assert not np.array_equal(np.asarray(today.u), np.asarray(moving.u))
    assert robust_row(0.25, 0.0, 2.0) == 0.25


def test_escape_is_the_box_action_with_the_best_worst_case_rate():
    """Infeasible robust row: the escape beats every other action in the box, and stop."""
    rng = np.random.default_rng(7)
    vessel = Vessel(obstacle_speed=0.9, center_b=(0.0, 0.0, 0.1))
    p = np.array([[0.6, 0.0, 0.1], [0.6, 0.12, 0.1]])  # ahead, inside the margin
    r = vessel(p)
    slow = ((-0.5, -1.0, -2.0), BOX[1])  # backs away at 0.5 m/s at most: slower than 0.9
    qp = CBFQP(lower=slow[0], upper=slow[1])
    h_row = robust_row(r.h, r.motion_cost, qp.config.gamma)
    u, info = qp.solve(np.array([1.0, 0.0, 0.0]), h_row, r.grad)
    assert info.status == "infeasible"
    worst = r.grad @ u - r.motion_cost  # the worst-case dh/dt of the escape
    samples = rng.uniform(slow[0], slow[1], (2000, 3))
    assert worst >= (samples @ r.grad - r.motion_cost).max() - 1e-12
    assert worst > -r.motion_cost  # better than stopping (u = 0)
    assert worst > r.grad @ np.array([1.0, 0.0, 0.0]) - r.motion_cost


def test_bad_bounds_raise_and_a_fast_obstacle_warns_with_the_figures():
    for bad in (-0.1, math.inf, math.nan, "1"):
        with pytest.raises((ValueError, TypeError), match="obstacle_speed"):
            VesselConfig(obstacle_speed=bad)
        with pytest.raises((ValueError, ConfigError), match="obstacle_speed"):
            SafetyFilterConfig(obstacle_speed=bad)
    with pytest.raises(ConfigError, match="max_ascent"):
        SafetyFilterConfig(obstacle_speed=0.5, qp=CBFQPConfig(fallback="zero"))
    with pytest.raises(ConfigError, match=r"vessel\.obstacle_speed"):
        SafetyFilterConfig(vessel=VesselConfig(obstacle_speed=0.5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_escape(0.5, (-0.5, -0.5, -1.0), (1.0, 0.5, 1.0))  # fast enough everywhere
    with pytest.warns(UserWarning, match=r"backward 0.5.*some directions.*backward"):
        check_escape(0.8, (-0.5, -0.5, -1.0), (1.0, 1.0, 1.0))
    with pytest.warns(UserWarning, match="any direction"):
        check_escape(2.0, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    s = escape_speeds((-0.5, -0.3, -1.0), (1.0, 0.4, 1.0))
    assert (s["slowest"], s["fastest"]) == (0.3, pytest.approx(math.hypot(1.0, 0.4)))


class _ToyEnv:
    """What the filter core reads of an env: the action box and declared attributes."""

    def __init__(self, dt: float, box: tuple = BOX) -> None:
        self.action_space = spaces.Box(np.float32(box[0]), np.float32(box[1]))
        self.dt = dt
        self.cloud_origin_b = (0.0, 0.0, 0.0)
        self.unwrapped = self


def _closed_loop(
    speed_bound: float, estimate: bool = False, wall_speed: float = 0.5, steps: int = 40
) -> dict:
    """A wall of points closing in on a robot that drives at it; true h over the holds.

    The robot (exact arcs of the kinematic model) is asked for 1 m/s forward; the wall,
    1.5 m ahead, moves toward it at ``wall_speed`` (within the bound). ``h`` of the true
    cloud is checked at 20 sub-times of every hold.
    """
    dt, sub = 0.1, 20
    env = _ToyEnv(dt)
    cfg = SafetyFilterConfig(
        center_b=(0.0, 0.0, 0.0), obstacle_speed=speed_bound, range_margin=0.0,
        obstacle_velocity="estimate" if estimate else "bound",
        velocity_error=0.1, timing=False,
    )  # fmt: skip
    core = SafetyFilterCore(env, cfg, cloud_source=lambda e, o, i: i["points_b"])
    wall = np.linspace(-1.0, 1.0, 21)
    world = np.stack((np.full(21, 1.5), wall, np.zeros(21)), 1)
    vel = np.tile([-wall_speed, 0.0, 0.0], (21, 1))
    pose = np.zeros(3)
    truth = Vessel()
    def info(t: float) -> dict:  # a fresh scan every step (the watchdog reads its stamp)
        return {"points_b": to_body(world, pose), "pose": pose, "scan_time": t, "sim_time": t}

    core.observe(env, None, info(0.0), reset=True)
    h_min, costs, escapes = math.inf, [], 0
    for step in range(steps):
        u = core.filter(np.array([1.0, 0.0, 0.0]))
        costs.append(core.last.get("motion_cost", 0.0))
        escapes += bool(core.last.get("escape", False))
        for k in range(1, sub + 1):
            t = k * dt / sub
            h = truth(to_body(world + t * vel, arc_step(pose, u, t))).h
            h_min = min(h_min, h)
        pose = arc_step(pose, u, dt)
        world = world + dt * vel
        core.observe(env, None, info((step + 1) * dt))
    return {"h_min": h_min, "cost": float(np.mean(costs)), "escapes": escapes, "core": core,
            "x": pose[0]}  # fmt: skip


def test_the_filter_escapes_instead_of_stopping_and_counts_it():
    slow = ((-0.5, -1.0, -2.0), BOX[1])
    cfg = SafetyFilterConfig(center_b=(0.0, 0.0, 0.0), obstacle_speed=0.9, range_margin=0.0,
                             timing=False)  # fmt: skip
    with pytest.warns(UserWarning, match="backward 0.5"):
        core = SafetyFilterCore(_ToyEnv(0.1, slow), cfg, cloud_source=lambda e, o, i: i["p"])
    points = {"p": np.array([[0.62, 0.0, 0.0], [0.62, 0.1, 0.0]]), "scan_time": 0.0,
              "sim_time": 0.0}  # fmt: skip
    core.observe(None, None, points, reset=True)
    u = core.filter(np.array([1.0, 0.0, 0.0]))
    assert core.last["escape"] and core.last["fallback"] and core.escapes == 1
    assert u[0] == pytest.approx(-0.5)  # backs away as fast as it can
    free = dict(points, p=np.array([[3.0, 0.0, 0.0]]))
    core.observe(None, None, free)
    core.filter(np.array([1.0, 0.0, 0.0]))
    assert not core.last["escape"] and core.escapes == 1


def test_closed_loop_among_approaching_points_stays_safe_only_with_the_bound():
    static = _closed_loop(0.0)
    robust = _closed_loop(0.5)
    assert static["h_min"] < -0.1, static["h_min"]  # the static filter is run over
    assert robust["h_min"] >= -1e-3, robust["h_min"]
    assert robust["core"].escapes == robust["escapes"]


def test_estimated_velocities_are_less_conservative_and_still_safe():
    """A wall at 0.2 m/s under a 0.5 m/s bound: the estimate charges for 0.2 (+ error)."""
    bound = _closed_loop(0.5, wall_speed=0.2)
    est = _closed_loop(0.5, estimate=True, wall_speed=0.2)
    assert bound["h_min"] >= -1e-3 and est["h_min"] >= -1e-3, (bound["h_min"], est["h_min"])
    assert est["cost"] < 0.8 * bound["cost"], (est["cost"], bound["cost"])
    assert est["h_min"] < bound["h_min"] - 0.05  # it lets the robot closer


def test_velocity_estimates_remove_the_robots_motion():
    rng = np.random.default_rng(8)
    world = rng.uniform(-3, 3, (50, 3))
    v_w = rng.uniform(-0.3, 0.3, (50, 3))
    pose0, pose1, dt = np.array([0.0, 0.0, 0.3]), np.array([0.08, 0.02, 0.45]), 0.1
    now = world + dt * v_w
    est = estimate_point_velocities(to_body(now, pose1), pose1, to_body(world, pose0), pose0,
                                    dt, 1.0)  # fmt: skip
    c, s = math.cos(pose1[2]), math.sin(pose1[2])
    v_b = np.stack((c * v_w[:, 0] + s * v_w[:, 1], c * v_w[:, 1] - s * v_w[:, 0], v_w[:, 2]), 1)
    np.testing.assert_allclose(est, v_b, atol=1e-9)
    capped = estimate_point_velocities(to_body(now, pose1), pose1, to_body(world, pose0), pose0,
                                       dt, 0.1)  # fmt: skip
    assert np.linalg.norm(capped, axis=1).max() <= 0.1 + 1e-12
    with pytest.raises(ValueError, match="dt"):
        estimate_point_velocities(now, pose1, world, pose0, 0.0, 1.0)


def test_device_path_with_a_bound_makes_no_host_round_trip():
    import torch

    from pcbf_gym.utils.host_sync import forbid_host_sync
    from pcbf_gym.vector import Go2NavVecEnv
    from pcbf_gym.wrappers import VesselSafetyFilterVec

    env = Go2NavVecEnv(4, rng="device", world={"id_range": (0, 4)}, lidar={"n_rays": 128},
                       observation={"mode": "cloud"}, max_episode_steps=20)  # fmt: skip
    env = VesselSafetyFilterVec(env, backend="warp", cloud_source="obs", cloud_key="points",
                                obstacle_speed=0.3)  # fmt: skip
    assert env.range_margin == 0.0 and env.hold.obstacle_speed == pytest.approx(0.3)
    env.reset(seed=0)
    assert env.on_device
    env.step(torch.zeros((4, 3)))  # builds the buffers and their cached views
    ahead = torch.tensor([[1.0, 0.0, 2.0]]).expand(4, 3)
    for _ in range(12):
        with forbid_host_sync():
            _, _, _, _, info = env.step(ahead)
        assert info["safety"]["escape"].dtype == torch.bool
        assert bool(torch.isfinite(info["safety"]["u_safe"]).all())
    env.close()


# ---------------------------------------------------------------- Mariner
def _gap_cloud() -> np.ndarray:
    """Two walls 1.5 m ahead with a 0.5 m gap straight ahead, at the needles' height."""
    y = np.concatenate((np.linspace(0.25, 1.5, 30), -np.linspace(0.25, 1.5, 30)))
    return np.stack((np.full(60, 1.5), y, np.zeros(60)), 1)


@pytest.mark.parametrize("order", [2, 4])
def test_inflated_needles_agree_across_paths(order):
    from pcbf_gym.planning import Mariner
    from pcbf_gym.planning.mariner_reference import needle_scales_dense

    rng = np.random.default_rng(9)
    pts = np.concatenate((rng.uniform(-3, 3, (300, 2)), rng.uniform(-0.1, 0.2, (300, 1))), 1)
    target = np.array([5.0, 0.0, 0.0])
    ref = Mariner(order=order, obstacle_speed=0.3)
    c = ref.config
    dense = needle_scales_dense(pts, ref.angles, c.needle_axes, order, c.s_max, c.inflation)
    static = needle_scales_dense(pts, ref.angles, c.needle_axes, order, c.s_max)
    assert (dense <= static).all() and (dense < static).any()
    batch = ref.batch(pts[None].astype(np.float32), target[None])
    np.testing.assert_allclose(np.asarray(batch.scales)[0], dense, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ref(pts.astype(np.float32), target).scales, dense, atol=1e-5)
    for kernel in ("window", "tiled"):
        m = Mariner(order=order, obstacle_speed=0.3, backend="warp", warp_kernel=kernel)
        np.testing.assert_allclose(m(pts.astype(np.float32), target).scales, dense, atol=1e-5)
    zero = Mariner(order=order, obstacle_speed=0.0)(pts.astype(np.float32), target).scales
    np.testing.assert_array_equal(zero, Mariner(order=order)(pts.astype(np.float32), target).scales)


def test_inflated_needle_is_no_longer_than_any_sampled_position_before_the_meeting():
    """Brute force: each point moved anywhere within ``kappa s_e`` (planar) of itself,
    ``s_e`` where the robot can first meet it along that needle."""
    from pcbf_gym.planning import Mariner
    from pcbf_gym.planning.mariner_math import point_weights
    from pcbf_gym.planning.mariner_motion import meeting_distance
    from pcbf_gym.planning.mariner_reference import needle_scales_dense

    rng = np.random.default_rng(10)
    kappa = 0.4
    m = Mariner(obstacle_speed=kappa, preview_speed=1.0)
    c = m.config
    a, b, cz = c.needle_axes
    reach = 2.0 * a * c.s_max
    pts = np.concatenate((rng.uniform(-2.5, 2.5, (40, 2)), rng.uniform(0.0, 0.15, (40, 1))), 1)
    half = np.sqrt(np.maximum(point_weights(pts[:, 2], b, cz, c.order), 0.0))
    inflated = needle_scales_dense(pts, m.angles, c.needle_axes, c.order, c.s_max, kappa)
    static = needle_scales_dense(pts, m.angles, c.needle_axes, c.order, c.s_max)
    assert (inflated <= static).all() and (inflated < static).any()
    for i in rng.choice(len(m.angles), 12, replace=False):
        th = m.angles[i : i + 1]
        cs, sn = math.cos(th[0]), math.sin(th[0])
        xp, yp = pts[:, 0] * cs + pts[:, 1] * sn, pts[:, 1] * cs - pts[:, 0] * sn
        s_e = meeting_distance(xp, yp, kappa, half)
        radius = np.where(s_e < reach, kappa * s_e, 0.0)
        worst = math.inf
        for _ in range(300):
            d = rng.normal(size=(len(pts), 2))
            d *= (rng.random((len(pts), 1)) ** 0.5) / np.linalg.norm(d, axis=1, keepdims=True)
            moved = pts.copy()
            moved[:, :2] += radius[:, None] * d
            worst = min(worst, needle_scales_dense(moved, th, c.needle_axes, c.order,
                                                      c.s_max)[0])  # fmt: skip
        assert inflated[i] <= worst + 1e-9


def test_meeting_distance_is_where_the_point_can_first_reach_the_robot():
    """Grid search: the first along-needle distance ``s`` at which a point moving at
    ``kappa`` times the robot's speed can be within the strip ``|y'| <= h`` at ``s``."""
    from pcbf_gym.planning.mariner_motion import meeting_distance, pair_inflate

    rng = np.random.default_rng(12)
    s = np.linspace(0.0, 12.0, 120_001)
    for kappa in (0.1, 0.5, 0.9):
        for _ in range(40):
            x, y, h = rng.uniform(-1.0, 4.0), rng.uniform(-3.0, 3.0), rng.uniform(0.0, 0.1)
            gap = np.hypot(x - s, max(abs(y) - h, 0.0)) - kappa * s
            hit = np.flatnonzero(gap <= 0.0)
            s_e = float(meeting_distance(np.array(x), np.array(y), kappa, h))
            if hit.size == 0:
                assert s_e == math.inf or s_e > s[-1]
            else:
                assert s_e == pytest.approx(s[hit[0]], abs=2e-4)
    # head-on, inside the strip: met at x' / (1 + kappa); moved there (and no farther)
    xp, yp = np.array([2.0, 2.0, -1.0]), np.array([0.05, 0.0, 0.0])
    np.testing.assert_allclose(meeting_distance(xp, yp, 0.5, 0.1)[:2], 2.0 / 1.5)
    assert meeting_distance(xp, yp, 0.5, 0.1)[2] == math.inf  # behind: never
    qx, qy = pair_inflate(xp, yp, 0.5, 0.1, reach=3.2)
    np.testing.assert_allclose(qx, [2.0 / 1.5, 2.0 / 1.5, -1.0])
    np.testing.assert_allclose(qy, [0.0, 0.0, 0.0])
    # met only beyond the longest needle, or kappa 0: left where it is
    qx, qy = pair_inflate(np.array([6.0]), np.array([-0.05]), 0.5, 0.1, reach=3.2)
    assert (qx[0], qy[0]) == (6.0, 0.05)
    qx, qy = pair_inflate(np.array([1.0]), np.array([0.3]), 0.0, 0.1, reach=3.2)
    assert (qx[0], qy[0]) == (1.0, 0.3)


def test_the_meeting_rule_refuses_bad_input():
    from pcbf_gym.planning.mariner_motion import meeting_distance, pair_inflate, window_sine

    x, y = np.array([1.0]), np.array([0.0])
    for kappa in (1.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="kappa"):
            meeting_distance(x, y, kappa, 0.1)
    with pytest.raises(ValueError, match="half_width"):
        meeting_distance(x, y, 0.5, -0.1)
    with pytest.raises(ValueError, match="reach"):
        pair_inflate(x, y, 0.5, 0.1, reach=0.0)
    with pytest.raises(ValueError, match="kappa"):
        window_sine(0.1, 1.0, 1.5, 3.2)
    from pcbf_gym.planning.mariner_math import pair_scale_ratio

    with pytest.raises(ValueError, match="reach"):  # moved pairs need the longest needle
        pair_scale_ratio(x, y, np.array([0.01]), 0.1, 2, kappa=0.5)


def test_prune_radius_and_window_hold_every_constraining_moved_pair():
    """No pair outside the pruning radius or the angular window constrains a needle."""
    from pcbf_gym.planning.mariner_math import point_weights, prune_radius
    from pcbf_gym.planning.mariner_motion import pair_inflate, window_sine

    rng = np.random.default_rng(13)
    a, b, cz, order, s_max = 0.8, 0.1, 0.2, 2, 2.0
    reach = 2.0 * a * s_max
    for kappa in (0.2, 0.6, 0.9):
        r = rng.uniform(0.05, 12.0, 200_000)
        rel = rng.uniform(-math.pi / 2, math.pi / 2, r.size)  # phi - theta
        w = point_weights(rng.uniform(-0.2, 0.2, r.size), b, cz, order)
        h = np.sqrt(np.maximum(w, 0.0))
        xp, yp = r * np.cos(rel), r * np.sin(rel)
        qx, qy = pair_inflate(xp, yp, kappa, h, reach)
        constrains = (qx > 0.0) & (w - qy * qy > 0.0) & (qx < reach)
        assert constrains.any()
        assert (r[constrains] < prune_radius(a, b, s_max, kappa)).all()
        sine = np.abs(np.sin(rel[constrains]))
        assert (sine <= window_sine(h[constrains], r[constrains], kappa, reach) + 1e-12).all()


def test_mariner_stops_short_of_a_closing_gap():
    from pcbf_gym.planning import Mariner

    target = np.array([4.0, 0.0, 0.0])
    static = Mariner()(_gap_cloud(), target)
    moving = Mariner(obstacle_speed=0.3)(_gap_cloud(), target)
    assert np.linalg.norm(static.subgoal_b) > 3.0  # static: straight through the gap
    assert np.linalg.norm(moving.subgoal_b) < 1.5 - 0.25  # before the gap: it may close
    with pytest.raises(ValueError, match="preview_speed"):
        Mariner(obstacle_speed=1.0)
    with pytest.raises(ValueError, match="obstacle_speed"):
        Mariner(obstacle_speed=-0.1)


def test_closed_loop_against_adversarial_pursuers():
    """Points that move straight down their own barrier at the bound, re-aimed 10x a hold."""
    dt, sub, speed = 0.1, 10, 0.5
    ia = 1.0 / np.square(np.array(VesselConfig().semi_axes))

    def run(bound: float) -> float:
        env = _ToyEnv(dt)
        cfg = SafetyFilterConfig(center_b=(0.0, 0.0, 0.0), obstacle_speed=bound,
                                 range_margin=0.0, timing=False)  # fmt: skip
        core = SafetyFilterCore(env, cfg, cloud_source=lambda e, o, i: i["points_b"])
        ang = np.random.default_rng(11).uniform(-1.0, 1.0, 5)
        world = np.stack((1.6 * np.cos(ang), 1.6 * np.sin(ang), np.zeros(5)), 1)
        pose, truth, h_min = np.zeros(3), Vessel(), math.inf

        def info(t: float) -> dict:
            return {"points_b": to_body(world, pose), "scan_time": t, "sim_time": t}

        core.observe(env, None, info(0.0), reset=True)
        for step in range(40):
            u = core.filter(np.array([1.0, 0.0, 0.0]))
            for _ in range(sub):
                g_b = 2.0 * ia * to_body(world, pose)  # the growth gradient, body frame
                c, s = math.cos(pose[2]), math.sin(pose[2])
                g_w = np.stack((c * g_b[:, 0] - s * g_b[:, 1], s * g_b[:, 0] + c * g_b[:, 1],
                                np.zeros(len(g_b))), 1)  # fmt: skip
                world = world - (dt / sub) * speed * _unit(g_w)
                pose = arc_step(pose, u, dt / sub)
                h_min = min(h_min, truth(to_body(world, pose)).h)
            core.observe(env, None, info((step + 1) * dt))
        return h_min

    assert run(0.0) < -0.5
    assert run(speed) >= -1e-3


def test_batched_estimates_equal_the_single_cloud_ones():
    rng = np.random.default_rng(12)
    b, n = 5, 30
    pts = np.concatenate([_cloud(rng, n)[None] for _ in range(b)])
    vel = rng.uniform(-0.4, 0.4, (b, n, 3))
    mask = rng.random((b, n)) > 0.2
    vessel = Vessel(obstacle_speed=0.5, center_b=(0.0, 0.0, 0.1))
    res = vessel.batch(pts, mask, point_velocity_b=vel, velocity_error=0.1)
    single = [vessel(pts[i][mask[i]], point_velocity_b=vel[i][mask[i]], velocity_error=0.1)
              for i in range(b)]  # fmt: skip
    np.testing.assert_allclose(res.motion_cost, [r.motion_cost for r in single], rtol=1e-9)
    bound = vessel.batch(pts, mask).motion_cost
    assert (res.motion_cost <= bound + 1e-12).all() and (res.motion_cost < bound).any()
    qp = CBFQP(lower=BOX[0], upper=BOX[1])
    u_ref = np.tile([1.0, 0.0, 1.0], (b, 1))
    out = BatchSafetyFilter(vessel, qp)(pts, u_ref, mask, point_velocity_b=vel,
                                        velocity_error=0.1)  # fmt: skip
    for i, r in enumerate(single):
        u, _ = qp.solve(u_ref[i], robust_row(r.h, r.motion_cost, 2.0), r.grad)
        np.testing.assert_allclose(out.u[i], u, atol=1e-9)
    with pytest.raises(ValueError, match="numpy backend"):
        Vessel(backend="warp").batch(pts.astype(np.float32), mask, point_velocity_b=vel)
