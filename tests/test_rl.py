"""SB3 agents behind the safety filter: factory, learner feedback, telemetry, PointNet."""

from __future__ import annotations

import importlib.util
import json
import pickle
import re
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from conftest import assert_yaml_rejected
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.logger import KVWriter, Logger

from agents.sb3 import (
    CONFIG_DIR,
    AgentConfig,
    LinearSchedule,
    build_model,
    config_to_dict,
    load_agent_config,
    make_env,
    make_vec_env,
    override_config,
    save_agent_config,
)
from pcbf_gym.config import from_dict
from pcbf_gym.envs.go2_nav import Go2NavEnv
from pcbf_gym.rl import (
    LearnerFeedback,
    PointNetExtractor,
    SafetyTelemetryCallback,
    SaveVecNormalize,
    WorldSchedule,
)
from pcbf_gym.wrappers import GlobalWaypoints, MarinerSubgoal, VesselSafetyFilter

ROOT = Path(__file__).resolve().parents[1]
LIDAR = {"n_rays": 96}
SECTORS = {"mode": "sectors", "n_sectors": 8}
#: The ablation wall 0.9 m ahead of the start: random actions hit it, the filter acts.
NEAR_WALL = {
    "id": "pcbf_gym/Go2NavWall-v0",
    "kwargs": {"lidar": LIDAR, "observation": SECTORS, "world": {"wall": {"wall_x": 0.9}}},
    "max_episode_steps": 100,
    "train_worlds": None,
}
TINY_HYPER = {
    "PPO": {"n_steps": 64, "batch_size": 64, "n_epochs": 1},
    "SAC": {"learning_starts": 32, "batch_size": 32, "buffer_size": 2000, "gradient_steps": 1},
}


def tiny(algo: str = "PPO", **changes: Any) -> AgentConfig:
    data: dict[str, Any] = {
        "algo": algo,
        "n_envs": 2,
        "hyperparameters": TINY_HYPER[algo],
        "policy_kwargs": {"net_arch": [16]},
        "env": {
            "kwargs": {"lidar": LIDAR, "observation": SECTORS},
            "max_episode_steps": 60,
        },
        "eval": {"n_worlds": 2, "freq": 0},
    }
    data.update(changes)
    return from_dict(AgentConfig, data)


def load_script(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(
        f"_script_{name}", ROOT / "scripts" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


class Recorder(BaseCallback):
    """Keeps every step's infos and sampled buffer actions, grouped by rollout."""

    def __init__(self) -> None:
        super().__init__()
        self.rollouts: list[list[dict]] = [[]]
        self.sampled: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.rollouts[-1].extend(self.locals["infos"])
        if "buffer_actions" in self.locals:
            self.sampled.append(np.array(self.locals["buffer_actions"], copy=True))
        return True

    def _on_rollout_end(self) -> None:
        self.rollouts.append([])


class MemoryWriter(KVWriter):
    """SB3 logger output that keeps every dump in memory."""

    def __init__(self) -> None:
        self.dumps: list[dict[str, Any]] = []

    def write(self, key_values: dict, key_excluded: dict, step: int = 0) -> None:
        self.dumps.append(dict(key_values))


# --------------------------------------------------------------------------- training
STACK = {
    "global_waypoints": {"enabled": True, "planner": {"planning_time": 0.05, "seed": 1}},
    "mariner": {"enabled": True},
    "filter": {"enabled": True},
}


@pytest.mark.parametrize(
    ("algo", "vec_env", "extra"),
    [
        ("PPO", "dummy", {}),
        ("PPO", "subproc", {}),
        ("SAC", "dummy", {"learner": {"store_applied_action": True}}),
        ("SAC", "subproc", {"normalize": {"enabled": True, "norm_reward": False}}),
    ],
)
def test_short_training_through_the_full_stack(algo, vec_env, extra):
    cfg = tiny(algo, vec_env=vec_env, **STACK, **extra)
    model = build_model(cfg, seed=0)
    venv = model.get_env()
    for wrapper in (GlobalWaypoints, MarinerSubgoal, VesselSafetyFilter, LearnerFeedback):
        assert all(venv.env_is_wrapped(wrapper))
    space = venv.action_space
    assert np.all(space.low == -1) and np.all(space.high == 1) and space.dtype == np.float32
    assert "subgoal" in venv.observation_space.spaces
    telemetry = SafetyTelemetryCallback()
    model.learn(256, callback=telemetry)
    assert model.num_timesteps >= 256
    assert telemetry.totals.steps + telemetry.window.steps == model.num_timesteps
    assert telemetry.totals.filtered_steps + telemetry.window.filtered_steps == model.num_timesteps
    venv.close()


def test_pointnet_policy_trains_on_clouds():
    cfg = tiny(
        env={"kwargs": {"lidar": LIDAR, "observation": {"mode": "cloud"}}, "max_episode_steps": 60},
        policy_kwargs={
            "features_extractor_class": "PointNetExtractor",
            "features_extractor_kwargs": {"point_layers": [8, 16], "vector_layers": [8]},
            "net_arch": [16],
        },
        normalize={"enabled": True, "obs_keys": ["goal", "last_action"]},
    )
    model = build_model(cfg, seed=0)
    assert isinstance(model.policy.features_extractor, PointNetExtractor)
    model.learn(128)
    assert model.num_timesteps >= 128


# -------------------------------------------------------------------------- telemetry
@pytest.mark.parametrize("use_filter", [True, False])
def test_telemetry_matches_the_episodes(use_filter):
    cfg = tiny(env=NEAR_WALL, filter={"enabled": use_filter})
    model = build_model(cfg, seed=3, env=make_vec_env(cfg, 3))
    writer = MemoryWriter()
    model.set_logger(Logger(folder=None, output_formats=[writer]))
    telemetry, recorder = SafetyTelemetryCallback(), Recorder()
    model.learn(256, callback=CallbackList([recorder, telemetry]))
    rollouts = [r for r in recorder.rollouts if r]
    logged = [d for d in writer.dumps if "safety/steps" in d]
    assert len(rollouts) == len(logged) == len(telemetry.history) == 2
    cost = 0.0
    for infos, dump, row in zip(rollouts, logged, telemetry.history, strict=True):
        collisions = sum(i["cost"] for i in infos)
        cost += collisions
        assert dump["safety/steps"] == row["steps"] == len(infos)
        assert dump["safety/collisions"] == row["collisions"] == collisions
        assert dump["safety/collisions_total"] == cost
        if not use_filter:
            assert "safety/intervention_rate" not in dump
            continue
        safety = [i["safety"] for i in infos]
        du = [np.linalg.norm(s["u_safe"] - s["u_ref"]) for s in safety]
        assert dump["safety/intervention_rate"] == pytest.approx(
            np.mean([s["intervened"] for s in safety])
        )
        assert dump["safety/mean_intervention"] == pytest.approx(np.mean(du))
        assert dump["safety/min_h"] == min(s["h"] for s in safety)
        assert dump["safety/fallbacks"] == sum(s["fallback"] for s in safety)
        assert dump["safety/filter_time_ms"] == pytest.approx(
            1e3 * np.mean([s["filter_time"] for s in safety])
        )
    assert telemetry.total_collisions == cost
    if use_filter:
        assert cost == 0 and telemetry.totals.interventions > 0
    else:
        assert cost > 0  # the random policy hits the wall: the counts are not trivially 0


# ------------------------------------------------------------------ learner feedback
def test_intervention_penalty_is_minus_lambda_du_squared():
    lam = 0.7
    cfg = tiny(env=NEAR_WALL, learner={"intervention_penalty": lam})
    env = make_env(cfg, seed=0)
    env.reset(seed=0)
    low, high = env.unwrapped.action_space.low, env.unwrapped.action_space.high
    penalised = 0
    for _ in range(30):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        s = info["safety"]
        du = np.asarray(s["u_safe"], np.float64) - np.asarray(s["u_ref"], np.float64)
        assert info["reward_intervention"] == pytest.approx(-lam * du.dot(du), abs=1e-12)
        terms = sum(v for k, v in info.items() if k.startswith("reward_"))
        assert reward == pytest.approx(terms)
        expected = 2 * (np.asarray(s["u_safe"]) - low) / (high - low) - 1
        np.testing.assert_allclose(info["applied_action"], expected, atol=1e-6)
        penalised += info["reward_intervention"] < 0
        assert not info["collision"]
        if terminated or truncated:
            break
    assert penalised > 0
    # without a filter there is nothing to penalise; the applied action is the action
    env = make_env(override_config(cfg, use_filter=False), seed=0)
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.array([0.5, -0.5, 0.25], np.float32))
    assert "reward_intervention" not in info
    np.testing.assert_allclose(info["applied_action"], [0.5, -0.5, 0.25], atol=1e-6)


def test_sac_stores_the_applied_action_in_its_replay_buffer(tmp_path):
    cfg = tiny("SAC", env=NEAR_WALL, learner={"store_applied_action": True}, n_envs=1)
    model = build_model(cfg, seed=1)
    assert type(model).__name__ == "AppliedSAC" and isinstance(model, SAC)
    recorder = Recorder()
    model.learn(120, callback=recorder)
    infos = [i for r in recorder.rollouts for i in r]
    applied = np.stack([i["applied_action"] for i in infos])
    sampled = np.concatenate(recorder.sampled)
    stored = model.replay_buffer.actions[: model.replay_buffer.pos, 0]
    np.testing.assert_allclose(stored, applied, atol=1e-6)
    intervened = np.array([i["safety"]["intervened"] for i in infos])
    assert intervened.any()
    assert not np.allclose(stored[intervened], sampled[intervened])
    np.testing.assert_allclose(stored[~intervened], sampled[~intervened], atol=1e-6)
    model.save(tmp_path / "m.zip")
    assert isinstance(SAC.load(tmp_path / "m.zip"), SAC)


def test_world_schedule_cycles_and_shuffles_reproducibly():
    def make(**kw: Any) -> WorldSchedule:
        return WorldSchedule(Go2NavEnv(lidar=LIDAR, observation=SECTORS), **kw)

    env = make(world_ids=range(100, 103))
    names = [env.reset()[1]["world"] for _ in range(4)]
    assert names[0] == names[3] and len(set(names[:3])) == 3
    assert env.reset(options={"world_id": 7})[1]["world"].endswith("007")
    a = make(world_ids=range(1000), shuffle=True)
    b = make(world_ids=range(1000), shuffle=True)
    assert [a.reset(seed=5)[1]["world"]] + [a.reset()[1]["world"] for _ in range(3)] == [
        b.reset(seed=5)[1]["world"]
    ] + [b.reset()[1]["world"] for _ in range(3)]
    with pytest.raises(ValueError, match="integers >= 0"):
        make(world_ids=[-1])


# ----------------------------------------------------------------------------- configs
# rsl_*.yaml are rsl_rl configs (agents.rsl.RslPPOConfig, tests/test_rsl_rl.py)
SB3_CONFIGS = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml") if not p.stem.startswith("rsl_"))


@pytest.mark.parametrize("name", SB3_CONFIGS)
def test_shipped_configs_load_and_round_trip(name, tmp_path):
    cfg = load_agent_config(name)
    assert load_agent_config(save_agent_config(cfg, tmp_path / "c.yaml")) == cfg
    assert config_to_dict(cfg)["algo"] == cfg.algo


@pytest.mark.parametrize(
    ("yaml_text", "culprit"),
    [
        ("n_env: 2", "n_env"),
        ("hyperparameters: {learnin_rate: 0.001}", "learnin_rate"),
        ("hyperparameters: {seed: 3}", "seed"),
        ("policy_kwargs: {net_arc: [8]}", "net_arc"),
        ("policy_kwargs: {features_extractor_class: PointNet}", "PointNet"),
        ("env: {kwargs: {observation: {mdoe: cloud}}}", "mdoe"),
        ("env: {kwarg: {}}", "kwarg"),
        ("filter: {overrides: {qp: {gama: 1.0}}}", "gama"),
        ("filter: {enable: false}", "enable"),
        ("mariner: {overrides: {evry: 2}}", "evry"),
        ("normalize: {norm_ob: true}", "norm_ob"),
        ("learner: {penalty: 1.0}", "penalty"),
        ("eval: {worlds: 3}", "worlds"),
        ("algo: PPOO", "PPOO"),
        ("policy: CnnPolicyy", "CnnPolicyy"),
        ("learner: {store_applied_action: true}", "off-policy"),
        ("eval: {world_start: 50}", "overlap"),
    ],
)
def test_bad_configs_are_rejected_with_a_clear_error(tmp_path, yaml_text, culprit):
    assert_yaml_rejected(load_agent_config, tmp_path / "bad.yaml", yaml_text + "\n", culprit)


@pytest.mark.parametrize(
    ("yaml_text", "key"),
    [
        ('normalize: {enabled: "no"}', "normalize.enabled"),
        ("normalize: {obs_keys: [1]}", "normalize.obs_keys"),
        ("normalize: {clip_obs: 0}", "normalize.clip_obs"),
        ("env: {kwargs: [1]}", "env.kwargs"),
        ("env: {train_worlds: [5, 2]}", "env.train_worlds"),
        ("env: {max_episode_steps: 0}", "env.max_episode_steps"),
        ("global_waypoints: {advance_radius: 0}", "global_waypoints.advance_radius"),
        ("global_waypoints: {exclude: [-1]}", "global_waypoints.exclude[0]"),
        ("mariner: {backend: cuda}", "mariner.backend"),
        ("learner: {intervention_penalty: -1}", "learner.intervention_penalty"),
        ('learner: {store_applied_action: "yes"}', "learner.store_applied_action"),
        ("eval: {n_worlds: 0}", "eval.n_worlds"),
        ("n_envs: 0", "n_envs"),
        ("vec_env: threads", "vec_env"),
        (
            "algo: SAC\nhyperparameters: {action_noise: {type: normal, sigma: abc}}",
            "hyperparameters.action_noise.sigma",
        ),
    ],
)
def test_config_sections_reject_bad_values_naming_the_key(tmp_path, yaml_text, key):
    # the message names the field (as its section key or as Class.field)
    named = rf"\b{re.escape(key.split('.')[-1])}(\[\d+\])? must be "
    assert_yaml_rejected(load_agent_config, tmp_path / "bad.yaml", yaml_text + "\n", named)


@pytest.mark.parametrize("normalize", [True, False])
def test_save_vec_normalize_writes_the_training_statistics(tmp_path, normalize):
    model = build_model(tiny(normalize={"enabled": normalize}, n_envs=1), seed=0)
    model.learn(64)
    path = tmp_path / "best" / "vecnormalize.pkl"
    callback = SaveVecNormalize(path)
    callback.init_callback(model)
    assert callback.on_step()
    if not normalize:
        assert not path.exists()
        return
    with path.open("rb") as f:
        saved = pickle.load(f)
    stats = model.get_vec_normalize_env().obs_rms
    for key, rms in stats.items():
        np.testing.assert_array_equal(saved.obs_rms[key].mean, rms.mean)
    assert saved.ret_rms.count == model.get_vec_normalize_env().ret_rms.count


def test_config_values_resolve():
    hyper = {"learning_rate": "lin_1e-3", "n_steps": 64, "batch_size": 64}
    model = build_model(tiny(hyperparameters=hyper, n_envs=1), seed=0)
    assert isinstance(model.learning_rate, LinearSchedule) and model.lr_schedule(0.5) == 5e-4
    sac = tiny(
        "SAC",
        hyperparameters={
            "train_freq": [1, "episode"],
            "action_noise": {"type": "normal", "sigma": 0.1},
        },
        n_envs=1,
    )
    model = build_model(sac, seed=0)
    assert model.train_freq.unit.value == "episode" and model.action_noise is not None


# ---------------------------------------------------------------------------- PointNet
def test_pointnet_ignores_invalid_points_and_handles_empty_clouds():
    env = Go2NavEnv(lidar={"n_rays": 64}, observation={"mode": "cloud"})
    env = MarinerSubgoal(env)
    space = env.observation_space
    space.seed(0)
    torch.manual_seed(0)
    net = PointNetExtractor(space, point_layers=(16, 32), vector_layers=(8,))
    assert net.features_dim == 40 and net.vector_keys == ("goal", "last_action", "subgoal")
    rng = np.random.default_rng(0)
    batch = 5
    obs = {
        k: torch.as_tensor(np.stack([space[k].sample() for _ in range(batch)])).float()
        for k in space.spaces
    }
    mask = torch.as_tensor(rng.random((batch, 64)) < 0.4).float()
    mask[3] = 0.0  # an all-invalid cloud
    obs["mask"] = mask
    with torch.no_grad():
        f1 = net(obs)
        changed = dict(obs)
        changed["points"] = torch.where(
            mask.bool().unsqueeze(-1), obs["points"], 100 * torch.randn_like(obs["points"])
        )
        f2 = net(changed)
    torch.testing.assert_close(f1, f2, rtol=0, atol=0)
    assert torch.isfinite(f1).all()
    assert torch.count_nonzero(f1[3, :32]) == 0  # empty cloud: zero cloud features
    moved = dict(obs)  # but the valid points do count
    moved["points"] = torch.where(mask.bool().unsqueeze(-1), -obs["points"], obs["points"])
    with torch.no_grad():
        assert not torch.equal(net(moved)[0], f1[0])
    net(obs).sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
    with pytest.raises(TypeError, match="points"):
        PointNetExtractor(Go2NavEnv(lidar={"n_rays": 64}, observation=SECTORS).observation_space)


# ------------------------------------------------------------------ train / evaluate CLI
def test_train_then_evaluate_scripts(tmp_path, capsys):
    cfg_path = save_agent_config(
        tiny(normalize={"enabled": True}, eval={"n_worlds": 1, "freq": 64}), tmp_path / "tiny.yaml"
    )
    train, evaluate = load_script("train"), load_script("evaluate")
    run = tmp_path / "run"
    args = ["--config", str(cfg_path), "--timesteps", "128", "--out", str(run), "--no-progress"]
    assert train.main([*args, "-v", "0", "--checkpoint-freq", "64", "--no-mariner"]) == 0
    for name in ("config.yaml", "final_model.zip", "vecnormalize.pkl", "summary.json"):
        assert (run / name).exists(), name
    assert (run / "best" / "best_model.zip").exists()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps"] == 128 and summary["training_safety"]["steps"] == 128
    assert summary["eval"]["success_rate"] is not None
    out = tmp_path / "eval.json"
    common = ["--n-worlds", "2", "--max-episode-steps", "40", "--quiet", "--json"]
    assert evaluate.main(["--model", str(run), *common, str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["settings"]) == {"on", "off"}
    for setting, data in result["settings"].items():
        s = data["summary"]
        assert s["episodes"] == 2 and len(data["episodes"]) == 2 and 0 <= s["success_rate"] <= 1
        assert (s["intervention_rate"] is None) == (setting == "off")
    assert [e["world_id"] for e in data["episodes"]] == [100_000, 100_001]
    scripted = tmp_path / "perf.json"
    args = ["--agent", "performance", "--config", str(cfg_path), "--filter", "on", "--mariner"]
    assert evaluate.main([*args, *common, str(scripted)]) == 0
    perf = json.loads(scripted.read_text())["settings"]["on"]["summary"]
    assert perf["contact_steps"] == 0
    table = capsys.readouterr().out
    assert "| performance | on | 2 |" in table
    assert evaluate.main(["--model", str(tmp_path / "missing.zip")]) == 2
    assert evaluate.main(["--model", str(run), "--mariner", *common, str(out)]) == 2
    assert "trained on" in capsys.readouterr().err


def test_train_script_rejects_unknown_keys(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"algo": "PPO", "hyperparameter": {}}))
    assert load_script("train").main(["--config", str(bad)]) == 2
    assert "hyperparameter" in capsys.readouterr().err


def test_learner_env_passes_the_sb3_env_checker():
    check_env(make_env(tiny(), seed=0))


def test_agent_env_speaks_physical_units():
    env = make_env(tiny(), learner=False, seed=0)
    assert isinstance(env.action_space, gym.spaces.Box)
    np.testing.assert_array_equal(env.action_space.high, [1.0, 1.0, 2.0])
    assert not any(isinstance(w, LearnerFeedback) for w in _wrappers(env))


def _wrappers(env: gym.Env) -> list[gym.Env]:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(env)
        env = env.env
    return out


def test_learner_stack_rebuilds_from_its_spec():
    env = make_env(tiny(**STACK), seed=0, world_ids=range(5, 8), shuffle_worlds=True)
    names = [w.name for w in env.spec.additional_wrappers]
    assert names == [
        "WorldSchedule",
        "GlobalWaypoints",
        "MarinerSubgoal",
        "VesselSafetyFilter",
        "LearnerFeedback",
        "RescaleAction",
    ]
    remade = gym.make(env.spec)
    assert [type(w).__name__ for w in _wrappers(remade)][:6] == names[::-1]


def test_plot_training_reads_progress_and_plots(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "plot_training", Path(__file__).resolve().parents[1] / "scripts" / "plot_training.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for seed, succ in ((0, 0.5), (1, 0.7)):
        logs = tmp_path / f"ppo_filter_s{seed}" / "logs"
        logs.mkdir(parents=True)
        (logs / "progress.csv").write_text(
            "time/total_timesteps,rollout/success_rate,safety/collisions_total\n"
            f"100,0.1,0\n200,{succ},0\n"
        )
    assert (
        mod.main(
            [
                str(tmp_path / "ppo_filter_s0"),
                str(tmp_path / "ppo_filter_s1"),
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert (tmp_path / "learning_curves.png").stat().st_size > 1000
