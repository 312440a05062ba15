"""``scripts/evaluate.py --video`` films episodes as MP4 through Gymnasium's RecordVideo."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("moviepy")


def test_evaluate_writes_mp4(run_script, tmp_path: Path) -> None:
    out = tmp_path / "videos"
    done = run_script(
        "evaluate.py",
        "--agent", "performance", "--filter", "on", "--n-worlds", "1",
        "--max-episode-steps", "5", "--video", out, "--video-size", "96", "64", "--quiet",
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    videos = list(out.rglob("*.mp4"))
    assert [v.name for v in videos] == ["eval-episode-0.mp4"]
    assert videos[0].parent.name == "performance_filter-on"
    assert videos[0].stat().st_size > 1000
