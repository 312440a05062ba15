"""Warp stays silent (no banner, no module load lines, no CUDA-driver notice) unless asked.

Each run uses an empty kernel cache, so compilation messages would show too.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from pcbf_gym.utils.warp_init import VERBOSE_ENV

ROOT = Path(__file__).resolve().parents[1]
STEP_WITH_WARP = """
import gymnasium as gym
import pcbf_gym
from pcbf_gym.wrappers import MarinerSubgoal

env = MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), backend="warp")
env.reset(seed=0)
env.step(env.action_space.sample())
"""


def _run(tmp_path: Path, code: str, verbose: bool) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "WARP_CACHE_PATH": str(tmp_path / "kernels"),
    }
    env.pop(VERBOSE_ENV, None)
    if verbose:
        env[VERBOSE_ENV] = "1"
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
        env=env,
    )


def test_warp_prints_nothing_by_default(tmp_path):
    out = _run(tmp_path, STEP_WITH_WARP, verbose=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""
    assert out.stderr == ""
    # the kernels were compiled in this run, not loaded from a cache
    assert any((tmp_path / "kernels").rglob("*mariner_kernels*"))


def test_verbose_switch_keeps_warps_banner(tmp_path):
    out = _run(tmp_path, "import pcbf_gym.cbf.warp_interop", verbose=True)
    assert out.returncode == 0, out.stderr
    assert "Warp " in out.stdout
    assert "initialized" in out.stdout
