"""Regression tests of defects found by adversarial testing (each failed before its fix)."""

from __future__ import annotations

import copy
import functools
import math
import pickle
import resource

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import warp as wp
from cloud_stub import CloudEnv
from conftest import assert_yaml_rejected

import pcbf_gym  # noqa: F401
from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, Vessel
from pcbf_gym.cbf.warp_interop import SIZE_CACHE_CAPACITY
from pcbf_gym.config import ConfigError, load_yaml
from pcbf_gym.planning import Mariner
from pcbf_gym.worlds import load_worlds_yaml
from pcbf_gym.wrappers import SafetyFilterConfig, VesselSafetyFilter, VesselSafetyFilterVec
from pcbf_gym.wrappers.cloud_source import max_cloud_points

CLOUD = np.array([[1.0, 0.2, 0.0], [0.8, -0.4, 0.1], [2.0, 1.0, -0.1]])


# ---------------------------------------------------------------- D1: Warp objects copy
def _copies(obj):
    return [copy.copy(obj), copy.deepcopy(obj), pickle.loads(pickle.dumps(obj))]


def test_warp_vessel_and_mariner_deep_copy_and_pickle():
    vessel = Vessel(order=2, center_b=(0.0, 0.0, 0.1), backend="warp")
    for c in _copies(vessel):
        assert c is not vessel and c.backend == "warp" and c.config == vessel.config
        assert c(CLOUD).h == pytest.approx(vessel(CLOUD).h, rel=1e-6)
    mariner = Mariner(n_needles=16, backend="warp", warp_kernel="tiled")
    custom = Mariner(angles=[-0.5, 0.0, 0.5], backend="warp")
    for m in (mariner, custom):
        for c in _copies(m):
            assert c.runtime.kernel == m.runtime.kernel
            np.testing.assert_array_equal(c.angles, m.angles)
            np.testing.assert_array_equal(c(CLOUD, [3.0, 0.0]).scales, m(CLOUD, [3.0, 0.0]).scales)


def test_qp_and_batch_filter_copy():
    qp = CBFQP(lower=(-1, -1, -2), upper=(1, 1, 2))
    batch = BatchSafetyFilter(Vessel(backend="warp"), CBFQP())
    for c in _copies(qp):
        assert c.solve([1.0, 0, 0], 0.1, [-1.0, 0, 0])[0] == pytest.approx([0.2, 0, 0])
    pts = np.asarray(CLOUD, np.float32)[None]
    for c in _copies(batch):
        np.testing.assert_allclose(c(pts, np.ones((1, 3))).u, batch(pts, np.ones((1, 3))).u)


def test_warp_vessel_plugs_into_the_filter_and_the_filter_pickles():
    env = VesselSafetyFilter(CloudEnv(CLOUD), barrier=Vessel(backend="warp"))
    env.reset(seed=0)
    u = env.action(np.array([1.0, 0.0, 0.0], np.float32))
    # what a subprocess vector env ships to its workers: the env factory
    factory = cloudpickle.loads(
        cloudpickle.dumps(lambda: VesselSafetyFilter(CloudEnv(CLOUD), barrier=env.barrier))
    )
    clone = factory()
    clone.reset(seed=0)
    np.testing.assert_allclose(clone.action(np.array([1.0, 0.0, 0.0], np.float32)), u)
    deep = copy.deepcopy(env)
    np.testing.assert_allclose(deep.action(np.array([1.0, 0.0, 0.0], np.float32)), u)


# ---------------------------------------------------------------- D2: bounded caches
def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


def test_warp_caches_stay_bounded_over_many_cloud_sizes():
    rng = np.random.default_rng(0)
    vessel = Vessel(backend="warp", softmin="sum")
    mariner = Mariner(n_needles=32, backend="warp")
    qp = CBFQP()

    def run(calls: int) -> None:
        for n in rng.integers(1, 6001, calls):
            cloud = rng.uniform(-5.0, 5.0, (n, 3)).astype(np.float32)
            vessel(cloud)
            mariner(cloud, [3.0, 0.0])
            b = int(n % 50) + 1
            qp.solve_batch(
                wp.array(np.ones((b, 3), np.float32), dtype=wp.vec3),
                wp.array(np.ones(b, np.float32)),
                wp.array(-np.ones((b, 3), np.float32), dtype=wp.vec3),
            )

    run(300)  # the LRU and the allocator reach their steady state
    before = _rss_bytes()
    run(2000)
    grown = _rss_bytes() - before
    assert grown < 5 * 2**20, f"RSS grew by {grown / 2**20:.1f} MiB"
    for cache in (vessel.runtime._buffers, mariner.runtime._buffers, qp._warp_qp._buffers):
        assert len(cache) <= SIZE_CACHE_CAPACITY
    assert len(mariner.runtime._views) <= 4 * SIZE_CACHE_CAPACITY


def test_evicted_buffers_never_serve_a_stale_launch():
    vessel = Vessel(backend="warp")
    clouds = {n: np.random.default_rng(n).uniform(0.5, 3.0, (n, 3)) for n in range(1, 30)}
    first = {n: vessel.batch(c[None]).h[0].copy() for n, c in clouds.items()}
    for n in (3, 17, 29, 1):
        assert vessel.batch(clouds[n][None]).h[0] == first[n]
        assert vessel.batch(clouds[n][None]).h[0] == pytest.approx(Vessel()(clouds[n]).h, rel=1e-5)


# ---------------------------------------------------------------- D3: bound at build time
def test_softmin_bound_is_checked_against_the_envs_largest_cloud():
    with pytest.raises(ConfigError, match=r"max_cloud_points=1024.*vessel\.delta below"):
        VesselSafetyFilter(CloudEnv(CLOUD, max_cloud_points=1024), vessel={"delta": 0.1})
    # a bound that holds, and an env that declares none, build
    VesselSafetyFilter(CloudEnv(CLOUD, max_cloud_points=100), vessel={"delta": 0.1})
    VesselSafetyFilter(CloudEnv(CLOUD), vessel={"delta": 0.1})
    VesselSafetyFilter(CloudEnv(CLOUD, 1024), vessel={"delta": 0.1, "softmin": "sum"})
    with pytest.raises(ConfigError, match=r"vessel\.beta above"):
        VesselSafetyFilter(CloudEnv(CLOUD, 1024), barrier=Vessel(delta=0.1))


def test_vector_filter_checks_the_largest_sub_env_cloud():
    envs = gym.vector.SyncVectorEnv([lambda n=n: CloudEnv(CLOUD, n) for n in (10, 2000)])
    assert max_cloud_points(envs) == 2000
    with pytest.raises(ConfigError, match="max_cloud_points=2000"):
        VesselSafetyFilterVec(envs, vessel={"delta": 0.1})


def test_go2nav_declares_its_ray_count_and_the_filter_rejects_a_bad_delta():
    env = gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 1024})
    assert env.unwrapped.max_cloud_points == 1024 == max_cloud_points(env)
    with pytest.raises(ConfigError, match=r"vessel\.delta below 0\.072"):
        VesselSafetyFilter(env, vessel={"delta": 0.1})


def test_max_cloud_points_must_be_an_integer():
    with pytest.raises(ValueError, match="max_cloud_points"):
        max_cloud_points(CloudEnv(CLOUD, max_cloud_points=10.5))


# ---------------------------------------------------------------- D4: booleans
def test_boolean_fields_reject_strings(tmp_path):
    with pytest.raises(ConfigError, match="terminate_on_collision"):
        gym.make("pcbf_gym/Go2Nav-v0", terminate_on_collision="no")
    with pytest.raises(ConfigError, match="use_action_bounds"):
        VesselSafetyFilter(CloudEnv(CLOUD), use_action_bounds="false")
    path = tmp_path / "filter.yaml"
    load = functools.partial(load_yaml, SafetyFilterConfig)
    assert_yaml_rejected(load, path, 'use_action_bounds: "false"\n', "use_action_bounds")
    with pytest.raises(ConfigError, match="use_action_bounds"):
        VesselSafetyFilter(CloudEnv(CLOUD), config=str(path))
    path.write_text("use_action_bounds: false\n")  # a YAML boolean is fine
    assert VesselSafetyFilter(CloudEnv(CLOUD), config=str(path)).qp.lower is None


# ---------------------------------------------------------------- D5: empty world list
@pytest.mark.parametrize("text", ["[]\n", "worlds: []\n"])
def test_empty_world_list_is_rejected_when_loaded(tmp_path, text):
    path = tmp_path / "none.yaml"
    assert_yaml_rejected(load_worlds_yaml, path, text, r"none\.yaml.*empty")
    with pytest.raises(ConfigError, match=r"none\.yaml.*empty"):
        gym.make("pcbf_gym/Go2Nav-v0", world={"source": "yaml", "path": str(path)})


# ---------------------------------------------------------------- D6: QP overflow
def _holds_or_fallback(u, a, b, fallback) -> bool:
    return bool(fallback) or float(np.dot(a, u)) >= b - 1e-6 * (1.0 + abs(b))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("bounded", [False, True])
def test_overflowing_gradient_never_passes_an_unsafe_action(bounded):
    kw = {"lower": (-1, -1, -2), "upper": (1, 1, 2)} if bounded else {}
    qp = CBFQP(**kw)
    u_ref = np.array([1.0, 0.0, 0.0])
    for a in ([-1e155, 0.0, 0.0], [-1e155, 1e155, 0.0], [-1e300, 0.0, 1e-300]):
        a = np.array(a)
        u, info = qp.solve(u_ref, 0.5, a)
        assert np.isfinite(u).all() and info.status != "pass"
        if bounded:  # the exact box solve scales the row by max |a_k|: solved, not a fallback
            assert info.status == "box" and _holds_or_fallback(u, a, -1.0, False), info
        else:
            assert info.fallback, info
    u, active, fallback = CBFQP().solve_batch(
        np.tile(u_ref, (2, 1)), np.array([0.5, 0.25]), np.array([[-1e155, 0, 0], [-1.0, 0, 0]])
    )
    assert fallback.tolist() == [True, False] and active.all()
    np.testing.assert_allclose(u, [[0, 0, 0], [0.5, 0, 0]])


def test_warp_qp_scales_large_gradients_instead_of_overflowing():
    grads = np.array([[-1e30, 0, 0], [-1e20, 3e19, 0], [-1.0, 0, 0]], np.float32)
    u_ref = np.ones((3, 3), np.float32)
    h = np.full(3, 0.25, np.float32)
    args = [wp.array(u_ref, dtype=wp.vec3), wp.array(h), wp.array(grads, dtype=wp.vec3)]
    u, active, fallback = (x.numpy() for x in CBFQP().solve_batch(*args))
    ref_u, _, ref_fallback = CBFQP().solve_batch(u_ref, h, grads)
    assert active.all() and not fallback.any() and not ref_fallback.any()
    np.testing.assert_allclose(u, ref_u, rtol=1e-5, atol=1e-6)
    for i in range(3):
        assert _holds_or_fallback(u[i].astype(np.float64), grads[i] / 1e19, -0.5 / 1e19, False)


# ---------------------------------------------------------------- D7: far points
@pytest.mark.parametrize(
    ("order", "point"), [(16, [30.0, 1.0, 0.0]), (4, [20000.0, 0.0, 0.0]), (1, [1e25, 0, 0])]
)
def test_far_points_give_finite_values_that_backends_agree_on(order, point):
    cloud = np.array([point, [-2 * point[0], 0.5, 0.0]])
    numpy_r = Vessel(order=order)(cloud)
    warp_r = Vessel(order=order, backend="warp")(cloud)
    batch_r = Vessel(order=order).batch(cloud[None])
    for r in (numpy_r, warp_r):
        assert math.isfinite(r.h) and r.h > 1e6 and np.isfinite(r.grad_twist).all()
        assert r.index == 0
    assert warp_r.h == pytest.approx(numpy_r.h, rel=2e-5)
    np.testing.assert_allclose(warp_r.grad_twist, numpy_r.grad_twist, rtol=1e-4, atol=1e-6)
    assert batch_r.h[0] == pytest.approx(numpy_r.h, rel=1e-12)
    # pulling a point in never raises h: the far one stays the most critical
    near = Vessel(order=order)(np.array([[point[0] / 2, 0.0, 0.0]]))
    assert near.h <= numpy_r.h * (1 + 1e-9)


def test_nonfinite_points_are_still_reported_as_such():
    for backend in ("numpy", "warp"):
        with pytest.raises(ValueError, match="NaN or inf"):
            Vessel(order=16, backend=backend)(np.array([[30.0, 0, 0], [np.inf, 0, 0]]))


# ---------------------------------------------------------------- D8: bound on valid points
def test_backends_apply_the_softmin_bound_to_valid_points():
    tight = {"beta": 1.01, "delta": 1e-3}  # at most 22026 points
    pts = np.random.default_rng(0).uniform(1.0, 3.0, (2, 30000, 3)).astype(np.float32)
    mask = np.zeros((2, 30000), bool)
    mask[:, :20000] = True
    numpy_r = Vessel(**tight).batch(pts, mask)
    warp_r = Vessel(**tight, backend="warp").batch(pts, mask)
    np.testing.assert_allclose(warp_r.h, numpy_r.h, rtol=2e-5)
    mask[1, :] = True
    for backend in ("numpy", "warp"):
        with pytest.raises(ValueError, match="N = 30000"):
            Vessel(**tight, backend=backend).batch(pts, mask)


# ---------------------------------------------------------------- found by the property tests
def test_a_batch_with_no_slots_is_all_open_field_on_both_backends():
    for backend in ("numpy", "warp"):
        res = Vessel(backend=backend).batch(np.zeros((2, 0, 3)))
        assert np.all(res.h == np.inf) and res.n_points.tolist() == [0, 0]
        assert res.status.tolist() == [1, 1] and res.index.tolist() == [-1, -1]


def test_validate_flags_reject_strings():
    pts = np.ones((1, 2, 3))
    for call in (
        lambda: Vessel().batch(pts, validate="no"),
        lambda: Mariner(n_needles=4).batch(pts, np.ones((1, 2)), validate="false"),
        lambda: BatchSafetyFilter(Vessel(backend="warp"), CBFQP())(pts, [[1, 0, 0]], validate="0"),
    ):
        with pytest.raises(ConfigError, match="validate"):
            call()
