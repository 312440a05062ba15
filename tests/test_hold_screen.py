"""The hold check's screen: a true lower bound, the same in numpy and Warp, used on the device.

``hold_screen.screen_lower`` is checked against the exact ``min h`` of holds drawn inside
the hull it was given (static and moving points, with lag, every order and softmin); the
Warp statement against the numpy one; ``DeviceHoldCheck.secure`` passes far clouds on
the screen alone, as the numpy-Vessel ``HoldCheck`` does, and still evaluates the rest.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
import warp as wp
from conftest import warp_devices

import pcbf_gym.cbf.hold_screen_kernels as SK
import pcbf_gym.cbf.vessel_kernels as VK
from pcbf_gym.cbf import Vessel, VesselConfig
from pcbf_gym.cbf.hold_screen import Screen, hull_top, keep_radius, screen_lower
from pcbf_gym.cbf.intersample import HOLD_STATUSES, HoldCheck
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
from pcbf_gym.utils.host_sync import forbid_host_sync

BOX = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))
MARGIN = 0.05


def _check(cfg: VesselConfig, tau: float = 0.05, backend: str = "numpy", device: str = "cpu"):
    vessel = Vessel.from_config(cfg, backend, device)
    return HoldCheck(vessel, 0.1, 10, tau, MARGIN, 5, *BOX, scan_latency=0.03)


def _clouds(rng: np.random.Generator, b: int, n: int, near: Any, far: float):
    """``b`` clouds of ``n`` points ``near..far`` m around the robot, 10 % masked out
    (``near``: a number, or ``(b,)`` per cloud)."""
    ang = rng.uniform(-np.pi, np.pi, (b, n))
    r = rng.uniform(np.broadcast_to(near, (b,))[:, None], far, (b, n))
    pts = np.stack((r * np.cos(ang), r * np.sin(ang), rng.uniform(-0.1, 0.1, (b, n))), 2)
    return pts.astype(np.float32), rng.random((b, n)) > 0.1


@pytest.mark.parametrize("softmin", ["mean", "sum"])
@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("speed", [0.0, 0.6])
def test_the_screen_bounds_every_hold_inside_its_hull(speed, order, softmin):
    """Commands and start velocities drawn in the hull of ``top`` (with lag): the exact
    ``min h`` of each hold never lies below the screen's bound, which is tight enough
    to pass some clouds."""
    rng = np.random.default_rng(order)
    cfg = VesselConfig(order=order, softmin=softmin, obstacle_speed=speed)
    check = _check(cfg)
    pts, mask = _clouds(rng, 48, 30, rng.uniform(0.5, 3.0, 48), 4.0)
    p = pts.astype(np.float64)
    top = rng.uniform(0.0, 1.0, (48, 3)) * [1.0, 1.0, 2.0]
    alpha_min, _ = check._critical(p, mask, None)
    lower = screen_lower(alpha_min, mask.sum(1), top, check.screen)
    for _ in range(6):
        u, v0 = (top * rng.uniform(-1.0, 1.0, (48, 3)) for _ in range(2))
        exact = check._hold_all(p, mask, u, v0).min(axis=1)
        assert (lower <= exact + 1e-9).all()
    assert (lower >= MARGIN).any() and (lower < MARGIN).any()


def test_the_pass_tests_hull_is_the_largest_component_of_command_and_velocity():
    u = np.array([[0.5, -0.2, 1.0], [-1.0, 0.0, 0.0]])
    v0 = np.array([[-0.7, 0.1, -0.5], [0.0, 0.3, -2.0]])
    np.testing.assert_array_equal(hull_top([u, v0]), [[0.7, 0.2, 1.0], [1.0, 0.3, 2.0]])


@wp.kernel
def _screen_kernel(
    alpha: wp.array(dtype=float),
    count: wp.array(dtype=float),
    r0: wp.array(dtype=float),
    top: wp.array(dtype=wp.vec3),
    sp: SK.ScreenParams,
    v: VK.VesselParams,
    lower: wp.array(dtype=float),
    keep2: wp.array(dtype=float),
):
    i = wp.tid()
    lower[i] = SK.screen_lower(alpha[i], count[i], top[i], sp, v)
    keep2[i] = SK.keep_radius_sq(alpha[i], r0[i], top[i], sp, v)


CASES = [(1, "mean", 0.0), (2, "sum", 0.0), (1, "sum", 0.8), (3, "mean", 0.4)]


@pytest.mark.parametrize("device", warp_devices())
@pytest.mark.parametrize(("order", "softmin", "speed"), CASES)
def test_warp_screen_matches_numpy(order, softmin, speed, device):
    rng = np.random.default_rng(5)
    cfg = VesselConfig(order=order, softmin=softmin, obstacle_speed=speed,
                       center_b=(0.1, -0.05, 0.0))  # fmt: skip
    check = _check(cfg, backend="warp", device=device)
    n = 500
    alpha = rng.uniform(0.0, 40.0, n)
    alpha[:3] = (0.0, np.nan, 1e6)
    count = rng.integers(0, 300, n)
    count[:3] = (5, 5, 5)
    top = rng.uniform(0.0, 1.0, (n, 3)) * [1.0, 1.0, 2.0]
    r0 = rng.uniform(0.0, 3.0, n)
    want = screen_lower(alpha, count, top, check.screen)
    keep = keep_radius(alpha, r0, top, check.screen)
    out = [wp.zeros(n, dtype=float, device=device) for _ in range(2)]
    host = [alpha, count, r0]
    wp.launch(_screen_kernel, dim=n, device=device, inputs=[
        *(wp.array(x.astype(np.float32), dtype=float, device=device) for x in host),
        wp.array(top.astype(np.float32), dtype=wp.vec3, device=device),
        SK.screen_params(check.screen), check.barrier.runtime.params, *out])  # fmt: skip
    got = out[0].numpy()
    assert np.isnan(got[1]) and np.isnan(want[1])
    assert np.isinf(got[count == 0]).all() and np.isinf(want[count == 0]).all()
    ok = ~np.isnan(want) & (count > 0)
    np.testing.assert_allclose(got[ok], want[ok], rtol=2e-5, atol=2e-5)
    fine = ~np.isnan(keep)
    np.testing.assert_allclose(out[1].numpy()[fine], keep[fine] ** 2, rtol=1e-4)


@pytest.mark.parametrize("speed", [0.0, 0.5])
def test_device_check_passes_far_clouds_on_the_screen_alone(speed, device):
    """Far clouds: no evaluation, the screen's bound as ``min h`` (the numpy Vessel's
    value), the command kept; near clouds are evaluated as before (on CUDA too)."""
    rng = np.random.default_rng(7)
    cfg = VesselConfig(obstacle_speed=speed)
    far, far_mask = _clouds(rng, 16, 40, 2.5, 4.0)
    near, near_mask = _clouds(rng, 16, 40, 0.45, 1.0)
    pts, mask = np.concatenate((far, near)), np.concatenate((far_mask, near_mask))
    u = np.clip(rng.uniform(-1.0, 1.0, (32, 3)) * [1.0, 1.0, 2.0], *BOX).astype(np.float32)
    v0 = np.clip(u + rng.normal(0.0, 0.2, u.shape), *BOX).astype(np.float32)
    host = _check(cfg)
    res = Vessel.from_config(cfg, "numpy").batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    want = host.secure(pts, u, h0, v0, mask, grad)
    check = DeviceHoldCheck(_check(cfg, backend="warp", device=device))
    dev = "cpu" if device == "cpu" else "cuda"
    args = [torch.as_tensor(a, device=dev) for a in (pts, u, h0, v0, mask, grad)]
    check.secure(*args)  # builds its buffers
    with forbid_host_sync():
        got = check.secure(*args)
    evals, status = got.evaluations.cpu().numpy(), got.status.cpu().numpy()
    h, gu = got.h_hold_min.cpu().numpy(), got.u.cpu().numpy()
    assert (evals[:16] == 0).all() and (evals[16:] > 0).all()
    assert (np.asarray(HOLD_STATUSES)[status[:16]] == "pass").all()
    np.testing.assert_array_equal(gu[:16], u[:16])
    np.testing.assert_allclose(h[:16], want.h_hold_min[:16], rtol=1e-5)
    exact = host.hold_h(pts, u, v0, mask).min(axis=1)
    assert (h[:16] >= MARGIN).all() and (h[:16] <= exact[:16] + 1e-6).all()
    np.testing.assert_allclose(h[16:][evals[16:] == 1], exact[16:][evals[16:] == 1], atol=1e-4)


@pytest.mark.parametrize("speed", [0.0, 0.5])
def test_the_vessels_critical_point_spares_the_screens_pass_and_changes_nothing(speed, device):
    """``critical=(h_min, index, n_points)`` of the Warp Vessel's result: the same
    statuses, evaluations and commands as the screen's own pass (near and far clouds,
    a masked-out and an empty one); bad ``critical`` is refused, naming it."""
    rng = np.random.default_rng(11)
    cfg = VesselConfig(obstacle_speed=speed)
    far, far_mask = _clouds(rng, 12, 48, 2.5, 4.0)
    near, near_mask = _clouds(rng, 12, 48, 0.45, 1.2)
    pts, mask = np.concatenate((far, near)), np.concatenate((far_mask, near_mask))
    mask[0] = False
    u = np.clip(rng.uniform(-1.0, 1.0, (24, 3)) * [1.0, 1.0, 2.0], *BOX).astype(np.float32)
    check = DeviceHoldCheck(_check(cfg, backend="warp", device=device))
    res = check.hold.barrier.batch(pts, mask)
    dev = "cpu" if device == "cpu" else "cuda"
    crit = tuple(torch.as_tensor(np.asarray(x), device=dev)
                 for x in (res.h_min, res.index, res.n_points))  # fmt: skip
    h0, grad = np.asarray(res.h, np.float32), np.asarray(res.grad, np.float32)
    args = [torch.as_tensor(a, device=dev) for a in (pts, u, h0, u, mask, grad)]
    own = check.secure(*args)
    given = check.secure(*args, critical=crit)
    assert torch.equal(own.status, given.status)
    assert torch.equal(own.evaluations, given.evaluations)
    assert (own.evaluations == 0).any() and (own.evaluations > 0).any()
    torch.testing.assert_close(given.u, own.u, rtol=0, atol=1e-6)
    torch.testing.assert_close(given.h_hold_min, own.h_hold_min, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="critical"):
        check.secure(*args, critical=crit[:2])
    with pytest.raises(TypeError, match="critical index"):
        check.secure(*args, critical=(crit[0], crit[1].float(), crit[2]))
    with pytest.raises(ValueError, match="critical n_points"):
        check.secure(*args, critical=(crit[0], crit[1], crit[2][:3]))


@pytest.mark.parametrize(("field", "value", "match"), [
    ("dt", 0.0, "dt"), ("delta", -1.0, "delta"), ("semi_axes", (0.5, 0.0, 0.2), "semi_axes"),
    ("order", 1.5, "order"), ("softmin", "max", "softmin"), ("center_xy", np.nan, "center_xy"),
    ("reach", -0.1, "reach")])  # fmt: skip
def test_screen_constants_are_validated(field, value, match):
    kw = dict(dt=0.1, semi_axes=(0.5, 0.3, 0.2), center_xy=0.0, order=1, beta=1.5,
              delta=1e-3, softmin="mean", reach=0.0)  # fmt: skip
    Screen(**kw)
    with pytest.raises(ValueError, match=match):
        Screen(**{**kw, field: value})
