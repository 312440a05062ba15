"""Every configuration dataclass rejects bad values when it is built.

The configs are found by walking the packages (every dataclass whose name ends in
``Config``), so a new config is covered without being listed here. For each field the
test builds the config with a value of the wrong kind for the field's annotation and
expects a ``ValueError`` (``ConfigError`` included) or ``TypeError`` at construction,
never a config that keeps the bad value to fail later, or never.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import pkgutil
import types
import typing
from pathlib import Path
from typing import Any

import pytest

import agents
import pcbf_gym

ROOT = Path(__file__).resolve().parents[1]
# Modules that need an optional dependency or a GPU stack to import.
_OPTIONAL = {"pcbf_gym.locomotion.physics"}


def _config_classes() -> list[type]:
    found: dict[str, type] = {}
    for package in (pcbf_gym, agents):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if info.name in _OPTIONAL:
                continue
            module = importlib.import_module(info.name)
            for obj in vars(module).values():
                if (
                    isinstance(obj, type)
                    and dataclasses.is_dataclass(obj)
                    and obj.__name__.endswith("Config")
                    and obj.__module__ == module.__name__
                ):
                    found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return [found[k] for k in sorted(found)]


CONFIGS = _config_classes()
#: Fields a config cannot default (a file the user names), with a value that exists.
_REQUIRED = {"PolicyConfig": {"model": "models/ppo_filter_s0/policy.onnx"}}


def _required(cls: type) -> dict[str, Any]:
    """``cls``'s required fields (paths under the checkout's root)."""
    return {k: str(ROOT / v) for k, v in _REQUIRED.get(cls.__name__, {}).items()}


def _bad_values(tp: Any) -> list[Any]:
    """Values that no field annotated ``tp`` can accept."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        bad = _bad_values(args[0]) if len(args) == 1 else []
        return [b for b in bad if b is not None] if optional else bad
    if tp is bool:
        return ["no", 1]
    if tp is int:
        return [1.5, "3", True]
    if tp is float:
        return [math.nan, "1.0", None]
    if tp is str:
        return [3.0]
    if origin is tuple:
        return ["not a tuple", (math.nan,) * max(1, len(typing.get_args(tp)))]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return ["not a config"]
    return []


def _cases() -> list[Any]:
    cases = []
    for cls in CONFIGS:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if not f.init:
                continue
            for bad in _bad_values(hints[f.name]):
                cases.append(pytest.param(cls, f.name, bad, id=f"{cls.__name__}.{f.name}={bad!r}"))
    return cases


def test_configs_are_found():
    names = {c.__name__ for c in CONFIGS}
    assert {"VesselConfig", "CBFQPConfig", "MarinerConfig", "Go2NavConfig", "LidarConfig"} <= names
    assert len(CONFIGS) >= 30


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_defaults_are_valid(cls):
    cls(**_required(cls))


@pytest.mark.parametrize(("cls", "name", "bad"), _cases())
def test_a_bad_field_is_rejected_at_construction(cls, name, bad):
    with pytest.raises((ValueError, TypeError), match=name.split("_")[0]):
        cls(**{**_required(cls), name: bad})
