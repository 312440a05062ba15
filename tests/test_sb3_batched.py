"""SB3 on the device-batched env: SAME_STEP autoreset, the SB3VecEnv adapter, the
batched learner feedback, world id ranges and the safe-RL study configs."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import same_step_ends
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import pcbf_gym  # noqa: F401  (registers the ids)
from agents.sb3.config import config_to_dict, load_agent_config
from agents.sb3.factories import build_model, make_vec_env
from pcbf_gym.config import replace
from pcbf_gym.rl import PPOLagrangian, SafetyTelemetryCallback
from pcbf_gym.rl.sb3_vec import SB3VecEnv
from pcbf_gym.rl.wrappers import LearnerFeedback, LearnerFeedbackVec, intervention_reward
from pcbf_gym.utils.checks import ConfigError
from pcbf_gym.wrappers import VesselSafetyFilter, VesselSafetyFilterVec

ID = "pcbf_gym/Go2Nav-v0"
SHORT = {"max_episode_steps": 12, "lidar": {"n_rays": 64}}
STUDY = Path(__file__).resolve().parents[1] / "configs" / "rl" / "safe_rl"


def _batched(n: int, **kw):
    return gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, **kw)  # fmt: skip


def _actions(rng, n, box):
    return rng.uniform(box.low, box.high, (n, 3)).astype(np.float32)


def test_same_step_matches_sync_vector_env():
    """Env i resets within the step its episode ends, exactly as Gymnasium's SyncVectorEnv."""
    kw = {**SHORT, "lidar": {"n_rays": 64, "range_noise_std": 0.02, "dropout_prob": 0.2}}
    n = 3
    vec = _batched(n, **kw)
    sync = SyncVectorEnv([lambda: gym.make(ID, **kw) for _ in range(n)],
                         autoreset_mode=AutoresetMode.SAME_STEP)  # fmt: skip
    rng = np.random.default_rng(0)

    def act(_obs):
        return _actions(rng, n, vec.single_action_space)

    ended = 0
    for iv, is_, done in same_step_ends(vec, sync, act, 40, seed=3, obs_atol=1e-4):
        ended += done.sum()
        for i in np.flatnonzero(done):
            for k, v in is_["final_obs"][i].items():
                np.testing.assert_allclose(iv["final_obs"][k][i].numpy(), v, atol=1e-4)
            assert bool(iv["final_info"]["success"][i]) == bool(is_["final_info"]["success"][i])
            assert float(iv["sim_time"][i]) == 0.0  # the main info is the new episode's
    assert ended >= 6


def test_autoreset_mode_is_validated():
    for bad in ("sometimes", AutoresetMode.DISABLED):
        with pytest.raises(ConfigError, match="autoreset_mode"):
            gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                         autoreset_mode=bad)  # fmt: skip
    assert _batched(2).metadata["autoreset_mode"] is AutoresetMode.SAME_STEP


def test_world_id_range_keeps_draws_inside():
    env = gym.make(ID, world={"id_range": [5, 7]})
    names = {env.reset(seed=s)[1]["world"] for s in range(12)}
    assert names == {"paper_005", "paper_006"}
    vec = _batched(4, world={"id_range": [5, 7]}, **SHORT)
    vec.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(30):
        vec.step(_actions(rng, 4, vec.single_action_space))
        assert set(vec.worlds.names) <= {"paper_005", "paper_006"}
    for bad in ([7, 7], [3, 1]):
        with pytest.raises(ConfigError, match="id_range"):
            gym.make(ID, world={"id_range": bad})
    with pytest.raises(ConfigError, match="id_range"):
        gym.make(ID, world={"source": "wall", "id_range": [0, 3]})


def test_adapter_terminal_observation_and_infos():
    n = 3
    venv = SB3VecEnv(_batched(n, **SHORT))
    venv.seed(5)
    obs = venv.reset()
    assert set(obs) == set(venv.observation_space.spaces)
    assert all(isinstance(v, np.ndarray) for v in obs.values())
    rng = np.random.default_rng(2)
    seen_trunc = False
    for _ in range(29):
        obs, rew, dones, infos = venv.step(_actions(rng, n, venv.action_space))
        assert rew.dtype == np.float32 and dones.shape == (n,) and len(infos) == n
        for i, info in enumerate(infos):
            assert "points_b" not in info and isinstance(info["cost"], float)
            assert info["is_success"] == bool(info["success"])
            if dones[i]:
                term = info["terminal_observation"]
                assert set(term) == set(obs) and info["episode"]["l"] >= 1
                seen_trunc |= info["TimeLimit.truncated"]
            else:
                assert "terminal_observation" not in info
    assert seen_trunc  # 12-step episodes must have hit the time limit


def test_adapter_seeds_like_the_single_env():
    venv = SB3VecEnv(_batched(2, **SHORT))
    venv.seed(11)
    obs = venv.reset()
    single, _ = gym.make(ID, **SHORT).reset(seed=12)
    for k, v in single.items():
        np.testing.assert_allclose(obs[k][1], v, atol=1e-4)


def test_adapter_passes_per_env_options():
    venv = SB3VecEnv(_batched(3, **SHORT))
    venv.set_options([{"world_id": 4}, {}, {"world_id": 9}])
    venv.reset()
    names = venv.env.unwrapped.worlds.names
    assert names[0] == "paper_004" and names[2] == "paper_009"
    venv.set_options({"world_id": 2})
    venv.reset()
    assert set(venv.env.unwrapped.worlds.names) == {"paper_002"}


def test_adapter_needs_same_step():
    env = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", **SHORT)
    with pytest.raises(ConfigError, match="SAME_STEP"):
        SB3VecEnv(env)


def test_adapter_attributes():
    venv = SB3VecEnv(_batched(2, **SHORT))
    assert venv.get_attr("dt") == [0.1, 0.1]
    assert venv.get_attr("dt", indices=1) == [0.1]
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    with pytest.raises(ConfigError, match="indices"):
        venv.set_attr("foo", 1, indices=[0])
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()


def test_learner_feedback_vec_matches_single():
    """Penalty, applied action and is_success agree with the single-env wrapper."""
    kw = {"lidar": {"n_rays": 128}}
    n, lam = 2, 0.7
    vec = LearnerFeedbackVec(
        VesselSafetyFilterVec(_batched(n, **kw), timing=False), intervention_penalty=lam
    )
    singles = [
        LearnerFeedback(VesselSafetyFilter(gym.make(ID, **kw), timing=False), lam) for _ in range(n)
    ]
    vec.reset(seed=0)
    for i, s in enumerate(singles):
        s.reset(seed=i)
    a = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (n, 1))
    for _ in range(15):
        _, rv, _, _, iv = vec.step(a)
        for i, s in enumerate(singles):
            _, rs, _, _, info = s.step(a[i])
            assert rv[i] == pytest.approx(rs, abs=1e-4)
            assert iv["reward_intervention"][i] == pytest.approx(info["reward_intervention"],
                                                                 abs=1e-6)  # fmt: skip
            np.testing.assert_allclose(iv["applied_action"][i], info["applied_action"], atol=1e-6)
    with pytest.raises(ValueError, match="intervention_penalty"):
        LearnerFeedbackVec(_batched(1), intervention_penalty=-1.0)


def test_intervention_reward_batched_and_single():
    safety = {"u_safe": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
              "u_ref": np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])}  # fmt: skip
    np.testing.assert_allclose(intervention_reward(safety, 0.5), [-0.5, -2.0])
    one = {k: v[1] for k, v in safety.items()}
    assert float(intervention_reward(one, 0.5)) == -2.0


def _study(name: str):
    return load_agent_config(STUDY / f"{name}.yaml")


ARMS = ("ppo", "ppo_lagrangian", "ppo_lagrangian_tight", "ppo_filter", "ppo_filter_penalty")


def test_study_arms_differ_only_where_they_should():
    arm_keys = {"algo", "filter", "learner"}
    lagrangian = {"cost_limit", "lagrangian_lr", "lagrangian_init"}
    base = config_to_dict(_study("ppo"))
    for name in ARMS:
        d = config_to_dict(_study(name))
        for key in set(base) | set(d):
            if key in arm_keys:
                continue
            if key == "hyperparameters":
                strip = {k: v for k, v in d[key].items() if k not in lagrangian}
                assert strip == base[key], name
            else:
                assert d[key] == base[key], (name, key)
    assert _study("ppo_lagrangian_tight").hyperparameters["cost_limit"] == 0.02
    assert _study("ppo_filter_penalty").learner.intervention_penalty == 1.0
    assert _study("ppo_filter").filter.enabled and not _study("ppo").filter.enabled


def test_batched_rejects_the_global_planner():
    cfg = _study("ppo_filter")
    with pytest.raises(ConfigError, match=r"global_waypoints\.enabled"):
        replace(cfg, global_waypoints=replace(cfg.global_waypoints, enabled=True))


def test_batched_stack_with_mariner():
    cfg = _study("ppo_filter")
    env = {**cfg.env.kwargs, "lidar": {"n_rays": 64}}
    cfg = replace(cfg, n_envs=2, env=replace(cfg.env, kwargs=env),
                  mariner=replace(cfg.mariner, enabled=True))  # fmt: skip
    venv = make_vec_env(cfg, seed=0)
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((2, 3), np.float32))
    assert "mariner" in infos[0] and "safety" in infos[0]
    venv.close()


@pytest.mark.parametrize("name", ["ppo_lagrangian", "ppo_filter_penalty"])
def test_batched_training_runs_through_the_stack(name):
    """A few hundred steps of PPO-Lagrangian / penalised filtered PPO on the batched env."""
    cfg = _study(name)
    hyper = {**cfg.hyperparameters, "n_steps": 16, "batch_size": 64, "n_epochs": 1}
    env = {**cfg.env.kwargs, "lidar": {"n_rays": 64}, "max_episode_steps": 20}
    cfg = replace(cfg, n_envs=8, hyperparameters=hyper, env=replace(cfg.env, kwargs=env))
    venv = make_vec_env(cfg, seed=0)
    model = build_model(cfg, 0, env=venv, verbose=0)
    telemetry = SafetyTelemetryCallback()
    model.learn(256, callback=telemetry)
    assert model.num_timesteps == 256
    assert telemetry.totals.steps + telemetry.window.steps == 256
    if isinstance(model, PPOLagrangian):
        assert model.multiplier.value >= 0.0
    else:
        assert telemetry.total_collisions == 0.0
    venv.close()
