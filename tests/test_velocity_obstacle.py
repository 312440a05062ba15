"""The velocity-obstacle shield: the cone's geometry against brute force, the closest
admissible command, and the stop when nothing is admissible."""

from __future__ import annotations

import numpy as np
import pytest

from pcbf_gym.baselines.ellipse_fit import Ellipse
from pcbf_gym.baselines.velocity_obstacle import (
    VelocityObstacleShield,
    discs_from_ellipses,
    in_velocity_obstacle,
)

LOW, HIGH = np.array([-1.0, -1.0, -2.0]), np.array([1.0, 1.0, 2.0])


def _brute_min_gap(u, c, v, tau, n=4001):
    """min over t in [0, tau] of |c + (v - u) t|, sampled densely."""
    t = np.linspace(0.0, tau, n)
    rel = c[None, :] + np.outer(t, v - u)
    return np.linalg.norm(rel, axis=1).min()


def test_velocity_obstacle_matches_a_brute_force_rollout():
    rng = np.random.default_rng(0)
    tau, r = 2.0, 0.4
    c = rng.uniform(-4, 4, (12, 2))
    c = c[np.linalg.norm(c, axis=1) > 1.5]  # not overlapping: the rollout decides
    rad = rng.uniform(0.2, 0.8, len(c))
    v = rng.uniform(-1, 1, (len(c), 2))
    u = rng.uniform(-1.5, 1.5, (300, 2))
    got = in_velocity_obstacle(u, c, rad, v, r, tau)
    checked = 0
    for k in range(len(u)):
        for m in range(len(c)):
            gap = _brute_min_gap(u[k], c[m], v[m], tau)
            if abs(gap - (r + rad[m])) < 2e-3:  # on the boundary: sampling decides
                continue
            assert got[k, m] == (gap < r + rad[m]), (k, m, gap)
            checked += 1
    assert checked > 0.95 * got.size
    assert 0.05 < got.mean() < 0.95  # both sides of the cone were exercised


def test_an_overlapping_disc_admits_only_separating_velocities():
    c, rad, v = np.array([[0.5, 0.0]]), np.array([0.3]), np.zeros((1, 2))
    u = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [-0.1, 0.9]])
    got = in_velocity_obstacle(u, c, rad, v, 0.4, 2.0)[:, 0]
    assert got.tolist() == [True, False, False, False]


def test_the_shield_returns_the_closest_admissible_command():
    rng = np.random.default_rng(3)
    shield = VelocityObstacleShield(LOW, HIGH, grid=21, tau=2.0, robot_radius=0.4, margin=0.0)
    c = np.array([[1.5, 0.0], [0.5, 2.0]])
    rad, v = np.array([0.4, 0.3]), np.array([[-0.5, 0.0], [0.0, -0.8]])
    for _ in range(20):
        ref = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-3, 3)]
        res = shield(ref, c, rad, v)
        gx = np.linspace(-1, 1, 21)
        grid = np.stack(np.meshgrid(gx, gx, indexing="ij"), -1).reshape(-1, 2)
        cand = np.vstack([ref[:2], grid, [0.0, 0.0]])
        ok = ~in_velocity_obstacle(cand, c, rad, v, 0.4, 2.0).any(axis=1)
        best = np.min(np.linalg.norm(cand[ok] - ref[:2], axis=1))
        assert res.admissible and res.n_admissible == ok.sum()
        assert np.linalg.norm(res.u[:2] - ref[:2]) == pytest.approx(best)
        assert res.u[2] == pytest.approx(np.clip(ref[2], -2, 2))
        if ok[0]:
            np.testing.assert_allclose(res.u, [*ref[:2], np.clip(ref[2], -2, 2)])
        assert res.intervention == pytest.approx(np.linalg.norm(res.u - ref))


def test_the_shield_stops_when_nothing_is_admissible():
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    c = 1.2 * np.column_stack([np.cos(ang), np.sin(ang)])
    v = -0.8 * c / 1.2  # a ring closing in at 0.8 m/s
    shield = VelocityObstacleShield(LOW, HIGH, grid=15)
    res = shield(np.array([1.0, 0.0, 0.5]), c, np.full(12, 0.4), v)
    assert not res.admissible and res.n_admissible == 0
    np.testing.assert_array_equal(res.u, np.zeros(3))


def test_discs_and_inputs_are_checked():
    centers, radii = discs_from_ellipses([Ellipse(np.array([1.0, 2.0]), 0.7, 0.2, 0.3)])
    np.testing.assert_array_equal(centers, [[1.0, 2.0]])
    np.testing.assert_array_equal(radii, [0.7])
    with pytest.raises(TypeError, match="ellipses"):
        discs_from_ellipses([(1.0, 2.0)])
    with pytest.raises(ValueError, match="same discs"):
        in_velocity_obstacle(np.zeros((1, 2)), np.zeros((2, 2)), [0.1], np.zeros((2, 2)), 0.3, 1)
    with pytest.raises(ValueError, match="tau"):
        in_velocity_obstacle(np.zeros((1, 2)), np.ones((1, 2)), [0.1], np.zeros((1, 2)), 0.3, 0)
    with pytest.raises(ValueError, match="low"):
        VelocityObstacleShield(HIGH, LOW)
