"""The batched Go2Nav env (``vector_entry_point``) against the single env it batches.

The contract: env ``i`` after ``reset(seed=s)`` behaves as the single env after
``reset(seed=s + i)``, step by step, through autoresets (the single env's next episode
is ``reset()`` without a seed).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import cuda_only

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.envs.config import RewardConfig
from pcbf_gym.envs.rewards import reward_terms
from pcbf_gym.robots.kinematic import KinematicBody, arc_step
from pcbf_gym.vector import Go2NavVecEnv
from pcbf_gym.vector.kinematics import arc_step_batch
from pcbf_gym.vector.rewards import reward_terms_batch
from pcbf_gym.worlds import Box, Cylinder, World, paper_world

ID = "pcbf_gym/Go2Nav-v0"
SCAN_ATOL = 1e-4


def make_vec(n: int, env_id: str = ID, **kw) -> Go2NavVecEnv:
    return gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", device="cpu", **kw
    )


def reset_side_by_side(n: int, seed: int, env_id: str = ID, **kw) -> tuple:
    """``(vec, singles, obs_v, info_v)``: the batched env and ``n`` single envs reset by the
    contract (env ``i`` with ``seed + i``), their first observations asserted equal."""
    vec = make_vec(n, env_id, **kw)
    singles = [gym.make(env_id, **kw) for _ in range(n)]
    obs_v, info_v = vec.reset(seed=seed)
    firsts = [env.reset(seed=seed + i) for i, env in enumerate(singles)]
    for i, (obs, info) in enumerate(firsts):
        compare(obs_v, info_v, i, obs, info)
    return vec, singles, obs_v, info_v


def run_contract(n: int, steps: int, seed: int, env_id: str = ID, **kw) -> dict[str, int]:
    """Step ``n`` single envs and the batched env side by side; assert they agree."""
    vec, singles, obs_v, info_v = reset_side_by_side(n, seed, env_id, **kw)
    rng = np.random.default_rng(seed)
    low, high = vec.single_action_space.low, vec.single_action_space.high
    done = np.zeros(n, dtype=bool)
    seen = {"collision": 0, "success": 0, "truncated": 0, "autoreset": 0}
    for _ in range(steps):
        acts = random_actions(rng, obs_v["goal"].numpy(), low, high)
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(acts)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: the batched env starts env i's next episode
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
                seen["autoreset"] += 1
                assert not info_v["_reward_progress"][i]
            else:
                obs, rew, term, trunc, info = env.step(acts[i])
                for k in ("progress", "success", "collision", "time"):
                    assert info_v[f"reward_{k}"][i].item() == pytest.approx(
                        info[f"reward_{k}"], abs=1e-6
                    )
                assert bool(info_v["action_clipped"][i]) == info["action_clipped"]
                seen["collision"] += info["collision"]
                seen["success"] += info["success"]
                seen["truncated"] += trunc
            compare(obs_v, info_v, i, obs, info)
            assert rew_v[i].item() == pytest.approx(rew, abs=1e-4)
            assert bool(term_v[i]) == term and bool(trunc_v[i]) == trunc
            done[i] = term or trunc
    return seen


def random_actions(
    rng: np.random.Generator, goal_b: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """Uniform random commands drifting towards the goal (so episodes meet obstacles)."""
    toward = goal_b / np.maximum(np.linalg.norm(goal_b, axis=1, keepdims=True), 1e-9)
    acts = rng.uniform(low, high, (len(goal_b), 3))
    acts[:, :2] = 0.5 * acts[:, :2] + toward
    return acts.astype(np.float32)  # up to 1.5 m/s: some get clipped


def compare(obs_v: dict, info_v: dict, i: int, obs: dict, info: dict) -> None:
    assert set(obs_v) == set(obs)
    for key, value in obs.items():
        got = obs_v[key][i].numpy()
        assert got.dtype == value.dtype and got.shape == value.shape, key
        if key == "mask":
            np.testing.assert_array_equal(got, value)
        else:
            np.testing.assert_allclose(got, value, atol=SCAN_ATOL, rtol=0, err_msg=key)
    assert info_v["world"][i] == info["world"]
    for key in ("collision", "success", "fall"):
        assert bool(info_v[key][i]) == info[key], key
    assert info_v["cost"][i].item() == info["cost"]
    assert info_v["distance_to_goal"][i].item() == pytest.approx(info["distance_to_goal"], abs=1e-9)
    np.testing.assert_allclose(info_v["pose"][i].numpy(), info["pose"], atol=1e-9)
    np.testing.assert_allclose(info_v["action_applied"][i].numpy(), info["action_applied"])
    # MuJoCo's mj_geomDistance is iterative for box-cylinder pairs; ours is exact.
    assert info_v["min_obstacle_distance"][i].item() == pytest.approx(
        info["min_obstacle_distance"], abs=1e-3
    )
    mask = info_v["points_b_mask"][i].numpy()
    np.testing.assert_allclose(
        info_v["points_b"][i].numpy()[mask], info["points_b"], atol=SCAN_ATOL
    )


def test_contract_4_worlds_200_steps():
    """Default config, full-range random actions: collisions, autoresets and truncations."""
    seen = run_contract(4, 200, seed=3, max_episode_steps=40)
    assert seen["collision"] > 0 and seen["truncated"] > 0 and seen["autoreset"] > 0


def test_contract_multi_channel_noise_lag_substeps():
    """Every batched option: multi-channel rays (floor hits, ground removal), range
    noise, dropout, command noise, velocity lag, substeps, the RNG streams."""
    kw = {
        "lidar": {
            "mode": "multi",
            "n_rays": 64,
            "channels": 8,
            "vertical_fov": (-30.0, 15.0),
            "range_noise_std": 0.02,
            "dropout_prob": 0.1,
        },
        "robot": {"tau": 0.15, "noise_std": (0.05, 0.05, 0.1)},
        "substeps": 3,
        "max_episode_steps": 25,
    }
    seen = run_contract(3, 60, seed=11, **kw)
    assert seen["autoreset"] > 0


def test_contract_floor_hits_kept():
    """Without ground removal the floor returns are points too (the plane intersection)."""
    lidar = {"mode": "multi", "n_rays": 90, "channels": 4, "vertical_fov": (-40.0, 0.0)}
    vec = make_vec(1, lidar={**lidar, "z_min_b": None})
    obs, _ = vec.reset(seed=2)
    z = obs["points"][0, :, 2][obs["mask"][0].bool()]
    assert (z < -0.2).sum() >= 90  # the -40 deg channel sees the floor all around
    run_contract(2, 20, seed=2, lidar={**lidar, "z_min_b": None})


def test_contract_wall_world():
    """The wall ablation (more boxes than the paper worlds' slots) through its own id."""
    seen = run_contract(2, 40, seed=1, env_id="pcbf_gym/Go2NavWall-v0")
    assert seen["collision"] > 0


@pytest.mark.parametrize("mode", ["ranges", "sectors"])
def test_contract_observation_modes(mode):
    run_contract(2, 30, seed=5, observation={"mode": mode}, lidar={"n_rays": 256})


def test_contract_empty_world_success():
    """The empty field: drive straight to the goal, reach it (success, bonus, terminated)."""
    vec = make_vec(2, world={"source": "empty"}, max_episode_steps=200)
    single = gym.make(ID, world={"source": "empty"})
    obs_v, _ = vec.reset(seed=0)
    single.reset(seed=0)
    for _ in range(100):
        goal = obs_v["goal"].numpy()
        acts = np.clip(goal / np.linalg.norm(goal, axis=1, keepdims=True), -1, 1)
        acts = np.concatenate([acts, np.zeros((2, 1))], axis=1).astype(np.float32)
        obs_v, rew_v, term_v, _, info_v = vec.step(acts)
        _, rew, term, _, info = single.step(acts[0])
        assert rew_v[0].item() == pytest.approx(rew, abs=1e-4)
        if term:
            break
    assert term and bool(term_v[0]) and info["success"] and bool(info_v["success"][0])


def test_registration_and_spaces():
    vec = make_vec(3)
    single = gym.make(ID)
    assert isinstance(vec.unwrapped, Go2NavVecEnv)
    assert isinstance(gym.make_vec("pcbf_gym/Go2NavEmpty-v0", num_envs=2), Go2NavVecEnv)
    assert vec.single_observation_space == single.observation_space
    assert vec.single_action_space == single.action_space
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert vec.num_envs == 3 and vec.config.max_episode_steps == 600
    obs, info = vec.reset(seed=0)
    for key, space in vec.single_observation_space.items():
        assert tuple(obs[key].shape) == (3, *space.shape)
    _, single_info = single.reset(seed=0)
    assert set(single_info) <= set(info)
    assert all(f"_{k}" in info for k in single_info)


def test_world_id_option_and_seed_list():
    vec = make_vec(3)
    _, info = vec.reset(seed=[4, None, 9], options={"world_id": [7, 8, None]})
    assert list(info["world"][:2]) == ["paper_007", "paper_008"]
    single = gym.make(ID)
    _, s_info = single.reset(seed=9)
    assert info["world"][2] == s_info["world"]
    _, info = vec.reset(options={"world_id": 2})
    assert list(info["world"]) == ["paper_002"] * 3


def test_large_world_grows_capacity():
    """A world with more obstacles than the slots: one reallocation, exact scans."""
    cylinders = [Cylinder((float(x), 3.0), 0.3) for x in range(-5, 6)]
    obstacles = (*cylinders, Box((0.0, -3.0), (2.0, 0.4), yaw=0.3))
    world = World(obstacles=obstacles, start=(0.0, 0.0, 0.5), goal=(5.0, 0.0))
    vec = make_vec(2, lidar={"n_rays": 360})
    single = gym.make(ID, lidar={"n_rays": 360})
    obs_v, info_v = vec.reset(seed=0, options={"world": world})
    obs, info = single.reset(seed=0, options={"world": world})
    assert vec.unwrapped.worlds.capacity == len(obstacles)
    compare(obs_v, info_v, 1, obs, info)
    assert obs["mask"].sum() > 100


def test_clearance_is_exact_footprint_distance():
    """The collision-box distance kernel equals ``World.footprint_distances`` (numpy)."""
    world = paper_world(12)
    vec = make_vec(64, world={"source": "empty"})
    vec.reset(seed=0, options={"world": world})
    env = vec.unwrapped
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-5, 5, (64, 2)), rng.uniform(-math.pi, math.pi, 64)])
    env._pose.copy_(torch.from_numpy(poses))
    env._update_clearance()
    foot = KinematicBody(env.config.robot).footprint
    planar = world.footprint_distances(poses, foot.half_extents, foot.offset_b)
    # In 3D a deep overlap is left fastest downwards: by the box's overlap with the
    # (1 m) obstacles, its top height.
    vertical = min(float(env._foot.z_high), 1.0 - float(env._foot.z_low))
    want = np.minimum(np.maximum(planar, -vertical), 10.0)
    np.testing.assert_allclose(env._clearance.numpy(), want, atol=1e-9)
    assert (planar < -vertical).any() and (planar < 0).sum() > (planar < -vertical).sum()


def test_arc_step_batch_matches_arc_step():
    rng = np.random.default_rng(2)
    pose = rng.uniform(-3, 3, (200, 3))
    vel = rng.uniform(-2, 2, (200, 3))
    vel[:50, 2] = rng.uniform(-1e-5, 1e-5, 50)  # the sinc series branch
    vel[50:60, 2] = 0.0
    got = arc_step_batch(torch.from_numpy(pose), torch.from_numpy(vel), 0.1).numpy()
    for p, v, g in zip(pose, vel, got, strict=True):
        want = arc_step(p, v, 0.1)
        np.testing.assert_allclose(g[:2], want[:2], atol=1e-12)
        assert math.remainder(g[2] - want[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_reward_terms_batch_matches_reward_terms():
    w = RewardConfig(progress=1.5, success=7.0, collision=3.0, time=0.02)
    prev, dist = np.array([3.0, 2.0, 1.0]), np.array([2.5, 2.1, 0.4])
    success, collision = np.array([False, False, True]), np.array([False, True, False])
    got = reward_terms_batch(w, *(torch.from_numpy(a) for a in (prev, dist, success, collision)))
    for i in range(3):
        want = reward_terms(w, prev[i], dist[i], bool(success[i]), bool(collision[i]))
        assert {k: v[i].item() for k, v in got.items()} == pytest.approx(want)


def test_rejects_what_is_not_batched():
    with pytest.raises(ValueError, match="render_mode"):
        Go2NavVecEnv(2, render_mode="human")
    with pytest.raises(ValueError, match="num_envs"):
        Go2NavVecEnv(0)
    with pytest.raises(ValueError, match="device"):
        Go2NavVecEnv(2, device="gpu")
    vec = make_vec(2)
    with pytest.raises(ValueError, match="highlight"):
        vec.reset(seed=0, options={"highlight": [-1]})
    with pytest.raises(ValueError, match="highlight"):
        vec.reset(seed=0, options={"highlight": [[0], [1], [2]]})
    with pytest.raises(ValueError, match="list of 2"):
        vec.reset(seed=0, options={"world_id": [1, 2, 3]})
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=1.5)


def test_bad_actions():
    vec = make_vec(2, action_mode="raise")
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 3)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite; envs \\[1\\]"):
        vec.step(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="envs \\[0\\]"):
        vec.step(np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    clip = make_vec(2)
    clip.reset(seed=0)
    _, _, _, _, info = clip.step(torch.tensor([[3.0, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    assert info["action_clipped"].tolist() == [True, False]
    assert info["action_applied"][0].tolist() == [1.0, 0.0, 0.0]


@pytest.mark.parametrize("source,key", [("obs", "points"), ("info", "points_b")])
def test_safety_filter_no_contact(source, key):
    """``VesselSafetyFilterVec`` (Warp) on the batched env's torch clouds (the
    observation, or info's padded cloud + mask): random full-speed actions over 4 envs
    x 200 steps never touch an obstacle."""
    from pcbf_gym.wrappers import VesselSafetyFilterVec

    vec = VesselSafetyFilterVec(
        make_vec(4), cloud_source=source, cloud_key=key, backend="warp", device="cpu"
    )
    contacts, intervened = filtered_contacts(vec, 200)
    assert contacts == 0 and intervened > 0


def filtered_contacts(vec: gym.vector.VectorEnv, steps: int) -> tuple[int, int]:
    """Contacts and interventions of a filtered vector env under random full-speed actions."""
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = vec.single_action_space.low, vec.single_action_space.high
    contacts = intervened = 0
    for _ in range(steps):
        acts = np.where(rng.random((vec.num_envs, 3)) < 0.5, low, high).astype(np.float32)
        _, _, _, _, info = vec.step(acts)
        contacts += int(info["collision"].sum())
        intervened += int(info["safety"]["intervened"].sum())
    return contacts, intervened


def test_bench_script_writes_rows(tmp_path, run_script):
    import json

    out = tmp_path / "bench.json"
    res = run_script("bench_vec_env.py", "--num-envs", "1,2", "--steps", "3", "--worlds", "3",
                     "--json", out)  # fmt: skip
    assert res.returncode == 0, res.stderr
    payload = json.loads(out.read_text())
    assert payload["machine"]["cores"] >= 1
    assert len(payload["machine"]["load_average"]) == 3
    rows = {(r["config"], r["num_envs"]): r for r in payload["rows"]}
    vector = ("bare", "filter", "filter_mariner")
    configs = ("single-bare", "single-filter", *vector)
    assert set(rows) == {(c, 1) for c in configs} | {(c, 2) for c in vector}
    assert all(r["steps_per_s"] > 0 and r["body"] == "kinematic" for r in rows.values())
    assert payload["worlds"] == 3
    bad = run_script("bench_vec_env.py", "--num-envs", "0")
    assert bad.returncode != 0 and "--num-envs" in bad.stderr
    bad = run_script("bench_vec_env.py", "--body", "kinematic,wheeled")
    assert bad.returncode != 0 and "--body" in bad.stderr


@cuda_only
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_cuda_env_matches_cpu_env(mode):
    """The CUDA batched env (and its filter) gives the CPU env's scans and outcomes."""
    from pcbf_gym.wrappers import VesselSafetyFilterVec

    kw = {"max_episode_steps": 30, "lidar": {"n_rays": 256}}

    def make(dev: str) -> VesselSafetyFilterVec:
        env = Go2NavVecEnv(8, device=dev, autoreset_mode=mode, **kw)
        return VesselSafetyFilterVec(env, backend="warp", device=dev, timing=False)

    envs = {dev: make(dev) for dev in ("cpu", "cuda")}
    obs = {dev: env.reset(seed=4)[0] for dev, env in envs.items()}
    assert obs["cuda"]["goal"].device.type == "cuda"
    rng = np.random.default_rng(0)
    box = envs["cpu"].single_action_space
    for _ in range(60):
        a = rng.uniform(box.low, box.high, (8, 3)).astype(np.float32)
        out = {dev: env.step(a) for dev, env in envs.items()}
        (oc, rc, tc, trc, ic), (og, rg, tg, trg, ig) = out["cpu"], out["cuda"]
        for k in oc:
            np.testing.assert_allclose(og[k].cpu().numpy(), oc[k].numpy(), atol=1e-4)
        np.testing.assert_allclose(rg.cpu().numpy(), rc.numpy(), atol=1e-4)
        assert torch.equal(tg.cpu(), tc) and torch.equal(trg.cpu(), trc)
        np.testing.assert_allclose(ig["safety"]["u_safe"].cpu().numpy(),
                                   ic["safety"]["u_safe"].numpy(), atol=1e-4)  # fmt: skip
        assert not bool(ic["collision"].any()) and not bool(ig["collision"].cpu().any())
