"""rsl_rl PPO on the batched env: the VecEnv adapter, the flat observation, a short
training run, its exported policy on the single env and its evaluation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

pytest.importorskip("rsl_rl", reason="needs rsl_rl: pip install 'pcbf-gym[rsl-rl]'")

import pcbf_gym  # noqa: F401  (registers the ids)
from agents.rsl import (
    LAYOUT_FILE,
    POLICY_FILE,
    RslAgent,
    RslPPOConfig,
    load_policy,
    load_rsl_config,
    make_rsl_vec_env,
)
from agents.sb3 import make_env
from pcbf_gym.config import from_dict
from pcbf_gym.rl.rsl_vec import POLICY_GROUP, ObservationLayout, RslVecEnv
from pcbf_gym.utils.checks import ConfigError

ROOT = Path(__file__).resolve().parents[1]
ID = "pcbf_gym/Go2Nav-v0"
ENV_KW = {"observation": {"mode": "sectors", "n_sectors": 8}, "lidar": {"n_rays": 64}}
SMALL = {
    "num_envs": 8,
    "iterations": 2,
    "runner": {"num_steps_per_env": 8, "save_interval": 1},
    "algorithm": {"num_mini_batches": 2, "num_learning_epochs": 2},
    "policy": {"actor_hidden_dims": [16], "critic_hidden_dims": [16]},
    "env": {"id": ID, "kwargs": ENV_KW, "max_episode_steps": 12},
    "eval": {"n_worlds": 2},
}


def _cfg(**changes) -> RslPPOConfig:
    return from_dict(RslPPOConfig, {**SMALL, **changes})


def test_shipped_config_loads_and_builds_the_runner_dict():
    cfg = load_rsl_config("rsl_ppo")
    train = cfg.train_cfg()
    assert train["obs_groups"] == {"actor": [POLICY_GROUP], "critic": [POLICY_GROUP]}
    assert train["algorithm"]["class_name"] == "PPO"
    assert train["actor"]["distribution_cfg"]["class_name"] == "GaussianDistribution"
    assert cfg.filter.enabled and cfg.agent_config().vec_env == "batched"
    with pytest.raises(ConfigError, match="store_applied_action"):
        _cfg(learner={"store_applied_action": True})
    with pytest.raises(ConfigError, match="overlap"):
        _cfg(eval={"world_start": 10})


def test_layout_sorts_keys_and_flattens_batches_and_single_observations():
    layout = ObservationLayout({"points": (2, 3), "goal": (2,), "mask": (2,)})
    assert layout.keys == ("goal", "mask", "points") and layout.dim == 10
    obs = {
        "points": np.arange(12, dtype=np.float32).reshape(2, 2, 3),
        "goal": np.array([[1, 2], [3, 4]], np.float32),
        "mask": np.array([[True, False], [False, True]]),
    }
    flat = layout.flatten({k: torch.as_tensor(v) for k, v in obs.items()})
    assert flat.dtype == torch.float32 and flat.shape == (2, 10)
    np.testing.assert_array_equal(flat[1].numpy(), [3, 4, 0, 1, 6, 7, 8, 9, 10, 11])
    one = layout.flatten_one({k: v[1] for k, v in obs.items()})
    np.testing.assert_array_equal(one.numpy(), flat[1:].numpy())
    with pytest.raises(ConfigError, match="missing"):
        layout.flatten({"goal": obs["goal"]})
    with pytest.raises(ConfigError, match="shape"):
        layout.flatten({**obs, "goal": obs["goal"][:, :1]})
    with pytest.raises(ConfigError, match="shapes"):
        ObservationLayout({"goal": (0,)})
    with pytest.raises(TypeError, match="Dict"):
        ObservationLayout.from_space(gym.spaces.Box(-1, 1, (3,)))


def test_adapter_shapes_dtypes_dones_timeouts_and_episode_log():
    venv = make_rsl_vec_env(_cfg(num_envs=4), seed=0)
    assert (venv.num_envs, venv.num_actions, venv.max_episode_length) == (4, 3, 12)
    assert venv.layout.keys == ("goal", "last_action", "sectors") and venv.layout.dim == 13
    obs = venv.get_observations()
    assert obs[POLICY_GROUP].shape == (4, 13) and obs[POLICY_GROUP].dtype == torch.float32
    for step in range(1, 13):
        obs, rewards, dones, extras = venv.step(torch.zeros(4, 3))  # standing still
        assert rewards.shape == (4,) and rewards.dtype == torch.float32
        assert dones.shape == (4,) and dones.dtype == torch.long
        assert extras["time_outs"].dtype == torch.bool
        if step < 12:
            assert not dones.any() and "log" not in extras
            assert venv.episode_length_buf.tolist() == [step] * 4
    assert dones.tolist() == [1] * 4 and extras["time_outs"].all()  # the 12-step limit
    ended = dones.bool()
    log = extras["log"]
    assert set(log) == {
        "/episode/success",
        "/episode/collision",
        "/episode/contact_steps",
        "/episode/intervention_rate",
    }
    assert all(v.shape == (int(ended.sum()),) for v in log.values())
    assert extras["final_obs"][POLICY_GROUP].shape == (4, 13)
    assert venv.episode_length_buf.eq(0).all()
    summary = venv.summary()
    assert summary["steps"] == 48 and summary["episodes"] == int(ended.sum())
    assert summary["final_window"] == summary["episodes"]
    with pytest.raises(ConfigError, match="actions"):
        venv.step(torch.zeros(3, 3))
    with pytest.raises(ConfigError, match="finite"):
        venv.step(torch.full((4, 3), float("nan")))
    with pytest.raises(ValueError, match="init_at_random_ep_len"):
        venv.episode_length_buf = torch.zeros(4, dtype=torch.long)


def test_adapter_clips_actions_into_the_learner_box():
    venv = make_rsl_vec_env(_cfg(num_envs=2), seed=0, use_filter=False)
    obs, *_ = venv.step(torch.full((2, 3), 5.0))
    last_action = obs[POLICY_GROUP][:, 2:5]  # after goal (2): the applied physical command
    high = venv.env.unwrapped.single_action_space.high
    np.testing.assert_allclose(last_action.numpy(), np.tile(high, (2, 1)))


def test_adapter_needs_same_step_autoreset():
    env = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", **ENV_KW)
    with pytest.raises(ConfigError, match="SAME_STEP"):
        RslVecEnv(env)


def test_flat_observation_of_the_single_env_is_the_batched_row():
    n, seed = 3, 5
    kw = {**ENV_KW, "max_episode_steps": 12}
    vec = gym.make_vec(
        ID, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", **kw
    )
    venv = RslVecEnv(vec, seed=seed)
    singles = [gym.make(ID, **kw) for _ in range(n)]
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    rng = np.random.default_rng(1)
    box = vec.single_action_space
    for _ in range(8):
        batch = venv.get_observations()[POLICY_GROUP]
        for i in range(n):
            one = venv.layout.flatten_one(obs[i])[0]
            np.testing.assert_allclose(batch[i].numpy(), one.numpy(), atol=1e-4)
        actions = rng.uniform(box.low, box.high, (n, 3)).astype(np.float32)
        venv.step(torch.as_tensor(actions))
        obs = [env.step(a)[0] for env, a in zip(singles, actions, strict=True)]


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rsl") / "run"
    config = out.parent / "small.yaml"
    config.write_text(yaml.safe_dump(SMALL))
    cmd = [
        sys.executable,
        str(ROOT / "scripts" / "train_rsl.py"),
        "--config",
        str(config),
        "--seed",
        "3",
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    return out, done.stdout


def test_training_runs_and_saves(trained_run):
    out, stdout = trained_run
    for name in (POLICY_FILE, LAYOUT_FILE, "config.yaml", "summary.json", "model_1.pt"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 8 * 8 * 2 and summary["num_envs"] == 8
    assert summary["steps_per_s"] > 0 and summary["wall_time_s"] > 0
    assert summary["episodes"] >= 8 and summary["filter"] is True
    assert 0.0 <= summary["final_success_rate"] <= 1.0
    assert "env steps" in stdout
    assert load_rsl_config(out / "config.yaml") == from_dict(RslPPOConfig, SMALL)
    assert any(p.name.startswith("events.out.tfevents") for p in out.iterdir())


def test_saved_policy_acts_on_the_single_env(trained_run):
    out, _ = trained_run
    cfg = load_rsl_config(out / "config.yaml")
    env = make_env(cfg.agent_config(), learner=False)
    agent = RslAgent.load(out, env.action_space)
    policy = load_policy(out)
    obs, _ = env.reset(seed=0, options={"world_id": 100_000})
    for _ in range(5):
        u = agent.act(obs)
        assert u.shape == (3,) and u.dtype == np.float32
        assert np.all(u >= env.action_space.low) and np.all(u <= env.action_space.high)
        unit = np.clip(policy.actor(policy.layout.flatten_one(obs)).detach().numpy()[0], -1, 1)
        span = env.action_space.high - env.action_space.low
        np.testing.assert_allclose(u, env.action_space.low + span * (unit + 1) / 2, atol=1e-6)
        obs, *_ = env.step(u)
    with pytest.raises(ConfigError, match="deterministic"):
        policy.predict(obs, deterministic=False)
    with pytest.raises(FileNotFoundError, match="rsl_rl run"):
        load_policy(out.parent)


def test_evaluate_runs_on_the_saved_run(trained_run, run_script, tmp_path):
    out, _ = trained_run
    report = tmp_path / "eval.json"
    done = run_script("evaluate.py", "--model", out, "--n-worlds", 2, "--json", report, "--quiet")
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(report.read_text())
    assert set(result["settings"]) == {"on", "off"}
    for setting in result["settings"].values():
        assert [e["world_id"] for e in setting["episodes"]] == [100_000, 100_001]
    assert result["settings"]["on"]["summary"]["intervention_rate"] is not None
    bad = run_script("evaluate.py", "--model", out, "--n-worlds", 1, "--stochastic")
    assert bad.returncode == 2 and "stochastic" in bad.stderr


def test_max_minutes_stops_at_the_first_checkpoint_past_the_limit(tmp_path, monkeypatch):
    """``--max-minutes``: learning runs in save_interval chunks; none starts past the limit."""
    import importlib.util

    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location("train_rsl", ROOT / "scripts" / "train_rsl.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    cfg = _cfg(iterations=3)
    summary = script.train(cfg, 0, tmp_path / "run", max_minutes=1e-6)
    assert summary["iterations"] == 1 and summary["steps"] == 8 * 8
    assert summary["max_minutes"] == 1e-6
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["iterations"] == 1
    with pytest.raises(SystemExit):
        script.parse_args(["--max-minutes", "0"])


def test_plot_rsl_reads_the_run_and_its_csv(trained_run, tmp_path, run_script):
    out, _ = trained_run
    res = run_script("plot_rsl.py", out, "--csv", tmp_path, "--out", tmp_path / "c.png")
    assert res.returncode == 0, res.stderr
    assert "2 iterations, 128 env steps" in res.stdout
    table = (tmp_path / f"{out.name}.csv").read_text().splitlines()
    assert table[0] == "iteration,steps,wall_s,success,intervention_rate,collision,mean_reward"
    assert [row.split(",")[:2] for row in table[1:]] == [["0.0", "64.0"], ["1.0", "128.0"]]
    assert (tmp_path / "c.png").stat().st_size > 0
    again = run_script("plot_rsl.py", tmp_path / f"{out.name}.csv", "--wall")
    assert again.returncode == 0 and "2 iterations" in again.stdout
    bad = run_script("plot_rsl.py", tmp_path)
    assert bad.returncode != 0 and "no TensorBoard events" in bad.stderr
