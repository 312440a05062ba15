"""Batched locomotion on MuJoCo Warp (run here on the CPU), PPO checkpoints, numpy policy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco_warp")
torch = pytest.importorskip("torch")

from pcbf_gym.config import ConfigError  # noqa: E402
from pcbf_gym.locomotion import LocomotionConfig  # noqa: E402
from pcbf_gym.locomotion.batched import BatchedLocomotion  # noqa: E402
from pcbf_gym.locomotion.config import RandomizationConfig  # noqa: E402
from pcbf_gym.locomotion.env import Go2LocomotionEnv  # noqa: E402
from pcbf_gym.locomotion.ppo import PPOConfig, PPOTrainer  # noqa: E402
from pcbf_gym.robots.legged_policy import LocomotionPolicy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: Everything random switched off, so that the two simulators see the same episode.
FIXED = LocomotionConfig(
    command={"resample_time": 100.0}, randomization=RandomizationConfig.nominal()
)
SMALL_PPO = PPOConfig(steps_per_env=4, epochs=1, minibatches=2, hidden=(32, 32))


@pytest.mark.parametrize("physics", ["warp", "rollout"])
def test_batch_agrees_with_the_mujoco_env(physics):
    cmd = np.array([0.5, 0.0, 0.3])
    single = Go2LocomotionEnv(FIXED)
    obs1, _ = single.reset(seed=0, options={"command": cmd})
    batch = BatchedLocomotion(3, FIXED, device="cpu", physics=physics, threads=2)
    batch.command[:] = torch.as_tensor(single.command, dtype=torch.float32)  # ramping ...
    batch.command_target[:] = torch.as_tensor(cmd, dtype=torch.float32)  # ... to this
    batch.obs, batch.critic_obs = batch._observe()
    np.testing.assert_allclose(batch.obs[0].numpy(), obs1, atol=1e-5)
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = rng.uniform(-0.3, 0.3, 12).astype(np.float32)
        obs1, r1, *_ = single.step(a)
        obs_b, r_b, term, trunc, _ = batch.step(torch.as_tensor(np.tile(a, (3, 1))))
        assert not term.any() and not trunc.any()
        np.testing.assert_allclose(batch.command[0].numpy(), single.command, atol=1e-6)
    # float32 MuJoCo Warp against float64 MuJoCo: ~1e-6 after 15 steps of random targets
    np.testing.assert_allclose(batch.qpos[0].numpy(), single.data.qpos, atol=2e-5)
    np.testing.assert_allclose(obs_b[0].numpy(), obs1, atol=1e-4)
    assert float(r_b[0]) == pytest.approx(r1, abs=1e-6)
    np.testing.assert_allclose(obs_b[1].numpy(), obs_b[0].numpy(), atol=1e-5)  # worlds alike
    lin_vel_b = single.data.xmat[single._trunk].reshape(3, 3).T @ single.data.qvel[:3]
    critic = batch.critic_obs[0].numpy()
    np.testing.assert_array_equal(critic[:45], obs_b[0].numpy())
    np.testing.assert_allclose(critic[45:48], 2.0 * lin_vel_b, atol=1e-4)
    assert critic[48] == pytest.approx(single.data.qpos[2] - FIXED.base_height_target, abs=2e-5)


@pytest.mark.parametrize("physics", ["warp", "rollout"])
def test_randomisation_differs_per_world_and_falls_reset(physics):
    env = BatchedLocomotion(4, device="cpu", seed=3, physics=physics)
    assert len(set(env.friction[:, env._floor, 0].tolist())) == 4
    assert len(set(env.mass[:, env._trunk].tolist())) == 4
    if physics == "rollout":  # each world's own model carries its draws
        for i, m in enumerate(env.sim._models):
            assert m.geom_friction[env._floor, 0] == pytest.approx(
                float(env.friction[i, env._floor, 0])
            )
            assert m.actuator_gainprm[0, 0] == pytest.approx(float(env.gain[i, 0, 0]))
    env.qpos[1, 2] = 0.05  # world 1 is on the floor: a fall
    _, _, term, _, info = env.step(torch.zeros(4, 12))
    assert term.tolist() == [False, True, False, False] and info["fall"][1]
    assert float(env.qpos[1, 2]) > 0.25 and int(env.steps[1]) == 0  # reset in place


def test_checkpoint_resumes_exactly_and_policy_exports(tmp_path):
    env = BatchedLocomotion(4, device="cpu")
    tr = PPOTrainer(env, SMALL_PPO, seed=0)
    stats = tr.iterate()
    assert stats["iteration"] == 1 and stats["env_steps"] == 16
    assert tr.ac.critic[0].in_features == env.critic_obs.shape[1] == 49  # asymmetric critic
    assert set(stats["terms"]) >= {"tracking_lin_vel", "termination"}
    env.command_scale = 0.55  # the curriculum's state travels with the checkpoint
    tr.save(tmp_path / "ck.pt")
    again = PPOTrainer(BatchedLocomotion(4, device="cpu"), SMALL_PPO, seed=1)
    again.load(tmp_path / "ck.pt")
    assert again.iteration == 1 and again.env_steps == 16 and again.lr == tr.lr
    assert again.env.command_scale == 0.55
    for (k, a), (_, b) in zip(
        tr.ac.state_dict().items(), again.ac.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), k
    tr.export(tmp_path / "policy.npz", {"test": True})
    policy = LocomotionPolicy(tmp_path / "policy.npz")
    obs = env.obs[0]
    with torch.no_grad():
        want = torch.clamp(tr.ac.dist(obs[None]).mean[0], -1, 1).numpy()
    np.testing.assert_allclose(policy.act(obs.numpy()), want, atol=1e-5)
    assert np.array_equal(policy.act(obs.numpy()), policy.act(obs.numpy()))  # deterministic


@pytest.mark.parametrize("threshold, grows", [(0.01, True), (1.0, False)])
def test_command_curriculum_grows_only_when_tracking_is_good(threshold, grows):
    command = {"resample_time": 0.04, "standing_prob": 0.0, "curriculum_start": 0.3}
    cfg = LocomotionConfig(command={**command, "curriculum_threshold": threshold})
    env = BatchedLocomotion(64, cfg, device="cpu", physics="rollout")
    assert env.command_target.abs().max(0).values.tolist() <= [0.3, 0.3, 0.6]
    for _ in range(4):  # two resample periods of 2 steps
        env.step(torch.zeros(64, 12))
    k = 0.4 if grows else 0.3  # 0.3 + 2 x 0.05
    assert env.command_scale == pytest.approx(k)
    bound = torch.tensor([1.0, 1.0, 2.0]) * k
    assert (env.command_target.abs() <= bound + 1e-6).all() and (
        env.command_target.abs() > 0.5 * bound
    ).any()
    with pytest.raises(ValueError, match="command_scale"):
        env.load_state_dict({"command_scale": 0.0})


def test_slow_commands_are_drawn_from_the_scaled_ranges():
    command = {"standing_prob": 0.0, "slow_prob": 1.0, "slow_scale": 0.25, "curriculum_start": 1}
    env = BatchedLocomotion(256, LocomotionConfig(command=command), device="cpu")
    peak = env.command_target.abs().max(0).values
    assert (peak <= torch.tensor([0.25, 0.25, 0.5]) + 1e-6).all() and (peak > 0.2).all()
    half = {**command, "slow_prob": 0.5}
    env = BatchedLocomotion(256, LocomotionConfig(command=half), device="cpu")
    slow = (env.command_target.abs() <= torch.tensor([0.25, 0.25, 0.5])).all(1).float().mean()
    assert 0.35 < float(slow) < 0.75  # half slow, plus fast ones that fell in the small box


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="physics"):
        BatchedLocomotion(2, device="cpu", physics="bullet")
    with pytest.raises(ValueError, match="threads"):
        BatchedLocomotion(2, device="cpu", physics="rollout", threads=0)
    with pytest.raises(ValueError, match="num_envs"):
        BatchedLocomotion(0, device="cpu")
    with pytest.raises(ValueError, match="latency_steps"):
        BatchedLocomotion(2, LocomotionConfig(randomization={"latency_steps": 2}), device="cpu")
    env = BatchedLocomotion(2, device="cpu")
    with pytest.raises(ValueError, match="action"):
        env.step(torch.zeros(2, 11))
    with pytest.raises(ValueError, match="action"):
        env.step(torch.full((2, 12), float("nan")))
    with pytest.raises(ValueError, match="idx"):
        env.reset_envs(torch.tensor([0.5]))
    with pytest.raises(ValueError, match="idx"):
        env.reset_envs(torch.tensor([2]))
    with pytest.raises(ConfigError, match="entropy_coef"):
        PPOConfig(entropy_coef=-0.1)
    with pytest.raises(ConfigError, match="max_std"):
        PPOConfig(max_std=0.0)
    with pytest.raises(ConfigError, match="init_std must be at most max_std"):
        PPOConfig(init_std=0.8, max_std=0.5)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not an exported"):
        LocomotionPolicy(tmp_path / "other.npz")


def test_training_script_checkpoints_and_resumes(tmp_path):
    def train(*extra: str) -> subprocess.CompletedProcess:
        script = str(ROOT / "scripts" / "train_locomotion.py")
        base = [
            sys.executable,
            script,
            "--device",
            "cpu",
            "--num-envs",
            "2",
            "--out",
            str(tmp_path),
        ]
        return subprocess.run(
            [*base, *extra], capture_output=True, text=True, timeout=600, cwd=ROOT
        )

    first = train("--iterations", "1")
    assert first.returncode == 0, first.stderr
    with open(tmp_path / "log.jsonl", "a") as log:  # a row logged after the checkpoint
        log.write(json.dumps({"iteration": 2, "std": -1.0}) + "\n" + '{"iteration": 3, "st')
    second = train("--iterations", "2", "--entropy-coef", "0")
    assert second.returncode == 0, second.stderr
    assert "resumed at iteration 1" in second.stdout
    third = train("--iterations", "3", "--max-std", "0.3", "--keep-policies")  # clamps std
    assert third.returncode == 0, third.stderr
    kept = sorted(f.name for f in tmp_path.glob("policy_it*.npz"))
    assert kept == ["policy_it00003.npz"]  # only saves of the call that asked to keep
    stds = [json.loads(line)["std"] for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert len(stds) == 3  # the stale and the cut-off row were dropped on resume
    assert stds[1] > 0.45 and 0.25 < stds[2] <= 0.3 + 1e-6
    bad = train("--entropy-coef", "-1")
    assert bad.returncode == 2 and "entropy_coef must be a finite number >= 0" in bad.stderr
    assert LocomotionPolicy(tmp_path / "policy.npz").n_obs == 45


@pytest.mark.cuda
def test_cuda_graph_replay_matches_plain_launches():
    import warp as wp

    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    envs = [BatchedLocomotion(8, FIXED, device="cuda:0", graph=g) for g in (False, True)]
    assert envs[0].sim._graph is None and envs[1].sim._graph is not None
    a = torch.linspace(-0.3, 0.3, 12, device="cuda:0").repeat(8, 1)
    for _ in range(10):
        obs = [env.step(a)[0] for env in envs]
    torch.testing.assert_close(envs[1].qpos, envs[0].qpos, atol=1e-4, rtol=0)
    torch.testing.assert_close(obs[1], obs[0], atol=1e-4, rtol=0)
    assert float((envs[1].qpos[:, 2] - 0.28).abs().max()) < 0.1  # standing, not diverged


def test_plot_locomotion_draws_a_log_and_rejects_bad_ones(tmp_path):
    script = str(ROOT / "scripts" / "plot_locomotion.py")
    log = tmp_path / "log.jsonl"
    rows = [
        {"iteration": i, "env_steps": 1000 * i, "mean_reward": 0.01 * i, "std": 0.5,
         "command_scale": 0.3, "terms": {"tracking_lin_vel": 0.02, "tracking_ang_vel": 0.01},
         "stage": "a" if i < 3 else "b"}
        for i in range(1, 6)
    ]  # fmt: skip
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "curves.png"
    res = subprocess.run(
        [sys.executable, script, str(log), "--out", str(out), "--window", "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 10_000 and "5 iterations" in res.stdout
    log.write_text('{"std": 0.5}\n')
    bad = subprocess.run([sys.executable, script, str(log)], capture_output=True, text=True)
    assert bad.returncode == 2 and "iteration" in bad.stderr
