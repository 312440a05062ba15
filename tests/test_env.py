from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import pcbf_gym
from pcbf_gym.config import ConfigError, load_yaml
from pcbf_gym.envs import Go2NavConfig, Go2NavEnv
from pcbf_gym.robots.kinematic import arc_step
from pcbf_gym.worlds import Box, Cylinder, World

ROOT = Path(__file__).resolve().parents[1]
IDS = list(pcbf_gym.ENV_IDS)
MODES = ["cloud", "ranges", "sectors"]


def _make(env_id="pcbf_gym/Go2Nav-v0", **kw):
    return gym.make(env_id, lidar={"n_rays": 256}, **kw)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_checker(env_id, mode):
    env = _make(env_id, observation={"mode": mode})
    gym_check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", MODES)
def test_sb3_checker(env_id, mode):
    from stable_baselines3.common.env_checker import check_env

    env = _make(env_id, observation={"mode": mode}).unwrapped
    with pytest.warns(UserWarning, match="symmetric and normalized"):
        check_env(env, warn=True)


def test_spaces_and_units():
    env = Go2NavEnv()
    assert env.action_space.shape == (3,) and env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.high, [1.0, 1.0, 2.0])
    obs, info = env.reset(seed=0)
    assert obs["points"].shape == (1024, 3) and obs["mask"].shape == (1024,)
    np.testing.assert_array_equal(
        np.asarray(info["points_b"]), obs["points"][obs["mask"].astype(bool)]
    )
    assert env.metadata["render_fps"] == 10
    # the ring is 0.25 m above the base: every hit sits at z = 0.25 in the body frame
    np.testing.assert_allclose(np.asarray(info["points_b"])[:, 2], 0.25, atol=1e-6)


def test_same_seed_same_world_and_observations():
    a, b = Go2NavEnv(), Go2NavEnv()
    oa, _ia = a.reset(seed=3)
    ob, _ib = b.reset(seed=3)
    assert a.world == b.world
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k])
    for _ in range(5):
        act = np.array([0.5, 0.1, 0.3], np.float32)
        sa, sb = a.step(act), b.step(act)
        for k in sa[0]:
            np.testing.assert_array_equal(sa[0][k], sb[0][k])
        assert sa[1] == sb[1]
        assert sa[4]["points_b"] == sb[4]["points_b"]  # points, stamp and invalid fraction
    a.reset(seed=4)
    assert a.world != b.world


def test_world_id_is_the_benchmark_world():
    from pcbf_gym.worlds import paper_world

    env = Go2NavEnv()
    env.reset(seed=0, options={"world_id": 7})
    assert env.world == paper_world(7)
    with pytest.raises(ValueError, match="world_id"):
        env.reset(options={"world_id": -1})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"wrld": 1})


def test_pose_follows_exact_single_integrator():
    env = Go2NavEnv(world={"source": "empty"})
    env.reset(seed=0)
    pose = env.robot.pose
    for u in ([1.0, 0.0, 0.0], [0.3, -0.4, 1.5], [0.0, 0.0, -2.0], [0.7, 0.2, 1e-9]):
        _, _, _, _, info = env.step(np.array(u, np.float32))
        pose = arc_step(pose, np.array(u, np.float32).astype(np.float64), 0.1)
        np.testing.assert_allclose(info["pose"][:2], pose[:2], atol=1e-9)
        assert math.remainder(info["pose"][2] - pose[2], 2 * math.pi) == pytest.approx(
            0.0, abs=1e-9
        )


def _box_ahead(gap: float) -> World:
    """A box whose face is ``gap`` m ahead of the robot's collision box."""
    from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B

    front = FOOTPRINT_OFFSET_B[0] + FOOTPRINT_HALF_EXTENTS[0]
    box = Box(center=(front + gap + 0.5, 0.0), half_size=(0.5, 0.5))
    return World(obstacles=(box,), start=(0.0, 0.0, 0.0), goal=(-5.0, 0.0))


@pytest.mark.parametrize(("gap", "hit"), [(1e-3, False), (-1e-3, True)])
def test_collision_exactly_at_contact(gap, hit):
    env = Go2NavEnv()
    _, info = env.reset(seed=0, options={"world": _box_ahead(gap)})
    assert info["collision"] is hit and info["cost"] == float(hit)
    assert info["min_obstacle_distance"] == pytest.approx(gap, abs=1e-6)


def test_collision_terminates_and_is_penalised():
    env = Go2NavEnv()
    env.reset(seed=0, options={"world": _box_ahead(0.05)})
    _, _r, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
    assert info["collision"] and term and not trunc
    assert info["reward_collision"] == -10.0
    env2 = Go2NavEnv(terminate_on_collision=False)
    env2.reset(seed=0, options={"world": _box_ahead(0.05)})
    assert not env2.step(np.array([1.0, 0.0, 0.0], np.float32))[2]


def test_min_distance_matches_world_geometry():
    from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B

    env = Go2NavEnv()
    rng = np.random.default_rng(0)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(5):
            _, _, term, _, info = env.step(env.action_space.sample())
            exact = env.world.footprint_distance(
                info["pose"], FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B
            )
            assert info["min_obstacle_distance"] == pytest.approx(min(exact, 10.0), abs=1e-5)
            if term:
                break
    del rng


def test_success_terminates_with_bonus():
    world = World(start=(0.0, 0.0, 0.0), goal=(0.55, 0.0))
    env = Go2NavEnv()
    env.reset(seed=0, options={"world": world})
    _, r, term, _, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
    assert info["success"] and term
    assert r == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")))
    assert info["reward_success"] == 10.0 and info["reward_progress"] == pytest.approx(
        0.05, abs=1e-9
    )


def test_reward_is_sum_of_terms():
    env = Go2NavEnv()
    env.reset(seed=1)
    for _ in range(20):
        _, r, term, _, info = env.step(env.action_space.sample())
        assert r == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")))
        if term:
            env.reset()


def test_goal_in_body_frame():
    world = World(start=(1.0, 2.0, math.pi / 2), goal=(1.0, 5.0))
    obs, info = Go2NavEnv().reset(seed=0, options={"world": world})
    np.testing.assert_allclose(obs["goal"], [3.0, 0.0], atol=1e-6)
    assert info["distance_to_goal"] == pytest.approx(3.0)


def test_sector_and_range_observations_agree_with_cloud():
    cyl = Cylinder(center=(2.0, 0.0), radius=0.5)
    world = World(obstacles=(cyl,), start=(0.0, 0.0, 0.0), goal=(-3.0, 0.0))
    ranges = Go2NavEnv(observation={"mode": "ranges"}).reset(seed=0, options={"world": world})[0][
        "ranges"
    ]
    sectors = Go2NavEnv(observation={"mode": "sectors", "n_sectors": 8}).reset(
        seed=0, options={"world": world}
    )[0]["sectors"]
    assert ranges.min() == pytest.approx(1.5, abs=1e-4)
    assert sectors.min() == pytest.approx(1.5, abs=1e-4) and (sectors == 10.0).sum() == 6
    assert np.argmin(sectors) in (3, 4)  # the sectors beside azimuth 0


@pytest.mark.parametrize("body", ["kinematic", "legged"])
def test_bad_actions(body):
    env = Go2NavEnv(body=body)
    env.reset(seed=0)
    for bad in ([np.nan, 0, 0], [0, np.inf, 0]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad, np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, np.float32))
    _, _, _, _, info = env.step(np.array([5.0, 0.0, -9.0], np.float32))
    assert info["action_clipped"]
    np.testing.assert_array_equal(info["action_applied"], [1.0, 0.0, -2.0])
    strict = Go2NavEnv(body=body, action_mode="raise")
    strict.reset(seed=0)
    with pytest.raises(ValueError, match="outside the limits"):
        strict.step(np.array([5.0, 0.0, 0.0], np.float32))


def test_unknown_config_keys():
    with pytest.raises(ConfigError, match="'n_ray'"):
        Go2NavEnv(lidar={"n_ray": 10})
    with pytest.raises(ConfigError, match="'colour'"):
        gym.make("pcbf_gym/Go2Nav-v0", colour="red")
    with pytest.raises(ConfigError, match=r"observation\.mode"):
        Go2NavEnv(observation={"mode": "image"})


def test_yaml_defaults_match_dataclass():
    assert load_yaml(Go2NavConfig, ROOT / "configs" / "go2nav.yaml") == Go2NavConfig()


def test_yaml_world_source():
    env = Go2NavEnv(
        world={"source": "yaml", "path": str(ROOT / "configs" / "worlds" / "example.yaml")}
    )
    env.reset(seed=0, options={"world_id": 1})
    assert env.world.obstacles
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"world_id": 99})


def test_pool_grows_for_large_worlds():
    obstacles = tuple(Box(center=(float(i) - 6, 3.0), half_size=(0.2, 0.2)) for i in range(12))
    env = Go2NavEnv()
    env.reset(seed=0)
    env.reset(seed=0, options={"world": World(obstacles=obstacles, start=(0, 0, 0), goal=(5, 0))})
    assert len(env._pool.obstacle_geoms) == 12
    assert env.points_b.shape[0] > 0


def test_vector_envs():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = gym.make_vec(
        "pcbf_gym/Go2Nav-v0", num_envs=2, vectorization_mode="sync", lidar={"n_rays": 64}
    )
    obs, _ = venv.reset(seed=0)
    assert obs["points"].shape == (2, 64, 3)
    _, _, _, _, infos = venv.step(venv.action_space.sample())
    assert len(infos["points_b"]) == 2 and np.asarray(infos["points_b"][1]).shape[1] == 3
    venv.close()
    # "module:id" makes a fresh subprocess import pcbf_gym (which registers the ids)
    sub = SubprocVecEnv([lambda: gym.make("pcbf_gym:pcbf_gym/Go2Nav-v0", lidar={"n_rays": 64})] * 2)
    sub.reset()
    _, rew, _, infos = sub.step(np.zeros((2, 3), np.float32))
    assert rew.shape == (2,) and "points_b" in infos[0]
    sub.close()


@pytest.mark.parametrize("camera", ["chase", "top"])
def test_render_rgb_array(camera):
    env = gym.make(
        "pcbf_gym/Go2Nav-v0",
        render_mode="rgb_array",
        render={"width": 320, "height": 240, "camera": camera},
    )
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and img.std() > 1.0
    env.close()


def test_lidar_never_sees_robot_and_ranges_exact():
    world = World(
        obstacles=(Box(center=(3.0, 0.0), half_size=(0.5, 2.0)),), start=(0, 0, 0), goal=(-3, 0)
    )
    env = Go2NavEnv(world={"source": "empty"})
    _obs, info = env.reset(seed=0, options={"world": world})
    pts = np.asarray(info["points_b"])
    assert np.linalg.norm(pts[:, :2], axis=1).min() > 2.4  # nothing of the robot's own geometry
    ahead = pts[np.abs(pts[:, 1]) < 1e-6]
    np.testing.assert_allclose(ahead[:, 0], 2.5, atol=1e-5)


def test_registration_horizon_matches_config():
    from pcbf_gym.registration import MAX_EPISODE_STEPS

    assert MAX_EPISODE_STEPS == Go2NavConfig().max_episode_steps
    assert gym.spec("pcbf_gym/Go2Nav-v0").max_episode_steps == MAX_EPISODE_STEPS


def test_human_mode_without_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = Go2NavEnv(render_mode="human")
    with pytest.raises(RuntimeError, match="needs a display"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="render_mode"):
        Go2NavEnv(render_mode="ascii")


def test_scan_stamp_and_invalid_fraction_in_info():
    env = gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 200, "dropout_prob": 0.25})
    _, info = env.reset(seed=0)
    assert info["sim_time"] == info["scan_time"] == info["points_b"].stamp == 0.0
    dt = env.unwrapped.config.control_dt
    assert env.unwrapped.dt == dt
    for k in range(1, 4):
        _, _, _, _, info = env.step(np.zeros(3, np.float32))
        cloud = info["points_b"]
        assert cloud.stamp == info["scan_time"] == info["sim_time"] == pytest.approx(k * dt)
        assert cloud.invalid_fraction == info["scan_invalid_fraction"]
        assert 0.1 < cloud.invalid_fraction < 0.4  # 0.25 of 200 rays dropped
        assert cloud.invalid_fraction == env.unwrapped._scan.invalid_fraction
    env.reset(seed=1)
    assert env.unwrapped.sim_time == 0.0


def test_blind_lidar_reports_an_empty_cloud_fully_invalid():
    env = gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 64, "dropout_prob": 1.0})
    obs, info = env.reset(seed=0)
    assert len(info["points_b"]) == 0 and info["scan_invalid_fraction"] == 1.0
    assert not obs["mask"].any()  # the observation is what it was: no valid ray
