"""Policies as ONNX models (pcbf_gym.deploy.onnx_export, policy_meta, policy_stage).

ONNX (onnxruntime) against the torch policies on observations recorded from the env:
the committed SB3 PPO run (VecNormalize folded in), a fresh SAC on raw clouds
(PointNetExtractor) and the committed rsl_rl run (its TorchScript file as reference);
the stage's observation against the env's own.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import pytest
import torch

import pcbf_gym  # noqa: F401  (registers the envs)
from agents.export import export_run, load_sb3_run
from pcbf_gym.deploy.config import TransformConfig
from pcbf_gym.deploy.onnx_export import export_onnx, read_metadata, sb3_policy_module
from pcbf_gym.deploy.policy_meta import PolicyMetadata
from pcbf_gym.deploy.policy_stage import PolicyStage, cloud_to_scan
from pcbf_gym.rl.rsl_vec import ObservationLayout

ROOT = Path(__file__).resolve().parents[1]
PPO_RUN = ROOT / "models" / "ppo_filter_s0"
RSL_RUN = ROOT / "models" / "rsl_ppo_cuda_h100_s0"
TOL = 1e-5


def _record(env: gym.Env, steps: int, seed: int) -> list[tuple[dict, np.ndarray]]:
    """(observation, sensor-frame cloud) pairs along a drive toward the goal."""
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    out = []
    for _ in range(steps):
        out.append((obs, (base.points_b - base.cloud_origin_b).astype(np.float32)))
        g = obs["goal"]
        u = np.array([0.8 * g[0] / max(1.0, np.hypot(*g)), 0.3, 0.5 * np.arctan2(g[1], g[0])])
        obs, _, term, trunc, _ = env.step(u.astype(np.float32))
        if term or trunc:
            obs, _ = env.reset(seed=seed + 1)
    return out


@pytest.fixture(scope="module")
def ppo(tmp_path_factory):
    path = tmp_path_factory.mktemp("onnx") / "ppo.onnx"
    _, meta = export_run(PPO_RUN, path)
    model, norm, cfg = load_sb3_run(PPO_RUN)
    env = gym.make(cfg.env.make_id, **cfg.env.make_kwargs())
    records = _record(env, 12, seed=5)
    env.close()
    return path, meta, model, norm, records


def test_ppo_onnx_equals_torch(ppo):
    path, meta, model, norm, records = ppo
    stage = PolicyStage(path)
    obs = {k: np.stack([o[k] for o, _ in records]) for k in records[0][0]}
    normed = norm.normalize_obs(obs)
    with torch.no_grad():
        tensor, _ = model.policy.obs_to_tensor(normed)
        mean = model.policy.get_distribution(tensor).get_actions(deterministic=True).numpy()
    raw = np.stack([stage.act(meta.flatten(o)) for o, _ in records])
    assert np.abs(raw - mean).max() < TOL
    # the stage's physical command: predict's clipped action rescaled (as SB3Agent does)
    pred, _ = model.predict(normed, deterministic=True)
    low, high = np.array(meta.action_low), np.array(meta.action_high)
    want = low + (high - low) * (pred + 1.0) / 2.0
    got = np.stack([stage.command(c, o["goal"], last_action=o["last_action"]) for o, c in records])
    assert np.abs(got - want).max() < TOL


def test_stage_observation_equals_env(ppo):
    path, meta, *_, records = ppo
    stage = PolicyStage(path)
    np.testing.assert_array_equal(stage.origin_b, (0.0, 0.0, 0.25))
    for obs, cloud in records:
        mine = stage.observation(cloud, obs["goal"], obs["last_action"])
        assert mine.keys() == obs.keys()
        for k in obs:
            np.testing.assert_allclose(mine[k], obs[k], atol=TOL, rtol=0)
    # a LiDAR mounted elsewhere, upside down and tilted (the Go2's): the same scan
    mount = TransformConfig(translation=(0.29, 0.0, -0.05), rpy=(0.1, 2.88, -0.2))
    rot, t = mount.rotation(), np.array(mount.translation)
    tilted = PolicyStage(path, sensor_to_body=mount)
    for obs, cloud in records:
        cloud_real = (cloud + stage.origin_b - t) @ rot  # p_S = R^T (p_B - t)
        mine = tilted.observation(cloud_real, obs["goal"], obs["last_action"])
        np.testing.assert_allclose(mine["sectors"], obs["sectors"], atol=TOL, rtol=0)
    # the flat vector is rsl_rl's ObservationLayout's
    layout = ObservationLayout(dict(meta.layout))
    obs = records[0][0]
    np.testing.assert_array_equal(meta.flatten(obs), layout.flatten_one(obs)[0].numpy())


def test_world_goal_and_empty_cloud(ppo):
    path, *_, records = ppo
    stage = PolicyStage(path)
    obs, cloud = records[3]
    pose = (1.5, -2.0, 0.7)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    g = obs["goal"].astype(np.float64)
    goal_w = (pose[0] + c * g[0] - s * g[1], pose[1] + s * g[0] + c * g[1])
    a = stage.command(cloud, obs["goal"], last_action=obs["last_action"])
    b = stage.command(cloud, goal_w, frame="world", pose=pose, last_action=obs["last_action"])
    np.testing.assert_allclose(a, b, atol=1e-5)
    empty = stage.observation(np.zeros((0, 3)), obs["goal"])
    assert (empty["sectors"] == stage.env_config.lidar.range_max).all()
    assert stage.command(None, obs["goal"]) == stage.command(np.zeros((0, 3)), obs["goal"])


def test_rsl_onnx_equals_torchscript(tmp_path, ppo):
    *_, records = ppo  # the same env config (sectors, 360 rays)
    path = tmp_path / "rsl.onnx"
    _, meta = export_run(RSL_RUN, path)
    assert meta.normalizer == "EmpiricalNormalization"
    script = torch.jit.load(f"{RSL_RUN}/policy.pt")
    layout = ObservationLayout(dict(meta.layout))
    stage = PolicyStage(path)
    flat = np.stack([meta.flatten(o) for o, _ in records])
    with torch.no_grad():
        want = script(
            layout.flatten({k: np.stack([o[k] for o, _ in records]) for k in layout.keys})
        )
    got = np.stack([stage.act(x) for x in flat])
    assert np.abs(got - want.numpy()).max() < TOL


def test_sac_pointnet_onnx_equals_torch(tmp_path):
    from stable_baselines3 import SAC

    from pcbf_gym.rl.features import PointNetExtractor

    env = gym.make("pcbf_gym/Go2Nav-v0", observation={"mode": "cloud"}, lidar={"n_rays": 64})
    model = SAC(
        "MultiInputPolicy",
        env,
        buffer_size=10,
        seed=0,
        policy_kwargs={
            "features_extractor_class": PointNetExtractor,
            "features_extractor_kwargs": {"point_layers": [16, 32], "vector_layers": [16]},
            "net_arch": [32, 32],
        },
    )
    records = _record(env, 6, seed=2)
    env.close()
    layout = {k: s.shape for k, s in env.observation_space.spaces.items()}
    meta = PolicyMetadata(
        layout=layout,
        action_low=(-1.0, -1.0, -2.0),
        action_high=(1.0, 1.0, 2.0),
        source="test:SAC",
        env_kwargs={"observation": {"mode": "cloud"}, "lidar": {"n_rays": 64}},
    )
    path = tmp_path / "sac.onnx"
    export_onnx(sb3_policy_module(model.policy, meta), meta, path)
    stage = PolicyStage(path)
    obs = {k: np.stack([o[k] for o, _ in records]) for k in layout}
    with torch.no_grad():
        tensor, _ = model.policy.obs_to_tensor(obs)
        want = model.policy.actor(tensor, deterministic=True).numpy()
    got = np.stack([stage.act(meta.flatten(o)) for o, _ in records])
    assert np.abs(got - want).max() < TOL
    # a cloud without valid points gives the PointNet's zero feature, also in ONNX
    blind = dict(records[0][0], mask=np.zeros(64, np.int8), points=np.zeros((64, 3), np.float32))
    with torch.no_grad():
        t, _ = model.policy.obs_to_tensor({k: v[None] for k, v in blind.items()})
        want = model.policy.actor(t, deterministic=True).numpy()[0]
    assert np.abs(stage.act(meta.flatten(blind)) - want).max() < TOL
    # the stage's cloud observation equals the env's (points and mask)
    for o, cloud in records:
        mine = stage.observation(cloud, o["goal"], o["last_action"])
        np.testing.assert_array_equal(mine["mask"], o["mask"])
        np.testing.assert_allclose(mine["points"], o["points"], atol=TOL, rtol=0)


def test_metadata_round_trip(ppo):
    path, meta, *_ = ppo
    assert read_metadata(path) == meta
    assert PolicyMetadata.from_props(meta.to_props()) == meta
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    assert PolicyMetadata.from_props(props) == meta
    stage = PolicyStage(path.read_bytes())
    assert stage.meta == meta
    assert meta.observation_size == 41 and meta.layout[0] == ("goal", (2,))
    assert meta.normalizer == "VecNormalize" and meta.source.startswith("sb3:PPO")
    assert meta.env_kwargs["observation"] == {"mode": "sectors", "n_sectors": 36}


def test_bad_inputs(ppo, tmp_path):
    path, meta, *_, records = ppo
    stage = PolicyStage(path)
    obs, cloud = records[0]
    with pytest.raises(ValueError, match=r"flat_obs.shape"):
        stage.act(np.zeros(40, np.float32))
    with pytest.raises(ValueError, match="goal"):
        stage.command(cloud, (np.nan, 1.0))
    with pytest.raises(ValueError, match="pose"):
        stage.command(cloud, (1.0, 1.0), frame="world")
    with pytest.raises(ValueError, match="frame"):
        stage.command(cloud, (1.0, 1.0), frame="map")
    with pytest.raises(ValueError, match=r"cloud.shape"):
        stage.command(np.zeros((5, 2)), (1.0, 1.0))
    with pytest.raises(ValueError, match="last_action"):
        stage.command(cloud, (1.0, 1.0), last_action=(0.0, np.inf, 0.0))
    with pytest.raises(ValueError, match="sectors"):
        meta.flatten({k: v for k, v in obs.items() if k != "sectors"})
    with pytest.raises(ValueError, match=r"obs\['goal'\].shape"):
        meta.flatten({**obs, "goal": np.zeros(3)})
    with pytest.raises(FileNotFoundError):
        PolicyStage(tmp_path / "none.onnx")
    # a model without the metadata
    plain = onnx.load(str(path))
    del plain.metadata_props[:]
    with pytest.raises(ValueError, match="lacks"):
        PolicyStage(plain.SerializeToString())
    with pytest.raises(ValueError, match="format"):
        PolicyMetadata.from_props({**meta.to_props(), "pcbf_gym.format": '"x/9"'})
    with pytest.raises(ValueError, match="action_low"):
        PolicyMetadata(layout={"goal": (2,)}, action_low=(1.0,), action_high=(0.0,))
    with pytest.raises(TypeError, match="TorchScript"):
        export_onnx(torch.jit.load(f"{RSL_RUN}/policy.pt"), meta)


def test_cloud_to_scan_nearest_point_per_ray():
    dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
    cloud = np.array(
        [
            [3.0, 0.01, 0],  # ray 0, far
            [2.0, -0.01, 0],  # ray 0, nearer: kept
            [0.0, 0.02, 0],  # ray 1, blind zone (< range_min)
            [np.nan, 0, 0],  # dropped
            [-20.0, 0, 0],  # ray 2, beyond range_max
            [0.0, -1.0, -0.5],  # ray 3 at 27 deg: too far from the ray
        ]
    )
    scan = cloud_to_scan(cloud + np.array([0, 0, 0.25]), dirs, (0, 0, 0.25), 0.05, 10.0, -0.2, 10.0)
    np.testing.assert_array_equal(scan.valid, [True, False, False, False])
    np.testing.assert_array_equal(scan.invalid, [False, True, False, False])
    assert scan.ranges[0] == pytest.approx(np.hypot(2.0, 0.01))
    np.testing.assert_allclose(scan.points_b[0], [2.0, -0.01, 0.25], rtol=1e-6)
    assert (scan.ranges[1:] == -1).all()


def test_export_script_checks_against_torch(tmp_path, capsys):
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location(
        "export_onnx", ROOT / "scripts" / "export_onnx.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "rsl.onnx"
    assert script.main(["--model", str(RSL_RUN), "--out", str(out), "--check", "32"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["onnx"] == str(out) and out.stat().st_size == report["bytes"]
    assert report["check"]["observations"] == 32
    assert report["check"]["max_abs_diff"] < TOL
    assert read_metadata(out).source.startswith("rsl_rl:MLPModel")
