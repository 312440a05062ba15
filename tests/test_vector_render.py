"""The batched env's frames: env ``i``'s is the single env's frame of the same state."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.vector.go2_nav_vec import Go2NavVecEnv
from pcbf_gym.vector.worlds import WorldBatch
from pcbf_gym.worlds import Box, Cylinder, World

SMALL = {"render": {"camera": "top", "width": 96, "height": 72, "lidar_stride": 1}}
ACTION = np.array([0.5, 0.0, 0.3])


def single_frame(env_id: str, seed: int, steps: int, **options) -> np.ndarray:
    env = gym.make(env_id, render_mode="rgb_array", **SMALL)
    env.reset(seed=seed, options=options or None)
    for _ in range(steps):
        env.step(ACTION.astype(np.float32))
    frame = env.render()
    env.close()
    return frame


@pytest.mark.parametrize(
    ("env_id", "num_envs", "steps"),
    [("pcbf_gym/Go2Nav-v0", 2, 12), ("pcbf_gym/Go2NavDynamic-v0", 2, 25),
     ("pcbf_gym/Go2NavLegged-v0", 1, 4)],
)
def test_each_frame_is_the_single_envs_frame(env_id, num_envs, steps):
    vec = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       render_mode="rgb_array", **SMALL)  # fmt: skip
    assert vec.metadata["render_fps"] == 10
    vec.reset(seed=7)
    for _ in range(steps):
        vec.step(np.tile(ACTION, (num_envs, 1)))
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == num_envs
    for i, frame in enumerate(frames):
        assert frame.shape == (72, 96, 3) and frame.dtype == np.uint8
        # the same scene and state, hit markers and moved obstacles included: the same
        # pixels but a few at an edge (the two envs' poses and scans agree to rounding)
        differ = (frame != single_frame(env_id, 7 + i, steps)).any(axis=-1)
        assert differ.mean() <= 1e-3, f"{differ.sum()} of {differ.size} pixels differ"
    np.testing.assert_array_equal(vec.render_env(num_envs - 1), frames[-1])
    vec.close()


def test_a_frame_shows_the_state_now():
    vec = Go2NavVecEnv(1, render_mode="rgb_array", **SMALL)
    vec.reset(seed=3)
    before = vec.render_env(0)
    np.testing.assert_array_equal(before, vec.render_env(0))  # drawing changes nothing
    vec.step(ACTION[None])
    assert not np.array_equal(before, vec.render_env(0))
    vec.close()


def test_highlight_colours_the_named_obstacles_for_one_episode():
    vec = Go2NavVecEnv(2, render_mode="rgb_array", **SMALL)
    vec.reset(seed=4, options={"highlight": [[0], [1, 2]]})
    for i, marked in enumerate(([0], [1, 2])):
        frame = vec.render_env(i)
        assert not np.array_equal(frame, single_frame("pcbf_gym/Go2Nav-v0", 4 + i, 0))
        differ = (frame != single_frame("pcbf_gym/Go2Nav-v0", 4 + i, 0, highlight=marked))
        assert differ.any(axis=-1).mean() <= 1e-3
    with pytest.raises(ValueError, match="highlight"):  # at reset: the worlds hold 5
        vec.reset(seed=4, options={"highlight": [7]})
    pooled = Go2NavVecEnv(1, rng="device", world={"source": "paper", "id_range": (0, 4)})
    with pytest.raises(ValueError, match="highlight"):  # a pool world is checked too
        pooled.reset(seed=4, options={"highlight": [7]})
    with pytest.raises(ValueError, match="highlight"):  # the single env checks them too
        gym.make("pcbf_gym/Go2Nav-v0").reset(seed=4, options={"highlight": [7]})


@pytest.mark.parametrize("rng", ["host", "device"])
def test_an_autoreset_ends_the_highlight(rng):
    kw = {**SMALL, "max_episode_steps": 2, "world": {"source": "paper", "id_range": (0, 8)}}
    marked = Go2NavVecEnv(1, render_mode="rgb_array", rng=rng, **kw)
    plain = Go2NavVecEnv(1, render_mode="rgb_array", rng=rng, **kw)
    marked.reset(seed=2, options={"highlight": [0, 1]})
    plain.reset(seed=2)
    assert not np.array_equal(marked.render_env(0), plain.render_env(0))
    for _ in range(3):  # the episode truncates at step 2; step 3 autoresets
        marked.step(ACTION[None])
        plain.step(ACTION[None])
    np.testing.assert_array_equal(marked.render_env(0), plain.render_env(0))


def test_world_rows_read_back_as_the_loaded_worlds():
    worlds = [
        World(obstacles=(Box((1.0, 2.0), (0.3, 0.2), 0.8, 0.4), Cylinder((-1.0, 0.5), 0.25, 1.2)),
              start=(0.0, -1.0, 0.3), goal=(4.0, 1.0)),
        World(obstacles=(Cylinder((2.0, 2.0), 0.4, 1.0),), goal=(3.0, -2.0)),
    ]  # fmt: skip
    batch = WorldBatch(2, 3, "cpu")
    batch.load([0, 1], worlds)
    for i, w in enumerate(worlds):
        got = batch.world(i)
        assert got.name == f"env_{i}" and len(got.obstacles) == len(w.obstacles)
        assert got.start == pytest.approx(w.start) and got.goal == pytest.approx(w.goal)
        for a, b in zip(got.obstacles, w.obstacles, strict=True):
            assert type(a) is type(b) and a.center == pytest.approx(b.center)
            assert a.height == pytest.approx(b.height)
            if isinstance(b, Box):
                assert a.half_size == pytest.approx(b.half_size) and a.yaw == pytest.approx(b.yaw)
            else:
                assert a.radius == pytest.approx(b.radius)
    for bad in (2, -1, 1.0, True):
        with pytest.raises(ValueError, match="env"):
            batch.world(bad)


def test_render_refuses_what_it_cannot_draw():
    with pytest.raises(ValueError, match="render_mode"):
        Go2NavVecEnv(2, render_mode="human")
    vec = Go2NavVecEnv(2, render_mode="rgb_array", **SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        vec.render()
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="env"):
        vec.render_env(2)
    quiet = Go2NavVecEnv(1)
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None


def test_gymnasium_records_a_batched_video(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers.vector import RecordVideo

    vec = Go2NavVecEnv(2, render_mode="rgb_array", max_episode_steps=5, **SMALL)
    rec = RecordVideo(vec, str(tmp_path), episode_trigger=lambda _: True, video_length=4)
    rec.reset(seed=1)
    for _ in range(5):
        rec.step(np.tile(ACTION, (2, 1)))
    rec.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
