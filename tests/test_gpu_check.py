"""``scripts/gpu_check.py`` as a dry run on the CPU: sections, and two calls merged."""

from __future__ import annotations

import json

SMALL = ("--device", "cpu", "--steps", "2", "--worlds", "4")


def test_a_second_call_merges_its_sections_into_the_first_calls_json(run_script, tmp_path):
    first, both = tmp_path / "first.json", tmp_path / "both.json"
    r = run_script("gpu_check.py", *SMALL, "--sections", "legged", "--legged-envs", "2",
                   "--out", first)  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = run_script("gpu_check.py", *SMALL, "--sections", "dynamic,tail", "--profile-envs", "2",
                   "--out", both, "--merge", first)  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(both.read_text())
    assert set(result["seconds"]) == {"legged", "dynamic", "tail"}
    tail = result["tail"]
    assert set(tail) == {"filter/static", "filter_robust/moving"}
    for cell in tail.values():  # every timed step split into one of the two kinds
        assert cell["steps"] == 3 and cell["mean_us"] > 0
        kinds = [cell["tight_steps"] > 0, cell["tight_steps"] < cell["steps"]]
        assert [cell["tight_mean_us"] is not None, cell["other_mean_us"] is not None] == kinds
        assert (cell["tight_max_evals"] is not None) == kinds[0]
    configs = {(row["config"], row["motion"]) for row in result["dynamic"]}
    assert {("filter", "static"), ("filter", "moving"), ("filter_robust", "dynamic")} <= configs
    robust = [row for row in result["dynamic"] if row["config"] == "filter_robust"]
    assert all(row["meets_target"] == (row["vs_static"] >= row["target"]) for row in robust)


def test_a_merge_from_a_missing_file_or_another_gpu_is_refused(run_script, tmp_path):
    r = run_script("gpu_check.py", *SMALL, "--sections", "legged", "--merge",
                   tmp_path / "none.json")  # fmt: skip
    assert r.returncode != 0 and "--merge" in r.stderr
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"machine": {"gpu": "NVIDIA H200"}}))
    r = run_script("gpu_check.py", *SMALL, "--sections", "legged", "--merge", other)
    assert r.returncode != 0 and "not a gpu_check result of this GPU" in r.stderr


def test_the_captured_rounds_report_their_median():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from gpu_check import median_round

    runs = [{"config": "a", "steps_per_s": v} for v in (3.0, 1.0, 2.0)]
    assert median_round(runs) == {"config": "a", "steps_per_s": 2.0, "rounds": [1.0, 2.0, 3.0]}
    two = median_round(runs[:2])
    assert two["steps_per_s"] == 1.0 and two["rounds"] == [1.0, 3.0]  # the lower of two
    failed = [{"config": "a", "error": "no CUDA"}, {"config": "a", "error": "again"}]
    assert median_round(failed) == failed[0]
    assert median_round([failed[0], runs[0]])["rounds"] == [3.0]
