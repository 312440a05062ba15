"""rsl_rl PPO on the batched env: the VecEnv adapter (on the device without host syncs,
its log and totals against a host recount), the flat observation, a short training run,
its exported policy on the single env and its evaluation."""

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
from pcbf_gym.rl.episode_tally import LOG_KEYS, EpisodeTally
from pcbf_gym.rl.rsl_vec import POLICY_GROUP, ObservationLayout, RslVecEnv
from pcbf_gym.rl.wrappers import LearnerFeedbackVec, RescaleActionVec, intervention_reward
from pcbf_gym.utils.checks import ConfigError
from pcbf_gym.utils.host_sync import forbid_host_sync
from pcbf_gym.wrappers import MarinerSubgoalVec, VesselSafetyFilterVec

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
# the same on the device path: worlds from a pool of 16, no host sync per step
DEVICE_SMALL = {**SMALL, "env": {**SMALL["env"], "rng": "device", "train_worlds": [0, 16]}}
# a wall 0.15 m ahead, the goal 1 m behind: random commands collide (without ending the
# episode), reach the goal or time out, so episodes of every kind end at staggered steps
WALL = {**ENV_KW, "max_episode_steps": 10, "success_radius": 0.8, "terminate_on_collision": False,
        "world": {"source": "wall", "wall": {"wall_x": 0.7, "goal": (-1.0, 0.0)}}}  # fmt: skip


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
    venv = make_rsl_vec_env(_cfg(num_envs=4), seed=0)  # rng="host", filter on
    assert (venv.num_envs, venv.num_actions, venv.max_episode_length) == (4, 3, 12)
    assert venv.layout.keys == ("goal", "last_action", "sectors") and venv.layout.dim == 13
    assert venv.steps_per_log == SMALL["runner"]["num_steps_per_env"] == 8
    obs = venv.get_observations()
    assert obs[POLICY_GROUP].shape == (4, 13) and obs[POLICY_GROUP].dtype == torch.float32
    for step in range(1, 17):
        obs, rewards, dones, extras = venv.step(torch.zeros(4, 3))  # standing still
        assert rewards.shape == (4,) and rewards.dtype == torch.float32
        assert dones.shape == (4,) and dones.dtype == torch.long
        assert extras["time_outs"].dtype == torch.bool
        assert extras["final_obs"][POLICY_GROUP].shape == (4, 13)
        assert ("log" in extras) == (step % 8 == 0)  # once per rollout of the runner
        if step < 12:
            assert not dones.any()
            assert venv.episode_length_buf.tolist() == [step] * 4
        if step == 8:  # no episode has ended yet
            assert set(extras["log"]) == set(LOG_KEYS)
            assert all(v.shape == () and v.isnan() for v in extras["log"].values())
        if step == 12:  # the 12-step limit
            assert dones.tolist() == [1] * 4 and extras["time_outs"].all()
            assert venv.episode_length_buf.eq(0).all()
    log = extras["log"]  # the 4 episodes that ended at step 12
    assert all(v.shape == () and v.dtype == torch.float32 for v in log.values())
    assert log["/episode/success"] == 0 and log["/episode/contact_steps"] == 0
    assert 0 <= log["/episode/intervention_rate"] <= 1
    summary = venv.summary()
    assert summary["steps"] == 64 and summary["episodes"] == 4
    assert summary["final_window"] == 4 and summary["nonfinite_actions"] == 0
    with pytest.raises(ConfigError, match="actions"):
        venv.step(torch.zeros(3, 3))
    # the filter's device path stops non-finite actions (flagged); the adapter counts them
    _, _, _, extras = venv.step(torch.full((4, 3), float("nan")))
    assert venv.summary()["nonfinite_actions"] == 4
    with pytest.raises(ValueError, match="init_at_random_ep_len"):
        venv.episode_length_buf = torch.zeros(4, dtype=torch.long)


class _DeviceSafety(gym.vector.VectorWrapper):
    """A stand-in for the device-resident filter: the forward command capped at 0.6 m/s,
    a non-finite proposal's env stopped, ``info["safety"]`` as device tensors."""

    def step(self, actions):
        u_ref = torch.as_tensor(actions, dtype=torch.float32)
        finite = torch.isfinite(u_ref).all(dim=1, keepdim=True)
        u_safe = torch.where(finite, u_ref, 0.0)
        u_safe = torch.cat((u_safe[:, :1].clamp(max=0.6), u_safe[:, 1:]), dim=1)
        obs, reward, term, trunc, info = self.env.step(u_safe)
        intervened = (u_safe != u_ref).any(dim=1)
        info["safety"] = {"u_ref": u_ref, "u_safe": u_safe, "intervened": intervened}
        return obs, reward, term, trunc, info


class _Recorder(gym.vector.VectorWrapper):
    """Keeps every step's ``(actions, obs, reward, terminated, truncated, info)`` (no copy)."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = []

    def step(self, actions):
        out = self.env.step(actions)
        self.steps.append((actions, *out))
        return out


def _device_env(n: int, safety: str | None):
    """A device-rng env on the CPU; the filter (or its stand-in), Mariner optional."""
    env = gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point",
                       autoreset_mode="SameStep", rng="device", **WALL)  # fmt: skip
    if safety == "mariner":  # Mariner's device path, then the filter's stand-in
        env = MarinerSubgoalVec(env, backend="warp", every=4)
    if safety in ("device", "mariner"):
        env = _DeviceSafety(env)
    elif safety == "filter":  # today's filter: numpy info["safety"], host round trips
        env = VesselSafetyFilterVec(env, backend="warp")
    return env


def _device_stack(n: int, safety: str | None, window: int, every: int):
    rec = _Recorder(RescaleActionVec(LearnerFeedbackVec(_device_env(n, safety), 0.5)))
    return RslVecEnv(rec, seed=0, window=window, steps_per_log=every), rec


def _recount(steps, n: int, window: int, every: int):
    """The log windows, totals and episode lengths of a recorded run, env by env on the host."""
    contact, intervened, length = (np.zeros(n, np.int64) for _ in range(3))
    episodes, since, logs = [], [], []
    totals = {"contact_steps": 0, "interventions": 0, "nonfinite_actions": 0}
    for t, (actions, _, _, term, trunc, info) in enumerate(steps, 1):
        done = np.asarray(term) | np.asarray(trunc)
        for i in range(n):
            src = info["final_info"] if done[i] else info  # the ended step's values
            hit = bool(src["collision"][i])
            contact[i] += hit
            length[i] += 1
            totals["contact_steps"] += hit
            if "safety" in info:
                changed = bool(np.asarray(info["safety"]["intervened"])[i])
                intervened[i] += changed
                totals["interventions"] += changed
            totals["nonfinite_actions"] += not np.isfinite(np.asarray(actions)[i]).all()
            if done[i]:
                rate = intervened[i] / length[i]
                ep = [bool(src["success"][i]), contact[i] > 0, contact[i], rate]
                episodes.append(ep)
                since.append(ep)
                contact[i] = intervened[i] = length[i] = 0
        if t % every == 0:
            logs.append(np.mean(since, axis=0) if since else np.full(4, np.nan))
            since = []
    recent = [e[0] for e in episodes[-window:]]
    summary = {
        "steps": n * len(steps),
        "episodes": len(episodes),
        "successes": sum(e[0] for e in episodes),
        "collision_episodes": sum(e[1] for e in episodes),
        **totals,
        "final_success_rate": float(np.mean(recent)) if recent else None,
        "final_window": len(recent),
    }
    return logs, summary, length


@pytest.mark.parametrize("safety", [None, "device", "mariner", "filter"])
def test_device_step_has_no_host_sync_and_logs_the_host_recount(safety):
    """The step of the rsl stack on a device-rng env never reads the device (bare, under a
    device-tensor filter's stand-in, under Mariner's device path, under the Vessel
    filter's device path); every ``extras["log"]``, the summary and the episode lengths
    equal a host recount."""
    n, window, every = 8, 3, 8
    venv, rec = _device_stack(n, safety, window, every)
    gen = torch.Generator().manual_seed(1)
    logs, out = [], []
    venv.step(torch.zeros(n, 3))  # the kernels' buffers and views are built on a first step
    with forbid_host_sync():
        for t in range(40):
            a = torch.rand(n, 3, generator=gen) * 2.4 - 1.2  # some outside [-1, 1]: clipped
            if t == 5:
                a[1] = float("nan")  # that env stops, counted, no NaN reward
            obs, rewards, _, extras = venv.step(a)
            out += [rewards, obs[POLICY_GROUP]]
            assert ("final_obs" in extras) == (safety != "mariner")  # no subgoal in it
            if "log" in extras:
                logs.append(extras["log"])
    assert all(torch.isfinite(x).all() for x in out)
    want_logs, want, lengths = _recount(rec.steps, n, window, every)
    assert want["episodes"] > 2 * window and 0 < want["successes"] < want["episodes"]
    if safety != "filter":  # the Vessel filter keeps the robots off the wall
        assert want["contact_steps"] > want["collision_episodes"] > 0  # repeated contacts
    assert want["nonfinite_actions"] == 1
    assert (want["interventions"] > 0) == (safety is not None)
    keys = LOG_KEYS if safety else LOG_KEYS[:-1]
    assert len(logs) == len(want_logs) == 40 // every
    for got, exp in zip(logs, want_logs, strict=True):
        assert set(got) == set(keys) and all(v.shape == () for v in got.values())
        values = [float(got[k]) for k in keys]
        np.testing.assert_allclose(values, exp[: len(keys)], atol=1e-6, equal_nan=True)
    got = venv.summary()
    assert got.pop("final_success_rate") == pytest.approx(want.pop("final_success_rate"))
    assert got == want
    assert venv.episode_length_buf.tolist() == lengths.tolist()


def test_episode_tally_equals_a_host_recount(device):
    """Random flags, often more episodes ending at once than the window holds: the same
    totals, log means and last-window success rate as counting env by env."""
    n, window, every = 64, 5, 10
    tally = EpisodeTally(n, window, device)
    rng = np.random.default_rng(0)
    steps, logs = [], []
    for t in range(1, 31):
        contact, success, done, changed = rng.random((4, n)) < np.array(
            [[0.2], [0.5], [0.3], [0.4]]
        )
        flags = {"collision": contact, "success": success}
        info = {**flags, "final_info": flags, "safety": {"intervened": changed}}
        steps.append((np.zeros((n, 3)), None, None, done, np.zeros(n, bool), info))
        tally.add(*(torch.as_tensor(x, device=device) for x in (contact, success, done, changed)))
        if t % every == 0:
            logs.append([float(v) for v in tally.log().values()])
    want_logs, want, _ = _recount(steps, n, window, every)
    np.testing.assert_allclose(logs, want_logs, atol=1e-6)
    got = tally.summary()
    assert got.pop("final_success_rate") == pytest.approx(want.pop("final_success_rate"))
    assert got == want
    with pytest.raises(ValueError, match="bool tensor"):
        tally.add(*(torch.zeros(n, device=device) for _ in range(3)))


def test_learner_feedback_and_rescale_keep_device_tensors():
    """Torch in, torch out on the device with the numpy path's numbers, without a host sync;
    the rescale is Gymnasium's ``RescaleAction``, bit for bit."""
    from gymnasium.wrappers.vector import RescaleAction

    inner = _Recorder(_DeviceSafety(_device_env(4, None)))
    feedback = LearnerFeedbackVec(inner, 0.5)
    env = RescaleActionVec(feedback)
    env.reset(seed=0)
    a = torch.tensor([[1.0, 0.0, 0.5], [-0.5, 1.0, -1.0], [0.2, -0.3, 0.0], [0.0, 0.0, 0.0]])
    with forbid_host_sync():
        _, reward, _, _, info = env.step(a)
    kinds = {"reward": (reward, torch.float32), "is_success": (info["is_success"], torch.bool),
             "reward_intervention": (info["reward_intervention"], torch.float64),
             "applied_action": (info["applied_action"], torch.float32)}  # fmt: skip
    for name, (x, dtype) in kinds.items():
        assert isinstance(x, torch.Tensor) and x.dtype == dtype and x.device.type == "cpu", name
    safety = {k: v.numpy() for k, v in info["safety"].items()}
    penalty = intervention_reward(safety, 0.5)
    assert (penalty < 0).sum() == 1  # env 0's forward command was capped
    np.testing.assert_allclose(info["reward_intervention"].numpy(), penalty, atol=1e-12)
    np.testing.assert_allclose(reward.numpy(), inner.steps[-1][2].numpy() + penalty, atol=1e-6)
    applied = feedback.normalise(safety["u_safe"])
    np.testing.assert_array_equal(info["applied_action"].numpy(), applied)
    gym_rescale = RescaleAction(feedback, np.float32(-1.0), np.float32(1.0))
    np.testing.assert_array_equal(env.actions(a).numpy(), gym_rescale.actions(a.numpy()))
    np.testing.assert_array_equal(env.actions(a.numpy()), gym_rescale.actions(a.numpy()))
    with pytest.raises(ValueError, match="min_action"):
        RescaleActionVec(feedback, 1.0, -1.0)


def test_runner_logs_each_iterations_episode_means(tmp_path):
    """rsl_rl's logger averages the adapter's ``extras["log"]`` of an iteration: what it
    writes to TensorBoard is the mean over the episodes that ended in that iteration."""
    from rsl_rl.runners import OnPolicyRunner
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = _cfg()
    every = cfg.runner.num_steps_per_env
    venv, rec = _device_stack(cfg.num_envs, "device", 100, every)
    runner = OnPolicyRunner(venv, cfg.train_cfg(), log_dir=str(tmp_path), device="cpu")
    runner.learn(num_learning_iterations=3)
    want_logs, _, _ = _recount(rec.steps, cfg.num_envs, 100, every)
    acc = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    acc.Reload()
    for j, key in enumerate(LOG_KEYS):
        logged = {e.step: e.value for e in acc.Scalars(key)}
        assert sorted(logged) == [0, 1, 2]
        want = [w[j] for w in want_logs]
        np.testing.assert_allclose([logged[i] for i in range(3)], want, atol=1e-6, equal_nan=True)


def test_adapter_clips_actions_into_the_learner_box():
    venv = make_rsl_vec_env(_cfg(num_envs=2), seed=0, use_filter=False)
    obs, *_ = venv.step(torch.full((2, 3), 5.0))
    last_action = obs[POLICY_GROUP][:, 2:5]  # after goal (2): the applied physical command
    high = venv.env.unwrapped.single_action_space.high
    np.testing.assert_allclose(last_action.numpy(), np.tile(high, (2, 1)))


def test_adapter_needs_same_step_autoreset():
    env = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", **ENV_KW)
    with pytest.raises(ConfigError, match="SAME_STEP"):
        RslVecEnv(env, steps_per_log=8)


def test_flat_observation_of_the_single_env_is_the_batched_row():
    n, seed = 3, 5
    kw = {**ENV_KW, "max_episode_steps": 12}
    vec = gym.make_vec(
        ID, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", **kw
    )
    venv = RslVecEnv(vec, seed=seed, steps_per_log=8)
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
    config.write_text(yaml.safe_dump(DEVICE_SMALL))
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
    assert 0.0 <= summary["final_success_rate"] <= 1.0 and summary["nonfinite_actions"] == 0
    assert "env steps" in stdout
    assert load_rsl_config(out / "config.yaml") == from_dict(RslPPOConfig, DEVICE_SMALL)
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
