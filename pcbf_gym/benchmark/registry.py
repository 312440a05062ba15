"""The benchmark's method registry: the library holds it, the method providers fill it.

A method is a name and a factory ``(env_kwargs) -> (env, agent)``. The library does not
know any method itself (its agents live in the top-level ``agents`` package, which
imports the library): a provider module registers its methods with
:func:`register_method` when it is imported. :func:`get_method` finds a provider in two
ways, so that spawned benchmark workers find the methods too:

- an explicit module list: :func:`load_plugins` (``run_all(..., plugins=...)`` imports
  them in every worker);
- package entry points of the group :data:`ENTRY_POINT_GROUP` (e.g. the project's
  ``agents.benchmark_methods``), loaded once, on the first lookup of an unknown name.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

import gymnasium as gym

from pcbf_gym.benchmark.agent import Agent

__all__ = [
    "ENTRY_POINT_GROUP",
    "METHODS",
    "Method",
    "get_method",
    "load_plugins",
    "method_names",
    "register_method",
]

ENTRY_POINT_GROUP = "pcbf_gym.benchmark_methods"
"""Entry-point group of modules that register benchmark methods when imported."""


@dataclass(frozen=True)
class Method:
    """A benchmarked method.

    Attributes:
        name: Key in tables and caches.
        build: ``build(env_kwargs) -> (env, agent)``: the wrapper stack on a
            ``Go2NavEnv`` made with ``env_kwargs``, and the :class:`Agent` driving it.
        has_local_planner: Whether ``t_LP`` applies.
        description: One line for the docs.
    """

    name: str
    build: Callable[[dict[str, Any]], tuple[gym.Env, Agent]]
    has_local_planner: bool
    description: str


METHODS: dict[str, Method] = {}
"""Registered methods by name, in registration order."""

_entry_points_loaded = False


def register_method(method: Method) -> None:
    """Add ``method`` to :data:`METHODS` (rejects a duplicate name)."""
    if method.name in METHODS:
        raise ValueError(f"method {method.name!r} is already registered")
    METHODS[method.name] = method


def load_plugins(modules: Iterable[str] = ()) -> None:
    """Import method-provider modules (each registers its methods on import).

    Importing a module twice does nothing (Python caches modules), so this is safe to
    call in every worker and in the parent.
    """
    for name in modules:
        importlib.import_module(name)


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        ep.load()


def method_names() -> list[str]:
    """Names of every registered method (entry-point providers loaded first)."""
    _load_entry_points()
    return list(METHODS)


def get_method(name: str) -> Method:
    """The registered method ``name``.

    Raises:
        ValueError: If no provider (imported or entry point) registered ``name``; the
            message lists the registered ones.
    """
    if name not in METHODS:
        _load_entry_points()
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; registered: {sorted(METHODS)}")
    return METHODS[name]
