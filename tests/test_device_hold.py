"""The hold check's device path: ``DeviceHoldCheck.secure`` on torch tensors.

The whole of ``HoldCheck.secure`` (pass test, push, retreat, escapes, keep-u, fallback)
runs in one kernel on the Vessel's device; these tests compare it with the host
``HoldCheck`` on scenes that drive at walls, so that every path happens, and check that
it never reads a value back to the host.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

from pcbf_gym.cbf import Vessel
from pcbf_gym.cbf.intersample import ESCAPE_STEPS, HOLD_STATUSES, HoldCheck
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck, DeviceHoldResult
from pcbf_gym.cbf.vessel import VesselConfig
from pcbf_gym.robots import kinematic
from pcbf_gym.robots import kinematic_kernels as KK
from pcbf_gym.utils.host_sync import HostSyncError, forbid_host_sync

ROOT = Path(__file__).resolve().parents[1]
BOX = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))
STEPS, MARGIN = 5, 0.05
PROJECTION, W = 4, (1.0, 1.1, 1.2)  # the defaults: IntersampleConfig's, the CBF-QP's W
#: Where the host's and the device's ``min h`` both lie farther than this from the
#: bound (a few float32 roundings of h), their Illinois steps went the same way.
AWAY = 1e-6


def _scene(b: int = 64, n: int = 48, seed: int = 0):
    """Walls at ``h`` in [-0.2, 0.8] around ``b`` robots, commands driving at them.

    Returns ``(points (b, n, 3) float32, mask (b, n), u (b, 3), v0 (b, 3))``; a third
    of the robots already move at the wall at full speed, whatever their command.
    """
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-np.pi, np.pi, b)
    ahead = np.stack((np.cos(phi), np.sin(phi)), 1)
    side = np.stack((-np.sin(phi), np.cos(phi)), 1)
    a, b_axis = VesselConfig().semi_axes[:2]
    radius = 1.0 / np.sqrt(np.cos(phi) ** 2 / a**2 + np.sin(phi) ** 2 / b_axis**2)
    dist = radius * np.sqrt(VesselConfig().beta + rng.uniform(0.1, 0.8, b))
    along = rng.uniform(-0.5, 0.5, (b, n, 1))
    xy = ahead[:, None] * dist[:, None, None] + side[:, None] * along
    pts = np.concatenate((xy, rng.uniform(-0.1, 0.1, (b, n, 1))), 2).astype(np.float32)
    mask = rng.random((b, n)) > 0.1
    speed = rng.uniform(0.2, 1.0, (b, 1))
    u = np.concatenate((ahead * speed + rng.normal(0, 0.2, (b, 2)), rng.uniform(-2, 2, (b, 1))), 1)
    u = np.clip(u, *BOX)
    v0 = np.clip(u + rng.normal(0, 0.3, (b, 3)), *BOX)
    rushing = rng.random(b) < 0.3
    v0[rushing, :2] = ahead[rushing]
    u[rushing] = rng.uniform(-1.0, 1.0, (int(rushing.sum()), 3))
    return pts, mask, u, v0


def _holds(tau: float, projection: int = PROJECTION) -> tuple[HoldCheck, HoldCheck]:
    """The same check on a Warp Vessel (what the device runs) and on a numpy one."""
    warp_v = Vessel.from_config(VesselConfig(), "warp", "cpu")
    numpy_v = Vessel.from_config(VesselConfig(), "numpy")
    return tuple(HoldCheck(v, 0.1, 10, tau, MARGIN, STEPS, *BOX, projection, weights=W)
                 for v in (warp_v, numpy_v))  # fmt: skip


def _torch(*arrays):
    return [None if a is None else torch.as_tensor(a) for a in arrays]


def _names(status: torch.Tensor) -> np.ndarray:
    return np.asarray(HOLD_STATUSES)[status.numpy()]


def _escaped(hold: HoldCheck, pts, mask, v0, grad) -> np.ndarray:
    """Where the retreat's best base is an escape, not the stop command (host's argmax)."""
    stop = hold.stop_command(v0)
    unit = grad / np.linalg.norm(grad, axis=1, keepdims=True)
    cands = [stop] + [np.clip(stop + s * unit, *BOX) for s in ESCAPE_STEPS]
    h = np.stack([hold.hold_h(pts, c, v0, mask).min(1) for c in cands], 1)
    return h.argmax(1) > 0


@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_hold_pose_matches_hold_poses(tau):
    """kinematic_kernels.hold_pose at every sub-time == kinematic.hold_poses (float32),
    with large and tiny yaw rates (the sinc series), with and without lag."""
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (64, 3)) * [1.0, 1.0, 3.0]
    u[:8, 2] = rng.uniform(-1e-4, 1e-4, 8) / 0.1  # wz dt below SINC_SERIES_BELOW
    v0 = rng.uniform(-1.0, 1.0, (64, 3))
    dt, n = 0.1, 10
    motion = KK.HoldMotion()
    motion.sub_dt, motion.n, motion.lag = dt / n, n, int(tau > 0)
    motion.decay, motion.mean_gain = kinematic.lag_gains(dt / n, tau)

    @wp.kernel
    def poses_kernel(
        u: wp.array(dtype=wp.vec3),
        v0: wp.array(dtype=wp.vec3),
        m: KK.HoldMotion,
        out: wp.array2d(dtype=wp.vec3),
    ):
        b, k = wp.tid()
        out[b, k] = KK.hold_pose(u[b], v0[b], k + 1, m)

    out = wp.zeros((64, n), dtype=wp.vec3, device="cpu")
    args = [wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu") for x in (u, v0)]
    wp.launch(poses_kernel, dim=(64, n), inputs=[*args, motion, out], device="cpu")
    want = kinematic.hold_poses(u, dt, n, v0, tau)
    np.testing.assert_allclose(out.numpy(), want, atol=2e-6)


def test_arc_end_pose_matches_kinematic():
    """kinematic_kernels.arc_end_pose == kinematic.arc_end_pose from any start pose."""
    rng = np.random.default_rng(1)
    poses, vels = rng.uniform(-2.0, 2.0, (32, 3)), rng.uniform(-1.0, 1.0, (32, 3))
    vels[:4, 2] = 1e-6

    @wp.kernel
    def arc_kernel(
        p: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)
    ):
        i = wp.tid()
        out[i] = KK.arc_end_pose(p[i], v[i], 0.3)

    out = wp.zeros(32, dtype=wp.vec3, device="cpu")
    args = [wp.array(x.astype(np.float32), dtype=wp.vec3, device="cpu") for x in (poses, vels)]
    wp.launch(arc_kernel, dim=32, inputs=[*args, out], device="cpu")
    want = [kinematic.arc_end_pose(*p, *v, 0.3) for p, v in zip(poses, vels, strict=True)]
    np.testing.assert_allclose(out.numpy(), np.array(want), atol=2e-6)


def _agree(got: np.ndarray, want: np.ndarray, tol: float, projection: int) -> None:
    """Equal within ``tol`` (bisection), or for 90 % of the envs and within 5e-2 for all
    (projection: float32 forward differences may pick another worst sub-time, whose row
    leads elsewhere on the same boundary)."""
    if not projection:
        np.testing.assert_allclose(got, want, atol=tol)
        return
    d = np.abs(got - want).reshape(len(got), -1).max(1)
    assert (d < tol).mean() > 0.9 and d.max() < 5e-2, (np.sort(d)[-5:], len(d))


@pytest.mark.parametrize("projection", [PROJECTION, 0], ids=["projection", "bisection"])
@pytest.mark.parametrize("use_grad", [True, False], ids=["grad", "no-grad"])
@pytest.mark.parametrize("tau", [0.0, 0.05], ids=["no-lag", "lag"])
def test_device_secure_matches_host(tau, use_grad, projection):
    """secure() on torch == HoldCheck.secure on the Warp Vessel (statuses everywhere,
    commands within 1e-4 away from the bound, 1e-3 after a projection: float32 forward
    differences), == the numpy Vessel's where the hold does not start on its bound; the
    projection, the push, the retreat, the escapes, keep-u and the fallback all happen;
    the evaluations follow the fixed sequence."""
    hold, host_numpy = _holds(tau, projection)
    tol = 1e-3 if projection else 1e-4
    pts, mask, u, v0 = _scene()
    res = hold.barrier.batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    g = grad if use_grad else None
    got = DeviceHoldCheck(hold).secure(*_torch(pts, u, h0, v0, mask, g))
    assert isinstance(got, DeviceHoldResult)
    assert (got.u.dtype, got.h_hold_min.dtype) == (torch.float32, torch.float32)
    assert (got.status.dtype, got.evaluations.dtype) == (torch.int8, torch.int32)
    status, gu, gh = _names(got.status), got.u.numpy(), got.h_hold_min.numpy()
    evals, bound = got.evaluations.numpy(), np.minimum(h0, MARGIN)

    want = hold.secure(pts, u, h0, v0, mask, g)  # the Warp Vessel's: never screened
    np.testing.assert_array_equal(status, want.status)
    screened = evals == 0  # passed on the screen's bound, which the exact value clears
    assert screened.any() and (status[screened] == "pass").all()
    assert (gh[screened] >= bound[screened]).all()
    assert (gh[screened] <= want.h_hold_min[screened] + 1e-5).all()
    np.testing.assert_array_equal(gu[screened], u.astype(np.float32)[screened])
    away = (np.abs(want.h_hold_min - bound) > AWAY) & (np.abs(gh - bound) > AWAY) & ~screened
    _agree(gu[away], want.u[away], tol, projection)
    # elsewhere a step landed within rounding of the bound and went the other way
    # (over 8 seeds x 4 cases: 97 % of envs within 1e-4, the worst 1.9e-2)
    du = np.abs(gu - want.u).max(1)
    assert (du < tol).mean() > 0.9 and du.max() < 5e-2
    h_tol = 5e-5 if projection else 2e-5  # projected commands turn and drive faster
    _agree(gh[away], want.h_hold_min[away], h_tol, projection)
    # the device's min h is the exact one of the command it returns (a bound if screened)
    exact = hold.hold_h(pts, gu, v0, mask).min(1)
    np.testing.assert_allclose(gh[~screened], exact[~screened], atol=h_tol)

    # the numpy Vessel (float64, screened too): where h0 > margin the bound is the margin
    ref = host_numpy.secure(pts, u, h0, v0, mask, g)
    clear = h0 > MARGIN + 0.01
    np.testing.assert_array_equal(status[clear], ref.status[clear])
    near = clear & (np.abs(ref.h_hold_min - bound) > AWAY) & (np.abs(gh - bound) > AWAY)
    _agree(gu[near], ref.u[near], tol, projection)
    exact = host_numpy.hold_h(pts, gu, v0, mask).min(1)  # a pass's h: the bound if screened
    np.testing.assert_allclose(gh[~screened], exact[~screened], atol=h_tol)
    np.testing.assert_allclose(gh[screened], ref.h_hold_min[screened], rtol=1e-5, atol=1e-5)

    # pass: 0 (screened) or 1; projection: 2 per step (1 .. projection steps), where it
    # passes; then push: far + steps; retreat: stop (+ escapes) + steps, where the base passes
    e, s = len(ESCAPE_STEPS), STEPS
    push, base = 2 + s, (3 + e) if use_grad else 2
    retreat = base + s
    proj = {2 * k for k in range(1, projection + 1)} or {0}
    # a passing projection that clears bound + slack is refined toward u (+ steps)
    projected = {1 + p + r for p in proj for r in (0, s)} if projection else set()
    after = {p + x for p in proj for x in (push, retreat)}
    assert set(evals[status == "pass"]) == {0, 1}
    assert set(evals[status == "tightened"]) <= projected | after
    assert set(evals[status == "fallback"]) <= {p + base for p in proj}
    tightened = status == "tightened"
    assert tightened.any() and (status == "pass").any()
    if projection:
        assert np.isin(evals[tightened], list(projected)).any()
    if use_grad and not projection:
        assert (evals[tightened] == push).any() and (evals[tightened] == retreat).any()
        retreated = tightened & (evals == retreat)
        assert _escaped(hold, pts, mask, v0, grad)[retreated].any()
    if tau > 0:  # without lag the stop command rests on h0 >= bound: it always passes
        fallback = status == "fallback"
        assert fallback.any()
        if not use_grad and not projection:
            assert (np.abs(gu - u).max(1) < 1e-6)[fallback].any()  # keep-u


@pytest.mark.parametrize("projection", [PROJECTION, 0], ids=["projection", "bisection"])
def test_device_secure_without_a_box(projection):
    """No action bounds: nothing is clipped (pushes, escapes and projections leave the
    box), as on the host; a projection without a box may land elsewhere on the boundary
    than the host's (another worst sub-time by rounding), but every tightened command
    is verified over its hold."""
    vessel = Vessel.from_config(VesselConfig(), "warp", "cpu")
    hold = HoldCheck(vessel, 0.1, 10, 0.05, MARGIN, STEPS, projection_steps=projection)
    pts, mask, u, v0 = _scene(seed=7)
    res = vessel.batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    got = DeviceHoldCheck(hold).secure(*_torch(pts, u, h0, v0, mask, grad))
    want = hold.secure(pts, u, h0, v0, mask, grad)
    status = _names(got.status)
    np.testing.assert_array_equal(status, want.status)
    assert (np.abs(want.u) > 1.0).any()  # beyond the box of the other tests
    du = np.abs(got.u.numpy() - want.u).max(1)
    if not projection:
        assert (du < 1e-4).mean() > 0.9 and du.max() < 5e-2
        return
    assert (du < 1e-3).mean() > 0.5
    ok = status != "fallback"
    exact = hold.hold_h(pts, got.u.numpy(), v0, mask).min(1)
    assert (exact[ok] >= np.minimum(h0, MARGIN)[ok] - 1e-5).all()


def test_device_secure_edge_cases():
    """Empty and fully masked clouds pass; a NaN point (every h NaN) falls back to the
    stop command; a NaN command or velocity, which the host rejects, is flagged
    fallback with a finite command (the boxed zero command where nothing else is)."""
    hold, _ = _holds(0.05)
    check = DeviceHoldCheck(hold)
    pts, mask, u, v0 = _scene(8, 16, seed=3)
    h0, grad = np.full(8, 0.3), np.tile([1.0, 0.0, 0.0], (8, 1))
    empty = check.secure(*_torch(pts[:, :0], u, h0, v0, mask[:, :0], None))
    assert (_names(empty.status) == "pass").all() and torch.isinf(empty.h_hold_min).all()
    np.testing.assert_allclose(empty.u.numpy(), u, atol=1e-7)
    none = check.secure(*_torch(pts[:0], u[:0], h0[:0], v0[:0], mask[:0], None))
    assert none.u.shape == (0, 3) and none.status.shape == (0,)

    mask[0] = False  # nothing valid in env 0
    pts[1, 0] = np.nan  # a valid NaN point in env 1
    rest = hold.secure(pts[4:], u[4:], h0[4:], v0[4:], mask[4:], grad[4:])
    u[2] = np.nan  # a NaN command in env 2
    v0[3] = np.nan  # a NaN velocity in env 3: even the stop command is NaN
    got = check.secure(*_torch(pts, u, h0, v0, mask, grad))
    status = _names(got.status)
    assert status[0] == "pass" and torch.isinf(got.h_hold_min[0])
    assert status[1] == status[2] == status[3] == "fallback"
    np.testing.assert_array_equal(status[4:], rest.status)
    np.testing.assert_allclose(got.u.numpy()[4:], rest.u, atol=2e-3)  # float32 projections
    np.testing.assert_allclose(got.u[1].numpy(), hold.stop_command(v0[1:2])[0], atol=1e-6)
    assert torch.isfinite(got.u).all()
    np.testing.assert_allclose(got.u[3].numpy(), 0.0)


def _padded(pts, mask, far: int, seed: int):
    """``pts``/``mask`` with ``far`` valid points 3-6 m away added to every cloud."""
    rng = np.random.default_rng(seed)
    b = len(pts)
    ang, r = rng.uniform(-np.pi, np.pi, (b, far)), rng.uniform(3.0, 6.0, (b, far))
    xyz = np.stack((r * np.cos(ang), r * np.sin(ang), rng.uniform(-0.1, 0.1, (b, far))), 2)
    return (np.concatenate((pts, xyz.astype(np.float32)), 1),
            np.concatenate((mask, np.ones((b, far), bool)), 1))  # fmt: skip


@pytest.mark.parametrize("speed", [0.0, 0.5], ids=["static", "moving"])
def test_device_secure_evaluates_only_the_gathered_near_points(speed, device):
    """Clouds padded with far points (which the gather leaves out but the softmin still
    counts): the statuses and commands of the host's full evaluation (on CUDA too); a
    NaN among the far points is still flagged; a wider cloud at the same B grows the
    scratch."""
    def hold_on(dev: str) -> HoldCheck:
        vessel = Vessel.from_config(VesselConfig(obstacle_speed=speed), "warp", dev)
        return HoldCheck(vessel, 0.1, 10, 0.05, MARGIN, STEPS, *BOX, PROJECTION, weights=W)

    hold, check = hold_on("cpu"), DeviceHoldCheck(hold_on(device))
    dev = "cpu" if device == "cpu" else "cuda"
    pts, mask, u, v0 = _scene(32, 48, seed=8)
    wide, wide_mask = _padded(pts, mask, 400, seed=9)
    for p, m in ((pts, mask), (wide, wide_mask)):  # narrow first: the scratch grows
        res = hold.barrier.batch(p, m)
        h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
        args = [torch.as_tensor(a, device=dev) for a in (p, u, h0, v0, m, grad)]
        got = check.secure(*args)
        want = hold.secure(p, u, h0, v0, m, grad)
        status = _names(got.status.cpu())
        ok = np.abs(want.h_hold_min - np.minimum(h0, MARGIN)) > AWAY
        np.testing.assert_array_equal(status[ok], want.status[ok])
        du = np.abs(got.u.cpu().numpy() - want.u).max(1)[ok]
        assert (du < 1e-3).mean() > 0.9 and du.max() < 5e-2
        assert {"pass", "tightened"} <= set(status)
    buf = check._secure_buffers.get((32, args[0].device))
    assert buf.tensors["near"].shape == (32, 448, 3)
    fresh = DeviceHoldCheck(hold_on(device)).secure(*args)
    torch.testing.assert_close(got.u, fresh.u, rtol=0, atol=0)
    failing = np.flatnonzero(status != "pass")[0]
    args[0][failing, -1, 2] = float("nan")  # beyond every keep radius: only the flag sees it
    nan = check.secure(*args)
    others = torch.as_tensor(np.arange(32) != failing, device=dev)
    assert _names(nan.status.cpu())[failing] == "fallback"
    torch.testing.assert_close(nan.u[others], got.u[others], rtol=0, atol=0)


@pytest.mark.parametrize("substeps", [7, 23])
def test_device_secure_evaluates_holds_of_any_length(substeps):
    """Holds shorter than one pass's chunk of sub-times and spanning several (the last
    one partial): the host's statuses, and a passing command's ``min h`` is the exact
    one, with the first worst sub-time."""
    vessel = Vessel.from_config(VesselConfig(obstacle_speed=0.3), "warp", "cpu")
    hold = HoldCheck(vessel, 0.1, substeps, 0.05, MARGIN, STEPS, *BOX, PROJECTION, weights=W)
    pts, mask, u, v0 = _scene(48, 40, seed=10)
    res = vessel.batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    got = DeviceHoldCheck(hold).secure(*_torch(pts, u, h0, v0, mask, grad))
    want = hold.secure(pts, u, h0, v0, mask, grad)
    status = _names(got.status)
    ok = np.abs(want.h_hold_min - np.minimum(h0, MARGIN)) > AWAY
    np.testing.assert_array_equal(status[ok], want.status[ok])
    assert {"pass", "tightened"} <= set(status)
    passed = (status == "pass") & (got.evaluations.numpy() == 1)
    exact = hold.hold_h(pts, u, v0, mask)
    assert passed.any() and exact.shape[1] == substeps
    np.testing.assert_allclose(got.h_hold_min.numpy()[passed], exact[passed].min(1), atol=2e-5)


def test_device_secure_has_no_host_sync_and_reuses_its_buffers():
    """Under forbid_host_sync: the first call (allocation, recording), later calls and a
    change of clouds (the recorded launch is rebound, not stale); results are fresh."""
    hold, _ = _holds(0.05)
    check = DeviceHoldCheck(hold)
    pts, mask, u, v0 = _scene(16, 32, seed=4)
    res = hold.barrier.batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    args = _torch(pts, u, h0, v0, mask, grad)
    other = torch.as_tensor(_scene(16, 32, seed=5)[0])
    no_grad = (*args[:4], None, None)  # no mask, no gradient: rebound as well
    with forbid_host_sync():
        first = check.secure(*args)
        launch = check._secure_buffers.get((16, torch.device("cpu"))).launch
        moved = check.secure(other, *args[1:])
        bare = check.secure(*no_grad)
        again = check.secure(*args)
        assert check._secure_buffers.get((16, torch.device("cpu"))).launch is launch
    fresh = [DeviceHoldCheck(hold).secure(*a) for a in ((other, *args[1:]), no_grad)]
    for a, b in ((first, again), (moved, fresh[0]), (bare, fresh[1])):
        torch.testing.assert_close(a.u, b.u, rtol=0, atol=0)
        assert torch.equal(a.status, b.status)
    assert not torch.equal(first.u, moved.u)  # first was not overwritten by later calls
    assert not torch.equal(first.evaluations, bare.evaluations)
    with pytest.raises(HostSyncError):  # the guard does catch a read-back
        with forbid_host_sync():
            first.u.numpy()


def test_device_secure_rejects_bad_input_without_syncing():
    hold, _ = _holds(0.0)
    check = DeviceHoldCheck(hold)
    pts, mask, u, v0 = _torch(*_scene(4, 8))
    h0 = torch.zeros(4)
    cases = [
        ((pts.double(), u, h0), TypeError, "points_b must be float32"),
        ((pts[..., :2].contiguous(), u, h0), ValueError, r"\(B, N, 3\)"),
        ((pts.numpy(), u, h0), TypeError, "points_b must be a torch tensor"),
        ((pts, u[:3], h0), ValueError, "commands must have shape"),
        ((pts, u.int(), h0), TypeError, "commands must be a float"),
        ((pts, u, h0.numpy()), TypeError, "h0 must be a torch tensor"),
        ((pts, u, torch.zeros(4, device="meta")), ValueError, "h0 is on meta"),
        ((pts, u, h0, v0[:, :2]), ValueError, "velocity_b must have shape"),
        ((pts, u, h0, None, mask.float()), TypeError, "mask must be a bool"),
        ((pts, u, h0, None, mask[:, :3]), ValueError, "mask must have shape"),
        ((pts, u, h0, None, None, torch.zeros(4, 2)), ValueError, "grad must have shape"),
    ]
    with forbid_host_sync():
        for args, err, match in cases:
            with pytest.raises(err, match=match):
                check.secure(*args)


CPU_BLOCKS = """
import warp as wp
wp.config.enable_cpu_blocks = True
import numpy as np, torch
from test_device_hold import _holds, _scene, _torch
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
hold, _ = _holds(0.05)
pts, mask, u, v0 = _scene(24, 40, seed=6)
res = hold.barrier.batch(pts, mask)
args = _torch(pts, u, np.asarray(res.h, np.float64), v0, mask, np.asarray(res.grad, np.float64))
one = DeviceHoldCheck(hold).secure(*args)
hold.barrier.runtime._block_dim = 8  # the CUDA shape of a block: 8 cooperating threads
check = DeviceHoldCheck(hold)
blocks = check.secure(*args)
assert check._secure_buffers.get((24, torch.device("cpu"))).launch.block_dim == 8
assert torch.equal(one.status, blocks.status), (one.status, blocks.status)
assert torch.equal(one.evaluations, blocks.evaluations)
assert (one.u - blocks.u).abs().max() < 1e-4, (one.u - blocks.u).abs().max()
h = check.hold_h(pts, u, v0, mask)
hold.barrier.runtime._block_dim = 1
assert np.abs(h - DeviceHoldCheck(hold).hold_h(pts, u, v0, mask)).max() < 1e-5
print("ok", sorted(set(one.status.tolist())))
"""


def test_device_secure_with_cooperative_cpu_blocks():
    """Eight threads per block (Warp's CPU fibers): every thread sees the broadcast
    reductions, so the result equals the one-thread block's (the kernel's outputs are
    written by the last thread, which holds no reduction of its own)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    out = subprocess.run([sys.executable, "-c", CPU_BLOCKS], capture_output=True, text=True,
                         timeout=300, env=env, cwd=ROOT)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ok [0, 1, 2]" in out.stdout
