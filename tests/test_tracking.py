"""Baseline A's ellipse tracking: the Kalman filter, association, births and deaths, and
the NMPC that predicts tracked centres (a closed loop with the kinematic body's arc)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcbf_gym.baselines.ellipse_fit import Ellipse
from pcbf_gym.baselines.nmpc import EllipseNMPC, NMPCConfig
from pcbf_gym.baselines.tracking import EllipseTracker, TrackerConfig, kf_predict, kf_update
from pcbf_gym.config import ConfigError
from pcbf_gym.robots.kinematic import arc_step
from pcbf_gym.utils.frames import to_body


def _circle_b(center_w, pose, radius=0.3) -> Ellipse:
    return Ellipse(to_body(np.asarray(center_w, float)[None], pose)[0], radius, radius, 0.0)


def _drive(pose, t):
    """A robot pose that moves and turns, so ego-motion must be removed."""
    return np.array([0.3 * t, 0.1 * t * t, 0.4 * t])


def test_kf_converges_to_a_constant_velocity_while_the_robot_moves():
    rng = np.random.default_rng(0)
    trk = EllipseTracker(dt=0.1, accel_noise=0.2, measurement_noise=0.03)
    v_true = np.array([[0.6, -0.3], [-0.2, 0.5]])
    start = np.array([[3.0, 1.0], [-2.0, -2.0]])
    for k in range(80):
        t = 0.1 * k
        pose = _drive(None, t)
        centers = start + v_true * t + rng.normal(0.0, 0.03, (2, 2))
        trk.update([_circle_b(c, pose) for c in centers], pose)
    assert len(trk.tracks) == 2
    est = np.array([t.velocity for t in sorted(trk.tracks, key=lambda t: t.id)])
    np.testing.assert_allclose(est, v_true, atol=0.05)
    # the body-frame velocities are the world ones rotated into B
    ell, vel_b = trk.body_obstacles(pose)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot_t = np.array([[c, s], [-s, c]])
    np.testing.assert_allclose(vel_b, est @ rot_t.T, atol=1e-12)
    np.testing.assert_allclose(ell[0].center, to_body(trk.tracks[0].ellipse.center[None], pose)[0])


def test_kf_without_process_noise_is_the_least_squares_line():
    rng = np.random.default_rng(1)
    ts = 0.1 * np.arange(30)
    z = np.array([1.0, -2.0]) + np.outer(ts, [0.7, 0.2]) + rng.normal(0, 0.05, (30, 2))
    s, p = np.r_[z[0], 0.0, 0.0], np.diag([1e6] * 4)  # diffuse prior: least squares
    for k in range(30):
        if k:
            s, p = kf_predict(s, p, 0.1, 1e-9)
        s, p = kf_update(s, p, z[k], 0.05)
    a = np.column_stack([np.ones(30), ts - ts[-1]])  # the line's value at the last time
    coef = np.linalg.lstsq(a, z, rcond=None)[0]
    np.testing.assert_allclose(s[:2], coef[0], atol=1e-4)
    np.testing.assert_allclose(s[2:], coef[1], atol=1e-4)
    np.testing.assert_allclose(p, p.T)


@pytest.mark.parametrize("association", ["hungarian", "nearest"])
def test_association_keeps_identities_through_a_crossing(association):
    # two obstacles pass 0.3 m apart (inside the 0.8 m gate) in opposite directions
    trk = EllipseTracker(association=association, measurement_noise=0.02)
    pose = np.zeros(3)
    for k in range(60):
        t = 0.1 * k
        a, b = np.array([-3.0 + t, 0.15]), np.array([3.0 - t, -0.15])
        trk.update([_circle_b(a, pose), _circle_b(b, pose)], pose)
        if k == 0:
            ids = {t.id: t.position[0] < 0 for t in trk.tracks}
    assert {t.id for t in trk.tracks} == set(ids)
    for t in trk.tracks:
        started_left = ids[t.id]
        assert (t.position[0] > 0) == started_left  # each crossed to the other side
        np.testing.assert_allclose(t.velocity, [1.0 if started_left else -1.0, 0.0], atol=0.1)


def test_tracks_are_born_coast_and_die():
    trk = EllipseTracker(max_misses=2, min_hits=2)
    pose = np.zeros(3)
    trk.update([_circle_b([2.0, 0.0], pose)], pose)
    first = trk.tracks[0].id
    _, vel = trk.body_obstacles(pose)
    assert np.all(vel == 0.0)  # unconfirmed: no velocity reported
    for _ in range(2):  # unseen twice: coasting, still kept at its predicted centre
        trk.update([], pose)
        ell, _ = trk.body_obstacles(pose)
        assert len(ell) == 1
    trk.update([_circle_b([-3.0, 1.0], pose)], pose)  # a third miss: dies; far away: born
    assert [t.id for t in trk.tracks] == [first + 1]
    trk.reset()
    assert trk.tracks == []


def test_tracker_validates_its_input():
    with pytest.raises((ValueError, ConfigError)):
        TrackerConfig(gate=-1.0)
    with pytest.raises(ConfigError):
        TrackerConfig(association="greedy")
    trk = EllipseTracker()
    with pytest.raises(ValueError, match="pose"):
        trk.update([], [0.0, 0.0])
    with pytest.raises(TypeError, match="ellipses_b"):
        trk.update([(1.0, 2.0)], np.zeros(3))


def _closed_loop(tracking: bool) -> float:
    """Least centre distance to an obstacle crossing the robot's path at 1 m/s, m."""
    cfg = NMPCConfig(horizon=12, max_obstacles=2, robot_radius=0.45, v_max=1.0, max_iter=200)
    nmpc = EllipseNMPC(cfg)
    trk = EllipseTracker() if tracking else None
    pose, goal = np.zeros(3), np.array([7.0, 0.0])
    start, v_obs = np.array([3.0, -3.0]), np.array([0.0, 1.0])
    least = math.inf
    for k in range(60):
        obs_w = start + v_obs * 0.1 * k
        least = min(least, float(np.hypot(*(obs_w - pose[:2]))))
        ellipses = (_circle_b(obs_w, pose),)
        vel = None
        if trk is not None:
            trk.update(ellipses, pose)
            ellipses, vel = trk.body_obstacles(pose)
        u, _ = nmpc.solve(to_body(goal[None], pose)[0], ellipses, vel)
        pose = arc_step(pose, np.array([u[0], 0.0, u[1]]), 0.1)
    return least


def test_tracking_nmpc_avoids_a_crossing_obstacle_that_the_static_one_hits():
    hit = 0.3 + 0.3  # obstacle and robot discs of 0.3 m
    assert _closed_loop(tracking=False) < hit
    assert _closed_loop(tracking=True) > hit


def test_nmpc_checks_the_velocities():
    nmpc = EllipseNMPC(NMPCConfig(horizon=4, max_obstacles=2))
    e = (Ellipse(np.array([2.0, 0.0]), 0.3, 0.3, 0.0),)
    with pytest.raises(ValueError, match="velocities"):
        nmpc.solve(np.array([5.0, 0.0]), e, np.zeros((2, 2)))
