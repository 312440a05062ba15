from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import random_cloud
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import minimize

from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, CBFQPConfig, Vessel

LO, HI = (-1.0, -1.0, -2.0), (1.0, 1.0, 2.0)
finite = st.floats(-5, 5, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)
weights = arrays(np.float64, 3, elements=st.floats(0.1, 10))


def _reference_qp(u_ref, a, b, W, lo=None, hi=None, G=None, g=None):
    """Independent solve with SciPy's SLSQP."""
    cons = [{"type": "ineq", "fun": lambda u: a @ u - b, "jac": lambda u: a}]
    if G is not None:
        cons.append({"type": "ineq", "fun": lambda u: G @ u - g, "jac": lambda u: G})
    bounds = list(zip(lo, hi, strict=True)) if lo is not None else None
    x0 = np.clip(u_ref, lo, hi) if lo is not None else u_ref
    res = minimize(
        lambda u: (u - u_ref) @ W @ (u - u_ref),
        x0,
        jac=lambda u: 2 * W @ (u - u_ref),
        constraints=cons,
        bounds=bounds,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    return res.x


@settings(max_examples=200, deadline=None)
@given(u_ref=vec3, a=vec3, h=st.floats(-2, 5), w=weights)
def test_closed_form_satisfies_constraint_and_is_optimal(u_ref, a, h, w):
    qp = CBFQP(weights=tuple(w))
    u, info = qp.solve(u_ref, h, a)
    b = -2.0 * h
    if a @ np.diag(1 / w) @ a <= 1e-12 and a @ u_ref < b:
        assert info.fallback and info.status == "infeasible" and not u.any()
        return
    assert a @ u >= b - 1e-9 * (1 + abs(b))
    assert info.margin >= -1e-9 * (1 + abs(b))
    if a @ u_ref >= b:
        np.testing.assert_array_equal(u, u_ref)
        assert not info.active and info.status == "pass" and info.intervention == 0
    else:
        assert info.active
        # KKT: u - u_ref is parallel to W^-1 a with a non-negative multiplier
        lam = (u - u_ref) * w
        assert np.allclose(np.cross(lam, a), 0, atol=1e-8 * (1 + np.abs(lam).max()))
        assert lam @ a >= -1e-12
        assert info.intervention == pytest.approx(np.linalg.norm(u - u_ref))


@settings(max_examples=100, deadline=None)
@given(u_ref=vec3, a=vec3, h=st.floats(-1, 5), w=weights)
def test_bounded_qp_respects_bounds_or_flags_infeasible(u_ref, a, h, w):
    qp = CBFQP(weights=tuple(w), lower=LO, upper=HI)
    u, info = qp.solve(u_ref, h, a)
    assert np.all(u >= np.array(LO) - 1e-7) and np.all(u <= np.array(HI) + 1e-7)
    assert np.isfinite(u).all()
    b = -2.0 * h
    box_max = np.maximum(a * LO, a * HI).sum()
    if box_max < b - 1e-9:
        assert info.fallback and info.status == "infeasible"
        np.testing.assert_allclose(u, np.where(a > 0, HI, np.where(a < 0, LO, 0.0)))
    elif box_max > b + 1e-3:
        assert not info.fallback
        assert a @ u >= b - 1e-6 * (1 + abs(b))
        ref = _reference_qp(u_ref, a, b, np.diag(w), LO, HI)
        cost = (u - u_ref) @ np.diag(w) @ (u - u_ref)
        ref_cost = (ref - u_ref) @ np.diag(w) @ (ref - u_ref)
        assert cost <= ref_cost + 1e-5 * (1 + ref_cost)


def test_closed_form_equals_osqp_when_no_bound_is_active(rng):
    cf, osqp_qp = CBFQP(), CBFQP(method="osqp")
    bounded = CBFQP(lower=(-10, -10, -10), upper=(10, 10, 10), method="osqp")
    n_active = 0
    for _ in range(50):
        u_ref, a, h = rng.normal(size=3), rng.normal(size=3), rng.uniform(-0.5, 1.0)
        u1, i1 = cf.solve(u_ref, h, a)
        u2, i2 = osqp_qp.solve(u_ref, h, a)
        u3, _ = bounded.solve(u_ref, h, a)
        n_active += i1.active
        np.testing.assert_allclose(u2, u1, atol=1e-6)
        np.testing.assert_allclose(u3, u1, atol=1e-6)
        if i1.active:
            assert i2.status == "osqp" and i2.iterations > 0
    assert n_active > 10


def test_auto_method_uses_closed_form_inside_box_and_the_exact_box_solve_outside():
    qp = CBFQP(lower=LO, upper=HI)
    _, info = qp.solve(np.array([0.8, 0.0, 0.0]), 0.1, np.array([-1.0, 0.0, 0.0]))
    assert info.status == "closed_form"
    u, info = qp.solve(np.array([0.8, 0.9, 0.0]), 0.1, np.array([-1.0, -1.0, 0.0]))
    assert info.status in ("closed_form", "box")
    u_ref, a = np.array([0.0, 0.95, 0.0]), np.array([-1.0, 2.0, 0.0])
    u, info = qp.solve(u_ref, -1.2, a)
    # closed form wants vy = 1.146 > 1: the bound binds, the answer is u = (-0.4, 1, 0)
    assert info.status == "box" and info.active and not info.fallback
    np.testing.assert_allclose(u, [-0.4, 1.0, 0.0], atol=1e-12)
    u_osqp, info = CBFQP(lower=LO, upper=HI, method="osqp").solve(u_ref, -1.2, a)
    assert info.status == "osqp"
    np.testing.assert_allclose(u_osqp, u, atol=1e-6)
    # a full W with bounds still goes to OSQP
    _, info = CBFQP(weights=((2.0, 0.5, 0), (0.5, 1.0, 0), (0, 0, 1.0)), lower=LO, upper=HI).solve(
        u_ref, -1.2, a
    )
    assert info.status == "osqp"


def test_extra_constraints():
    qp = CBFQP(n_extra=1)
    G, g = np.array([[0.0, 1.0, 0.0]]), np.array([0.5])  # vy >= 0.5
    u, info = qp.solve(np.array([1.0, 0.0, 0.0]), 1.0, np.array([-1.0, 0.0, 0.0]), G, g)
    assert u[1] >= 0.5 - 1e-6 and -u[0] >= -2.0 - 1e-6 and info.status == "osqp"
    ref = _reference_qp(
        np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]), -2.0, np.diag([1, 1.1, 1.2]), G=G, g=g
    )
    np.testing.assert_allclose(u, ref, atol=1e-5)
    # infeasible: vy >= 0.5 and vy <= -0.5
    qp2 = CBFQP(n_extra=2)
    u, info = qp2.solve(
        np.zeros(3),
        1.0,
        np.array([1.0, 0, 0]),
        np.array([[0, 1.0, 0], [0, -1.0, 0]]),
        np.array([0.5, 0.5]),
    )
    assert info.fallback and not u.any()
    with pytest.raises(ValueError, match="needs G"):
        qp.solve(np.zeros(3), 1.0, np.ones(3))
    with pytest.raises(ValueError, match="n_extra=0"):
        CBFQP().solve(np.zeros(3), 1.0, np.ones(3), G, g)


def test_full_weight_matrix_and_six_dof():
    W = np.array([[2.0, 0.5, 0], [0.5, 1.0, 0], [0, 0, 1.0]])
    qp = CBFQP(weights=W.tolist())
    u_ref, a = np.array([1.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    u, _ = qp.solve(u_ref, 0.1, a)
    np.testing.assert_allclose(u, _reference_qp(u_ref, a, -0.2, W), atol=1e-6)
    qp6 = CBFQP(weights=(1.0,) * 6)
    u, info = qp6.solve(np.ones(6), 0.0, -np.eye(6)[2])  # vz into an obstacle above
    assert u[2] == pytest.approx(0.0) and info.active


def test_empty_cloud_passes_reference_through():
    vessel, qp = Vessel(), CBFQP()
    r = vessel(np.zeros((0, 3)))
    u_ref = np.array([0.7, -0.2, 1.0])
    u, info = qp.solve(u_ref, r.h, r.grad)
    np.testing.assert_array_equal(u, u_ref)
    assert not info.active and info.margin == math.inf
    u, active, fb = qp.solve_batch(u_ref[None], np.array([math.inf]), np.zeros((1, 3)))
    np.testing.assert_array_equal(u[0], u_ref)
    assert not active[0] and not fb[0]
    bounded = CBFQP(lower=LO, upper=HI)
    u, info = bounded.solve(np.array([3.0, 0.0, 0.0]), r.h, r.grad)  # outside the box
    np.testing.assert_allclose(u, [1.0, 0.0, 0.0], atol=1e-6)


def test_fallbacks():
    a = np.array([-1.0, 0.5, 0.0])
    u, info = CBFQP(lower=LO, upper=HI).solve(np.zeros(3), -5.0, a)
    assert info.fallback
    np.testing.assert_array_equal(u, [-1.0, 1.0, 0.0])
    u, info = CBFQP(lower=LO, upper=HI, fallback="zero").solve(np.zeros(3), -5.0, a)
    assert info.fallback and not u.any()
    u, info = CBFQP().solve(np.ones(3), -0.1, np.zeros(3))
    assert info.fallback and not u.any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": math.nan}, "gamma"),
        ({"weights": (1.0, -1.0, 1.0)}, "positive definite"),
        ({"weights": ((1.0, 2.0), (0.0, 1.0))}, "symmetric"),
        ({"lower": (-1, -1, -1)}, "both lower and upper"),
        ({"lower": (1, -1, -1), "upper": (0, 1, 1)}, "lower < upper"),
        ({"lower": (-1, -1), "upper": (1, 1)}, "lower must be 3 finite numbers"),
        ({"fallback": "brake"}, "fallback"),
        ({"method": "cvxpy"}, "method"),
        ({"method": "closed_form", "lower": LO, "upper": HI}, "closed_form"),
        ({"n_extra": -1}, "n_extra"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CBFQP(**kwargs)


def test_unknown_override_key():
    from pcbf_gym.config import ConfigError

    with pytest.raises(ConfigError, match="'gama'"):
        CBFQP(gama=2.0)
    assert CBFQP(CBFQPConfig(gamma=3.0)).config.gamma == 3.0


def test_bad_solve_inputs():
    qp = CBFQP()
    with pytest.raises(ValueError, match="u_ref must be finite"):
        qp.solve([np.nan, 0, 0], 1.0, np.ones(3))
    with pytest.raises(ValueError, match=r"u_ref must have shape \(3,\)"):
        qp.solve([0, 0], 1.0, np.ones(3))
    with pytest.raises(ValueError, match="grad must be finite"):
        qp.solve(np.zeros(3), 1.0, [0, np.inf, 0])
    with pytest.raises(ValueError, match="h must be"):
        qp.solve(np.zeros(3), math.nan, np.ones(3))
    with pytest.raises(ValueError, match="finite"):
        qp.solve_batch(np.full((2, 3), np.nan), np.ones(2), np.ones((2, 3)))
    full_w = ((2.0, 0.5, 0), (0.5, 1.0, 0), (0, 0, 1.0))
    with pytest.raises(ValueError, match="diagonal W"):
        CBFQP(weights=full_w, lower=LO, upper=HI).solve_batch(
            np.zeros((2, 3)), np.ones(2), np.ones((2, 3))
        )
    with pytest.raises(ValueError, match="n_extra=1"):
        CBFQP(n_extra=1).solve_batch(np.zeros((2, 3)), np.ones(2), np.ones((2, 3)))


def test_batch_closed_form_equals_single(rng, device):
    import torch

    qp = CBFQP()
    b = 64
    u_ref, grad, h = rng.normal(size=(b, 3)), rng.normal(size=(b, 3)), rng.uniform(-1, 2, b)
    h[3] = np.inf
    grad[5], h[5] = 0.0, -1.0
    u, active, fb = qp.solve_batch(u_ref, h, grad)
    for i in range(b):
        ui, info = qp.solve(u_ref[i], h[i], grad[i])
        np.testing.assert_allclose(u[i], ui, atol=1e-12)
        assert active[i] == info.active and fb[i] == info.fallback
    dev = "cpu" if device == "cpu" else "cuda"
    t = [torch.tensor(x, dtype=torch.float32, device=dev) for x in (u_ref, h, grad)]
    ut, at, ft = qp.solve_batch(*t)
    np.testing.assert_allclose(ut.cpu().numpy(), u, atol=1e-5)
    np.testing.assert_array_equal(at.cpu().numpy().astype(bool), active)
    np.testing.assert_array_equal(ft.cpu().numpy().astype(bool), fb)


@pytest.mark.parametrize("order", [1, 2])
def test_batch_safety_filter_backends_agree(rng, device, order):
    b, n = 16, 256
    p = np.stack([random_cloud(rng, n, scale=0.6) for _ in range(b)])
    mask = rng.random((b, n)) > 0.3
    mask[0] = False
    u_ref = rng.normal(size=(b, 3))
    qp = CBFQP()
    ref = BatchSafetyFilter(Vessel(order=order, delta=1e-2), qp)(p, u_ref, mask)
    got = BatchSafetyFilter(Vessel(order=order, delta=1e-2, backend="warp", device=device), qp)(
        p.astype(np.float32), u_ref.astype(np.float32), mask
    )
    np.testing.assert_allclose(got.u, ref.u, atol=1e-4 * (1 + np.abs(ref.u).max()))
    np.testing.assert_array_equal(got.active, ref.active)
    np.testing.assert_array_equal(got.fallback, ref.fallback)
    assert ref.active.any() and not ref.active[0]
    np.testing.assert_array_equal(ref.u[0], u_ref[0])
    for i in range(b):  # never violates the CBF condition
        if np.isfinite(ref.vessel.h[i]) and not ref.fallback[i]:
            assert ref.vessel.grad[i] @ ref.u[i] >= -2.0 * ref.vessel.h[i] - 1e-9


def test_batch_safety_filter_rejects_bounds_with_a_full_weight():
    full_w = ((2.0, 0.5, 0), (0.5, 1.0, 0), (0, 0, 1.0))
    with pytest.raises(ValueError, match="diagonal W"):
        BatchSafetyFilter(Vessel(), CBFQP(weights=full_w, lower=LO, upper=HI))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gamma": -1.0}, "gamma"),
        ({"gamma": True}, "gamma"),
        ({"weights": (1.0, 0.0, 1.0)}, "positive definite"),
        ({"weights": "diag"}, "weights"),
        ({"lower": (-1, -1, math.inf), "upper": (1, 1, 1)}, "lower"),
        ({"upper": (1, 1, 1)}, "both lower and upper"),
        ({"n_extra": 1.5}, "n_extra"),
        ({"eps": 0.0}, "eps"),
        ({"max_iter": 0}, "max_iter"),
    ],
)
def test_config_validates_itself(kwargs, match):
    from pcbf_gym.config import from_dict

    with pytest.raises(ValueError, match=match):
        CBFQPConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        from_dict(CBFQPConfig, kwargs)


def test_config_normalises_sequences():
    c = CBFQPConfig(weights=[1, 2, 3], lower=[-1, -1, -2], upper=np.array([1, 1, 2]))
    assert c.weights == (1.0, 2.0, 3.0)
    assert c.lower == (-1.0, -1.0, -2.0) and c.upper == (1.0, 1.0, 2.0)
    assert CBFQPConfig(weights=[[2, 0], [0, 1]]).weights == ((2.0, 0.0), (0.0, 1.0))


def test_closed_form_one_problem_matches_batch(rng):
    from pcbf_gym.cbf import closed_form

    w_inv = CBFQP().W_inv
    u_ref, a = rng.normal(size=(16, 3)), rng.normal(size=(16, 3))
    b = rng.normal(size=16)
    a[3] = 0.0
    b[3] = 1.0  # binds with a zero normal: degenerate
    u, active, degenerate = closed_form(u_ref, a, b, w_inv)
    assert degenerate.tolist() == [i == 3 for i in range(16)]
    for i in range(16):
        u_i, active_i, degenerate_i = closed_form(u_ref[i].copy(), a[i], b[i], w_inv)
        assert (active_i, degenerate_i) == (active[i], degenerate[i])
        if not degenerate_i:
            np.testing.assert_allclose(u_i, u[i], rtol=1e-12, atol=1e-12)
