"""The adversarial stress benchmark script: its JSON report, exit code and stale-scan wrapper."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pcbf_gym  # noqa: F401
from pcbf_gym.wrappers import FrozenScan

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture(scope="module")
def stress():
    sys.path.insert(0, str(SCRIPTS))  # the script imports its sibling _single_thread
    try:
        spec = importlib.util.spec_from_file_location("stress", SCRIPTS / "stress.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(SCRIPTS))
    return module


def test_tiny_run_writes_the_report_and_passes(run_script, tmp_path):
    out = tmp_path / "stress.json"
    args = ["--episodes", 1, "--steps", 20, "--rays", 64, "--workers", 1, "--json", out,
            "--policies", "kamikaze_spin", "corners",
            "--conditions", "nominal", "stale"]  # fmt: skip
    proc = run_script("stress.py", *args)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert {"cpu", "cores", "python"} <= set(doc["machine"])
    rows = doc["rows"]
    assert [(r["policy"], r["condition"]) for r in rows] == [
        ("kamikaze_spin", "nominal"), ("kamikaze_spin", "stale"),
        ("corners", "nominal"), ("corners", "stale"),
    ]  # fmt: skip
    for r in rows:
        assert r["episodes"] == 1 and 0 < r["steps"] <= 20
        assert r["contacts"] == 0 and r["exceptions"] == 0 and r["first_exception"] is None
        assert r["h_hold_min"] is not None and r["min_clearance"] > 0
        assert r["h_true_min"] is not None
        if r["condition"] == "nominal":  # the filter's cloud is the true scan
            assert r["h_true_min"] == r["h_hold_min"]
        assert (r["fault_steps"] > 0) == (r["condition"] == "stale")
        assert r["fault_u_max"] <= 0.05 and r["fault_first_bad"] == 0
    totals = doc["totals"]
    assert totals["episodes"] == 4 and totals["contacts"] == 0 and totals["exceptions"] == 0
    assert totals["rss_growth_mib"] >= 0 and totals["rss_peak_mib"] > 0
    assert "| kamikaze_spin | stale |" in proc.stdout


def test_bad_arguments_are_rejected(run_script):
    proc = run_script("stress.py", "--episodes", 0)
    assert proc.returncode == 2 and "--episodes" in proc.stderr
    proc = run_script("stress.py", "--range-margin", -0.1)
    assert proc.returncode == 2 and "range_margin" in proc.stderr


def test_frozen_scan_repeats_the_old_cloud_and_stamp(stress):
    env = FrozenScan(gym.make("pcbf_gym/Go2NavEmpty-v0", lidar={"n_rays": 64}), after=2)
    env.reset(seed=0)
    infos = [env.step(np.array([1.0, 0.0, 1.0], np.float32))[4] for _ in range(4)]
    frozen = infos[1]["points_b"]
    assert infos[0]["scan_time"] < infos[1]["scan_time"]  # live before the freeze
    for info in infos[2:]:
        assert info["points_b"] is frozen and info["scan_time"] == infos[1]["scan_time"]
        assert info["sim_time"] > infos[1]["scan_time"]  # the robot's clock goes on
    _, info = env.reset(seed=1)
    assert env.step(np.zeros(3, np.float32))[4]["scan_time"] > info["scan_time"]
    with pytest.raises(ValueError, match="after"):
        FrozenScan(env, after=0)


def test_summary_counts_contacts_and_exceptions(stress):
    episodes = [{"contacts": 1, "h_hold_min": -0.1, "h_true_min": 0.2, "h_verified_min": 0.0,
                 "fallbacks": 2,
                 "below_bound": 0, "min_clearance": 0.0, "fault_steps": 0, "fault_u_max": 0.0,
                 "fault_first_bad": 0, "steps": 5, "error": "boom"}]  # fmt: skip
    row = stress.summarize("forward", "nominal", episodes)
    assert row["contacts"] == 1 and row["exceptions"] == 1 and row["first_exception"] == "boom"
    assert row["h_true_min"] == 0.2 and row["h_hold_min"] == -0.1
    assert stress.world_of(0) == "wall" and stress.world_of(3) == "paper:2"


def test_the_true_scan_is_the_noise_free_scan_at_the_same_pose(stress):
    noisy = {"range_noise_std": 0.03, "dropout_prob": 0.3, "n_rays": 128}
    env = gym.make("pcbf_gym/Go2Nav-v0", lidar=noisy)
    exact = gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 128})
    truth = stress.TrueScan(env)
    for world in (3, 7):  # a second world: the twin follows a rebuilt model
        _, info = env.reset(seed=0, options={"world_id": world})
        _, ref = exact.reset(seed=0, options={"world_id": world})
        for _ in range(3):
            np.testing.assert_array_equal(truth(), np.asarray(ref["points_b"]))
            assert len(info["points_b"]) < len(ref["points_b"])  # dropout: fewer hits
            a = np.array([0.3, 0.1, 0.5], np.float32)
            info, ref = env.step(a)[4], exact.step(a)[4]


def test_runs_of_disjoint_episode_ranges_merge(run_script, tmp_path):
    """Two runs of episodes 0 and 1 merge into the figures of one run of episodes 0-1."""
    common = ["--steps", 15, "--rays", 64, "--workers", 1, "--policies", "kamikaze",
              "--conditions", "nominal", "noisy"]  # fmt: skip
    parts = []
    for first in (0, 1):
        out = tmp_path / f"part{first}.json"
        proc = run_script("stress.py", "--episodes", 1, "--first-episode", first, "--json", out,
                          *common)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        parts.append(out)
    both = tmp_path / "both.json"
    assert run_script("stress.py", "--episodes", 2, "--json", both, *common).returncode == 0
    merged = tmp_path / "merged.json"
    proc = run_script("stress.py", "--merge", *parts, "--json", merged)
    assert proc.returncode == 0, proc.stderr
    got, want = json.loads(merged.read_text()), json.loads(both.read_text())
    for g, w in zip(got["rows"], want["rows"], strict=True):
        for key in ("episodes", "steps", "contacts", "fallbacks", "h_hold_min", "h_true_min",
                    "min_clearance", "fault_steps"):  # fmt: skip
            assert g[key] == w[key], key
    assert got["totals"]["episodes"] == 4
    assert run_script("stress.py", "--first-episode", -1).returncode == 2
