"""The device path makes no host round trip: the guard, and the whole filtered stack.

``Go2NavVecEnv(rng="device")`` + ``MarinerSubgoalVec(backend="warp")`` +
``VesselSafetyFilterVec(backend="warp")``, kinematic and legged bodies, both autoreset
modes, driven at full speed into obstacles: every step runs under
:func:`~pcbf_gym.utils.host_sync.forbid_host_sync`, which raises on any conversion of a
tensor to a host value (on the CPU they are free views, so nothing else would notice),
and the run must exercise the bounded QP's clipping, the fallback, the hold check's
tightening and Mariner's replanning.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp
from conftest import cuda_only

from pcbf_gym.utils.host_sync import HostSyncError, forbid_host_sync
from pcbf_gym.vector import Go2NavVecEnv
from pcbf_gym.wrappers import MarinerSubgoalVec, VesselSafetyFilterVec

CLOUD = {"cloud_source": "obs", "cloud_key": "points"}


@pytest.mark.parametrize(
    "call",
    [
        lambda t: bool(t[0]),
        lambda t: t[0].item(),
        lambda t: t.tolist(),
        lambda t: np.asarray(t),
        lambda t: t.numpy(),
        lambda t: t.cpu(),
        lambda t: t.to("cpu"),
        lambda t: float(t[0]),
        lambda t: int(t[0]),
        lambda t: [1, 2][t[0].long()],
        lambda t: t[t > 0],
        lambda t: t.__setitem__(t > 0, 0.0),
        lambda t: torch.nonzero(t),
        lambda t: torch.where(t > 0),
        lambda t: torch.as_tensor(np.ones(3)),
        lambda t: torch.tensor([1.0]),
        lambda t: torch.from_numpy(np.ones(3)),
        lambda t: t.new_tensor([1.0]),
        lambda t: wp.zeros(3).numpy(),
        lambda t: wp.zeros(3).assign(np.ones(3)),
        lambda t: wp.synchronize(),
    ],
)
def test_guard_raises_on_each_host_round_trip(call):
    t = torch.ones(4)
    with pytest.raises(HostSyncError), forbid_host_sync():
        call(t)


def test_guard_allows_device_work_and_restores_everything():
    t = torch.ones(4)
    with forbid_host_sync():
        torch.where(t > 0, t, 0.0).sum()
        t.to(torch.float64).masked_fill(t > 0, 2.0)
        torch.as_tensor(t)
        t[torch.arange(2)] * 2.0
        wp.from_torch(t)
        torch.zeros(3)
    assert bool(t[0]) and t.cpu().numpy().shape == (4,)
    assert torch.from_numpy(np.ones(2)).shape == (2,)
    wp.zeros(2).assign(np.ones(2))


def _stack(body: str, mode: str, n: int = 8) -> VesselSafetyFilterVec:
    kw = {"physics": "warp", "max_episode_steps": 8} if body == "legged" else {
        "max_episode_steps": 20}  # fmt: skip
    env = Go2NavVecEnv(n, rng="device", body=body, autoreset_mode=mode,
                       world={"id_range": (0, 12)}, lidar={"n_rays": 256},
                       observation={"mode": "cloud"}, **kw)  # fmt: skip
    env = MarinerSubgoalVec(env, backend="warp", **CLOUD)
    return VesselSafetyFilterVec(env, backend="warp", **CLOUD)


def _kamikaze(obs: dict, t: int) -> torch.Tensor:
    """Full speed at each robot's nearest point while spinning at 2 rad/s (device ops).

    Every 7th step the speed is 1.6 m/s, beyond the box (the QP clips); at step 3 env 2's
    command is NaN (the filter stops it and flags the fallback).
    """
    p, m = obs["points"][..., :2], obs["mask"].bool()
    r = torch.where(m, p.norm(dim=-1), float("inf"))
    near = p[torch.arange(len(p)), r.argmin(dim=1)]
    ahead = torch.zeros_like(near)
    ahead[:, 0] = 1.0
    d = torch.where(torch.isfinite(r.min(dim=1).values)[:, None],
                    near / near.norm(dim=1, keepdim=True).clamp_min(1e-6), ahead)  # fmt: skip
    a = torch.cat((d * (1.6 if t % 7 == 0 else 1.0), torch.full_like(d[:, :1], 2.0)), 1)
    if t == 3:
        a[2, 1] = float("nan")
    return a


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize("body", ["kinematic", "legged"])
def test_filtered_mariner_stack_step_makes_no_host_round_trip(body, mode):
    steps = 40 if body == "kinematic" else 10
    env = _stack(body, mode)
    obs, _ = env.reset(seed=0)
    assert env.on_device
    # the first step builds the kernels' buffers and their cached torch views (on the
    # CPU, Warp makes those through numpy): later steps reuse them
    obs, *_ = env.step(torch.zeros((env.num_envs, 3)))
    seen = {"intervened": 0, "clipped": 0, "fallback": 0, "tightened": 0, "replanned": 0,
            "autoreset": 0, "contacts": 0}  # fmt: skip
    for t in range(steps):
        a = _kamikaze(obs, t)
        with forbid_host_sync():
            obs, _, term, trunc, info = env.step(a)
        s, m = info["safety"], info["mariner"]
        seen["intervened"] += int(s["intervened"].sum())
        seen["clipped"] += int((s["u_ref"][:, :2].abs() > 1.0).any(dim=1).sum())
        seen["fallback"] += int(s["fallback"].sum())
        seen["tightened"] += int((s["hold_status"] == 1).sum())
        seen["replanned"] += int(m["updated"].sum())
        seen["autoreset"] += int((term | trunc).sum())
        seen["contacts"] += int(info["collision"].sum())
        assert bool((s["u_safe"].abs() <= torch.tensor([1.0, 1.0, 2.0]) + 1e-6).all())
        assert bool(torch.isfinite(s["u_safe"]).all())
    assert seen["contacts"] == 0, seen
    assert seen["intervened"] > 0 and seen["clipped"] > 0 and seen["fallback"] > 0, seen
    assert seen["replanned"] > env.num_envs and seen["autoreset"] > 0, seen
    if body == "kinematic":
        assert seen["tightened"] > 0, seen


def test_strict_mode_raises_on_bad_actions():
    env = _stack("kinematic", "NextStep", n=2)
    strict = VesselSafetyFilterVec(env.env, backend="warp", strict=True, **CLOUD)
    strict.reset(seed=0)
    with pytest.raises(ValueError, match=r"finite; envs \[1\] are not"):
        strict.step(torch.tensor([[0.5, 0.0, 0.0], [float("nan"), 0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"envs \[0\] lie outside the action box"):
        strict.step(torch.tensor([[1.5, 0.0, 0.0], [0.5, 0.0, 0.0]]))


@cuda_only
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_cuda_stack_step_has_no_sync_and_matches_the_cpu(mode):
    """On CUDA the guard also runs torch's sync debug mode; the CPU stack agrees."""
    stacks = {}
    for dev in ("cpu", "cuda"):
        env = Go2NavVecEnv(8, rng="device", device=dev, autoreset_mode=mode,
                           max_episode_steps=20, world={"id_range": (0, 12)},
                           lidar={"n_rays": 256}, observation={"mode": "cloud"})  # fmt: skip
        stacks[dev] = VesselSafetyFilterVec(MarinerSubgoalVec(env, backend="warp", **CLOUD),
                                            backend="warp", **CLOUD)  # fmt: skip
    obs = {dev: env.reset(seed=0)[0] for dev, env in stacks.items()}
    obs = {dev: env.step(torch.zeros((8, 3), device=dev))[0] for dev, env in stacks.items()}
    worst = 0.0
    for t in range(30):
        a = _kamikaze({k: v.cpu() for k, v in obs["cpu"].items()}, t)
        out_c = stacks["cpu"].step(a)
        a_gpu = a.cuda()  # the copy to the device is the test's, outside the guard
        with forbid_host_sync():
            out_g = stacks["cuda"].step(a_gpu)
        obs = {"cpu": out_c[0], "cuda": out_g[0]}
        du = out_g[4]["safety"]["u_safe"].cpu() - out_c[4]["safety"]["u_safe"]
        worst = max(worst, float(du.abs().max()))
        assert not bool(out_g[4]["collision"].any())
    assert worst < 1e-3


@cuda_only
def test_cuda_captured_step_replays_the_eager_step():
    """CapturedStep: the graph's replay gives the eager stack's outputs, step by step."""
    from pcbf_gym.vector.capture import CapturedStep

    def make() -> VesselSafetyFilterVec:
        env = Go2NavVecEnv(16, rng="device", device="cuda", max_episode_steps=15,
                           world={"id_range": (0, 12)}, lidar={"n_rays": 256},
                           observation={"mode": "cloud"})  # fmt: skip
        return VesselSafetyFilterVec(MarinerSubgoalVec(env, backend="warp", **CLOUD),
                                     backend="warp", **CLOUD)  # fmt: skip

    eager, graphed = make(), make()
    zero = torch.zeros((16, 3), device="cuda")
    for env in (eager, graphed):
        env.reset(seed=0)
    captured = CapturedStep(graphed, zero, warmup=3)
    for _ in range(3):  # the capture's warm-up steps, on the eager stack too
        obs, *_ = eager.step(zero)
    for t in range(40):
        a = _kamikaze(obs, t)
        obs, rew, term, trunc, info = eager.step(a)
        g_obs, g_rew, g_term, g_trunc, g_info = captured.step(a)
        for k in obs:
            torch.testing.assert_close(g_obs[k], obs[k], atol=1e-4, rtol=0)
        torch.testing.assert_close(g_rew, rew, atol=1e-4, rtol=0)
        assert torch.equal(g_term, term) and torch.equal(g_trunc, trunc)
        torch.testing.assert_close(g_info["safety"]["u_safe"], info["safety"]["u_safe"],
                                   atol=1e-4, rtol=0)  # fmt: skip


def _tensor_state(*objects) -> dict[tuple[int, str], int]:
    """``(object, attribute[index]) -> data_ptr`` of the tensors ``objects`` hold (directly
    or in a tuple)."""
    out = {}
    for i, o in enumerate(objects):
        for k, v in vars(o).items():
            items = v if isinstance(v, tuple) else (v,)
            for j, t in enumerate(items):
                if isinstance(t, torch.Tensor):
                    out[(i, f"{k}[{j}]")] = t.data_ptr()
    return out


def test_step_state_is_updated_in_place():
    """No tensor the step keeps is rebound: what a captured CUDA graph reads at its
    recorded addresses stays this step's state (the bug class that a graph replays
    silently wrong: a filter reading the cloud of the step it was recorded on)."""
    env = _stack("kinematic", "NextStep")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(torch.zeros((env.num_envs, 3)))
    base = env.unwrapped
    mariner = env.env._on_device
    parts = (base, base._draws, base.worlds, base.lidar, env, env._device_step,
             env._device_step.watchdog, mariner, mariner.plan)  # fmt: skip
    before = _tensor_state(*parts)
    assert len(before) > 30
    for t in range(6):
        obs, *_ = env.step(_kamikaze(obs, t))
    after = _tensor_state(*parts)
    moved = sorted(k for k, p in before.items() if after.get(k) != p)
    assert not moved, [f"{type(parts[i]).__name__}.{name}" for i, name in moved]
