"""The filter's device path: clouds of a device-batched env never leave its device.

``VesselSafetyFilterVec(backend="warp")`` on torch clouds keeps them on the env's device:
the fused Vessel + QP kernel reads them there, the inter-sample pass test runs there
(:class:`~pcbf_gym.cbf.intersample_warp.DeviceHoldCheck`), and only failing envs'
clouds are copied to the host. On the CPU device the same code runs, so these tests
check it against the host path.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pcbf_gym.cbf import Vessel
from pcbf_gym.cbf.intersample import HOLD_STATUSES, HoldCheck
from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck
from pcbf_gym.cbf.vessel import VesselConfig
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.vector import Go2NavVecEnv
from pcbf_gym.wrappers import VesselSafetyFilterVec

BOX = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))


def _clouds(b: int = 48, n: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.4, 1.4, (b, n, 3)).astype(np.float32)
    pts[..., 2] = rng.uniform(-0.2, 0.3, (b, n))
    mask = rng.random((b, n)) > 0.2
    mask[3] = False  # an empty cloud
    return pts, mask


def _hold(softmin: str = "mean", tau: float = 0.0) -> HoldCheck:
    vessel = Vessel.from_config(VesselConfig(softmin=softmin), "warp", "cpu")
    return HoldCheck(vessel, 0.1, 10, tau, 0.05, 5, *BOX)


@pytest.mark.parametrize("softmin", ["mean", "sum"])
def test_device_hold_h_matches_host(softmin):
    """The kernel's h at every sub-time equals HoldCheck.hold_h (float32), both softmins."""
    hold = _hold(softmin)
    pts, mask = _clouds()
    u = np.random.default_rng(1).uniform(-1.0, 1.0, (len(pts), 3))
    host = hold.hold_h(pts, u, None, mask)
    dev = DeviceHoldCheck(hold).hold_h(torch.as_tensor(pts), u, None, torch.as_tensor(mask))
    assert dev.shape == (len(pts), 10)
    assert np.array_equal(np.isinf(host), np.isinf(dev)) and np.isinf(dev[3]).all()
    fin = np.isfinite(host)
    np.testing.assert_allclose(dev[fin], host[fin], atol=2e-5)
    unmasked = DeviceHoldCheck(hold).hold_h(pts, u)  # numpy in, no mask
    np.testing.assert_allclose(unmasked, hold.hold_h(pts, u), atol=2e-5)


@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_device_secure_matches_host(tau):
    """secure(): the same statuses and commands as HoldCheck.secure, with and without lag."""
    hold = _hold(tau=tau)
    pts, mask = _clouds(seed=2)
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.0, 1.0, (len(pts), 3))
    v0 = rng.uniform(-0.5, 0.5, (len(pts), 3))
    res = hold.barrier.batch(pts, mask)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    want = hold.secure(pts, u, h0, v0, mask, grad)
    got = DeviceHoldCheck(hold).secure(torch.as_tensor(pts), u, h0, v0, torch.as_tensor(mask), grad)
    assert {"pass", "tightened"} <= set(want.status)
    np.testing.assert_array_equal(got.status, want.status)
    np.testing.assert_allclose(got.u, want.u, atol=1e-5)
    np.testing.assert_allclose(got.h_hold_min, want.h_hold_min, atol=2e-5)


def test_device_hold_rejects_bad_input():
    numpy_vessel = Vessel.from_config(VesselConfig(), "numpy")
    with pytest.raises(TypeError, match="Warp Vessel"):
        DeviceHoldCheck(HoldCheck(numpy_vessel, 0.1))
    pts, _ = _clouds(4, 10)
    with pytest.raises(ValueError, match="commands"):
        DeviceHoldCheck(_hold()).hold_h(pts, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        DeviceHoldCheck(_hold()).hold_h(pts[..., :2], np.zeros((4, 3)))


def test_shorten_rays_torch_matches_numpy():
    pts, _ = _clouds(4, 50)
    pts[0, 0] = np.nan
    pts[1, 1] = (0.1, 0.0, 0.21)  # within the margin of the origin
    origin = (0.1, 0.0, 0.2)
    out = shorten_rays(torch.as_tensor(pts), origin, 0.06)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32
    want = shorten_rays(pts, origin, 0.06)
    np.testing.assert_allclose(out.numpy(), want, atol=1e-6)
    assert np.array_equal(np.isnan(out.numpy()), np.isnan(want))
    same = torch.as_tensor(pts)
    assert shorten_rays(same, origin, 0.0) is same


class _HostClouds(Go2NavVecEnv):
    """The env with its clouds as host numpy arrays: the filter's host path, to compare."""

    @staticmethod
    def _host(info):
        info = dict(info)
        info["points_b"] = info["points_b"].numpy()
        info["points_b_mask"] = info["points_b_mask"].numpy()
        return info

    def reset(self, **kw):
        obs, info = super().reset(**kw)
        return obs, self._host(info)

    def step(self, actions):
        *out, info = super().step(actions)
        return (*out, self._host(info))


@pytest.mark.parametrize("lag", [0.0, 0.05])
def test_filter_device_path_matches_host_path(lag):
    """The Warp filter on the env's torch clouds (the device path) against the same filter
    on host copies of the same clouds (the host path), step by step on one trajectory,
    driving into the obstacles: 4 envs x 80 steps, zero contacts.

    Where the QP's command passes its hold both paths agree to float32 rounding; where it
    is tightened the device's float32 Illinois steps may land on the other side of the
    bound than the host's float64 ones, and the two tightened commands then differ.
    """
    kw = {"max_episode_steps": 80, "lidar": {"n_rays": 256}, "robot": {"tau": lag}}
    env = Go2NavVecEnv(4, **kw)
    dev = VesselSafetyFilterVec(env, backend="warp", cloud_source="info", timing=False)
    host = VesselSafetyFilterVec(_HostClouds(4, **kw), backend="warp", cloud_source="info",
                                 timing=False)  # fmt: skip
    obs, info = env.reset(seed=7)
    dev._observe(obs, info, reset=True)
    host._observe(obs, _HostClouds._host(info), reset=True)
    assert dev.on_device and isinstance(dev.cloud[0], torch.Tensor)
    assert not host.on_device and isinstance(host.cloud[0], np.ndarray)
    a = np.tile(np.float32([1.0, 0.0, 0.0]), (4, 1))
    same = total = 0
    statuses = set()
    for _ in range(80):
        u_dev, u_host = dev.actions(a), host.actions(a)
        d, h = dev._last, host._last
        names = np.asarray(HOLD_STATUSES)[d["hold_status"].numpy()]
        agree = names == h["hold_status"]
        same, total = same + int(agree.sum()), total + len(agree)
        passed = agree & (names == "pass")
        np.testing.assert_allclose(u_dev.numpy()[passed], u_host[passed], atol=1e-4)
        np.testing.assert_allclose(d["h"].numpy(), h["h"], atol=1e-4)
        statuses |= set(names)
        obs, _, _, _, info = env.step(u_dev)
        dev._observe(obs, info)
        host._observe(obs, _HostClouds._host(info))
        assert not bool(info["collision"].any())
    assert "pass" in statuses and "tightened" in statuses
    assert same >= 0.95 * total, (same, total)


def test_batched_device_filter_equals_single_env_filters():
    """Go2NavVecEnv + VesselSafetyFilterVec (Warp, clouds on the device) gives each env
    the commands of VesselSafetyFilter (Warp) on the single env seeded s + i, under
    bound-hugging random actions (3 envs x 40 steps, until the first episode ends)."""
    import gymnasium as gym

    from pcbf_gym.wrappers import SafetyFilterConfig, VesselSafetyFilter

    kw = {"lidar": {"n_rays": 256}}
    vec = VesselSafetyFilterVec(Go2NavVecEnv(3, **kw), backend="warp", timing=False)

    def single() -> VesselSafetyFilter:
        env = gym.make("pcbf_gym/Go2Nav-v0", **kw)
        vessel = Vessel.from_config(SafetyFilterConfig().vessel_for(env), "warp", "cpu")
        return VesselSafetyFilter(env, barrier=vessel, timing=False)

    singles = [single() for _ in range(3)]
    vec.reset(seed=5)
    for i, env in enumerate(singles):
        env.reset(seed=5 + i)
    rng = np.random.default_rng(2)
    low, high = vec.single_action_space.low, vec.single_action_space.high
    intervened = 0
    for _ in range(40):
        acts = np.where(rng.random((3, 3)) < 0.5, low, high).astype(np.float32)
        _, _, term, trunc, info = vec.step(acts)
        for i, env in enumerate(singles):
            _, _, t, tr, si = env.step(acts[i])
            np.testing.assert_allclose(info["safety"]["u_safe"][i], si["safety"]["u_safe"],
                                       atol=1e-4)  # fmt: skip
            assert HOLD_STATUSES[info["safety"]["hold_status"][i]] == si["safety"]["hold_status"]
            assert bool(term[i]) == t and bool(trunc[i]) == tr
        intervened += int(info["safety"]["intervened"].sum())
        assert not bool(info["collision"].any())
        if bool((term | trunc).any()):
            break
    assert intervened > 0
