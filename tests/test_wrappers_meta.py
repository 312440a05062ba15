"""Every wrapper records its constructor arguments (Gymnasium's RecordConstructorArgs)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import pcbf_gym  # noqa: F401
from pcbf_gym.wrappers import (
    GlobalWaypoints,
    MarinerSubgoal,
    VesselSafetyFilter,
    VesselSafetyFilterVec,
)

CASES = [
    (VesselSafetyFilter, {"qp": {"gamma": 1.5}, "timing": False}),
    (MarinerSubgoal, {"every": 3, "mode": "replace"}),
    (GlobalWaypoints, {"advance_radius": 0.7, "exclude": (1,)}),
]


@pytest.mark.parametrize(("cls", "kwargs"), CASES, ids=lambda c: getattr(c, "__name__", ""))
def test_records_all_kwargs_and_rebuilds(cls, kwargs):
    env = cls(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 64}), **kwargs)
    saved = env._saved_kwargs
    for k, v in kwargs.items():
        assert saved[k] == v
    spec = env.spec
    assert spec is not None and spec.additional_wrappers[-1].kwargs == saved
    remade = gym.make(spec)
    assert type(remade) is cls


def test_vector_wrapper_records_kwargs():
    venv = gym.make_vec(
        "pcbf_gym/Go2Nav-v0", num_envs=2, vectorization_mode="sync", lidar={"n_rays": 64}
    )
    w = VesselSafetyFilterVec(venv, backend="numpy", qp={"gamma": 1.0})
    assert w._saved_kwargs["backend"] == "numpy" and w._saved_kwargs["qp"] == {"gamma": 1.0}
