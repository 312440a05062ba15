"""The core install needs no optional dependency; a missing extra is named on import.

The core runs in a subprocess whose imports of every extra's packages fail (a
``sys.meta_path`` finder installed before ``import pcbf_gym``), as after a plain
``pip install pcbf-gym``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pcbf_gym.utils.checks import ConfigError
from pcbf_gym.utils.optional import EXTRAS, missing_extra, require_extra

tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[1]
BLOCKED = (
    "torch",
    "stable_baselines3",
    "tensorboard",
    "rsl_rl",
    "tensordict",
    "matplotlib",
    "imageio",
    "moviepy",
    "ompl",
    "casadi",
    "sklearn",
    "mujoco_warp",
    "onnx",
    "onnxscript",
    "onnxruntime",
    "cyclonedds",
    "rosbags",
)
BLOCKER = f"""
import sys

class _Missing:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in {BLOCKED!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None

sys.meta_path.insert(0, _Missing())
"""
CORE = """
import importlib
import gymnasium as gym
import numpy as np
import pcbf_gym
from pcbf_gym.wrappers import MarinerSubgoal, VesselSafetyFilter

env = VesselSafetyFilter(MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0")))
obs, info = env.reset(seed=0)
for _ in range(3):
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
print("stepped", np.isfinite(info["safety"]["h"]), sorted(obs))
from pcbf_gym.deploy.core import FilterCore
from pcbf_gym.deploy.node import FilterNode
_, status = FilterCore(frame_id="").step(np.array([[3.0, 0, 0]]), 0.0, (0.5, 0, 0), 0.0)
print(f"FilterCore | {status.code}")
try:
    FilterNode()
except ImportError as err:
    print(f"FilterNode | {err}")
for name in (
    "pcbf_gym.rl",
    "agents.sb3",
    "pcbf_gym.locomotion.ppo",
    "pcbf_gym.deploy.messages",
    "pcbf_gym.deploy.onnx_export",
    "pcbf_gym.deploy.policy_stage",
    "pcbf_gym.deploy.replay",
    "pcbf_gym.deploy.recorder",
):
    try:
        importlib.import_module(name)
    except ImportError as err:
        print(f"{name} | {err}")
from pcbf_gym.planning import GlobalPlanner
from pcbf_gym.worlds import paper_world
try:
    GlobalPlanner().plan(paper_world(0))
except ImportError as err:
    print(f"GlobalPlanner | {err}")
"""


def _run_without_extras(code: str) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    return subprocess.run(
        [sys.executable, "-c", BLOCKER + code],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
        env=env,
    )


def test_core_runs_without_any_extra_and_names_the_missing_ones():
    out = _run_without_extras(CORE)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("stepped True"), out.stdout
    errors = dict(line.split(" | ", 1) for line in lines[1:])
    assert errors.keys() == {
        "pcbf_gym.rl",
        "agents.sb3",
        "pcbf_gym.locomotion.ppo",
        "pcbf_gym.deploy.onnx_export",
        "pcbf_gym.deploy.policy_stage",
        "pcbf_gym.deploy.replay",
        "pcbf_gym.deploy.recorder",
        "GlobalPlanner",
        "FilterCore",
        "FilterNode",
        "pcbf_gym.deploy.messages",
    }
    assert errors["FilterCore"] == "clear"
    for name in ("FilterNode", "pcbf_gym.deploy.messages"):
        assert "needs Cyclone DDS's Python binding: pip install 'pcbf-gym[deploy]'" in errors[name]
    assert re.match(r"pcbf_gym\.rl needs (PyTorch|Stable-Baselines3): ", errors["pcbf_gym.rl"])
    assert "pip install 'pcbf-gym[rl]'" in errors["pcbf_gym.rl"]
    assert "pip install 'pcbf-gym[rl]'" in errors["agents.sb3"]
    assert "needs PyTorch: pip install 'pcbf-gym[locomotion]'" in errors["pcbf_gym.locomotion.ppo"]
    for name, project in (
        ("onnx_export", "ONNX"),
        ("policy_stage", "ONNX Runtime"),
        ("replay", "rosbags"),
        ("recorder", "rosbags"),
    ):
        want = f"pcbf_gym.deploy.{name} needs {project}: pip install 'pcbf-gym[deploy]'"
        assert errors[f"pcbf_gym.deploy.{name}"].startswith(want), errors
    assert errors["GlobalPlanner"].startswith(
        "GlobalPlanner needs OMPL's Python bindings: pip install 'pcbf-gym[planning]'"
    )


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0].lower() for r in requirements}


def test_core_dependencies_exclude_the_heavy_ones():
    core = _names(_pyproject()["project"]["dependencies"])
    heavy = {"torch", "stable-baselines3", "tensorboard", "ompl", "matplotlib", "mujoco-warp"}
    assert not core & heavy
    assert not {n for n in core if n.startswith("nvidia")}
    assert {"numpy", "scipy", "gymnasium", "mujoco", "warp-lang", "osqp", "pyyaml"} <= core


def test_extras_hold_what_their_modules_need():
    extras = _pyproject()["project"]["optional-dependencies"]
    assert {"torch", "stable-baselines3", "tensorboard"} <= _names(extras["rl"])
    assert _names(extras["planning"]) == {"ompl"}
    assert _names(extras["viz"]) == {"matplotlib", "imageio", "moviepy"}
    assert {"torch", "mujoco-warp"} <= _names(extras["locomotion"])
    deploy = {"cyclonedds", "onnx", "onnxscript", "onnxruntime", "rosbags"}
    assert _names(extras["deploy"]) == deploy
    assert set(EXTRAS) <= extras.keys()
    dev = next(r for r in extras["dev"] if r.startswith("pcbf-gym["))
    assert set(dev[len("pcbf-gym[") : -1].split(",")) == set(EXTRAS)


def test_require_extra_imports_or_names_the_extra():
    assert require_extra("json", extra="viz", user="x").__name__ == "json"
    with pytest.raises(
        ModuleNotFoundError, match=r"^the plot needs no_such_mod_h8: pip install 'pcbf-gym\[viz\]'"
    ):
        require_extra("no_such_mod_h8.sub", extra="viz", user="the plot")
    err = missing_extra(ModuleNotFoundError("x", name="torch"), extra="rl", user="pcbf_gym.rl")
    assert str(err).startswith("pcbf_gym.rl needs PyTorch: pip install 'pcbf-gym[rl]'")
    with pytest.raises(ConfigError, match="extra"):
        require_extra("json", extra="gpu", user="x")
    with pytest.raises(ConfigError, match="user"):
        missing_extra(ImportError("x"), extra="rl", user="")
