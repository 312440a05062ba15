"""The shipped configs: one lookup, the same files in a checkout and in a built wheel."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from setuptools import find_packages

from pcbf_gym.config import ConfigError, config_path

tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(
    p.relative_to(ROOT / "configs").as_posix() for p in (ROOT / "configs").rglob("*.yaml")
)


def test_pyproject_lists_every_package_and_the_configs():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = find_packages(str(ROOT), include=["pcbf_gym*", "agents*"])
    assert sorted(tool["packages"]) == sorted([*found, "pcbf_gym._configs"])
    assert tool["package-dir"] == {"pcbf_gym._configs": "configs"}


def test_config_path_finds_the_checkouts_configs():
    assert config_path() == ROOT / "configs"
    assert config_path("rl") == ROOT / "configs" / "rl"
    for name in CONFIGS:
        assert config_path(name) == ROOT / "configs" / name


@pytest.mark.parametrize("name", ["/etc/passwd", "../pyproject.toml", "rl/../../README.md", 3])
def test_config_path_rejects_names_outside_the_folder(name):
    with pytest.raises(ConfigError, match="name"):
        config_path(name)


def test_config_path_names_the_shipped_configs_when_one_is_missing():
    with pytest.raises(FileNotFoundError, match=r"rl/nope\.yaml.*rl/ppo\.yaml"):
        config_path("rl/nope.yaml")


INSTALLED = """
import sys
from pathlib import Path
import agents.sb3
from pcbf_gym.config import config_path

target = Path(sys.argv[1]).resolve()
assert config_path().resolve() == target / "pcbf_gym" / "_configs", config_path()
shipped = sorted(p.relative_to(config_path()).as_posix() for p in config_path().rglob("*.yaml"))
print(",".join(shipped))
cfg = agents.sb3.load_agent_config("ppo")
print(cfg.algo)
"""


def test_a_built_wheel_ships_the_configs_and_finds_them(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    for name in ("pcbf_gym", "agents", "configs"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    wheels, target = tmp_path / "wheels", tmp_path / "site"
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(src)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    wheel = next(wheels.glob("pcbf_gym-*.whl"))
    subprocess.run(
        [*pip, "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run(
        [sys.executable, "-c", INSTALLED, str(target)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    shipped, algo = out.stdout.split()
    assert shipped.split(",") == CONFIGS
    assert algo == "PPO"
