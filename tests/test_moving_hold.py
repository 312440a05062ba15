"""The hold check among moving points: every point at its worst within its reach.

``vessel_math.growth_lower`` is checked against a brute-force minimum over the ball of
displacements; ``HoldCheck`` with a moving Vessel against its own formula, against real
point motions (any motion within the bound stays above the checked value), against its
unscreened evaluation, and against the Warp kernels; a robot squeezed between two
closing walls escapes along the gap instead of fleeing each wall in turn.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import pcbf_gym.cbf.vessel_math as vm
from pcbf_gym.cbf import Vessel, VesselConfig
from pcbf_gym.cbf.intersample import HOLD_STATUSES, HoldCheck
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
from pcbf_gym.utils.frames import to_body_poses
from pcbf_gym.utils.host_sync import forbid_host_sync

BOX = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))
SPEED, LATENCY = 0.5, 0.03


def _sphere(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_growth_lower_is_below_every_displacement_and_tight_for_small_reach(order):
    rng = np.random.default_rng(order)
    cfg = VesselConfig(order=order)
    ia = 1.0 / np.square(np.array(cfg.semi_axes))
    q = rng.uniform(-1.0, 1.0, (200, 3))
    alpha = vm.growth(q, ia, order)
    for reach in (0.01, 0.1, 0.4):
        lower = vm.growth_lower(q, alpha, ia, order, reach)
        e = reach * _sphere(rng, 4000) * rng.uniform(0.0, 1.0, (4000, 1)) ** (1 / 3)
        worst = np.array([vm.growth(p + e, ia, order).min() for p in q])
        assert (worst >= lower - 1e-12).all()
    # first order: along -g the loss is r |g| + O(r^2)
    g = vm.grad_alpha(q, ia, order)
    step = 1e-5 * g / np.linalg.norm(g, axis=1, keepdims=True)
    along = vm.growth(q - step, ia, order)
    np.testing.assert_allclose(along, vm.growth_lower(q, alpha, ia, order, 1e-5), atol=1e-8)


def _scene(rng: np.random.Generator, b: int = 24, n: int = 40):
    """Points 0.45-1.3 m around ``b`` robots, commands toward them and turning."""
    ang = rng.uniform(-np.pi, np.pi, (b, n))
    r = rng.uniform(0.45, 1.3, (b, n))
    pts = np.stack((r * np.cos(ang), r * np.sin(ang), rng.uniform(-0.1, 0.1, (b, n))), 2)
    u = np.clip(rng.uniform(-1.0, 1.0, (b, 3)) * [1.0, 1.0, 2.0], *BOX)
    return pts.astype(np.float32), rng.random((b, n)) > 0.1, u


def _check(speed: float = SPEED, backend: str = "numpy", device: str = "cpu", **kw) -> HoldCheck:
    vessel = Vessel.from_config(VesselConfig(obstacle_speed=speed), backend, device)
    return HoldCheck(vessel, 0.1, 10, 0.0, 0.05, 5, *BOX, scan_latency=LATENCY, **kw)


def test_hold_h_is_the_softmin_of_each_points_worst_value():
    rng = np.random.default_rng(0)
    pts, mask, u = _scene(rng)
    check = _check()
    got = check.hold_h(pts, u, mask=mask)
    cfg = check.barrier.config
    ia = 1.0 / np.square(np.array(cfg.semi_axes))
    reach = SPEED * (LATENCY + 0.01 * np.arange(1, 11))
    for i in range(len(pts)):
        cloud = pts[i][mask[i]].astype(np.float64)[None]
        moved = to_body_poses(cloud, check.poses(u[i:i + 1], u[i:i + 1]))[0]
        alpha = vm.growth(moved, ia, cfg.order)
        low = vm.growth_lower(moved, alpha, ia, cfg.order, reach[:, None])
        a_min = low.min(axis=1)
        s = np.exp((a_min[:, None] - low) / cfg.delta).sum(axis=1)
        want = a_min - cfg.beta - cfg.delta * np.log(s / mask[i].sum())
        np.testing.assert_allclose(got[i], want, atol=1e-9)
    static = _check(0.0).hold_h(pts, u, mask=mask)
    assert (got < static).all()


def test_no_point_motion_within_the_bound_goes_below_the_checked_value():
    """Random and adversarial (straight down each point's gradient) motions."""
    rng = np.random.default_rng(1)
    pts, mask, u = _scene(rng, b=8, n=16)
    check = _check()
    checked = check.hold_h(pts, u, mask=mask)
    truth = Vessel()
    ia = 1.0 / np.square(np.array(VesselConfig().semi_axes))
    for i in range(len(pts)):
        p = pts[i][mask[i]].astype(np.float64)
        poses = check.poses(u[i:i + 1], u[i:i + 1])[0]
        for trial in range(20):
            dirs = _sphere(rng, len(p))
            for k, pose in enumerate(poses):
                t = LATENCY + 0.01 * (k + 1)
                seen = to_body_poses(p[None], pose[None, None])[0, 0]
                if trial == 0:  # the adversary: each point straight at the robot's barrier
                    g = vm.grad_alpha(seen, ia, 1)
                    dirs_b = -g / np.linalg.norm(g, axis=1, keepdims=True)
                    seen = seen + SPEED * t * dirs_b
                else:
                    seen = to_body_poses((p + SPEED * t * dirs)[None], pose[None, None])[0, 0]
                assert truth(seen).h >= checked[i, k] - 1e-9


def test_the_screen_never_reports_more_than_the_exact_value():
    rng = np.random.default_rng(2)
    pts, mask, u = _scene(rng, b=64)
    pts[::3] *= 2.5  # far clouds: the screen clears them without evaluating
    for speed in (0.0, SPEED, 1.5):
        check = _check(speed)
        p, m = pts.astype(np.float64), mask
        screened = check._evaluator(p, m, [u, u])(u, u)
        exact = check._hold_all(p, m, u, u).min(axis=1)
        assert (screened <= exact + 1e-9).all(), speed
        assert np.isclose(screened, exact).any() and (screened < exact - 1e-6).any()


def test_warp_kernels_match_numpy_among_moving_points():
    rng = np.random.default_rng(3)
    pts, mask, u = _scene(rng)
    host = _check().hold_h(pts, u, mask=mask)
    device = DeviceHoldCheck(_check(backend="warp")).hold_h(pts, u, mask=mask)
    np.testing.assert_allclose(device, host, rtol=1e-4, atol=1e-4)


def _squeeze(gap: float = 0.42) -> tuple[np.ndarray, np.ndarray]:
    """Two walls along x at y = +-gap beside the robot, a slow command along them."""
    x = np.linspace(-1.0, 1.0, 41)
    walls = [np.stack((x, np.full_like(x, s * gap), np.zeros_like(x)), 1) for s in (1, -1)]
    return np.concatenate(walls)[None].astype(np.float32), np.array([[0.3, 0.1, 0.0]])


def test_a_squeezed_robot_flees_neither_wall_toward_the_other_on_both_paths():
    """Walls that may close from both sides: no command keeps the worst case, so the
    check falls back to its best escape, which keeps off both walls (a static check
    passes the command)."""
    pts, u = _squeeze()
    check = _check()
    h0 = np.array([Vessel()(pts[0]).h])
    res = check.secure(pts, u, h0, grad=np.array([[0.0, -9.0, 0.0]]))  # toward y = -gap
    assert res.status[0] == "fallback" and abs(res.u[0, 1]) < 0.2, res.u
    flee = check.hold_h(pts, np.array([[0.0, 1.0, 0.0]])).min()
    assert res.h_hold_min[0] > flee + 0.5  # fleeing along Lg h is far worse
    assert _check(0.0).secure(pts, u, h0).status[0] == "pass"  # walls that stand still
    dev = DeviceHoldCheck(_check(backend="warp"))
    got = dev.secure(*(torch.as_tensor(a) for a in (pts, u, h0)), None, None,
                     torch.tensor([[0.0, -9.0, 0.0]]))  # fmt: skip
    assert HOLD_STATUSES[int(got.status[0])] == "fallback" and abs(float(got.u[0, 1])) < 0.2
    np.testing.assert_allclose(got.h_hold_min.numpy(), res.h_hold_min, atol=1e-4)


def test_device_secure_matches_host_among_moving_points(device):
    """On the CPU and on CUDA (Warp on torch's stream, no host read inside)."""
    rng = np.random.default_rng(4)
    pts, mask, u = _scene(rng, b=64)
    pts[:, :, :2] *= 1.2  # every outcome of the search happens
    host = _check(backend="warp")
    res = host.barrier.batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    want = host.secure(pts, u, h0, None, mask, grad)
    dev = "cpu" if device == "cpu" else "cuda"
    args = [torch.as_tensor(a, device=dev) for a in (pts, u, h0, mask, grad)]
    check = DeviceHoldCheck(_check(backend="warp", device=device))
    check.secure(args[0], args[1], args[2], None, args[3], args[4])  # builds its buffers
    with forbid_host_sync():
        got = check.secure(args[0], args[1], args[2], None, args[3], args[4])
    got = type(got)(*(x.cpu() for x in (got.u, got.h_hold_min, got.status, got.evaluations)))
    status = np.asarray(HOLD_STATUSES)[got.status.numpy()]
    assert {"pass", "tightened", "fallback"} <= set(want.status)
    assert (status == want.status).mean() > 0.9
    same = status == want.status
    du = np.abs(got.u.numpy() - want.u).max(axis=1)[same]
    assert (du < 1e-3).mean() > 0.9, np.sort(du)[-5:]
    exact = host.hold_h(pts, got.u.numpy(), None, mask).min(axis=1)
    h, screened = got.h_hold_min.numpy(), got.evaluations.numpy() == 0  # a screen's bound
    np.testing.assert_allclose(h[~screened], exact[~screened], atol=1e-3)
    assert (h[screened] <= exact[screened] + 1e-5).all()


def test_scan_latency_is_validated_and_shown():
    with pytest.raises(ValueError, match="scan_latency"):
        HoldCheck(Vessel(), 0.1, scan_latency=-0.1)
    assert "scan_latency=0.03" in repr(_check())


def test_rays_are_shortened_for_motion_only_where_no_hold_check_runs():
    from pcbf_gym.vector import Go2NavVecEnv
    from pcbf_gym.wrappers import VesselSafetyFilterVec

    def filtered(**kw):
        env = Go2NavVecEnv(2, world={"id_range": (0, 2)}, lidar={"n_rays": 64})
        return VesselSafetyFilterVec(env, obstacle_speed=0.3, scan_latency=0.05, **kw)

    held = filtered()
    assert held.range_margin == 0.0 and held.hold.scan_latency == 0.05
    bare = filtered(intersample={"enabled": False})
    assert bare.hold is None and bare.range_margin == pytest.approx(0.3 * (0.1 + 0.05))


def test_velocity_estimates_tighten_the_checked_value_and_still_bound_the_motion():
    """Points whose estimates are right to within ``e``: the check's value rises above the
    bound-only one (they move away) and stays below every motion the estimates allow."""
    rng = np.random.default_rng(5)
    pts, mask, u = _scene(rng, b=6, n=12)
    away = pts.astype(np.float64) / np.linalg.norm(pts, axis=2, keepdims=True) * 0.3
    err = 0.1
    vessel = Vessel.from_config(VesselConfig(obstacle_speed=SPEED), "numpy")
    check = HoldCheck(vessel, 0.1, 10, 0.0, 0.05, 5, *BOX, scan_latency=LATENCY,
                      velocity_error=err)  # fmt: skip
    bound_only = check.hold_h(pts, u, mask=mask)
    est = check.hold_h(pts, u, mask=mask, point_velocity=away)
    assert (est >= bound_only - 1e-12).all() and (est > bound_only + 1e-3).any()
    truth = Vessel()
    for i in range(len(pts)):
        ok = mask[i]
        p, v = pts[i][ok].astype(np.float64), away[i][ok]
        for k, pose in enumerate(check.poses(u[i:i + 1], u[i:i + 1])[0]):
            t = LATENCY + 0.01 * (k + 1)
            for _ in range(10):
                moved = p + t * (v + err * _sphere(rng, len(p)) * rng.uniform(0, 1, (len(p), 1)))
                seen = to_body_poses(moved[None], pose[None, None])[0, 0]
                assert truth(seen).h >= est[i, k] - 1e-9
    res = check.secure(pts, u, np.full(6, 1.0), None, mask, point_velocity=away)
    assert res.u.shape == (6, 3)
    with pytest.raises(ValueError, match="point_velocity"):
        check.hold_h(pts, u, mask=mask, point_velocity=away[:, :3])
    with pytest.raises(ValueError, match="point_velocity"):
        _check(0.0).hold_h(pts, u, mask=mask, point_velocity=away)
    with pytest.raises(ValueError, match="velocity_error"):
        HoldCheck(vessel, 0.1, velocity_error=-1.0)
