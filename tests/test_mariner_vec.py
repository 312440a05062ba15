"""``MarinerSubgoalVec``: its env ``i`` is ``MarinerSubgoal`` seeded ``s + i``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.config import ConfigError
from pcbf_gym.planning import mariner_math
from pcbf_gym.utils.frames import to_body, to_world
from pcbf_gym.wrappers import MarinerSubgoal, MarinerSubgoalVec, VesselSafetyFilterVec

ID = "pcbf_gym/Go2Nav-v0"
ATOL = 1e-5  # float32 clouds and scales
EPISODE = 25  # short episodes: every env truncates or ends at least twice in 60 steps


def make_vec(n: int, **kw) -> gym.vector.VectorEnv:
    return gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", device="cpu",
                        max_episode_steps=EPISODE, **kw)  # fmt: skip


def actions_toward(rng: np.random.Generator, goal_b: np.ndarray) -> np.ndarray:
    """Noisy commands toward the (sub)goal: the robots meet obstacles and reach goals."""
    toward = goal_b / np.maximum(np.linalg.norm(goal_b, axis=1, keepdims=True), 1e-9)
    acts = rng.uniform(-0.5, 0.5, (len(goal_b), 3))
    acts[:, :2] += toward
    return acts.astype(np.float32)


def compare(obs_v: dict, info_v: dict, i: int, obs: dict, info: dict, key: str) -> None:
    """Env ``i`` of the batched step against the single wrapper's step."""
    assert set(obs_v) == set(obs)
    for k in ("goal", key):
        got = obs_v[k][i].numpy()
        assert got.dtype == obs[k].dtype
        np.testing.assert_allclose(got, obs[k], atol=ATOL, err_msg=k)
    mv, ms = info_v["mariner"], info["mariner"]
    assert set(mv) == set(ms)
    for k in ("index", "valid_any", "updated", "valid"):
        np.testing.assert_array_equal(mv[k][i], ms[k], err_msg=k)
    for k in ("scales", "tips_b", "angles", "subgoal_b"):
        assert mv[k][i].shape == np.shape(ms[k]), k
        np.testing.assert_allclose(mv[k][i], ms[k], atol=ATOL, err_msg=k)
    assert info_v["world"][i] == info["world"]
    for k in ("collision", "success"):
        assert bool(info_v[k][i]) == info[k], k


def run_pair(backend: str, mode: str, n: int, steps: int, seed: int, **cfg) -> dict[str, int]:
    """Step ``MarinerSubgoalVec`` and ``n`` ``MarinerSubgoal`` side by side; assert agreement."""
    vec = MarinerSubgoalVec(make_vec(n, autoreset_mode=mode), backend=backend, **cfg)
    singles = [
        MarinerSubgoal(gym.make(ID, max_episode_steps=EPISODE), backend=backend, **cfg)
        for _ in range(n)
    ]
    key = "subgoal" if vec.config.mode == "add" else "goal"
    obs_v, info_v = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        compare(obs_v, info_v, i, *env.reset(seed=seed + i), key)
    rng = np.random.default_rng(seed)
    done = np.zeros(n, dtype=bool)
    seen = {"resets": 0, "updates": 0, "ended": 0}
    for _ in range(steps):
        acts = actions_toward(rng, obs_v[key].numpy())
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(acts)
        seen["updates"] += int(info_v["mariner"]["updated"].sum())
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP: this step resets env i
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
                seen["resets"] += 1
            else:
                obs, rew, term, trunc, info = env.step(acts[i])
            if mode == "SameStep" and (term or trunc):
                final = info_v["final_obs"]
                assert info_v["_final_obs"][i] and "subgoal" not in final  # left as given
                # the env's own goal (not the subgoal): its norm is the distance to go
                dist = np.linalg.norm(final["goal"][i].numpy())
                assert dist == pytest.approx(info["distance_to_goal"], abs=ATOL)
                np.testing.assert_allclose(info_v["final_info"]["pose"][i], info["pose"])
                obs, info = env.reset()
                seen["resets"] += 1
            compare(obs_v, info_v, i, obs, info, key)
            assert rew_v[i].item() == pytest.approx(rew, abs=1e-4)
            assert bool(term_v[i]) == term and bool(trunc_v[i]) == trunc
            seen["ended"] += term or trunc
            done[i] = (term or trunc) and mode == "NextStep"
    return seen


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_matches_single_wrapper_next_step(backend):
    """4 paper worlds x 60 steps, NEXT_STEP autoresets, the default config."""
    seen = run_pair(backend, "NextStep", n=4, steps=60, seed=3, timing=False)
    assert seen["resets"] >= 4 and seen["ended"] >= 4
    assert seen["updates"] > 4 * 60 // 5  # the regular schedule plus the restarts


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_matches_single_wrapper_same_step(backend):
    """3 worlds x 60 steps, SAME_STEP autoresets; replace mode, the paper's tip rule."""
    cfg = {"every": 3, "mode": "replace", "selection": "tip", "timing": False}
    seen = run_pair(backend, "SameStep", n=3, steps=60, seed=11, config=cfg)
    assert seen["resets"] >= 3


def test_schedule_restarts_per_env_and_timing():
    """An env that autoresets replans at once and then every ``every`` steps of its own."""
    vec = MarinerSubgoalVec(make_vec(2), every=4)
    obs, info = vec.reset(seed=0)
    assert info["mariner"]["updated"].all() and (info["mariner"]["plan_time"] > 0).all()
    stop = np.zeros((2, 3), np.float32)
    for _ in range(3):
        obs, _, _, _, info = vec.step(stop)
        assert not info["mariner"]["updated"].any()
    obs, _, _, _, info = vec.step(stop)
    assert info["mariner"]["updated"].all()
    assert vec.observation_space["subgoal"].shape == (2, 2)
    assert isinstance(obs["subgoal"], torch.Tensor) and obs["subgoal"].dtype == torch.float32
    np.testing.assert_allclose(
        to_body(vec.subgoal_w, info["pose"].numpy()), obs["subgoal"].numpy(), atol=1e-6
    )


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_inside_safety_filter_no_contact(backend):
    """``VesselSafetyFilterVec(MarinerSubgoalVec(env))``, the single pipeline's order:
    full-speed forward commands over 4 envs x 100 steps never touch an obstacle."""
    env = MarinerSubgoalVec(make_vec(4), backend=backend)
    vec = VesselSafetyFilterVec(env, backend="warp")
    assert vec.hold is not None  # the control period reaches the filter through the wrapper
    vec.reset(seed=0)
    forward = np.tile([vec.single_action_space.high[0], 0.0, 0.0], (4, 1)).astype(np.float32)
    contacts = intervened = 0
    for _ in range(100):
        obs, _, _, _, info = vec.step(forward)
        contacts += int(info["collision"].sum())
        intervened += int(info["safety"]["intervened"].sum())
        assert info["mariner"]["subgoal_b"].shape == (4, 2) and "subgoal" in obs
    assert contacts == 0 and intervened > 0


def test_cloud_from_observation():
    """``cloud_source="obs"`` reads the cloud observation; the plans are the same."""
    a = MarinerSubgoalVec(make_vec(2), cloud_source="obs", cloud_key="points")
    b = MarinerSubgoalVec(make_vec(2))
    _, ia = a.reset(seed=5)
    _, ib = b.reset(seed=5)
    np.testing.assert_array_equal(ia["mariner"]["scales"], ib["mariner"]["scales"])


class _DropInfo(gym.vector.VectorWrapper):
    """Removes one info key (an env that does not report it)."""

    def __init__(self, env: gym.vector.VectorEnv, key: str) -> None:
        super().__init__(env)
        self.key = key

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        info.pop(self.key)
        return obs, info


def test_rejects_bad_input():
    with pytest.raises(TypeError, match="VectorEnv"):
        MarinerSubgoalVec(gym.make(ID))
    with pytest.raises(TypeError, match="'target'"):
        MarinerSubgoalVec(make_vec(2), goal_key="target")
    with pytest.raises(TypeError, match="already has"):
        MarinerSubgoalVec(make_vec(2), subgoal_key="goal")
    with pytest.raises(ConfigError, match="cloud_source"):
        MarinerSubgoalVec(make_vec(2), cloud_source="lidar")
    with pytest.raises(ConfigError, match="every"):
        MarinerSubgoalVec(make_vec(2), config={"every": 0})
    vec = MarinerSubgoalVec(make_vec(2))
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 3)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        vec.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        vec.step(np.zeros(3))
    with pytest.raises(KeyError, match="pose"):
        MarinerSubgoalVec(_DropInfo(make_vec(2), "pose")).reset(seed=0)
    with pytest.raises(KeyError, match="points_b"):
        MarinerSubgoalVec(_DropInfo(make_vec(2), "points_b")).reset(seed=0)
    with pytest.raises(KeyError, match="'scan'"):
        MarinerSubgoalVec(make_vec(2), cloud_source="obs", cloud_key="scan").reset(seed=0)


def test_batched_frames_and_commitment_match_single():
    """``to_body``/``to_world`` with ``(B, 3)`` poses and ``commit_needles`` row by row."""
    rng = np.random.default_rng(0)
    poses, pts = rng.normal(size=(6, 3)), rng.normal(size=(6, 2))
    for fn in (to_body, to_world):
        rows = np.array([fn(p, q) for p, q in zip(pts, poses, strict=True)])
        np.testing.assert_allclose(fn(pts, poses), rows, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="pose"):
        to_body(pts, poses[:, :2])
    angles = np.linspace(-np.pi, np.pi, 9, endpoint=False)
    goals, target = rng.normal(size=(6, 9, 2)), rng.normal(size=(6, 2))
    valid = rng.random((6, 9)) < 0.6
    valid[0] = False
    heading = np.where(rng.random(6) < 0.3, np.nan, rng.uniform(-3, 3, 6))
    got = mariner_math.commit_needles(goals, valid, target, angles, heading, 0.5)
    for i in range(6):
        h = None if np.isnan(heading[i]) else heading[i]
        single = mariner_math.commit_needle(goals[i], valid[i], target[i], angles, h, 0.5)
        assert got[i] == single
    cands = mariner_math.candidate_goals(goals, target, segment=True)
    np.testing.assert_array_equal(
        cands[2], mariner_math.candidate_goals(goals[2], target[2], segment=True)
    )


def test_sync_vector_env_of_single_envs():
    """Gymnasium's ``SyncVectorEnv`` (numpy arrays, per-env clouds padded here) plans as
    the batched env does; the constructor's arguments are recorded."""
    sync = gym.make_vec(ID, num_envs=2, vectorization_mode="sync", max_episode_steps=EPISODE)
    a = MarinerSubgoalVec(sync, backend="warp", every=2)
    b = MarinerSubgoalVec(make_vec(2), backend="warp", every=2)
    assert a._saved_kwargs["every"] == 2 and a._saved_kwargs["backend"] == "warp"
    (oa, ia), (ob, ib) = a.reset(seed=1), b.reset(seed=1)
    for _ in range(6):
        assert isinstance(oa["subgoal"], np.ndarray)
        np.testing.assert_allclose(oa["subgoal"], ob["subgoal"].numpy(), atol=ATOL)
        np.testing.assert_array_equal(ia["mariner"]["index"], ib["mariner"]["index"])
        acts = np.tile([0.6, 0.0, 0.3], (2, 1)).astype(np.float32)
        (oa, *_, ia), (ob, *_, ib) = a.step(acts), b.step(acts)
