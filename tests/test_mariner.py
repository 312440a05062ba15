from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import BAD_BACKEND_ARGS, assert_rejects_bad_clouds

from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.planning import Mariner, MarinerConfig
from pcbf_gym.planning import mariner_math as mm
from pcbf_gym.planning.mariner_reference import mariner_reference, needle_scales_dense
from pcbf_gym.planning.mariner_warp import KERNELS
from pcbf_gym.utils.frames import wrap_angle

AXES = (0.8, 0.1, 0.2)
A, B_N, C_N = AXES
S_MIN, S_MAX = 0.5, 2.0
#: The numpy backend and the Warp kernels compute in float32.
F32 = {"rtol": 1e-4, "atol": 1e-6}


def brute_scales(points, angles, order, axes=AXES, s_max=S_MAX):
    """The needle-scale formula as a pure-Python double loop over needles and points."""
    a, b, c = axes
    out = []
    for theta in np.asarray(angles, dtype=float).tolist():
        ct, st = math.cos(theta), math.sin(theta)
        s = s_max
        for x, y, z in np.asarray(points, dtype=float).tolist():
            xp = ct * x + st * y
            yp = -st * x + ct * y
            md = 1.0 - abs(yp / b) ** order - abs(z / c) ** order
            if xp > 0.0 and md > 0.0:
                s = min(s, xp / ((1.0 + md ** (1.0 / order)) * a))
        out.append(s)
    return np.array(out)


def brute_choice(scales, angles, target, a=A, s_min=S_MIN):
    best, index = math.inf, -1
    for i, (s, theta) in enumerate(zip(scales.tolist(), angles.tolist(), strict=True)):
        if s < s_min:
            continue
        d = math.hypot(
            2 * a * s * math.cos(theta) - target[0], 2 * a * s * math.sin(theta) - target[1]
        )
        if d < best:
            best, index = d, i
    return index, best


def cloud(rng, n, r_lo=0.05, r_hi=4.0, z=0.3):
    """Points around the robot: some inside the needles' reach, some near the centre."""
    r = rng.uniform(r_lo, r_hi, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    return np.stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(-z, z, n)], axis=1)


def assert_choice_is_closest(res, target, tol=1e-9):
    """The chosen tip is a valid one and no valid tip is closer (within ``tol``)."""
    d = np.hypot(res.tips_b[:, 0] - target[0], res.tips_b[:, 1] - target[1])
    d[~res.valid] = np.inf
    if not res.valid.any():
        assert res.index == -1 and not res.valid_any and res.subgoal_b is None
        return
    assert res.valid[res.index] and res.valid_any
    assert d[res.index] <= d.min() + tol
    np.testing.assert_array_equal(res.subgoal_b, res.tips_b[res.index])


# ------------------------------------------------------------------ the needle scales
@pytest.mark.parametrize("order", [2, 4])
def test_scales_match_brute_force(rng, order):
    needles = mm.NeedleSet.build(mm.needle_angles("paper", 100))
    mariner = Mariner(order=order)
    for trial in range(4):
        p = cloud(rng, int(rng.integers(1, 250)), z=0.0 if trial == 0 else 0.3)
        expected = brute_scales(p, mariner.angles, order)
        assert (expected < S_MAX).sum() > 5, "the cloud must shorten some needles"
        exact = mm.needle_scales(np.ascontiguousarray(p), needles, AXES, order, S_MAX)
        np.testing.assert_allclose(exact, expected, rtol=1e-12, atol=1e-14)
        dense = needle_scales_dense(p, mariner.angles, AXES, order, S_MAX)
        np.testing.assert_allclose(dense, expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(mariner(p, (1.0, 0.0)).scales, expected, **F32)


def test_unsorted_custom_angles_and_other_orders(rng):
    angles = rng.permutation(np.linspace(-3.0, 3.0, 31)) + 2 * math.pi * rng.integers(-1, 2, 31)
    needles = mm.NeedleSet.build(angles)
    assert needles.order is not None
    for order in (1, 3, 7):
        p = cloud(rng, 200)
        expected = brute_scales(p, angles, order)
        got = mm.needle_scales(np.ascontiguousarray(p), needles, AXES, order, S_MAX)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
        res = Mariner(order=order, angles=angles)(p, (0.0, 1.0))
        np.testing.assert_allclose(res.scales, expected, **F32)


def test_point_straight_ahead_by_hand():
    angles = [0.0, math.pi / 2, math.pi]
    for d in (0.4, 1.6, 3.0):
        res = Mariner(angles=angles)(np.array([[d, 0.0, 0.0]]), (1.0, 0.0))
        # y' = z = 0: m = 1, so s = D / (2 a); the side and rear needles see x' <= 0.
        assert res.scales[0] == pytest.approx(d / (2 * A), rel=1e-6)
        assert res.scales[1:].tolist() == [S_MAX, S_MAX]
        assert res.tips_b[0] == pytest.approx([d, 0.0, 0.0], rel=1e-6, abs=1e-12)
        assert res.valid[0] == (d / (2 * A) >= S_MIN)
    # Beyond the longest needle (2 a s_max = 3.2 m) nothing changes.
    assert Mariner(angles=angles)(np.array([[3.3, 0.0, 0.0]]), (1.0, 0.0)).scales[0] == S_MAX
    # Off-axis by hand: m^2 = 1 - (y/b)^2 - (z/c)^2 = 1 - 0.25 - 0.25 = 0.5.
    res = Mariner(angles=angles)(np.array([[1.0, 0.05, 0.1]]), (1.0, 0.0))
    assert res.scales[0] == pytest.approx(1.0 / ((1 + math.sqrt(0.5)) * A), rel=1e-6)
    # Rotated needle: a point at 1 m on the 90 degree needle's axis.
    res = Mariner(angles=angles)(np.array([[0.0, 1.0, 0.0]]), (1.0, 0.0))
    assert res.scales.tolist() == pytest.approx([S_MAX, 1.0 / (2 * A), S_MAX], rel=1e-6)


def test_strict_boundaries_do_not_constrain():
    needles = mm.NeedleSet.build(np.array([0.0]))
    for p in ([0.0, 0.05, 0.0], [1.0, 0.1, 0.0], [1.0, 0.0, 0.2], [1.0, 0.0, -0.25]):
        pts = np.array([p])
        assert brute_scales(pts, [0.0], 2)[0] == S_MAX  # x' = 0 or m^d = 0 exactly
        assert mm.needle_scales(pts, needles, AXES, 2, S_MAX)[0] == S_MAX
        assert Mariner(angles=[0.0])(pts, (1.0, 0.0)).scales[0] == S_MAX


def test_prune_radius_is_exact_for_high_orders():
    # Order 8: a point 3.2001 m away, 3.5 cm off the needle axis, still shortens the
    # needle below s_max, although it lies beyond the tip of the longest needle.
    y = 0.0354
    x = 3.1999
    assert math.hypot(x, y) > 2 * A * S_MAX
    pts = np.array([[x, y, 0.0]])
    expected = brute_scales(pts, [0.0], 8)[0]
    assert expected < S_MAX - 1e-5
    needles = mm.NeedleSet.build(np.array([0.0]))
    assert mm.needle_scales(pts, needles, AXES, 8, S_MAX)[0] == pytest.approx(expected, rel=1e-12)
    assert Mariner(order=8, angles=[0.0])(pts, (1.0, 0.0)).scales[0] == pytest.approx(expected)


def test_empty_cloud_is_open_field(device):
    for mariner in (Mariner(), Mariner(backend="warp", device=device)):
        res = mariner(np.zeros((0, 3)), (5.0, 0.0, 0.3))
        assert (res.scales == S_MAX).all() and res.valid.all() and res.valid_any
        assert res.index == 50  # the forward needle of the paper distribution
        assert res.subgoal_b == pytest.approx([2 * A * S_MAX, 0.0, 0.0], abs=1e-6)
        batch = mariner.batch(np.zeros((3, 0, 3), np.float32), np.ones((3, 2), np.float32))
        assert (np.asarray(batch.scales) == S_MAX).all() and np.asarray(batch.valid_any).all()


def test_far_and_high_points_are_ignored(rng):
    p = cloud(rng, 300, r_lo=3.3, r_hi=8.0)
    q = cloud(rng, 300, r_lo=0.3, r_hi=3.0)
    q[:, 2] = rng.choice([-1, 1], len(q)) * rng.uniform(0.2, 1.0, len(q))  # |z| >= c
    res = Mariner()(np.concatenate([p, q]), (1.0, 0.0))
    assert (res.scales == S_MAX).all()


# ------------------------------------------------------------------ choosing the subgoal
def test_chosen_tip_is_closest_valid(rng):
    mariner = Mariner(order=4, distribution="release")
    for _ in range(6):
        p = cloud(rng, 300, r_lo=0.6)
        target = rng.uniform(-5, 5, 2)
        res = mariner(p, target)
        assert_choice_is_closest(res, target)
        index, _ = brute_choice(brute_scales(p, mariner.angles, 4), mariner.angles, target)
        assert res.index == index


def test_reference_implementation(rng):
    mariner = Mariner(order=4)
    p = cloud(rng, 200, r_lo=0.6)
    target = np.array([2.0, -3.0])
    scales, index, subgoal = mariner_reference(p, target, mariner.angles, order=4)
    np.testing.assert_allclose(scales, brute_scales(p, mariner.angles, 4), rtol=1e-12)
    res = mariner(p, target)
    assert index == res.index == brute_choice(scales, mariner.angles, target)[0]
    np.testing.assert_allclose(subgoal, res.subgoal_b, rtol=1e-5)
    _, index, subgoal = mariner_reference(p * 0.3, target, mariner.angles, order=4)
    assert index == -1 and subgoal is None


def test_wall_all_around_within_s_min_reports_no_needle(device):
    # A ring at 0.6 m < 2 a s_min = 0.8 m: every needle stops below s_min.
    phi = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    wall = np.stack([0.6 * np.cos(phi), 0.6 * np.sin(phi), np.zeros_like(phi)], axis=1)
    for mariner in (Mariner(), Mariner(backend="warp", device=device)):
        res = mariner(wall, (3.0, 0.0))
        assert not res.valid.any() and (res.scales < S_MIN).all()
        assert res.index == -1 and not res.valid_any and res.subgoal_b is None
        out = mariner.batch(np.stack([wall, wall * 3]).astype(np.float32), np.ones((2, 3)))
        assert np.asarray(out.index).tolist()[0] == -1
        assert np.asarray(out.valid_any).tolist() == [False, True]
        assert np.asarray(out.status).tolist() == [1, 0]
        assert np.isnan(np.asarray(out.subgoal_b)[0]).all()
        assert np.isfinite(np.asarray(out.subgoal_b)[1]).all()


def test_target_uses_xy_distance():
    mariner = Mariner()
    a = mariner(np.zeros((0, 3)), (0.0, 3.0))
    b = mariner(np.zeros((0, 3)), (0.0, 3.0, -50.0))
    assert a.index == b.index == 75  # the +90 degree needle


# ------------------------------------------------------------------ numpy == Warp
def masked_batch(rng, b=6, n=256):
    p = np.stack([cloud(rng, n, r_lo=0.3) for _ in range(b)])
    mask = rng.random((b, n)) < 0.7
    mask[2] = False  # an env without points: open field
    if b > 4:
        mask[4] = False
        mask[4, :3] = True  # an env with three points
    p[~mask] = np.nan  # garbage in masked slots must be ignored
    target = rng.uniform(-4, 4, (b, 2))
    return p, mask, target


@pytest.mark.parametrize("order", [2, 4])
def test_numpy_batch_equals_single_and_brute_force(rng, order):
    p, mask, target = masked_batch(rng)
    mariner = Mariner(order=order)
    res = mariner.batch(p, target, mask)
    for i in range(len(p)):
        single = mariner(p[i][mask[i]], target[i])
        np.testing.assert_allclose(res.scales[i], single.scales, rtol=1e-6)
        expected = brute_scales(p[i][mask[i]], mariner.angles, order)
        np.testing.assert_allclose(res.scales[i], expected, **F32)
        assert res.index[i] == single.index
        np.testing.assert_allclose(res.tips_b[i], single.tips_b, rtol=1e-6, atol=1e-12)
    assert res.status.tolist() == [0] * len(p)
    assert (res.scales[2] == S_MAX).all()
    exact = mm.needle_scales_batch(p, mask, mariner.needles, AXES, order, S_MAX)
    for i in range(len(p)):
        ref = brute_scales(p[i][mask[i]], mariner.angles, order)
        np.testing.assert_allclose(exact[i], ref, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("order", [2, 4])
def test_warp_agrees_with_numpy(rng, device, kernel, order):
    p, mask, target = masked_batch(rng)
    ref = Mariner(order=order).batch(p, target, mask)
    mariner = Mariner(order=order, backend="warp", device=device, warp_kernel=kernel)
    assert mariner.runtime.kernel == kernel
    got = mariner.batch(p.astype(np.float32), target.astype(np.float32), mask)
    np.testing.assert_allclose(got.scales, ref.scales, **F32)
    np.testing.assert_array_equal(got.valid, ref.valid)
    np.testing.assert_allclose(got.tips_b, ref.tips_b, rtol=1e-4, atol=1e-5)
    for i in range(len(p)):  # the same subgoal, unless two tips tie within float32
        d = np.hypot(*(ref.tips_b[i, :, :2] - target[i]).T)
        d[~ref.valid[i]] = np.inf
        assert got.index[i] == ref.index[i] or abs(d[got.index[i]] - d.min()) < 1e-4
        np.testing.assert_allclose(got.subgoal_b[i], ref.tips_b[i, got.index[i]], atol=1e-4)
    np.testing.assert_array_equal(got.status, ref.status)
    single = mariner(p[0][mask[0]], target[0])
    np.testing.assert_allclose(single.scales, ref.scales[0], **F32)
    assert_choice_is_closest(single, target[0], tol=1e-4)


def test_warp_device_arrays_and_bad_values(rng, device):
    import warp as wp

    p, mask, target = masked_batch(rng, b=3, n=64)
    mariner = Mariner(backend="warp", device=device)
    ref = Mariner().batch(p, target, mask)
    pw = wp.array(np.nan_to_num(p).astype(np.float32), dtype=wp.vec3, device=device)
    mw = wp.array(mask, dtype=wp.bool, device=device)
    tw = wp.array(np.c_[target, np.zeros(3)].astype(np.float32), dtype=wp.vec3, device=device)
    out = mariner.batch(pw, tw, mw)
    assert isinstance(out.scales, wp.array) and str(out.scales.device) == str(pw.device)
    np.testing.assert_allclose(out.scales.numpy(), ref.scales, **F32)
    q = p.astype(np.float32)
    q[1, np.flatnonzero(mask[1])[0], 0] = np.nan
    with pytest.raises(ValueError, match=r"envs \[1\]"):
        mariner.batch(q, target.astype(np.float32), mask)
    out = mariner.batch(
        wp.array(np.nan_to_num(q, nan=np.inf), dtype=wp.vec3, device=device), tw, mw
    )
    assert out.status.numpy().tolist() == [0, 2, 0] and out.index.numpy()[1] == -1
    bad_t = target.astype(np.float32)
    bad_t[2, 1] = np.nan
    out = mariner.batch(q * 0, bad_t, mask, validate=False)
    assert out.status.tolist()[2] == 3


# ------------------------------------------------------------------ distributions, config
def test_distributions():
    n = 100
    paper = Mariner(distribution="paper").angles
    np.testing.assert_allclose(
        paper, [2 * math.pi * i / n - math.pi for i in range(n)], rtol=0, atol=1e-15
    )
    assert paper[0] == -math.pi and paper[50] == 0.0
    release = Mariner(distribution="release", n_needles=9).angles
    np.testing.assert_allclose(release, np.arange(-4, 5) * 7 * math.pi / 32, atol=1e-15)
    assert release[0] == -7 * math.pi / 8 and release[-1] == 7 * math.pi / 8
    custom = Mariner(distribution=lambda i, n: 0.1 * i - 0.05 * n, n_needles=5)
    np.testing.assert_allclose(custom.angles, [-0.25, -0.15, -0.05, 0.05, 0.15])
    explicit = Mariner(angles=[0.3, -0.2])
    assert explicit.config.n_needles == 2 and explicit.config.distribution == "custom"
    assert explicit.angles.tolist() == [0.3, -0.2] and not explicit.angles.flags.writeable


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"needle_axes": (0.8, 0.0, 0.2)}, "needle_axes"),
        ({"needle_axes": (0.8, 0.1)}, "needle_axes"),
        ({"needle_axes": (math.nan, 0.1, 0.2)}, "needle_axes"),
        ({"order": 0}, "order"),
        ({"order": 2.0}, "order"),
        ({"order": True}, "order"),
        ({"n_needles": 0}, "n_needles"),
        ({"distribution": "uniform"}, "distribution"),
        ({"distribution": "custom"}, "angles"),
        ({"distribution": lambda i, n: math.nan}, "finite real yaw"),
        ({"distribution": lambda i, n: "x"}, "real yaw"),
        ({"s_min": -0.1}, "s_min"),
        ({"s_min": 2.5}, "s_min"),
        ({"s_max": 0.0}, "s_max"),
        ({"s_max": math.inf}, "s_max"),
        ({"angles": []}, "angles"),
        ({"angles": [0.0, math.nan]}, "angles"),
        ({"angles": [[0.0]]}, "angles"),
        ({"angles": [0.0, 1.0], "n_needles": 3}, "n_needles"),
        ({"angles": [0.0], "distribution": "paper"}, "not both"),
        *BAD_BACKEND_ARGS,
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Mariner(**kwargs)


def test_config_from_dict():
    cfg = from_dict(
        MarinerConfig, {"needle_axes": [0.7, 0.1, 0.2], "order": 4, "distribution": "release"}
    )
    assert cfg.needle_axes == (0.7, 0.1, 0.2) and cfg.order == 4
    assert Mariner(cfg).config == cfg
    with pytest.raises(ConfigError, match=r"unknown MarinerConfig key.*'needles'"):
        from_dict(MarinerConfig, {"needles": 50})
    with pytest.raises(ConfigError, match="n_needle"):
        Mariner(n_needle=50)
    with pytest.raises(ValueError, match="order"):
        from_dict(MarinerConfig, {"order": -1})


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_bad_inputs(backend):
    mariner = Mariner(backend=backend)
    assert_rejects_bad_clouds(lambda points: mariner(points, (1.0, 0.0)))
    p = np.ones((10, 3))
    for target in ((1.0,), (1.0, 2.0, 3.0, 4.0), np.zeros((1, 2))):
        with pytest.raises(ValueError, match="target_b must have shape"):
            mariner(p, target)
    for target in ((math.nan, 0.0), (0.0, math.inf), (0.0, 0.0, math.nan)):
        with pytest.raises(ValueError, match="target_b must be finite"):
            mariner(p, target)
    pb = np.ones((2, 5, 3), np.float32)
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        mariner.batch(np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="mask must have shape"):
        mariner.batch(pb, np.zeros((2, 2)), np.ones((2, 4), bool))
    with pytest.raises(ValueError, match="target_b must have shape"):
        mariner.batch(pb, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN or inf"):
        q = pb.copy()
        q[1, 2, 2] = np.inf
        mariner.batch(q, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="target_b"):
        mariner.batch(pb, np.array([[0.0, 1.0], [math.nan, 0.0]]))


# ------------------------------------------------------- the wrapper's selection rules
def test_commit_needle_by_hand():
    angles = np.array([-math.pi, -0.5, 0.0, 0.5])
    goals = np.array([[-1.0, 0.0], [1.0, -0.6], [1.2, 0.0], [1.0, 0.6]])
    valid = np.array([True, True, False, True])
    target = np.array([3.0, 0.0])
    d = np.linalg.norm(goals - target, axis=1)
    assert d[1] == pytest.approx(d[3])  # a tie: the lower index wins
    assert mm.commit_needle(goals, valid, target, angles, None, 0.5) == 1
    assert mm.commit_needle(goals, valid, target, angles, 0.45, 0.5) == 3  # kept heading
    assert mm.commit_needle(goals, valid, target, angles, 0.45, 0.0) == 1  # paper's rule
    # the backward needle is 1.9 m worse: kept only with a margin above that
    assert mm.commit_needle(goals, valid, target, angles, 3.1, 1.0) == 1
    assert mm.commit_needle(goals, valid, target, angles, 3.1, 2.5) == 0  # wraps at pi
    assert mm.commit_needle(goals, valid & False, target, angles, 0.0, 0.5) == -1
    seg = mm.candidate_goals(np.array([[3.2, 0.0], [0.0, 2.0]]), np.array([1.0, 1.0]), True)
    np.testing.assert_allclose(seg, [[1.0, 0.0], [0.0, 1.0]])
    # a needle pointing away offers its tip: a robot whose valid needles all point away
    # moves off along the best of them instead of stopping where it stands
    away = np.array([[-1.0, 1.5], [-2.0, -0.5], [0.5, 0.0]])
    seg = mm.candidate_goals(away, np.array([4.0, 0.0]), True)
    np.testing.assert_allclose(seg, [away[0], away[1], [0.5, 0.0]])
    assert mm.commit_needle(seg[:2], np.ones(2, bool), np.array([4.0, 0.0]),
                            np.array([2.2, -2.9]), None, 0.0) == 0  # fmt: skip
    np.testing.assert_allclose(mm.candidate_goals(away, np.zeros(2), True), 0.0)  # at target
    np.testing.assert_allclose(
        wrap_angle(np.array([math.pi, -math.pi, 7.0])), [-math.pi, -math.pi, 7.0 - 2 * math.pi]
    )


@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("segment", [True, False])
def test_fused_subgoal_planner_agrees_with_numpy(rng, order, segment):
    from pcbf_gym.planning.mariner_warp import WarpSubgoalPlanner

    m = Mariner(order=order)
    center = np.array([0.0, 0.0, 0.25])
    fused = WarpSubgoalPlanner(m.config, m.needles, center, segment, 0.5)
    chosen = 0
    for k in range(60):
        pts = (
            cloud(rng, int(rng.integers(0, 300)), r_lo=0.3) + center if k % 10 else np.zeros((0, 3))
        )
        target = rng.uniform(-6.0, 6.0, 2)
        heading = None if k % 3 == 0 else float(rng.uniform(-4.0, 4.0))
        index, goal = fused.plan(pts, target, heading)
        ref = m(pts - center, target)
        np.testing.assert_allclose(
            fused.scales_np, brute_scales(pts - center, m.angles, order), **F32
        )
        goals = mm.candidate_goals(ref.tips_b[:, :2], target, segment)
        assert index == mm.commit_needle(goals, ref.valid, target, m.angles, heading, 0.5)
        if index >= 0:
            chosen += 1
            np.testing.assert_allclose(goal, goals[index], atol=1e-5)
    assert chosen > 40
    # only needles pointing away from the target are free: the fused rule takes a tip
    front = cloud(rng, 3000, r_lo=0.3, r_hi=0.6, z=0.1)
    front = front[front[:, 0] > -0.1] + center
    index, goal = fused.plan(front, np.array([5.0, 1.5]), None)
    ref = m(front - center, np.array([5.0, 1.5]))
    goals = mm.candidate_goals(ref.tips_b[:, :2], np.array([5.0, 1.5]), segment)
    assert index == mm.commit_needle(goals, ref.valid, np.array([5.0, 1.5]), m.angles, None, 0.5)
    assert index >= 0 and np.linalg.norm(goal) > 1.0
    np.testing.assert_allclose(goal, goals[index], atol=1e-5)
    wall = cloud(rng, 2000, r_lo=0.3, r_hi=0.6, z=0.1) + center  # boxed in: no valid needle
    assert fused.plan(wall, np.array([5.0, 0.0]), None)[0] == -1
    with pytest.raises(ValueError, match=r"rows \[2\]"):
        fused.plan(np.array([[1.0, 0, 0], [2.0, 0, 0], [np.nan, 0, 0]]), target, None)
    with pytest.raises(ValueError, match="shape"):
        fused.plan(np.zeros((4, 2)), target, None)
    with pytest.raises(ValueError, match="finite"):
        fused.plan(np.zeros((1, 3)), np.array([np.nan, 0.0]), None)
    with pytest.raises(ValueError, match="finite"):
        fused.plan(np.zeros((1, 3)), target, float("inf"))
    far = fused.plan(np.array([[1e39, 0.0, 0.25]]), target, None)  # float32 overflow: far
    assert far == fused.plan(np.zeros((0, 3)), target, None) and far[0] >= 0


def test_cpu_replay_runs_the_recorded_launch():
    import warp as wp

    from pcbf_gym.cbf.warp_interop import cpu_replay
    from pcbf_gym.planning import mariner_kernels as K

    scales = wp.zeros((2, 5), dtype=float, device="cpu")
    bad = wp.ones(2, dtype=int, device="cpu")
    launch = wp.launch(
        K.window_init_kernel,
        dim=(2, 5),
        inputs=[1.5, wp.zeros(1, dtype=wp.uint8, device="cpu"), 0],
        outputs=[scales, bad],
        device="cpu",
        record_cmd=True,
    )
    replay = cpu_replay(launch)
    view = scales.numpy()
    view[:] = 0.0
    bad.numpy()[:] = 7
    replay()
    assert (view == 1.5).all() and (bad.numpy() == 0).all()


def test_runtime_and_warp_kernel_choice():
    assert Mariner().runtime is None
    from pcbf_gym.planning import mariner_warp

    assert Mariner(backend="warp").runtime.kernel == mariner_warp.CPU_KERNEL
    with pytest.raises(ValueError, match="kernel"):
        Mariner(backend="warp", warp_kernel="loop")
    with pytest.raises(ValueError, match="warp_kernel needs backend='warp'"):
        Mariner(warp_kernel="tiled")


def test_package_reexports_result_types():
    from pcbf_gym.planning import MarinerBatchResult, MarinerResult, mariner_types

    assert MarinerResult is mariner_types.MarinerResult
    assert MarinerBatchResult is mariner_types.MarinerBatchResult
