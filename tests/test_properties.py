"""Property tests: random clouds, configs and actions through the safety stack.

Every call either succeeds with finite results or raises a documented ``ValueError``
(``ConfigError`` included) whose message names the problem; numpy and Warp (CPU) agree;
the CBF-QP's action meets its constraint or is flagged as the fallback.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp
from cloud_stub import CloudEnv
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pcbf_gym.cbf import CBFQP, Vessel, VesselConfig
from pcbf_gym.config import ConfigError
from pcbf_gym.planning import Mariner
from pcbf_gym.wrappers import VesselSafetyFilter

#: Deterministic and bounded: the whole file runs in well under a minute on 2 CPU cores.
PROPERTY = settings(
    max_examples=70,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)

#: Coordinates (m): near, at the origin, and far enough to overflow float32 powers.
COORD = st.one_of(
    st.floats(-4.0, 4.0, allow_nan=False, width=32),
    st.sampled_from([0.0, 0.05, -0.05, 2e4, -2e4, 1e12, -3e25]),
)


@st.composite
def clouds(draw: st.DrawFn) -> np.ndarray:
    """``(N, 3)`` float64 clouds: empty, tiny, with duplicates, or up to 2000 points."""
    kind = draw(st.sampled_from(["rows", "rows", "duplicates", "large"]))
    if kind == "large":
        rng = np.random.default_rng(draw(st.integers(0, 2**16)))
        n = draw(st.integers(500, 2000))
        return rng.uniform(-6.0, 6.0, (n, 3))
    rows = draw(st.lists(st.tuples(COORD, COORD, COORD), min_size=0, max_size=12))
    p = np.array(rows, dtype=np.float64).reshape(-1, 3)
    if kind == "duplicates" and len(p):
        p = np.repeat(p, draw(st.integers(2, 40)), axis=0)
    return p


VESSEL_KW = st.fixed_dictionaries(
    {
        "order": st.sampled_from([1, 2, 3, 4, 8, 16]),
        "beta": st.floats(1.0, 3.0),
        "delta": st.sampled_from([1e-4, 1e-3, 1e-2, 0.1, 0.5]),
        "softmin": st.sampled_from(["mean", "sum"]),
    }
)
VEC3 = st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3).map(np.array)
GRAD = st.one_of(
    VEC3,
    st.tuples(*[st.sampled_from([0.0, 1e-8, -5.0, 1e6, -1e150, 1e155])] * 3).map(np.array),
    VEC3.map(lambda v: v * 1e155),  # a^T W^-1 a overflows float64
)
H = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([0.0, math.inf, 1e30, -1e30]))


def _bound_breaks(kw: dict, n: int) -> bool:
    return n > VesselConfig(**kw).max_points


def _check_vessel_result(r, n: int, softmin: str) -> None:
    if n == 0:
        assert r.h == math.inf and r.index == -1 and not r.grad_twist.any()
        return
    assert math.isfinite(r.h) and math.isfinite(r.h_min)
    assert np.isfinite(r.grad_twist).all() and 0 <= r.index < n
    # "mean" bounds the minimum from above, "sum" from below (float32 rounding aside)
    low, high = (r.h_min, r.h) if softmin == "mean" else (r.h, r.h_min)
    assert low <= high + 1e-6 * (1.0 + abs(high))


@PROPERTY
@given(cloud=clouds(), kw=VESSEL_KW)
def test_vessel_numpy_and_warp_agree_or_raise_the_same_documented_error(cloud, kw):
    n = len(cloud)
    results = []
    for backend in ("numpy", "warp"):
        vessel = Vessel(**kw, backend=backend)
        if _bound_breaks(kw, n):
            with pytest.raises(ValueError, match=r"softmin bound violated.*softmin='sum'"):
                vessel(cloud)
            continue
        r = vessel(cloud)
        _check_vessel_result(r, n, kw["softmin"])
        results.append(r)
    if len(results) < 2 or n == 0:
        return
    ref, got = results
    # float32 rounding of alpha can move softmin weights by up to a factor N: delta ln N
    slack = kw["delta"] * math.log(n) + 1e-5
    assert abs(got.h - ref.h) <= 2e-5 * abs(ref.h) + slack
    a_min = ref.h_min + kw["beta"]
    if a_min * 1e-5 < kw["delta"] * 1e-2:  # weights insensitive to float32 rounding
        scale = max(1.0, float(np.abs(ref.grad_twist).max()))
        np.testing.assert_allclose(got.grad_twist / scale, ref.grad_twist / scale, atol=1e-3)


@PROPERTY
@given(cloud=clouds(), kw=VESSEL_KW, n_pad=st.integers(0, 5))
def test_vessel_batch_matches_single_clouds_on_both_backends(cloud, kw, n_pad):
    n = len(cloud)
    pts = np.concatenate([cloud, np.full((n_pad, 3), np.nan)])[None]
    mask = np.arange(n + n_pad)[None] < n
    for backend in ("numpy", "warp"):
        vessel = Vessel(**kw, backend=backend)
        if _bound_breaks(kw, n):
            with pytest.raises(ValueError, match="softmin bound violated"):
                vessel.batch(pts, mask)
            continue
        res = vessel.batch(pts, mask)
        single = vessel(cloud)
        assert int(res.n_points[0]) == n
        if n == 0:
            assert res.h[0] == math.inf and res.status[0] == 1
            continue
        assert res.status[0] == 0
        assert res.h[0] == pytest.approx(single.h, rel=2e-5, abs=kw["delta"] * math.log(n) + 1e-5)


@PROPERTY
@given(u_ref=VEC3, h=H, grad=GRAD, bounded=st.booleans(), gamma=st.floats(0.1, 5.0))
def test_qp_output_meets_its_constraint_or_is_the_flagged_fallback(u_ref, h, grad, bounded, gamma):
    box = {"lower": (-1.0, -1.0, -2.0), "upper": (1.0, 1.0, 2.0)} if bounded else {}
    for method in ("auto", "osqp") if bounded else ("closed_form",):
        qp = CBFQP(gamma=gamma, method=method, **box)
        with np.errstate(over="ignore", invalid="ignore"):
            u, info = qp.solve(u_ref, h, grad)
        assert np.isfinite(u).all() and u.shape == (3,)
        if bounded:
            assert (u >= qp.lower - 1e-6).all() and (u <= qp.upper + 1e-6).all()
        if info.fallback:
            assert info.status == "infeasible"
            np.testing.assert_array_equal(u, qp.fallback_action(grad))
            continue
        if h != math.inf:
            b = -gamma * h
            terms = grad * u
            lhs = math.fsum(terms)
            assert lhs >= b - 1e-6 * (1.0 + abs(b) + float(np.abs(terms).sum())), info
        if info.status == "pass":
            np.testing.assert_array_equal(u, u_ref)


@PROPERTY
@given(
    u_ref=st.lists(VEC3, min_size=1, max_size=6),
    h=st.lists(st.one_of(st.floats(-3.0, 3.0), st.just(math.inf)), min_size=6, max_size=6),
    grad=st.lists(GRAD, min_size=6, max_size=6),
)
def test_batched_qp_agrees_with_the_single_closed_form_on_numpy_and_warp(u_ref, h, grad):
    b = len(u_ref)
    u_ref, h, grad = np.array(u_ref), np.array(h[:b]), np.array(grad[:b])
    qp = CBFQP()
    with np.errstate(over="ignore", invalid="ignore"):
        u, _, fallback = qp.solve_batch(u_ref, h, grad)
        singles = [qp.solve(u_ref[i], h[i], grad[i]) for i in range(b)]
    assert np.isfinite(u).all()
    for i, (ui, info) in enumerate(singles):
        assert fallback[i] == info.fallback
        if not fallback[i]:
            np.testing.assert_allclose(u[i], ui, rtol=1e-9, atol=1e-12)
    # Warp (float32): moderate inputs only, where float32 keeps the problem intact
    moderate = (np.abs(grad) <= 1e6).all(axis=1) & (np.abs(grad).max(axis=1) > 1e-3)
    if not moderate.any():
        return
    rows = np.flatnonzero(moderate)
    f32 = [np.ascontiguousarray(x[rows], np.float32) for x in (u_ref, h, grad)]
    args = [wp.array(f32[0], dtype=wp.vec3), wp.array(f32[1]), wp.array(f32[2], dtype=wp.vec3)]
    uw, _, fw = (x.numpy() for x in qp.solve_batch(*args))
    assert np.isfinite(uw).all()
    ref_u, _, ref_f = qp.solve_batch(*(x.astype(np.float64) for x in f32))
    np.testing.assert_array_equal(fw.astype(bool), ref_f)
    scale = np.maximum(1.0, np.abs(ref_u).max(axis=1, keepdims=True))
    np.testing.assert_allclose(uw / scale, ref_u / scale, atol=2e-3)


MARINER_KW = st.fixed_dictionaries(
    {
        "order": st.sampled_from([1, 2, 4, 8]),
        "n_needles": st.integers(1, 40),
        "distribution": st.sampled_from(["paper", "release"]),
        "s_min": st.floats(0.0, 1.0),
    }
)


@PROPERTY
@given(cloud=clouds(), kw=MARINER_KW, target=st.tuples(COORD, COORD))
def test_mariner_numpy_and_warp_agree(cloud, kw, target):
    ref = Mariner(**kw)(cloud, target)
    for kernel in ("window", "tiled"):
        got = Mariner(**kw, backend="warp", warp_kernel=kernel)(cloud, target)
        for r in (ref, got):
            assert np.isfinite(r.scales).all() and np.isfinite(r.tips_b).all()
            assert ((r.scales >= 0) & (r.scales <= 2.0 + 1e-6)).all()
            assert r.valid_any == (r.index >= 0) == (r.subgoal_b is not None)
        np.testing.assert_allclose(got.scales, ref.scales, rtol=1e-4, atol=1e-5)
        near_edge = np.abs(ref.scales - kw["s_min"]) < 1e-4
        np.testing.assert_array_equal(got.valid[~near_edge], ref.valid[~near_edge])


@PROPERTY
@given(cloud=clouds(), target=st.tuples(COORD, COORD))
def test_mariner_rejects_only_bad_input(cloud, target):
    bad = cloud.copy()
    if len(bad):
        bad[len(bad) // 2, 1] = np.nan
        for backend in ("numpy", "warp"):
            with pytest.raises(ValueError, match="NaN or inf"):
                Mariner(n_needles=8, backend=backend)(bad, target)
    with pytest.raises(ValueError, match="target_b must be finite"):
        Mariner(n_needles=8)(cloud, (math.inf, 0.0))


@PROPERTY
@given(
    cloud=clouds(),
    kw=VESSEL_KW,
    action=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    max_points=st.sampled_from([None, 10, 1024]),
    backend=st.sampled_from(["numpy", "warp"]),
)
def test_filter_on_a_stub_env_builds_or_names_the_setting(cloud, kw, action, max_points, backend):
    env = CloudEnv(cloud, max_cloud_points=max_points)
    limit = max(max_points or 0, len(cloud))
    vessel = {**kw, "order": min(kw["order"], 4)}
    try:
        wrapped = VesselSafetyFilter(env, barrier=Vessel(**vessel, backend=backend), timing=False)
    except ConfigError as err:
        assert max_points is not None and _bound_breaks(vessel, max_points)
        assert "vessel.delta" in str(err) and "vessel.softmin='sum'" in str(err)
        return
    wrapped.reset(seed=0)
    if _bound_breaks(vessel, limit):
        with pytest.raises(ValueError, match="softmin bound violated"):
            wrapped.step(np.array(action, np.float32))
        return
    _, _, _, _, info = wrapped.step(np.array(action, np.float32))
    s = info["safety"]
    assert wrapped.action_space.contains(s["u_safe"])
    assert np.isfinite(s["u_safe"]).all()
    assert s["fallback"] or s["margin"] >= -1e-5 * (1.0 + abs(s["h"]))
