from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_rejects_bad_clouds, body_motion, twist_finite_difference

from pcbf_gym.baselines import RELEASE_FOOTPRINT, SDFBarrier, SDFBarrierConfig
from pcbf_gym.baselines.sdf_barrier import rectangle_distance, smooth_max_terms
from pcbf_gym.cbf import Barrier, BarrierResult


def _ring(rng: np.random.Generator, n: int, lo: float = 0.8, hi: float = 4.0, z: float = 0.25):
    """Planar points 0.8-4 m from the origin at height z (a ring LiDAR's hits)."""
    phi = rng.uniform(-math.pi, math.pi, n)
    rad = rng.uniform(lo, hi, n)
    return np.column_stack([rad * np.cos(phi), rad * np.sin(phi), np.full(n, z)])


def _naive_s(xi, eta, length, r, k):
    a = eta**2 - r**2
    b = xi**2 - (length / 2) ** 2
    return k**2 * np.log((np.exp(a / k**2) + np.exp(b / k**2)) / 2)


# ---------------------------------------------------------------------- per-point s
def test_smooth_max_matches_naive_formula_and_bounds(rng):
    q = rng.uniform(-3, 3, size=(500, 2))
    s, _, _ = smooth_max_terms(q, 1.0, 0.3, 0.5)
    np.testing.assert_allclose(s, _naive_s(q[:, 0], q[:, 1], 1.0, 0.3, 0.5), rtol=1e-12, atol=1e-12)
    hard = np.maximum(q[:, 1] ** 2 - 0.09, q[:, 0] ** 2 - 0.25)
    assert (s <= hard + 1e-12).all()
    assert (s >= hard - 0.25 * math.log(2) - 1e-12).all()


@pytest.mark.parametrize(("length", "r", "k"), [(1.0, 0.3, 0.5), (*RELEASE_FOOTPRINT, 0.5)])
def test_smooth_max_gradient_matches_finite_difference(rng, length, r, k):
    q = rng.uniform(-2, 2, size=(300, 2))
    _, gx, gy = smooth_max_terms(q, length, r, k)
    eps = 1e-6
    for col, g in ((0, gx), (1, gy)):
        dq = np.zeros(2)
        dq[col] = eps
        sp = smooth_max_terms(q + dq, length, r, k)[0]
        sm = smooth_max_terms(q - dq, length, r, k)[0]
        np.testing.assert_allclose(g, (sp - sm) / (2 * eps), rtol=1e-6, atol=1e-7)


def test_rectangle_distance_exact_cases():
    q = np.array([[1.5, 0.0], [0.0, 1.3], [1.5, 1.3], [0.0, 0.0], [0.4, 0.1], [-0.5, 0.0]])
    np.testing.assert_allclose(
        rectangle_distance(q, 1.0, 0.3), [1.0, 1.0, math.sqrt(2.0), -0.3, -0.1, 0.0], atol=1e-15
    )


# ---------------------------------------------------------------------- the barrier
@pytest.mark.parametrize("d", [0.6, 0.9, 1.7])
@pytest.mark.parametrize(("length", "r"), [(1.0, 0.3), RELEASE_FOOTPRINT])
def test_single_point_straight_ahead_matches_hand_computation(d, length, r):
    p = np.array([[d, 0.0, 0.25]])
    a, b = -(r**2), d**2 - length**2 / 4
    s = 0.25 * math.log((math.exp(a / 0.25) + math.exp(b / 0.25)) / 2)
    w_b = math.exp(b / 0.25) / (math.exp(a / 0.25) + math.exp(b / 0.25))
    cons = SDFBarrier(length=length, half_width=r, mode="consistent")(p)
    assert cons.h == pytest.approx(s - 0.4, rel=1e-12)  # one point: softmin = s
    np.testing.assert_allclose(cons.grad, [-2 * d * w_b, 0.0, 0.0], rtol=1e-12, atol=1e-15)
    faith = SDFBarrier(length=length, half_width=r)(p)
    assert faith.distance == pytest.approx(d - length / 2, rel=1e-12)
    assert faith.h == pytest.approx(d - length / 2 - 0.4, rel=1e-12)
    np.testing.assert_allclose(faith.grad, [-1.0, 0.0, 0.0], atol=1e-15)
    assert faith.h_smooth == pytest.approx(cons.h, rel=1e-12)


def test_single_point_numbers_for_the_default_footprint():
    # d = 0.9: A = -0.09, B = 0.56, s = 0.25 ln((e^-0.36 + e^2.24) / 2) = 0.404624 m^2
    r = SDFBarrier(mode="consistent")(np.array([[0.9, 0.0, 0.0]]))
    assert r.h == pytest.approx(0.4046244 - 0.4, abs=1e-7)


@pytest.mark.parametrize("center_b", [(0.0, 0.0, 0.0), (0.1, -0.05, 0.25)])
@pytest.mark.parametrize("softmin", ["mean", "sum"])
def test_lie_derivative_matches_finite_difference_of_motion(rng, center_b, softmin):
    """Lg h against dh/dt under the exact rigid motion (all six twist components)."""
    p = _ring(rng, 200, lo=0.6, hi=2.5)
    p[:, 2] = rng.uniform(-0.3, 0.5, len(p))  # z != 0 exercises the roll/pitch rows
    barrier = SDFBarrier(mode="consistent", center_b=center_b, softmin=softmin)
    r = barrier(p)
    eps = 1e-6
    fd = twist_finite_difference(barrier, p, eps)
    for k in range(6):
        assert r.grad_twist[k] == pytest.approx(fd[k], rel=1e-5, abs=1e-7), f"twist component {k}"
    np.testing.assert_allclose(r.grad, r.grad_twist[[0, 1, 5]])
    assert r.grad_twist[2] == 0.0


def test_yaw_derivative_is_not_doubled():
    # A point at 45 deg; yawing left at wz moves it clockwise in B: check against a
    # rotation by a finite angle (a doubled yaw term, a known slip of the statement, fails).
    barrier = SDFBarrier(mode="consistent")
    p = np.array([[1.0, 1.0, 0.0]])
    yaw, t = np.r_[0, 0, 0, 0, 0, 1.0], 1e-6
    fd = (barrier(body_motion(p, yaw, t)).h - barrier(body_motion(p, yaw, -t)).h) / (2 * t)
    assert barrier(p).grad[2] == pytest.approx(fd, rel=1e-6)
    assert abs(barrier(p).grad[2]) > 0.1


def test_faithful_value_and_gradient_under_motion():
    """Faithful h is the exact clearance: its rate along a face normal is -1 per m/s."""
    barrier = SDFBarrier()
    p = np.array([[2.0, 0.1, 0.25], [0.2, 2.2, 0.25], [-2.4, -0.4, 0.25]])
    r = barrier(p)
    assert r.index == 0 and r.h == pytest.approx(1.5 - 0.4)
    eps = 1e-6
    e = np.r_[1.0, 0, 0, 0, 0, 0]
    fd = (barrier(body_motion(p, e, eps)).h - barrier(body_motion(p, e, -eps)).h) / (2 * eps)
    assert fd == pytest.approx(-1.0, rel=1e-6)
    assert math.hypot(r.grad[0], r.grad[1]) == pytest.approx(1.0, rel=1e-12)
    assert r.grad[0] < -0.99  # the smoothed direction points along the exact one


def test_faithful_and_consistent_modes(rng):
    p = _ring(rng, 150)
    faith = SDFBarrier()(p)
    raw = SDFBarrier(gradient="raw")(p)
    cons = SDFBarrier(mode="consistent")(p)
    for r in (faith, raw):
        assert r.h == pytest.approx(r.distance - 0.4) and r.h_min == r.h
        assert r.index == int(rectangle_distance(p[:, :2], 1.0, 0.3).argmin())
    assert cons.h == cons.h_smooth and cons.h_min == pytest.approx(cons.s_min - 0.4)
    assert faith.h_smooth == cons.h_smooth and faith.s_min == cons.s_min
    assert faith.distance == cons.distance
    np.testing.assert_allclose(raw.grad_twist, cons.grad_twist, rtol=1e-15)
    # unit: the same direction, planar part of unit length
    scale = math.hypot(*cons.grad[:2])
    np.testing.assert_allclose(faith.grad_twist, cons.grad_twist / scale, rtol=1e-12)
    assert faith.h != pytest.approx(cons.h)
    assert SDFBarrier(distance_offset=0.0)(p).h == pytest.approx(faith.distance)


def test_softmin_bounds_and_limit(rng):
    for n in (1, 10, 500):
        p = _ring(rng, n)
        for delta in (1e-3, 0.05, 0.15):
            mean = SDFBarrier(mode="consistent", delta=delta)(p)
            low = SDFBarrier(mode="consistent", delta=delta, softmin="sum")(p)
            slack = delta * math.log(n)
            assert mean.h_min - 1e-12 <= mean.h <= mean.h_min + slack + 1e-12
            assert low.h_min - slack - 1e-12 <= low.h <= low.h_min + 1e-12
            assert mean.h - low.h == pytest.approx(slack, abs=1e-10)
    p = _ring(rng, 300)
    gaps = [SDFBarrier(mode="consistent", delta=d)(p) for d in (0.15, 1e-2, 1e-4)]
    gaps = [r.h - r.h_min for r in gaps]
    assert gaps[0] > gaps[1] > gaps[2] >= 0 and gaps[2] < 1e-3


def test_far_points_do_not_overflow(rng):
    near = _ring(rng, 50)
    far = _ring(rng, 50, lo=1e3, hi=2e3)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        only_far = SDFBarrier(mode="consistent")(far)
        mixed = SDFBarrier(mode="consistent")(np.vstack([near, far]))
        faith = SDFBarrier()(far)
    assert math.isfinite(only_far.h) and only_far.h > 1e5
    assert np.isfinite(only_far.grad_twist).all() and np.isfinite(faith.grad_twist).all()
    assert faith.h == pytest.approx(faith.distance - 0.4) and faith.distance > 999
    # the far points' softmin weights are exactly zero: only the 1/N changes
    ref = SDFBarrier(mode="consistent")(near)
    np.testing.assert_allclose(mixed.grad_twist, ref.grad_twist, rtol=1e-12)
    assert mixed.h == pytest.approx(ref.h + 0.15 * math.log(2), rel=1e-12)


def test_empty_cloud_is_open_field():
    for mode in ("faithful", "consistent"):
        r = SDFBarrier(mode=mode)(np.zeros((0, 3)))
        assert r.h == math.inf and r.h_min == math.inf and r.distance == math.inf
        assert not r.grad.any() and not r.grad_twist.any()
        assert r.grad.shape == (3,) and r.grad_twist.shape == (6,)
        assert r.index == -1 and r.n_points == 0


def test_center_shifts_the_footprint_but_not_the_rotation_centre(rng):
    p = _ring(rng, 40)
    c = np.array([0.2, -0.1, 0.25])
    shifted = SDFBarrier(mode="consistent", center_b=tuple(c))
    moved = SDFBarrier(mode="consistent")(p - c)  # the same geometry, footprint at 0
    r = shifted(p)
    assert r.h == pytest.approx(moved.h, rel=1e-12)
    assert r.distance == pytest.approx(moved.distance, rel=1e-12)
    np.testing.assert_allclose(r.grad[:2], moved.grad[:2], rtol=1e-12)
    # yaw is about the body origin: the moment arm of the mean gradient shifts by c
    g = -r.grad[:2]
    assert r.grad[2] == pytest.approx(moved.grad[2] + c[1] * g[0] - c[0] * g[1], rel=1e-10)


def test_point_inside_footprint_is_unsafe():
    r = SDFBarrier()(np.array([[0.2, 0.05, 0.0]]))
    assert r.distance == pytest.approx(-0.25) and r.h < 0 and r.s_min < 0


def test_protocol_and_release_preset():
    barrier = SDFBarrier()
    assert isinstance(barrier, Barrier)
    assert isinstance(barrier(np.array([[1.0, 0.0, 0.0]])), BarrierResult)
    rel = SDFBarrierConfig.release()
    assert (rel.length, rel.half_width) == RELEASE_FOOTPRINT and rel.offset == 0.4
    assert SDFBarrier(rel)(np.array([[1.625, 0.0, 0.0]])).distance == pytest.approx(1.0)
    assert SDFBarrierConfig.release(mode="consistent").mode == "consistent"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"length": 0.0}, "length"),
        ({"length": -1.0}, "length"),
        ({"half_width": math.nan}, "half_width"),
        ({"half_width": True}, "half_width"),
        ({"k": 0.0}, "k"),
        ({"delta": -0.1}, "delta"),
        ({"offset": math.inf}, "offset"),
        ({"distance_offset": "0.4"}, "distance_offset"),
        ({"mode": "exact"}, "mode"),
        ({"gradient": "normalised"}, "gradient"),
        ({"softmin": "max"}, "softmin"),
        ({"center_b": (0.0, 0.0)}, "center_b"),
        ({"center_b": (0.0, math.nan, 0.0)}, "center_b"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SDFBarrierConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        SDFBarrier(**kwargs)


def test_bad_points():
    barrier = SDFBarrier()
    assert_rejects_bad_clouds(barrier, nonfinite=r"NaN or inf.*\[4\]")
    with pytest.raises(ValueError, match="overflow"), np.errstate(over="ignore"):
        barrier(np.array([[1e200, 0.0, 0.0]]))
