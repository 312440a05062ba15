"""The legged body runs its policy on its own: layering and the policy-facing config.

``pcbf_gym.robots`` sits below the locomotion task, so none of its modules may import
``pcbf_gym.locomotion``; what the body needs of the task it was trained on is the
:class:`~pcbf_gym.robots.legged_control.LeggedControlConfig`, which
``LocomotionConfig.control`` builds from the task's own fields.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from pcbf_gym.config import ConfigError, load_yaml
from pcbf_gym.locomotion import LocomotionConfig
from pcbf_gym.robots.legged import LeggedBodyConfig
from pcbf_gym.robots.legged_control import LeggedControlConfig, fallen, ramp_command

ROOT = Path(__file__).resolve().parents[1]


def _imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_robots_import_nothing_from_locomotion():
    files = sorted((ROOT / "pcbf_gym" / "robots").glob("*.py"))
    assert files
    upward = {
        f"{f.name}: {m}"
        for f in files
        for m in _imported_modules(f)
        if m == "pcbf_gym.locomotion" or m.startswith("pcbf_gym.locomotion.")
    }
    assert not upward, sorted(upward)


def test_the_legged_body_defaults_are_the_locomotion_task_defaults():
    assert LeggedBodyConfig().control == LocomotionConfig().control == LeggedControlConfig()
    for path in sorted((ROOT / "configs").glob("locomotion*.yaml")):
        cfg = load_yaml(LocomotionConfig, path)
        assert cfg.control.substeps == cfg.substeps == 4, path.name
        np.testing.assert_array_equal(cfg.control.command_step_limit, cfg.command_step_limit)


def test_the_task_fields_make_up_its_control():
    cfg = LocomotionConfig(kp=30.0, kd=0.5, max_lin_accel=0.0)
    ctl = cfg.control
    assert (ctl.kp, ctl.kd, ctl.control_dt, ctl.sim_dt) == (30.0, 0.5, 0.02, 0.005)
    np.testing.assert_allclose(ctl.command_step_limit, (np.inf, np.inf, 6.0 * 0.02))
    body = LeggedBodyConfig(control={"kp": 30.0, "kd": 0.5, "max_lin_accel": 0.0})
    assert body.control == ctl


def test_bad_legged_control_values_name_the_field():
    with pytest.raises(ConfigError, match="sim_dt"):
        LeggedControlConfig(control_dt=0.02, sim_dt=0.003)
    with pytest.raises(ConfigError, match="kd"):
        LeggedControlConfig(kd=-1.0)
    with pytest.raises(ConfigError, match="fall_tilt"):
        LeggedControlConfig(fall_tilt=float("nan"))
    with pytest.raises(ConfigError, match="max_yaw_accel"):
        LeggedControlConfig(max_yaw_accel=-1.0)
    with pytest.raises(ConfigError):
        LeggedBodyConfig(control={"wind": 1.0})
    with pytest.raises(ConfigError, match=r"legged\.policy"):
        LeggedBodyConfig(policy=3)
    with pytest.raises(ConfigError, match=r"legged\.control"):
        LeggedBodyConfig(control=LocomotionConfig())


def test_ramp_and_fall_test():
    limit = LeggedControlConfig().command_step_limit  # 0.06 m/s, 0.06 m/s, 0.12 rad/s
    np.testing.assert_allclose(
        ramp_command(np.zeros(3), np.array([1.0, -0.01, -2.0]), limit), (0.06, -0.01, -0.12)
    )
    assert not fallen(0.28, -1.0, 0.15, 1.0)
    assert fallen(0.10, -1.0, 0.15, 1.0) and fallen(0.28, -0.5, 0.15, 1.0)
