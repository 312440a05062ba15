"""Shared fixtures: Warp devices (CPU always, CUDA when present), seeded RNGs, a
locomotion policy that only stands, a runner for the command-line scripts, and the
``cuda_only`` mark of the tests that need torch and Warp on CUDA; helpers shared by test
modules."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

# Headless rendering: MuJoCo picks its GL backend when first imported, so this must be
# set before any test module imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

#: ``(kwargs, match)`` that every component with a numpy and a Warp backend rejects.
BAD_BACKEND_ARGS = [
    ({"backend": "jax"}, "backend"),
    ({"device": "cuda"}, "numpy backend runs on 'cpu'"),
    ({"backend": "warp", "device": "tpu"}, "device"),
]


@pytest.fixture
def run_script():
    """``run_script(name, *args, timeout=600)``: ``scripts/<name>`` in a subprocess.

    Runs from the repository root with this interpreter; returns the
    ``CompletedProcess`` with text ``stdout``/``stderr`` (the caller checks the code).
    """

    def run(name: str, *args: object, timeout: float = 600) -> subprocess.CompletedProcess:
        cmd = [sys.executable, str(ROOT / "scripts" / name), *map(str, args)]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)

    return run


def warp_devices() -> list[str]:
    import warp as wp

    wp.init()
    return ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


def cuda_only(test: Callable) -> Callable:
    """Mark ``test`` ``cuda`` and skip it unless torch and Warp both see a CUDA device."""
    import torch
    import warp as wp

    ready = torch.cuda.is_available() and wp.is_cuda_available()
    skip = pytest.mark.skipif(not ready, reason="needs a CUDA device (torch and Warp)")
    return pytest.mark.cuda(skip(test))


@pytest.fixture(params=warp_devices())
def device(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(scope="session")
def standing_policy(tmp_path_factory: pytest.TempPathFactory) -> str:
    """An exported locomotion policy with all weights zero: it always stands."""
    from pcbf_gym.robots.legged_policy import OBS_SIZE

    path = tmp_path_factory.mktemp("policy") / "stand.npz"
    np.savez(
        path,
        obs_mean=np.zeros(OBS_SIZE, np.float32),
        obs_var=np.ones(OBS_SIZE, np.float32),
        w0=np.zeros((12, OBS_SIZE), np.float32),
        b0=np.zeros(12, np.float32),
        n_layers=np.array(1),
        metadata=np.array("standing test policy"),
    )
    return str(path)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def random_cloud(rng: np.random.Generator, n: int, scale: float = 2.0) -> np.ndarray:
    """Points on a shell 0.6-4 m from the origin (outside the default Vessel)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] *= 0.3
    return d * rng.uniform(0.6, scale * 2, size=(n, 1))


def body_motion(p: np.ndarray, twist: np.ndarray, t: float) -> np.ndarray:
    """Body-frame coordinates of static points after the body moves with a constant twist.

    Exact rigid motion for a twist ``(vx, vy, vz, wx, wy, wz)`` whose linear or angular
    part is zero: the body's pose after ``t`` is ``(R, d) = (exp(w t), v t)``, and a
    static point's new body coordinates are ``R^T (p - d)``.
    """
    from scipy.spatial.transform import Rotation

    v, w = np.asarray(twist[:3], float), np.asarray(twist[3:], float)
    assert not (v.any() and w.any()), "one of the linear and angular parts must be zero"
    return (p - v * t) @ Rotation.from_rotvec(w * t).as_matrix()


def twist_finite_difference(barrier, p: np.ndarray, eps: float) -> np.ndarray:
    """``(6,)`` central differences of ``barrier(cloud).h`` along each unit twist."""
    out = np.zeros(6)
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1.0
        out[k] = (barrier(body_motion(p, e, eps)).h - barrier(body_motion(p, e, -eps)).h) / (
            2 * eps
        )
    return out


def assert_rejects_bad_clouds(call, nonfinite: str = "NaN or inf") -> None:
    """``call(points)`` raises ``ValueError`` on a cloud not ``(N, 3)`` and on NaN or inf.

    The non-finite coordinate sits in row 4 of a ``(10, 3)`` cloud; its error must match
    the pattern ``nonfinite``.
    """
    for bad in (np.zeros((5, 2)), np.zeros(3), np.zeros((2, 3, 3))):
        with pytest.raises(ValueError, match="shape"):
            call(bad)
    p = np.ones((10, 3))
    for value in (np.nan, np.inf, -np.inf):
        q = p.copy()
        q[4, 1] = value
        with pytest.raises(ValueError, match=nonfinite):
            call(q)


def same_step_ends(vec, sync, act: Callable, steps: int, seed: int, obs_atol: float):
    """Step a batched env and a ``SyncVectorEnv`` (both SAME_STEP autoreset) in lockstep.

    Both reset with ``seed``, then take ``steps`` steps of the actions ``act(obs of vec)``
    (``(N, 3)``). At every step the observations agree within ``obs_atol``, the rewards
    within 1e-4, terminations and truncations exactly; ``_final_obs`` flags exactly the
    envs that ended (no ``final_obs`` where none did).

    Yields:
        ``(info of vec, info of sync, done (N,) bool)`` at each step where an env ended,
        for the caller's checks of the final observations and infos.
    """
    ov, _ = vec.reset(seed=seed)
    sync.reset(seed=seed)
    for _ in range(steps):
        a = act(ov)
        ov, rv, tv, trv, iv = vec.step(a)
        os_, rs, ts, trs, is_ = sync.step(a)
        for k in os_:
            np.testing.assert_allclose(ov[k].numpy(), os_[k], atol=obs_atol)
        np.testing.assert_allclose(rv.numpy(), rs, atol=1e-4)
        np.testing.assert_array_equal(tv.numpy(), ts)
        np.testing.assert_array_equal(trv.numpy(), trs)
        done = ts | trs
        if done.any():
            np.testing.assert_array_equal(iv["_final_obs"], done)
            yield iv, is_, done
        else:
            assert "final_obs" not in iv


def assert_yaml_rejected(load, path: Path, text: str, match: str) -> None:
    """Write ``text`` to ``path``; ``load(path)`` must raise ``ConfigError`` matching ``match``."""
    from pcbf_gym.config import ConfigError

    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load(path)
