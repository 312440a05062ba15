"""The Go2's mirror maps (checked against MuJoCo's physics) and PPO's mirror loss."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pcbf_gym.config import ConfigError
from pcbf_gym.locomotion import LocomotionConfig
from pcbf_gym.locomotion.env import locomotion_model
from pcbf_gym.locomotion.symmetry import GO2_MIRROR, MirrorMap, joint_mirror, layout_mirror
from pcbf_gym.locomotion.terms import CRITIC_LAYOUT, critic_observation
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.legged_policy import policy_observation, trunk_state

ROOT = Path(__file__).resolve().parents[1]
J = joint_mirror()


def mirror_state(src: mujoco.MjData, dst: mujoco.MjData) -> None:
    """Reflect a Go2 state in the world's x-z plane (written out from the geometry)."""
    dst.qpos[:3] = src.qpos[:3] * [1, -1, 1]
    dst.qpos[3:7] = src.qpos[3:7] * [1, -1, 1, -1]  # (w, x, y, z) of the reflected rotation
    dst.qpos[7:] = J(src.qpos[7:])
    dst.qvel[:3] = src.qvel[:3] * [1, -1, 1]
    dst.qvel[3:6] = src.qvel[3:6] * [-1, 1, -1]
    dst.qvel[6:] = J(src.qvel[6:])


def test_maps_are_involutions_with_the_legs_swapped():
    names = C.JOINT_NAMES
    assert names[J.perm[names.index("FR_hip")]] == "FL_hip"
    assert names[J.perm[names.index("RL_calf")]] == "RR_calf"
    assert J.sign.tolist() == [-1.0, 1.0, 1.0] * 4
    rng = np.random.default_rng(0)
    for m in (GO2_MIRROR.obs, GO2_MIRROR.critic_obs, GO2_MIRROR.action):
        x = rng.normal(size=(5, m.perm.shape[0])).astype(np.float32)
        np.testing.assert_array_equal(m(m(x)), x)
        assert not np.array_equal(m(x), x)
    assert GO2_MIRROR.critic_obs.perm.shape == (sum(n for _, n in CRITIC_LAYOUT),) == (49,)


def test_physics_is_equivariant_under_the_maps():
    """Two robots started mirrored, driven by mirrored targets, stay mirrored."""
    model = locomotion_model(LocomotionConfig())
    a, b = mujoco.MjData(model), mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, a, 0)
    rng = np.random.default_rng(1)
    a.qpos[7:] += rng.uniform(-0.2, 0.2, 12)
    a.qvel[:] = rng.uniform(-0.5, 0.5, 18)
    mirror_state(a, b)
    for _ in range(100):  # 0.5 s with the feet on the floor
        target = model.key_qpos[0][7:] + rng.uniform(-0.15, 0.15, 12)
        a.ctrl[:], b.ctrl[:] = target, J(target)
        mujoco.mj_step(model, a)
        mujoco.mj_step(model, b)
    assert a.ncon >= 2 and abs(a.qpos[1]) > 1e-3  # touching the floor, and not on y = 0
    trunk, cmd, last = model.body("go2").id, np.array([0.4, 0.2, 0.5]), rng.uniform(-1, 1, 12)
    obs_a = policy_observation(a, trunk, cmd, last)
    obs_b = policy_observation(b, trunk, cmd * [1, -1, -1], J(last))
    np.testing.assert_allclose(GO2_MIRROR.obs(obs_a), obs_b, atol=1e-4)
    critic = [
        critic_observation(o, trunk_state(d, trunk)["lin_vel_b"], np.array([d.qpos[2] - 0.28]))
        for o, d in ((obs_a, a), (obs_b, b))
    ]
    np.testing.assert_allclose(GO2_MIRROR.critic_obs(critic[0]), critic[1], atol=1e-4)


def test_bad_maps_and_inputs():
    with pytest.raises(ValueError, match="permutation"):
        MirrorMap(np.array([0, 0]), np.ones(2, dtype=np.float32))
    with pytest.raises(ValueError, match="sign"):
        MirrorMap(np.array([1, 0]), np.array([1.0, 0.5], dtype=np.float32))
    with pytest.raises(ValueError, match="no mirror rule for observation piece 'foot_force'"):
        layout_mirror((("command", 3), ("foot_force", 4)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 12\)"):
        J(np.zeros(11))


torch = pytest.importorskip("torch")
pytest.importorskip("mujoco_warp")

from pcbf_gym.locomotion.batched import BatchedLocomotion  # noqa: E402
from pcbf_gym.locomotion.ppo import PPOConfig, PPOTrainer  # noqa: E402

SYM_PPO = PPOConfig(steps_per_env=4, epochs=4, minibatches=2, hidden=(32, 32), symmetry_coef=20.0)


def test_torch_maps_match_numpy():
    x = np.random.default_rng(2).normal(size=(3, 45)).astype(np.float32)
    out = GO2_MIRROR.obs(torch.as_tensor(x))
    np.testing.assert_array_equal(out.numpy(), GO2_MIRROR.obs(x))
    np.testing.assert_array_equal(GO2_MIRROR.obs.permute(x), x[:, GO2_MIRROR.obs.perm])
    assert GO2_MIRROR.obs(torch.as_tensor(x)).dtype == torch.float32


def test_mirror_loss_falls_and_normalisers_become_symmetric():
    env = BatchedLocomotion(8, device="cpu", physics="rollout", seed=4)
    plain_cfg = PPOConfig(steps_per_env=4, epochs=4, minibatches=2, hidden=(32, 32))
    trainers = [PPOTrainer(env, cfg, seed=0) for cfg in (SYM_PPO, plain_cfg)]
    for tr in trainers:
        with torch.no_grad():
            tr.ac.log_std[:] = torch.linspace(-1.2, -0.6, 12)  # lopsided exploration too
    losses = [trainers[0].iterate()["symmetry_loss"] for _ in range(6)]
    assert "symmetry_loss" not in trainers[1].iterate()
    for _ in range(5):
        trainers[1].iterate()
    obs = env.obs
    with torch.no_grad():
        sym, plain = (float(tr.mirror_loss(obs, tr.ac.dist(obs).mean)) for tr in trainers)
    assert losses[-1] < 0.5 * losses[0] and sym < 0.5 * plain
    for norm, m in (
        (trainers[0].ac.norm, GO2_MIRROR.obs),
        (trainers[0].ac.critic_norm, GO2_MIRROR.critic_obs),
    ):
        torch.testing.assert_close(m(norm.mean), norm.mean, atol=1e-5, rtol=0)
        torch.testing.assert_close(m.permute(norm.var), norm.var)
    m = GO2_MIRROR.obs
    assert not torch.allclose(m(trainers[1].ac.norm.mean), trainers[1].ac.norm.mean, atol=1e-3)


def test_bad_symmetry_and_network_options(tmp_path):
    with pytest.raises(ConfigError, match="symmetry_coef"):
        PPOConfig(symmetry_coef=-1.0)
    with pytest.raises(ConfigError, match="hidden"):
        PPOConfig(hidden=(32, 0))

    class NoMirror:
        num_envs, obs = 2, torch.zeros(2, 45)

    with pytest.raises(ConfigError, match="mirror"):
        PPOTrainer(NoMirror(), SYM_PPO)
    env = BatchedLocomotion(2, device="cpu", physics="rollout")
    PPOTrainer(env, SYM_PPO).save(tmp_path / "ck.pt")
    other = PPOTrainer(env, PPOConfig(hidden=(16,)))
    with pytest.raises(ConfigError, match=r"hidden layers \(32, 32\)"):
        other.load(tmp_path / "ck.pt")


def test_training_script_takes_symmetry_and_network_size(tmp_path):
    def train(*extra: str) -> subprocess.CompletedProcess:
        base = [sys.executable, str(ROOT / "scripts" / "train_locomotion.py"), "--physics"]
        base += ["rollout", "--num-envs", "2", "--out", str(tmp_path), "--iterations", "1"]
        return subprocess.run(
            [*base, *extra], capture_output=True, text=True, timeout=600, cwd=ROOT
        )

    first = train("--symmetry-coef", "1", "--hidden", "16", "16")
    assert first.returncode == 0, first.stderr
    row = json.loads((tmp_path / "log.jsonl").read_text().splitlines()[0])
    assert row["symmetry_loss"] > 0.0
    again = train("--hidden", "32")
    assert again.returncode == 2 and "cannot resume" in again.stderr
