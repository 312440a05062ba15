"""The bounded CBF-QP solved exactly: numpy ``box_qp`` against OSQP, the Warp kernel
against numpy, and the batched filter (bounds + lag row) against the host path."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp
from conftest import cuda_only, random_cloud
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, Vessel
from pcbf_gym.cbf.box_qp import box_qp
from pcbf_gym.cbf.intersample import HoldCheck
from pcbf_gym.cbf.qp import lag_row
from pcbf_gym.robots.kinematic import lag_gains
from pcbf_gym.utils.host_sync import forbid_host_sync

LO, HI = (-1.0, -1.0, -2.0), (1.0, 1.0, 2.0)
PROPERTY = settings(
    max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
#: Gradient entries: exact zeros, or magnitudes where the problem is well conditioned.
GRAD_ENTRY = st.one_of(
    st.just(0.0), st.floats(0.05, 5.0), st.floats(-5.0, -0.05), st.sampled_from([1.0, -2.0])
)
H = st.one_of(st.floats(-3.0, 3.0), st.just(math.inf), st.sampled_from([0.0, -0.5]))


@st.composite
def boxes(draw: st.DrawFn) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``(lower, upper)``: the default box, or random ones down to 1 mm wide."""
    if draw(st.booleans()):
        return LO, HI
    lo = [draw(st.floats(-2.0, 0.5)) for _ in range(3)]
    width = [draw(st.one_of(st.floats(1e-3, 3.0), st.just(1e-3))) for _ in range(3)]
    return tuple(lo), tuple(x + w for x, w in zip(lo, width, strict=True))


@st.composite
def problems(draw: st.DrawFn) -> dict:
    """One bounded problem: u_ref inside or outside the box, h of either sign or +inf."""
    lo, hi = draw(boxes())
    return {
        "u_ref": np.array([draw(st.floats(-4.0, 4.0)) for _ in range(3)]),
        "a": np.array([draw(GRAD_ENTRY) for _ in range(3)]),
        "h": draw(H),
        "w": tuple(draw(st.floats(0.2, 5.0)) for _ in range(3)),
        "gamma": draw(st.floats(0.2, 4.0)),
        "lower": lo,
        "upper": hi,
        "fallback": draw(st.sampled_from(["max_ascent", "zero"])),
    }


def _rhs(h: float, gamma: float) -> float:
    return -math.inf if h == math.inf else -gamma * h


def _slsqp(u_ref, a, b, w, lo, hi):
    """Independent solve of the bounded problem with SciPy's SLSQP."""
    res = minimize(
        lambda u: (u - u_ref) @ (w * (u - u_ref)),
        np.clip(u_ref, lo, hi),
        jac=lambda u: 2 * w * (u - u_ref),
        constraints=[{"type": "ineq", "fun": lambda u: a @ u - b, "jac": lambda u: a}],
        bounds=list(zip(lo, hi, strict=True)),
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    return res.x


def _near_feasibility_edge(a, b, lo, hi, tol) -> bool:
    """Whether ``max_box a.u`` is within ``tol`` of ``b`` (either answer is right there)."""
    box_max = np.maximum(a * np.asarray(lo), a * np.asarray(hi)).sum()
    return b != -math.inf and abs(box_max - b) <= tol * (1.0 + abs(b))


@PROPERTY
@given(p=problems())
def test_box_qp_equals_osqp(p):
    kw = {"weights": p["w"], "gamma": p["gamma"], "lower": p["lower"], "upper": p["upper"]}
    kw["fallback"] = p["fallback"]
    # a fresh, tight OSQP per problem: warm starts from unrelated problems cost accuracy
    ref = CBFQP(method="osqp", eps=1e-8, max_iter=40000, **kw)
    u_ref, a, h = p["u_ref"], p["a"], p["h"]
    u_osqp, info = ref.solve(u_ref, h, a)
    b = _rhs(h, p["gamma"])
    w_inv = 1.0 / np.asarray(p["w"])
    u, active, fallback = box_qp(u_ref, a, b, w_inv, p["lower"], p["upper"], p["fallback"])
    assert isinstance(active, bool) and isinstance(fallback, bool)
    batched = box_qp(u_ref[None], a[None], [b], w_inv, p["lower"], p["upper"], p["fallback"])
    np.testing.assert_allclose(batched[0][0], u, rtol=0, atol=1e-12)
    assert (batched[1][0], batched[2][0]) == (active, fallback)
    assert np.isfinite(u).all()
    assert (u >= np.asarray(p["lower"])).all() and (u <= np.asarray(p["upper"])).all()
    assert active == info.active
    if _near_feasibility_edge(a, b, p["lower"], p["upper"], 1e-9):
        return
    if info.fallback and not fallback:
        # OSQP may run out of iterations on a feasible problem (2 in 4000 random ones with
        # these settings): then SciPy's SLSQP is the reference
        assert np.maximum(a * np.asarray(p["lower"]), a * np.asarray(p["upper"])).sum() >= b
        u_osqp = _slsqp(u_ref, a, b, np.asarray(p["w"]), p["lower"], p["upper"])
    else:
        assert fallback == info.fallback
    if fallback:
        np.testing.assert_array_equal(u, ref.fallback_action(a))
        return
    np.testing.assert_allclose(u, u_osqp, atol=1e-5)
    w = np.asarray(p["w"])
    obj, obj_osqp = ((x - u_ref) @ (w * (x - u_ref)) for x in (u, u_osqp))
    assert obj == pytest.approx(obj_osqp, abs=1e-5 * (1.0 + obj_osqp))
    assert a @ u >= b - 1e-9 * (1.0 + abs(b))
    # the auto method takes the exact path and returns the same action
    u_auto, info_auto = CBFQP(**kw).solve(u_ref, h, a)
    np.testing.assert_allclose(u_auto, u, atol=1e-12)
    assert info_auto.status in ("pass", "closed_form", "box") and not info_auto.fallback


def test_box_qp_batch_equals_one_by_one(rng):
    """The array statement (B problems) and the scalar one (1 problem) agree."""
    b = 500
    u_ref = rng.normal(size=(b, 3)) * 2.0
    a = rng.normal(size=(b, 3)) * (rng.random((b, 3)) > 0.2)
    rhs = rng.uniform(-3.0, 3.0, b)
    rhs[::7] = -math.inf
    w_inv = np.array([1.0, 0.5, 2.0])
    u, active, fallback = box_qp(u_ref, a, rhs, w_inv, LO, HI)
    assert u.shape == (b, 3) and active.dtype == bool and fallback.dtype == bool
    for i in range(b):
        ui, ai, fi = box_qp(u_ref[i], a[i], rhs[i], w_inv, LO, HI)  # the scalar path
        np.testing.assert_allclose(u[i], ui, rtol=0, atol=1e-12)
        assert (active[i], fallback[i]) == (ai, fi)
    assert fallback.any() and (active & ~fallback).any() and (~active).any()


@PROPERTY
@given(
    probs=st.lists(problems(), min_size=1, max_size=8),
    box=boxes(),
    fallback=st.sampled_from(["max_ascent", "zero"]),
)
def test_warp_box_qp_equals_numpy(probs, box, fallback):
    u_ref = np.array([p["u_ref"] for p in probs], np.float32)
    a = np.array([p["a"] for p in probs], np.float32)
    h = np.array([p["h"] for p in probs], np.float32)
    qp = CBFQP(weights=probs[0]["w"], gamma=probs[0]["gamma"], lower=box[0], upper=box[1],
               fallback=fallback)  # fmt: skip
    args = [wp.array(u_ref, dtype=wp.vec3), wp.array(h), wp.array(a, dtype=wp.vec3)]
    u_w, active_w, fallback_w = (x.numpy() for x in qp.solve_batch(*args))
    u, active, fb = qp.solve_batch(*(x.astype(np.float64) for x in (u_ref, h, a)))
    for i in range(len(probs)):
        b = _rhs(float(h[i]), qp.config.gamma)
        # float32 rounds a.u_ref and the box's best: skip the flags right at either edge
        at_edge = _near_feasibility_edge(a[i].astype(np.float64), b, *box, 1e-5) or (
            b != -math.inf and abs(a[i].astype(np.float64) @ u_ref[i] - b) <= 1e-5 * (1 + abs(b))
        )
        if not at_edge:
            assert bool(fallback_w[i]) == fb[i] and bool(active_w[i]) == active[i]
        if bool(fallback_w[i]) == fb[i]:
            np.testing.assert_allclose(u_w[i], u[i], atol=1e-4)


#: Magnitudes that underflow or overflow the steps of a naive solve (float64 and float32).
EXTREME = st.sampled_from(
    [0.0, 5e-324, -1e-310, 1e-300, -1e-39, 1e-20, 1.0, -3.0, 1e20, -1e38, 1e155, -1e300]
)


def _scaled_margin(a, u, b) -> tuple[float, float]:
    """``(a . u - b) / max|a|`` and ``b / max|a|``, computed without overflow."""
    size = np.abs(a).max()
    if size == 0.0:
        return -b, b
    with np.errstate(over="ignore"):  # b / a subnormal size: an inf margin and tolerance
        return (a / size) @ u - b / size, b / size


def _clearly_feasible(a, b, lo, hi) -> bool:
    """Whether the box's best ``a . u`` beats ``b`` by a margin (scaled by ``max|a|``)."""
    if not np.isfinite(a).all() or b == -math.inf:
        return b == -math.inf and np.isfinite(a).all()
    best = np.where(a > 0, hi, lo)
    margin, bn = _scaled_margin(a, best, b)
    return margin > 1e-3 * (1.0 + abs(bn))


@PROPERTY
@given(
    u_ref=st.lists(st.one_of(st.floats(-4.0, 4.0), st.sampled_from([1e30, -1e-30])), min_size=3,
                   max_size=3),
    a=st.lists(EXTREME, min_size=3, max_size=3),
    h=st.one_of(H, st.sampled_from([1e-300, -1e-300, 1e30, -1e30])),
    box=boxes(),
)  # fmt: skip
# a breakpoint beyond the float range (2 / 8.8e-309) beside a still component (a_1 = 0)
@example(u_ref=[1.0, 2.0, 0.0], a=[-3.0, 0.0, 2.6e-308], h=0.0, box=(LO, HI))
@example(u_ref=[1.0, 2.0, 0.0], a=[-3.0, 0.0, 2.6e-39], h=0.0, box=(LO, HI))  # float32's
def test_extreme_values_give_a_finite_boxed_action_that_is_safe_or_flagged(u_ref, a, h, box):
    u_ref, a, b = np.array(u_ref), np.array(a), _rhs(h, 2.0)
    lo, hi = np.asarray(box[0]), np.asarray(box[1])
    u, _, fallback = box_qp(u_ref, a, b, np.ones(3), lo, hi)
    assert np.isfinite(u).all() and (u >= lo).all() and (u <= hi).all()
    assert not (fallback and _clearly_feasible(a, b, lo, hi))
    if not fallback and b != -math.inf:
        margin, bn = _scaled_margin(a, u, b)
        assert margin >= -1e-9 * (1.0 + abs(bn))
    qp = CBFQP(lower=box[0], upper=box[1], weights=(1.0, 1.0, 1.0))
    with np.errstate(over="ignore"):
        f32 = [np.array(x, np.float32).reshape(1, -1) for x in (u_ref, a)]
        h32 = np.array([h], np.float32)
    args = [wp.array(f32[0], dtype=wp.vec3), wp.array(h32), wp.array(f32[1], dtype=wp.vec3)]
    u_w, _, fallback_w = (x.numpy()[0] for x in qp.solve_batch(*args))
    assert np.isfinite(u_w).all()
    assert (u_w >= lo.astype(np.float32)).all() and (u_w <= hi.astype(np.float32)).all()
    a32 = f32[1][0].astype(np.float64)
    b32 = -2.0 * float(h32[0])
    if np.isfinite(f32[0]).all() and not np.isnan(b32):
        assert not (fallback_w and _clearly_feasible(a32, b32, lo, hi))
    if not fallback_w and h32[0] != np.inf:
        margin, bn = _scaled_margin(a32, u_w.astype(np.float64), b32)
        assert margin >= -1e-5 * (1.0 + abs(bn) + np.abs(u_w).max())


def _clouds(rng, b, n):
    """``(B, N, 3)`` clouds and masks: env 0 empty, env 1 with a point inside the Vessel."""
    p = np.stack([random_cloud(rng, n, scale=0.5) for _ in range(b)]).astype(np.float32)
    mask = rng.random((b, n)) > 0.3
    mask[0] = False
    p[1, 0], mask[1, 0] = (0.05, 0.0, 0.0), True  # deep inside: the row cannot be met
    return p, mask


@pytest.mark.parametrize("fallback", ["max_ascent", "zero"])
def test_batch_filter_bounded_with_lag_equals_the_host_path(rng, device, fallback):
    import torch

    b, n, dt, tau = 32, 64, 0.1, 0.15
    p, mask = _clouds(rng, b, n)
    u_ref = (rng.normal(size=(b, 3)) * 1.5).astype(np.float32)  # some outside the box
    v0 = (rng.normal(size=(b, 3)) * 0.8).astype(np.float32)
    qp = CBFQP(lower=LO, upper=HI, fallback=fallback)
    gain = lag_gains(dt, tau)[1]
    vessel = Vessel(delta=1e-2, backend="warp", device=device)
    hold = HoldCheck(vessel, dt, tau=tau, lower=LO, upper=HI)
    dev = "cpu" if device == "cpu" else "cuda"
    t = [torch.tensor(x, device=dev) for x in (p, u_ref, mask, v0)]
    res = BatchSafetyFilter(vessel, qp, lag_gain=gain)(t[0], t[1], t[2], velocity=t[3])
    assert all(isinstance(x, torch.Tensor) and x.device.type == dev
               for x in (res.u, res.active, res.fallback, res.vessel.h))  # fmt: skip
    u, active, fb = (x.cpu().numpy() for x in (res.u, res.active, res.fallback))
    h, grad = (x.cpu().numpy().astype(np.float64) for x in (res.vessel.h, res.vessel.grad))
    # the numpy backend (float64 Vessel) follows the same host path
    ref_np = BatchSafetyFilter(Vessel(delta=1e-2), qp, lag_gain=gain)(p, u_ref, mask, velocity=v0)
    gamma = qp.config.gamma
    for i in range(b):
        ui, info = qp.solve(u_ref[i], *hold.lag_constraint(h[i], grad[i], v0[i], gamma))
        np.testing.assert_allclose(u[i], ui, atol=1e-4)
        assert (bool(active[i]), bool(fb[i])) == (info.active, info.fallback)
        h_np, g_np = ref_np.vessel.h[i], ref_np.vessel.grad[i]
        ui, info = qp.solve(u_ref[i], *hold.lag_constraint(h_np, g_np, v0[i], gamma))
        np.testing.assert_allclose(ref_np.u[i], ui, atol=1e-12)
        assert (ref_np.active[i], ref_np.fallback[i]) == (info.active, info.fallback)
    assert h[0] == math.inf and fb[1] and int(res.vessel.status[1]) == 3
    assert (active & ~fb).any() and (~active).any()
    outside = ((u_ref < LO) | (u_ref > HI)).any(axis=1)
    assert active[outside].all()


def test_batch_filter_on_torch_reads_nothing_back_to_the_host(rng):
    import torch

    b, n = 16, 48
    p, mask = _clouds(rng, b, n)
    u_ref = rng.normal(size=(b, 3)).astype(np.float32)
    v0 = rng.normal(size=(b, 3)).astype(np.float32)
    t = [torch.tensor(x) for x in (p, u_ref, mask, v0)]
    filt = BatchSafetyFilter(Vessel(backend="warp"), CBFQP(lower=LO, upper=HI), lag_gain=0.3)
    # The first call allocates, records the launch and builds the torch views of the
    # buffers (on the CPU wp.to_torch views a numpy array: torch.as_tensor, which the guard
    # counts as a copy); later calls replay over the same buffers.
    filt(t[0], t[1], t[2], velocity=t[3], validate=False)
    with forbid_host_sync():
        for _ in range(2):
            res = filt(t[0], t[1], t[2], velocity=t[3], validate=False)
            u = res.u.clone()
    np.testing.assert_array_equal(u.numpy(), res.u.numpy())
    assert res.fallback[1] == 1


def test_batch_filter_non_finite_inputs_become_a_flagged_fallback(rng):
    import torch

    b, n = 4, 16
    p, mask = _clouds(rng, b, n)
    mask[1] = False  # env 1: only the velocity is bad
    u_ref = rng.uniform(-0.5, 0.5, (b, 3)).astype(np.float32)
    v0 = np.zeros((b, 3), np.float32)
    u_ref[2, 0] = np.nan
    v0[1, 1] = np.inf
    p[3, 5], mask[3, 5] = np.nan, True
    t = [torch.tensor(x) for x in (p, u_ref, mask, v0)]
    qp = CBFQP(lower=LO, upper=HI)
    filt = BatchSafetyFilter(Vessel(backend="warp"), qp, lag_gain=0.3)
    res = filt(t[0], t[1], t[2], velocity=t[3])
    u, fb = res.u.numpy(), res.fallback.numpy().astype(bool)
    assert np.isfinite(u).all() and fb[1:].all() and not fb[0]
    np.testing.assert_array_equal(u[2], qp.fallback_action(res.vessel.grad[2].numpy()))
    np.testing.assert_array_equal(res.vessel.status.numpy()[1:], [3, 3, 2])


def test_lag_row_is_the_hold_checks_lag_constraint(rng):
    hold = HoldCheck(Vessel(), 0.1, tau=0.2)
    h, grad, v0 = rng.normal(size=5), rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    h[2] = math.inf
    got = lag_row(h, grad, v0, lag_gains(0.1, 0.2)[1], 2.0)
    for x, y in zip(got, hold.lag_constraint(h, grad, v0, 2.0), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-15)


def test_batch_filter_rejects_what_it_cannot_solve():
    full_w = ((2.0, 0.5, 0.0), (0.5, 1.0, 0.0), (0.0, 0.0, 1.0))
    for backend in ("numpy", "warp"):
        with pytest.raises(ValueError, match="diagonal W"):
            BatchSafetyFilter(Vessel(backend=backend), CBFQP(weights=full_w, lower=LO, upper=HI))
    with pytest.raises(ValueError, match="n_extra=1"):
        BatchSafetyFilter(Vessel(), CBFQP(n_extra=1))
    for gain in (-0.1, 1.0, math.nan, True):
        with pytest.raises(ValueError, match="lag_gain"):
            BatchSafetyFilter(Vessel(), CBFQP(), lag_gain=gain)
    filt = BatchSafetyFilter(Vessel(), CBFQP(lower=LO, upper=HI), lag_gain=0.2)
    with pytest.raises(ValueError, match="velocity must have shape"):
        filt(np.ones((2, 3, 3)), np.zeros((2, 3)), velocity=np.zeros((3, 3)))
    import torch

    filt = BatchSafetyFilter(Vessel(backend="warp"), CBFQP(lower=LO, upper=HI), lag_gain=0.2)
    pts, u = torch.ones((2, 3, 3)), torch.zeros((2, 3))
    with pytest.raises(ValueError, match="velocity"):
        filt(pts, u, velocity=torch.zeros((2, 3), dtype=torch.float64))
    with pytest.raises(ValueError, match="velocity"):
        filt(pts, u, velocity=torch.zeros((3, 3)))


@cuda_only
def test_cuda_filter_runs_on_torchs_stream_without_host_syncs_and_matches_the_cpu(rng):
    import torch

    b, n = 64, 128
    p, mask = _clouds(rng, b, n)
    u_ref = (rng.normal(size=(b, 3)) * 1.5).astype(np.float32)
    v0 = rng.normal(size=(b, 3)).astype(np.float32)
    qp = CBFQP(lower=LO, upper=HI)
    cpu = BatchSafetyFilter(Vessel(backend="warp"), qp, lag_gain=0.3)
    ref = cpu(*(torch.tensor(x) for x in (p, u_ref, mask)), velocity=torch.tensor(v0))
    filt = BatchSafetyFilter(Vessel(backend="warp", device="cuda:0"), qp, lag_gain=0.3)
    t = [torch.tensor(x, device="cuda") for x in (p, u_ref, mask, v0)]
    filt(t[0], t[1], t[2], velocity=t[3])  # allocates, records, builds the views
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(side), forbid_host_sync():
        # inputs written on the side stream just before: a launch on another stream
        # could read them before they are there
        u_in, v_in = t[1] * 1.0, t[3] * 1.0
        res = filt(t[0], u_in, t[2], velocity=v_in)
        u, fallback = res.u.clone(), res.fallback.clone()
    side.synchronize()
    np.testing.assert_allclose(u.cpu().numpy(), ref.u.numpy(), atol=1e-4)
    np.testing.assert_array_equal(fallback.cpu().numpy(), ref.fallback.numpy())
    assert ref.fallback[1] == 1
