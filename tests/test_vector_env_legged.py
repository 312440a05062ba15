"""The batched env's legged body against the single legged env it batches (CPU, rollout).

Env ``i`` after ``reset(seed=s)`` is ``gym.make(LEGGED)`` after ``reset(seed=s + i)``: the
same world and exactly the same start; under the same actions the poses, velocities and
scans agree to the tolerances below (measured on 4 worlds x 30 steps: pose 3.3e-6,
velocity 2.6e-5, scan points 7.7e-4 m where a ray meets the floor at a grazing angle),
and so do collisions, falls and terminations. The whole difference is MuJoCo's solver
warm start, which ``rollout`` restarts at every policy step while the single env's
``mj_step`` carries it: with the single env's warm start restarted the same way
(:func:`same_warm_start`) both runs are the same to float64 rounding.
"""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
import warp as wp
from conftest import cuda_only, same_step_ends
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from test_vector_env import filtered_contacts

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.envs.config import RewardConfig
from pcbf_gym.robots.go2_model import collision_box_b
from pcbf_gym.robots.legged_control import LeggedControlConfig
from pcbf_gym.robots.legged_policy import LocomotionPolicy, packaged_policy_path, policy_forward
from pcbf_gym.vector import Go2NavVecEnv
from pcbf_gym.vector.legged import upright_bounds

LEGGED = "pcbf_gym/Go2NavLegged-v0"
POSE_ATOL = 2e-5  # m and rad
VEL_ATOL = 2e-4  # m/s and rad/s
SCAN_ATOL = 3e-3  # m: grazing floor hits amplify the pose difference
#: The batched clearance bounds the tilted box by an upright one: never larger than the
#: single env's, smaller by up to this (8 deg of tilt seen under random commands).
CLEARANCE_SLACK = 0.03
#: m and rad: how far the single env's obstacle deflects its robot within the step of first
#: contact (the batched robot walks on into it; the episode ends there).
CONTACT_POSE_ATOL = 0.15


@pytest.fixture
def same_warm_start(monkeypatch):
    """Restart every single env's solver warm start at each policy step, as rollout does."""
    substeps = LeggedControlConfig().substeps
    calls: dict[int, int] = {}  # physics steps since the body's last mj_forward
    step, forward = mujoco.mj_step, mujoco.mj_forward

    def restarted(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        k = calls.get(id(d), 0)
        if k % substeps == 0:
            d.qacc_warmstart[:] = 0.0
        calls[id(d)] = k + 1
        step(m, d)

    def forwarded(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        calls[id(d)] = 0  # the body's reset and the end of every apply
        forward(m, d)

    monkeypatch.setattr(mujoco, "mj_step", restarted)
    monkeypatch.setattr(mujoco, "mj_forward", forwarded)


def make_vec(n: int, **kw) -> Go2NavVecEnv:
    return gym.make_vec(LEGGED, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def actions(
    rng: np.random.Generator,
    goal_b: np.ndarray,
    low: tuple[float, float, float] = (-0.3, -0.3, -1.0),
    high: tuple[float, float, float] = (0.6, 0.3, 1.0),
    speed: float = 0.5,
) -> np.ndarray:
    """Uniform commands in ``[low, high]`` plus ``speed`` m/s towards the goal.

    The defaults stay within what the policy tracks, drifting towards the goal.
    """
    toward = goal_b / np.maximum(np.linalg.norm(goal_b, axis=1, keepdims=True), 1e-9)
    acts = rng.uniform(low, high, (len(goal_b), 3))
    acts[:, :2] += speed * toward
    return acts.astype(np.float32)


#: Nearly straight at the goal at 0.9 m/s: into whatever stands in the way.
forward_actions = functools.partial(actions, low=(-0.1, -0.2, -0.3), high=(0.1, 0.2, 0.3),
                                    speed=0.9)  # fmt: skip


def compare(
    obs_v: dict, info_v: dict, i: int, obs: dict, info: dict, pose_tol: float = POSE_ATOL
) -> None:
    """Env ``i`` of the batch against a single env (``pose_tol`` 0: just reset).

    With a pose tolerance under 1e-6 the scans must agree to 1e-4 m (the kinematic
    body's contract), else to :data:`SCAN_ATOL`. On a step that ends in contact only the
    flags and the pose (to :data:`CONTACT_POSE_ATOL`) are compared: the single env's
    obstacle pushed its robot back from the first touch on, the batched robot walked on.
    """
    scan_tol = 1e-4 if pose_tol < 1e-6 else SCAN_ATOL
    assert info_v["world"][i] == info["world"]
    for key in ("collision", "success", "fall"):
        assert bool(info_v[key][i]) == info[key], key
    got = info_v["pose"][i].numpy()
    err = np.abs(got - info["pose"])
    err[2] = abs(math.remainder(got[2] - info["pose"][2], 2 * math.pi))
    if info["collision"]:
        assert err.max() <= CONTACT_POSE_ATOL, (got, info["pose"])
        return
    assert err.max() <= pose_tol, (got, info["pose"])
    np.testing.assert_allclose(info_v["velocity_b"][i].numpy(), info["velocity_b"], atol=VEL_ATOL)
    gap = info["min_obstacle_distance"] - info_v["min_obstacle_distance"][i].item()
    assert -1e-6 <= gap <= CLEARANCE_SLACK
    mask = info_v["points_b_mask"][i].numpy()
    np.testing.assert_allclose(info_v["points_b"][i].numpy()[mask], info["points_b"],
                               atol=scan_tol)  # fmt: skip
    for key, value in obs.items():
        np.testing.assert_allclose(obs_v[key][i].numpy(), value, atol=scan_tol, err_msg=key)


def run_contract(
    n: int, steps: int, seed: int, pose_tol: float = POSE_ATOL, policy=actions, **kw
) -> dict:
    """Step ``n`` single legged envs and the batched env side by side (NEXT_STEP)."""
    vec = make_vec(n, **kw)
    singles = [gym.make(LEGGED, **kw) for _ in range(n)]
    obs_v, info_v = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        compare(obs_v, info_v, i, *env.reset(seed=seed + i), pose_tol=0.0)
    rng = np.random.default_rng(seed)
    done = np.zeros(n, dtype=bool)
    seen = {"collision": 0, "truncated": 0, "autoreset": 0}
    for _ in range(steps):
        acts = policy(rng, obs_v["goal"].numpy())
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(acts)
        for i, env in enumerate(singles):
            if done[i]:
                obs, info = env.reset()
                rew, term, trunc, tol = 0.0, False, False, 0.0
                seen["autoreset"] += 1
            else:
                obs, rew, term, trunc, info = env.step(acts[i])
                tol = pose_tol
                seen["collision"] += info["collision"]
                seen["truncated"] += trunc
            compare(obs_v, info_v, i, obs, info, tol)
            progress = kw.get("reward", {}).get("progress", RewardConfig().progress)
            reward_tol = CONTACT_POSE_ATOL * progress if info["collision"] else 1e-4
            assert rew_v[i].item() == pytest.approx(rew, abs=reward_tol)
            assert bool(term_v[i]) == term and bool(trunc_v[i]) == trunc
            done[i] = term or trunc
    return seen


def test_contract_4_worlds_30_steps():
    """Default config (1024-ray ring), episodes of 12 steps: truncations and autoresets."""
    seen = run_contract(4, 30, seed=0, max_episode_steps=12)
    assert seen["truncated"] > 0 and seen["autoreset"] > 0


def test_contract_multi_channel_substeps():
    """Tilted 3-D rays (multi-channel LiDAR) and 5 nav substeps of one policy step each."""
    lidar = {"mode": "multi", "n_rays": 64, "channels": 4, "vertical_fov": (-10.0, 10.0)}
    run_contract(3, 20, seed=5, lidar=lidar, substeps=5)


def test_contract_is_exact_with_the_same_warm_start(same_warm_start):
    """4 worlds x 40 steps with autoresets: the same poses to float64 rounding."""
    seen = run_contract(4, 40, seed=3, pose_tol=1e-9, max_episode_steps=15)
    assert seen["autoreset"] > 0


def test_contract_walking_into_the_wall(same_warm_start):
    """The same first contacts (terminated there), then autoresets."""
    seen = run_contract(4, 60, seed=0, pose_tol=1e-9, policy=forward_actions,
                        world={"source": "wall"}, lidar={"n_rays": 256})  # fmt: skip
    assert seen["collision"] >= 4 and seen["autoreset"] >= 4


def test_fall_terminates_and_autoresets_as_the_single_env():
    """A trunk rolled past ``fall_tilt`` falls in both envs; the next step resets it."""
    kw = {"lidar": {"n_rays": 64}}
    vec = make_vec(2, **kw)
    singles = [gym.make(LEGGED, **kw) for _ in range(2)]
    vec.reset(seed=1)
    for i, env in enumerate(singles):
        env.reset(seed=1 + i)
    roll = (math.cos(0.65), math.sin(0.65), 0.0, 0.0)  # 1.3 rad about x
    singles[0].unwrapped.data.qpos[3:7] = roll
    vec.unwrapped._legged.sim.qpos[0, 3:7] = torch.tensor(roll, dtype=torch.float64)
    zero = np.zeros((2, 3), np.float32)
    _, _, term_v, _, info_v = vec.step(zero)
    outs = [env.step(zero[i]) for i, env in enumerate(singles)]
    assert [o[4]["fall"] for o in outs] == [True, False] == info_v["fall"].tolist()
    assert [o[2] for o in outs] == [True, False] == term_v.tolist()
    obs_v, rew_v, term_v, _, info_v = vec.step(zero)
    obs, info = singles[0].reset()
    compare(obs_v, info_v, 0, obs, info, pose_tol=0.0)
    assert rew_v[0].item() == 0.0 and not bool(term_v[0])


def test_make_vec_modes_and_spaces():
    kw = {"lidar": {"n_rays": 32}}
    vec = gym.make_vec(LEGGED, num_envs=2, **kw)
    assert isinstance(vec, Go2NavVecEnv) and isinstance(make_vec(2, **kw), Go2NavVecEnv)
    sync = gym.make_vec(LEGGED, num_envs=2, vectorization_mode="sync", **kw)
    assert isinstance(sync, SyncVectorEnv)
    single = gym.make(LEGGED, **kw)
    assert vec.single_observation_space == single.observation_space
    assert vec.single_action_space == single.action_space
    assert vec.observation_space == sync.observation_space
    assert vec.command_lag_tau is None is single.unwrapped.command_lag_tau
    np.testing.assert_allclose(vec.cloud_origin_b, single.unwrapped.cloud_origin_b, atol=1e-12)
    _, info = vec.reset(seed=0)
    _, single_info = single.reset(seed=0)
    assert set(single_info) <= set(info)
    sync.close()


def test_same_step_autoreset_matches_sync_vector_env(same_warm_start):
    kw = {"lidar": {"n_rays": 64}, "max_episode_steps": 6}
    n = 2
    vec = make_vec(n, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    sync = SyncVectorEnv([lambda: gym.make(LEGGED, **kw) for _ in range(n)],
                         autoreset_mode=AutoresetMode.SAME_STEP)  # fmt: skip
    rng = np.random.default_rng(2)

    def act(obs):
        return actions(rng, obs["goal"].numpy())

    ended = 0
    for iv, is_, done in same_step_ends(vec, sync, act, 14, seed=2, obs_atol=SCAN_ATOL):
        ended += done.sum()
        for i in np.flatnonzero(done):
            np.testing.assert_allclose(iv["final_info"]["pose"][i].numpy(),
                                       is_["final_info"]["pose"][i], atol=POSE_ATOL)  # fmt: skip
            np.testing.assert_array_equal(iv["pose"][i].numpy(), is_["pose"][i])
    assert ended >= 4
    sync.close()


def test_safety_filter_keeps_the_legged_batch_off_obstacles():
    """``VesselSafetyFilterVec`` on 3 legged worlds x 60 steps of full-speed commands."""
    from pcbf_gym.wrappers import VesselSafetyFilterVec

    env = make_vec(3, lidar={"n_rays": 256})
    vec = VesselSafetyFilterVec(env, cloud_source="info", backend="warp", device="cpu")
    contacts, intervened = filtered_contacts(vec, 60)
    assert contacts == 0 and intervened > 0


def test_posed_scan_of_a_level_body_is_the_planar_scan():
    """``cast_posed`` with a level rotation at the base height gives ``cast``'s scan."""
    vec = make_vec(3, lidar={"mode": "multi", "n_rays": 128, "channels": 4})
    vec.reset(seed=4)
    pose = vec.unwrapped._pose
    c, s = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    rot = torch.zeros((3, 3, 3), dtype=torch.float64)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    height = torch.full((3, 1), vec.lidar.base_z, dtype=torch.float64)
    position = torch.cat((pose[:, :2], height), 1)
    lidar, worlds = vec.unwrapped.lidar, vec.unwrapped.worlds
    planar = lidar.cast(wp.from_torch(pose.contiguous()), worlds, None)
    posed = lidar.cast_posed(position, rot, worlds, None)
    assert torch.equal(planar.mask, posed.mask) and torch.equal(planar.invalid, posed.invalid)
    torch.testing.assert_close(posed.points_b, planar.points_b, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="float64"):
        lidar.cast_posed(position.float(), rot, worlds, None)


def test_upright_bounds_touch_the_tilted_box():
    half, center = (torch.tensor(v, dtype=torch.float64) for v in collision_box_b())
    yaw = torch.tensor([0.3, -2.0], dtype=torch.float64)
    tilt = torch.tensor([0.0, 0.12], dtype=torch.float64)  # pitch, rad
    cy, sy, ct, st = torch.cos(yaw), torch.sin(yaw), torch.cos(tilt), torch.sin(tilt)
    rz = torch.zeros((2, 3, 3), dtype=torch.float64)
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cy, -sy, sy, cy, 1.0
    ry = torch.zeros((2, 3, 3), dtype=torch.float64)
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 2, 0], ry[:, 2, 2], ry[:, 1, 1] = ct, st, -st, ct, 1.0
    rot, pos = rz @ ry, torch.tensor([[1.0, 2.0, 0.3], [-1.0, 0.5, 0.25]], dtype=torch.float64)
    box = upright_bounds(pos, rot, yaw, half, center)
    signs = torch.tensor([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    corners = pos[:, None] + ((center + signs * half) @ rot.transpose(1, 2))
    rel = corners[..., :2] - box[:, None, :2]
    along = torch.stack((cy[:, None] * rel[..., 0] + sy[:, None] * rel[..., 1],
                         -sy[:, None] * rel[..., 0] + cy[:, None] * rel[..., 1]), -1)  # fmt: skip
    extent = torch.cat((along.abs().amax(1), corners[..., 2].amin(1, keepdim=True),
                        corners[..., 2].amax(1, keepdim=True)), 1)  # fmt: skip
    torch.testing.assert_close(extent, box[:, 2:], atol=1e-12, rtol=0)
    torch.testing.assert_close(box[0, 2:4], half[:2].double(), atol=1e-12, rtol=0)  # level


def test_policy_forward_in_torch_is_the_numpy_policy():
    policy = LocomotionPolicy(packaged_policy_path())
    obs = np.random.default_rng(0).normal(size=(16, policy.n_obs))
    want = np.stack([policy.act(o) for o in obs])
    t = lambda x: torch.as_tensor(x)  # noqa: E731
    layers = [(t(w), t(b)) for w, b in policy.layers]
    got = policy_forward(t(obs), t(policy.mean), t(policy.std), layers, xp=torch)
    np.testing.assert_allclose(got.numpy(), want, atol=1e-6)


def test_warp_physics_matches_rollout():
    """MuJoCo Warp (float32; here on the CPU device) walks as the float64 rollout does."""
    kw = {"lidar": {"n_rays": 64}}
    envs = [Go2NavVecEnv(2, body="legged", physics=p, **kw) for p in ("warp", "rollout")]
    for env in envs:
        env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(4):
        a = actions(rng, np.array([[1.0, 0.0], [0.0, 1.0]]))
        (_, rw, tw, _, iw), (_, rr, tr, _, ir) = (env.step(a) for env in envs)
        np.testing.assert_allclose(iw["pose"].numpy(), ir["pose"].numpy(), atol=1e-4)
        np.testing.assert_allclose(rw.numpy(), rr.numpy(), atol=1e-3)
        assert torch.equal(tw, tr) and torch.equal(iw["fall"], ir["fall"])


def test_rejects_bad_inputs():
    with pytest.raises(ValueError, match="physics"):
        Go2NavVecEnv(2, body="legged", physics="bullet", lidar={"n_rays": 16})
    with pytest.raises(ValueError, match="threads"):
        Go2NavVecEnv(2, body="legged", threads=0, lidar={"n_rays": 16})
    body = Go2NavVecEnv(2, body="legged", lidar={"n_rays": 16})._legged
    start = torch.zeros((1, 3), dtype=torch.float64)
    with pytest.raises(ValueError, match="ids"):
        body.reset(torch.tensor([2]), start)
    with pytest.raises(ValueError, match="start"):
        body.reset(torch.tensor([0]), start.float())
    with pytest.raises(ValueError, match="command_b"):
        body.apply(torch.zeros((3, 3), dtype=torch.float64), 0.1)
    with pytest.raises(ValueError, match="duration"):
        body.apply(torch.zeros((2, 3), dtype=torch.float64), 0.03)
    eye = torch.eye(3, dtype=torch.float64)[None]
    with pytest.raises(ValueError, match="yaw"):
        upright_bounds(start, eye, torch.zeros(1), eye[0, 0], eye[0, 1])


def test_bench_script_writes_legged_rows(tmp_path, run_script):
    import json

    out = tmp_path / "bench.json"
    res = run_script("bench_vec_env.py", "--body", "legged", "--num-envs", "2", "--steps", "2",
                     "--worlds", "3", "--json", out)  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = json.loads(out.read_text())["rows"]
    assert {r["config"] for r in rows} == {
        "single-bare", "single-filter", "bare", "filter", "filter_mariner"
    }  # fmt: skip
    assert all(r["steps_per_s"] > 0 and r["body"] == "legged" for r in rows)


@cuda_only
def test_cuda_legged_env_walks_as_the_cpu_env():
    """MuJoCo Warp on the GPU (CUDA graph) against the CPU rollout, 4 worlds x 10 steps."""
    kw = {"lidar": {"n_rays": 256}}
    envs = {dev: Go2NavVecEnv(4, body="legged", device=dev, **kw) for dev in ("cpu", "cuda")}
    obs = {dev: env.reset(seed=4)[0] for dev, env in envs.items()}
    assert obs["cuda"]["goal"].device.type == "cuda"
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = actions(rng, obs["cpu"]["goal"].numpy())
        (obs["cpu"], _, tc, _, ic), (obs["cuda"], _, tg, _, ig) = (
            env.step(a) for env in envs.values()
        )
        np.testing.assert_allclose(ig["pose"].cpu().numpy(), ic["pose"].numpy(), atol=1e-3)
        assert torch.equal(tg.cpu(), tc) and torch.equal(ig["fall"].cpu(), ic["fall"])
