"""scripts/safe_rl_report.py: aggregation over seeds, curves and argument handling."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

HEADER = "time/total_timesteps,eval/success_rate,rollout/success_rate,safety/collisions_total\n"


def _run(root: Path, name: str, collisions: float, success_on: float, steps: int = 200_000):
    """A fake finished run folder: summary.json, progress.csv and heldout.json."""
    folder = root / name
    (folder / "logs").mkdir(parents=True)
    summary = {
        "timesteps": steps,
        "wall_time_s": 120.0,
        "training_safety": {"collisions": collisions, "intervention_rate": None},
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    rows = [f"{s},{success_on * s / steps},,{collisions * s / steps}\n"
            for s in (100_000, 200_000)]  # fmt: skip
    (folder / "logs" / "progress.csv").write_text(HEADER + "".join(rows))
    settings = {
        "on": {"summary": {"success_rate": success_on, "collision_rate": 0.0}},
        "off": {"summary": {"success_rate": success_on / 2, "collision_rate": 0.5}},
    }
    (folder / "heldout.json").write_text(json.dumps({"settings": settings}))


def test_report_aggregates_seeds(tmp_path, run_script):
    _run(tmp_path, "ppo_s0", collisions=10, success_on=0.8)
    _run(tmp_path, "ppo_s1", collisions=30, success_on=0.6)
    _run(tmp_path, "ppo_filter_s0", collisions=0, success_on=1.0)
    (tmp_path / "unfinished_s3").mkdir()  # no summary.json: not a finished run
    out = tmp_path / "report.json"
    png = tmp_path / "curves.png"
    res = run_script("safe_rl_report.py", "--runs", tmp_path, "--json", out, "--figure", png)
    assert res.returncode == 0, res.stderr
    rows = {r["arm"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"ppo", "ppo_filter"}
    ppo = rows["ppo"]
    assert ppo["seeds"] == 2
    assert ppo["train_collisions"] == {"mean": 20.0, "min": 10.0, "max": 30.0}
    assert ppo["collisions_per_100k"]["mean"] == pytest.approx(10.0)
    assert ppo["success_on"]["mean"] == pytest.approx(0.7)
    assert ppo["success_off"]["max"] == pytest.approx(0.4)
    assert rows["ppo_filter"]["train_collisions"]["max"] == 0.0
    assert png.stat().st_size > 1000
    assert "ppo_filter" in res.stdout


def test_report_rejects_bad_arguments(tmp_path, run_script):
    res = run_script("safe_rl_report.py", "--runs", tmp_path / "missing")
    assert res.returncode == 2 and "not a folder" in res.stderr
    res = run_script("safe_rl_report.py", "--runs", tmp_path)
    assert res.returncode == 2 and "no finished runs" in res.stderr
    res = run_script("safe_rl_report.py", "--runs", tmp_path, "--workers", "0")
    assert res.returncode == 2 and "--workers" in res.stderr
