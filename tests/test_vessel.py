from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import (
    BAD_BACKEND_ARGS,
    assert_rejects_bad_clouds,
    body_motion,
    random_cloud,
    twist_finite_difference,
)

from pcbf_gym.cbf import Vessel, VesselConfig
from pcbf_gym.cbf.reference import vessel_reference

AXES = (0.5, 0.3, 0.2)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("softmin", ["mean", "sum"])
def test_value_and_gradient_match_brute_force(rng, order, softmin):
    for _ in range(5):
        p = random_cloud(rng, int(rng.integers(1, 600)))
        delta = float(rng.choice([1e-3, 1e-2, 0.1]))
        r = Vessel(AXES, order, beta=3.0, delta=delta, softmin=softmin)(p)
        h, h_min, twist, idx = vessel_reference(p, AXES, order, 3.0, delta, softmin)
        assert r.h == pytest.approx(h, rel=1e-10, abs=1e-10)
        assert r.h_min == pytest.approx(h_min, rel=1e-12)
        np.testing.assert_allclose(r.grad_twist, twist, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(r.grad, twist[[0, 1, 5]], rtol=1e-8, atol=1e-10)
        assert r.index == idx
        assert r.n_points == len(p)


def test_known_single_point():
    # One point 1 m ahead: alpha = (1/0.5)^2 = 4, h = 4 - 1.5; forward motion lowers h.
    r = Vessel(AXES, beta=1.5)(np.array([[1.0, 0.0, 0.0]]))
    assert r.h == pytest.approx(2.5)
    np.testing.assert_allclose(r.grad, [-8.0, 0.0, 0.0], atol=1e-12)


def test_softmin_bounds(rng):
    for n in (1, 10, 500):
        p = random_cloud(rng, n)
        for delta in (1e-3, 1e-2, 0.05):
            mean = Vessel(AXES, delta=delta, beta=2.0)(p)
            low = Vessel(AXES, delta=delta, beta=2.0, softmin="sum")(p)
            slack = delta * math.log(n)
            assert mean.h_min - 1e-12 <= mean.h <= mean.h_min + slack + 1e-12
            assert low.h_min - slack - 1e-12 <= low.h <= low.h_min + 1e-12
            assert mean.h - low.h == pytest.approx(slack, abs=1e-12)


def test_softmin_tends_to_min(rng):
    p = random_cloud(rng, 300)
    gaps = [
        Vessel(AXES, delta=d, beta=2.0)(p).h - Vessel(AXES, delta=d, beta=2.0)(p).h_min
        for d in (1e-1, 1e-2, 1e-3, 1e-5)
    ]
    assert all(g2 < g1 for g1, g2 in itertools.pairwise(gaps))
    assert gaps[-1] < 1e-4


@pytest.mark.parametrize("order", [1, 2, 3])
def test_lie_derivative_matches_finite_difference_of_motion(rng, order):
    """Lg h against dh/dt under the exact rigid motion (catches a doubled yaw term)."""
    p = random_cloud(rng, 200)
    vessel = Vessel(AXES, order, beta=1.5, delta=0.05)
    grad = vessel(p).grad_twist
    eps = 1e-6
    fd = twist_finite_difference(vessel, p, eps)
    for k in range(6):
        assert grad[k] == pytest.approx(fd[k], rel=1e-5, abs=1e-6), f"twist component {k}"


def test_yaw_gradient_for_point_to_the_side():
    # A point at (0, 1): yawing left (wz > 0) rotates it toward -x in B, i.e. toward
    # the long axis... alpha = x^2/a^2 + y^2/b^2 falls as it moves off the short axis.
    r = Vessel(AXES, delta=1e-3)(np.array([[0.0, 1.0, 0.0]]))
    # dp/dt = (-wz*y*(-1)... ) -> for wz: dx/dt = wz*y = 1, dy/dt = -wz*x = 0; dalpha/dx = 0
    assert r.grad[2] == pytest.approx(0.0, abs=1e-12)
    r = Vessel(AXES, delta=1e-3)(np.array([[0.5, 1.0, 0.0]]))
    # d alpha/dt = 2x/a^2 * (wz y) + 2y/b^2 * (-wz x) = 2*0.5*1*(1/0.25 - 1/0.09)
    assert r.grad[2] == pytest.approx(2 * 0.5 * 1.0 * (1 / 0.25 - 1 / 0.09), rel=1e-10)


def test_empty_cloud_is_open_field():
    for backend in ("numpy", "warp"):
        r = Vessel(backend=backend)(np.zeros((0, 3)))
        assert r.h == math.inf and r.h_min == math.inf
        assert not r.grad.any() and not r.grad_twist.any()
        assert r.index == -1 and r.n_points == 0


def test_point_at_centre_gives_negative_h_and_zero_gradient():
    r = Vessel(AXES, beta=1.5)(np.zeros((1, 3)))
    assert r.h == pytest.approx(-1.5)
    assert not r.grad.any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"semi_axes": (0.5, -0.3, 0.2)}, "semi_axes"),
        ({"semi_axes": (0.5, 0.3)}, "semi_axes"),
        ({"semi_axes": (0.5, math.nan, 0.2)}, "semi_axes"),
        ({"order": 0}, "order"),
        ({"order": 1.5}, "order"),
        ({"order": True}, "order"),
        ({"beta": 0.9}, "beta"),
        ({"beta": math.inf}, "beta"),
        ({"delta": 0.0}, "delta"),
        ({"delta": -1e-3}, "delta"),
        ({"softmin": "max"}, "softmin"),
        *BAD_BACKEND_ARGS,
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Vessel(**kwargs)


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_bad_points(backend):
    assert_rejects_bad_clouds(Vessel(backend=backend))


def test_softmin_bound_violation_is_reported():
    v = Vessel(AXES, beta=1.01, delta=1e-3)  # beta - 1 = 0.01 -> N < e^10 ~ 22026
    assert v.config.max_points == 22026
    v(np.ones((22026, 3)) * 2)
    with pytest.raises(ValueError, match="softmin bound violated"):
        v(np.ones((22027, 3)) * 2)
    Vessel(AXES, beta=1.01, delta=1e-3, softmin="sum")(np.ones((30000, 3)) * 2)
    with pytest.raises(ValueError, match="softmin bound"):
        Vessel(AXES, beta=1.01, delta=1e-3).batch(np.ones((1, 30000, 3)))


def test_config_from_dict_rejects_unknown_keys():
    from pcbf_gym.config import ConfigError, from_dict

    assert from_dict(VesselConfig, {"semi_axes": [0.6, 0.4, 0.3]}).semi_axes == (0.6, 0.4, 0.3)
    with pytest.raises(ConfigError, match=r"unknown VesselConfig key.*'axes'"):
        from_dict(VesselConfig, {"axes": [0.6, 0.4, 0.3]})


def _masked_batch(rng, b=7, n=300):
    p = np.stack([random_cloud(rng, n) for _ in range(b)])
    mask = rng.random((b, n)) > 0.4
    mask[2] = False  # an env without hits
    mask[5] = False
    mask[5, 0] = True  # an env with one hit
    p[~mask] = np.nan  # garbage in invalid slots must be ignored
    return p, mask


@pytest.mark.parametrize("order", [1, 2])
def test_numpy_batch_equals_per_env(rng, order):
    p, mask = _masked_batch(rng)
    v = Vessel(AXES, order, delta=1e-2)
    res = v.batch(p, mask)
    for i in range(len(p)):
        single = v(p[i][mask[i]])
        assert res.h[i] == pytest.approx(single.h, rel=1e-12) or (res.h[i] == single.h == math.inf)
        np.testing.assert_allclose(res.grad_twist[i], single.grad_twist, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(res.grad[i], single.grad, rtol=1e-9, atol=1e-12)
        assert res.n_points[i] == mask[i].sum()
        expected_index = np.flatnonzero(mask[i])[single.index] if single.index >= 0 else -1
        assert res.index[i] == expected_index
    assert res.status.tolist() == [0, 0, 1, 0, 0, 0, 0]


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("softmin", ["mean", "sum"])
def test_warp_agrees_with_numpy(rng, device, order, softmin):
    p, mask = _masked_batch(rng)
    kw = {"semi_axes": AXES, "order": order, "delta": 1e-2, "softmin": softmin}
    ref = Vessel(**kw).batch(p, mask)
    got = Vessel(**kw, backend="warp", device=device).batch(p.astype(np.float32), mask)
    finite = np.isfinite(ref.h)
    np.testing.assert_allclose(got.h[finite], ref.h[finite], rtol=2e-5)
    assert (got.h[~finite] == np.inf).all()
    scale = np.abs(ref.grad_twist).max(axis=1, keepdims=True) + 1e-12
    np.testing.assert_allclose(got.grad_twist / scale, ref.grad_twist / scale, atol=2e-5)
    np.testing.assert_array_equal(got.index, ref.index)
    np.testing.assert_array_equal(got.n_points, ref.n_points)
    np.testing.assert_array_equal(got.status, ref.status)
    single = Vessel(**kw, backend="warp", device=device)(p[0][mask[0]])
    assert single.h == pytest.approx(ref.h[0], rel=2e-5)


def test_warp_batch_without_mask_and_nonfinite_status(rng, device):
    p = np.stack([random_cloud(rng, 64) for _ in range(3)]).astype(np.float32)
    v = Vessel(backend="warp", device=device, delta=1e-2)
    ref = Vessel(delta=1e-2).batch(p)
    np.testing.assert_allclose(v.batch(p).h, ref.h, rtol=2e-5)
    p[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"envs \[1\]"):
        v.batch(p)
    res = v.batch(p, validate=False)
    assert res.status.tolist() == [0, 2, 0] and math.isnan(res.h[1])


def test_warp_reuses_buffers_and_keeps_array_kind(rng, device):
    import torch
    import warp as wp

    v = Vessel(backend="warp", device=device)
    p = np.stack([random_cloud(rng, 128) for _ in range(4)]).astype(np.float32)
    first = v.batch(p)
    ptr = first.h.ctypes.data if device == "cpu" else None
    v.batch(p * 1.1)
    if ptr is not None:
        assert v.batch(p).h.ctypes.data == ptr  # same buffer, no new allocation
    wp_in = wp.array(p, dtype=wp.vec3, device=device)
    out = v.batch(wp_in)
    assert isinstance(out.h, wp.array) and str(out.h.device) == str(wp_in.device)
    buf = v.runtime.buffers(4, 128)
    assert out.h.ptr == buf.h.ptr and v.batch(wp_in).grad.ptr == buf.grad.ptr
    t_in = torch.from_numpy(p).to("cpu" if device == "cpu" else "cuda")
    out_t = v.batch(t_in, torch.ones(4, 128, dtype=torch.bool, device=t_in.device))
    assert isinstance(out_t.h, torch.Tensor)
    np.testing.assert_allclose(out_t.h.cpu().numpy(), Vessel().batch(p).h, rtol=2e-5)


def test_batch_bad_shapes():
    v = Vessel()
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        v.batch(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="mask must have shape"):
        v.batch(np.zeros((2, 5, 3)), np.ones((2, 4), bool))
    with pytest.raises(ValueError, match="NaN or inf"):
        p = np.ones((2, 5, 3))
        p[1, 2, 2] = np.inf
        v.batch(p)


CENTER = (0.1, -0.05, 0.25)


def test_offset_centre_matches_reference_and_motion(rng):
    p = random_cloud(rng, 300) + np.array(CENTER)
    vessel = Vessel(AXES, 2, beta=2.0, delta=0.05, center_b=CENTER)
    r = vessel(p)
    h, _h_min, twist, idx = vessel_reference(p, AXES, 2, 2.0, 0.05, center_b=CENTER)
    assert r.h == pytest.approx(h, rel=1e-10) and r.index == idx
    np.testing.assert_allclose(r.grad_twist, twist, rtol=1e-8, atol=1e-10)
    eps = 1e-6
    for k in range(6):  # the body still rotates about its origin, not the Vessel centre
        e = np.zeros(6)
        e[k] = 1.0
        fd = (vessel(body_motion(p, e, eps)).h - vessel(body_motion(p, e, -eps)).h) / (2 * eps)
        assert r.grad_twist[k] == pytest.approx(fd, rel=1e-5, abs=1e-6), f"component {k}"


def test_offset_centre_backends_agree(rng, device):
    p, mask = _masked_batch(rng)
    p = p + np.array(CENTER)
    kw = {"semi_axes": AXES, "delta": 1e-2, "center_b": CENTER}
    ref = Vessel(**kw).batch(p, mask)
    got = Vessel(**kw, backend="warp", device=device).batch(p.astype(np.float32), mask)
    finite = np.isfinite(ref.h)
    np.testing.assert_allclose(got.h[finite], ref.h[finite], rtol=2e-5)
    scale = np.abs(ref.grad_twist).max(axis=1, keepdims=True) + 1e-12
    np.testing.assert_allclose(got.grad_twist / scale, ref.grad_twist / scale, atol=2e-5)
    single = Vessel(**kw)(p[0][mask[0]])
    np.testing.assert_allclose(ref.grad_twist[0], single.grad_twist, rtol=1e-9)
    with pytest.raises(ValueError, match="center_b"):
        Vessel(center_b=(0.0, math.nan, 0.0))


def test_runtime_and_check_count():
    assert Vessel().runtime is None
    v = Vessel(backend="warp")
    from pcbf_gym.cbf.vessel_warp import WarpVessel

    assert isinstance(v.runtime, WarpVessel) and v.runtime.device == v.device
    tight = Vessel(beta=1.01, delta=1e-3)  # max_points = floor(exp(10)) = 22026
    tight.check_count(22026)
    with pytest.raises(ValueError, match="softmin bound violated"):
        tight.check_count(22027)
    Vessel(beta=1.01, delta=1e-3, softmin="sum").check_count(10**9)


def test_package_reexports_result_types():
    from pcbf_gym.cbf import VesselBatchResult, VesselResult, vessel_types

    assert VesselResult is vessel_types.VesselResult
    assert VesselBatchResult is vessel_types.VesselBatchResult
    assert vessel_types.empty_result().h == math.inf
