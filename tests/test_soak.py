"""The memory soak script: argument checks and a tiny run's report."""

from __future__ import annotations

import json

import pytest


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--steps", 1], "--steps"),
        (["--steps", 100, "--warmup", 100], "--warmup"),
        (["--warmup", -1], "--warmup"),
        (["--rays", 0], "--rays"),
        (["--dropout", 0.0], "--dropout"),
        (["--dropout", 1.0], "--dropout"),
        (["--backends", "torch"], "--backends"),
    ],
)
def test_bad_arguments_are_rejected(run_script, args, flag):
    proc = run_script("soak.py", *args)
    assert proc.returncode == 2 and flag in proc.stderr


def test_tiny_run_reports_rss_and_a_varying_point_count(run_script, tmp_path):
    out = tmp_path / "soak.json"
    proc = run_script("soak.py", "--steps", 200, "--warmup", 50, "--rays", 128, "--no-pin",
                      "--device", "cpu", "--json", out)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert {"cpu", "cores", "python"} <= set(doc["machine"])
    assert doc["machine"]["dropout"] == 0.3 and doc["machine"]["target_growth_mib"] == 5.0
    assert [r["backend"] for r in doc["rows"]] == ["numpy", "warp"]
    for r in doc["rows"]:
        assert r["steps"] == 200 and r["warmup"] == 50 and r["device"] == "cpu"
        assert r["count_changed"] > 100 and r["points_min"] < r["points_max"] <= 128
        assert 0 < r["rss_start_mib"] and 0 < r["rss_warm_mib"] and 0 < r["rss_end_mib"]
        assert r["growth_mib"] == pytest.approx(r["rss_end_mib"] - r["rss_warm_mib"], abs=0.02)
        assert r["meets_target"] == (r["growth_mib"] < 5.0)
        assert len(r["rss_trace_mib"]) == 20
    assert "warp" in proc.stdout and "growth_mib" in proc.stdout
