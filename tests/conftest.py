"""Shared fixtures: Warp devices (CPU always, CUDA when present) and seeded RNGs."""

from __future__ import annotations

import os

# Headless rendering: MuJoCo picks its GL backend when first imported, so this must be
# set before any test module imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest


def warp_devices() -> list[str]:
    import warp as wp

    wp.init()
    return ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=warp_devices())
def device(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def random_cloud(rng: np.random.Generator, n: int, scale: float = 2.0) -> np.ndarray:
    """Points on a shell 0.6-4 m from the origin (outside the default Vessel)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] *= 0.3
    return d * rng.uniform(0.6, scale * 2, size=(n, 1))
