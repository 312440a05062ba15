"""Tracking baseline A's ellipses: a constant-velocity Kalman filter per cluster centre.

Each scan's ellipses (:mod:`~pcbf_gym.baselines.ellipse_fit`, body frame B) are moved to
the world frame W with the robot's pose, which removes the robot's own motion: a
static obstacle's centre stays put in W while the robot drives past it. Every track
holds a state ``s = (x, y, vx, vy)`` (m, m/s, frame W) and its covariance ``P``:

- predict (white-acceleration model, step ``T``):
  ``s <- F s``, ``P <- F P F^T + Q`` with ``F = [[I, T I], [0, I]]`` and
  ``Q = q^2 [[T^4/4 I, T^3/2 I], [T^3/2 I, T^2 I]]`` (``q``: ``accel_noise``);
- associate the scan's centres with the predicted tracks: a pair is allowed when the
  Euclidean distance is at most ``gate``; the pairing minimises the summed distance
  (Hungarian, :func:`scipy.optimize.linear_sum_assignment`) or takes the closest pairs
  first (``"nearest"``, greedy);
- update each matched track with its centre ``z`` (``H = [I, 0]``,
  ``R = r^2 I``, ``r``: ``measurement_noise``): ``K = P H^T (H P H^T + R)^-1``,
  ``s <- s + K (z - H s)``, ``P <- (I - K H) P``;
- a scan centre without a track starts one (velocity 0, std ``initial_speed_std``);
  a track missed in more than ``max_misses`` consecutive scans ends.

A track is *confirmed* after ``min_hits`` updates; only confirmed tracks report their
velocity (:meth:`EllipseTracker.body_obstacles`), so that a new cluster's first,
unreliable estimate does not move it. A track missed in the latest scan (occluded)
keeps its last shape at its predicted centre. The controller then predicts each
ellipse's centre over its horizon as ``c_k = c + v k T``
(:class:`~pcbf_gym.baselines.nmpc.EllipseNMPC`, ``velocities``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.baselines.ellipse_fit import Ellipse
from pcbf_gym.config import Config, NonNegativeInt, Positive, PositiveInt, coerce
from pcbf_gym.utils import checks

__all__ = ["EllipseTracker", "Track", "TrackerConfig", "kf_predict", "kf_update"]


@dataclass(frozen=True)
class TrackerConfig(Config):
    """Settings of the constant-velocity tracker (see the module docstring).

    Attributes:
        dt: Time between scans ``T``, s.
        accel_noise: Std ``q`` of the white acceleration driving the velocity, m/s^2.
        measurement_noise: Std ``r`` of a cluster centre's position, m (the centre of a
            partly seen obstacle moves as the view changes).
        initial_speed_std: Std of a new track's velocity (started at 0), m/s.
        gate: Largest distance between a predicted track and a scan centre that may be
            paired, m.
        max_misses: Consecutive scans a track may go unseen before it ends.
        min_hits: Updates after which a track is confirmed (its velocity reported).
        max_speed: Reported velocities are capped at this speed, m/s.
        association: ``"hungarian"`` (least summed distance) or ``"nearest"`` (greedy).
    """

    dt: Positive = 0.1
    accel_noise: Positive = 0.5
    measurement_noise: Positive = 0.1
    initial_speed_std: Positive = 1.0
    gate: Positive = 0.8
    max_misses: NonNegativeInt = 3
    min_hits: PositiveInt = 3
    max_speed: Positive = 3.0
    association: Literal["hungarian", "nearest"] = "hungarian"


def _transition(dt: float, q: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(F, Q)`` of the constant-velocity model over ``dt`` s with acceleration std ``q``."""
    eye = np.eye(2)
    f = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
    qq = (
        q * q * np.block([[dt**4 / 4.0 * eye, dt**3 / 2.0 * eye], [dt**3 / 2.0 * eye, dt**2 * eye]])
    )
    return f, qq


def kf_predict(
    s: NDArray[np.float64], p: NDArray[np.float64], dt: float, accel_noise: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One Kalman prediction of the constant-velocity model.

    Args:
        s: ``(4,)`` state ``(x, y, vx, vy)``, m and m/s.
        p: ``(4, 4)`` covariance.
        dt: Step, s, > 0.
        accel_noise: Acceleration std, m/s^2, > 0.

    Returns:
        The predicted ``(s, P)``.
    """
    f, q = _transition(checks.positive("dt", dt), checks.positive("accel_noise", accel_noise))
    return f @ s, f @ p @ f.T + q


def kf_update(
    s: NDArray[np.float64], p: NDArray[np.float64], z: NDArray[np.float64], noise: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One Kalman update with a position measurement.

    Args:
        s: ``(4,)`` predicted state.
        p: ``(4, 4)`` predicted covariance.
        z: ``(2,)`` measured position, m.
        noise: Position std, m, > 0.

    Returns:
        The updated ``(s, P)`` (Joseph form, so ``P`` stays symmetric).
    """
    r = checks.positive("noise", noise) ** 2 * np.eye(2)
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    a = np.eye(4) - k @ h
    return s + k @ (z - h @ s), a @ p @ a.T + k @ r @ k.T


@dataclass
class Track:
    """One tracked cluster.

    Attributes:
        id: Unique (per tracker) track number.
        state: ``(4,)`` ``(x, y, vx, vy)``, m and m/s, frame W.
        cov: ``(4, 4)`` state covariance.
        ellipse: The last seen ellipse, frame W (its centre: the last measurement).
        hits: Updates so far.
        misses: Consecutive scans without a match.
    """

    id: int
    state: NDArray[np.float64]
    cov: NDArray[np.float64]
    ellipse: Ellipse
    hits: int = 1
    misses: int = 0

    @property
    def position(self) -> NDArray[np.float64]:
        """``(2,)`` estimated centre, m, frame W."""
        return self.state[:2].copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """``(2,)`` estimated velocity, m/s, frame W."""
        return self.state[2:].copy()


def _associate(cost: NDArray[np.float64], gate: float, method: str) -> list[tuple[int, int]]:
    """Pairs ``(track, measurement)`` with ``cost <= gate`` (see the module docstring)."""
    if cost.size == 0:
        return []
    if method == "hungarian":
        from scipy.optimize import linear_sum_assignment

        # gated pairs cost more than any set of allowed ones, so they are taken last
        big = gate * (min(cost.shape) + 1) + 1.0
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
        return [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if cost[i, j] <= gate]
    pairs, used_t, used_m = [], set(), set()
    for flat in np.argsort(cost, axis=None, kind="stable"):
        i, j = np.unravel_index(flat, cost.shape)
        if cost[i, j] > gate:
            break
        if i not in used_t and j not in used_m:
            pairs.append((int(i), int(j)))
            used_t.add(i)
            used_m.add(j)
    return pairs


def _to_world(e: Ellipse, pose: NDArray[np.float64]) -> Ellipse:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    x, y = e.center
    center = pose[:2] + np.array([c * x - s * y, s * x + c * y])
    return Ellipse(center, e.a, e.b, e.theta + float(pose[2]), e.z)


class EllipseTracker:
    """Tracks ellipses across scans with one constant-velocity Kalman filter each.

    Args:
        config: A :class:`TrackerConfig`, or None for the defaults; keyword arguments
            override its fields.
    """

    def __init__(self, config: TrackerConfig | None = None, **overrides: Any) -> None:
        self.config = coerce(TrackerConfig, config, overrides)
        self.reset()

    def reset(self) -> None:
        """Forget every track (call at every episode start)."""
        self.tracks: list[Track] = []
        self._next_id = 0
        self._started = False

    def update(self, ellipses_b: tuple[Ellipse, ...] | list[Ellipse], pose: Any) -> list[Track]:
        """Advance the tracks by one scan.

        Args:
            ellipses_b: This scan's ellipses, body frame B.
            pose: ``(3,)`` robot pose ``(x, y, yaw)`` when the scan was taken, m and
                rad, frame W.

        Returns:
            The live tracks (matched, coasting and new), frame W.
        """
        pose = np.asarray(checks.finite_vector("pose", pose, 3), dtype=np.float64)
        for i, e in enumerate(ellipses_b):
            if not isinstance(e, Ellipse):
                raise TypeError(f"ellipses_b[{i}] must be an Ellipse, got {type(e).__name__}")
        cfg = self.config
        meas = [_to_world(e, pose) for e in ellipses_b]
        if self._started:
            for t in self.tracks:
                t.state, t.cov = kf_predict(t.state, t.cov, cfg.dt, cfg.accel_noise)
        self._started = True
        z = np.array([e.center for e in meas]).reshape(-1, 2)
        pred = np.array([t.state[:2] for t in self.tracks]).reshape(-1, 2)
        cost = np.linalg.norm(pred[:, None, :] - z[None, :, :], axis=2)
        pairs = _associate(cost, cfg.gate, cfg.association)
        matched_t = {i for i, _ in pairs}
        matched_m = {j for _, j in pairs}
        for i, j in pairs:
            t = self.tracks[i]
            t.state, t.cov = kf_update(t.state, t.cov, z[j], cfg.measurement_noise)
            t.ellipse, t.hits, t.misses = meas[j], t.hits + 1, 0
        for i, t in enumerate(self.tracks):
            if i not in matched_t:
                t.misses += 1
        self.tracks = [t for t in self.tracks if t.misses <= cfg.max_misses]
        for j, e in enumerate(meas):
            if j not in matched_m:
                cov = np.diag([cfg.measurement_noise**2] * 2 + [cfg.initial_speed_std**2] * 2)
                self.tracks.append(Track(self._next_id, np.r_[z[j], 0.0, 0.0], cov, e))
                self._next_id += 1
        return list(self.tracks)

    def body_obstacles(self, pose: Any) -> tuple[tuple[Ellipse, ...], NDArray[np.float64]]:
        """The tracked ellipses and their velocities in the body frame at ``pose``.

        A track seen in the latest scan keeps that scan's ellipse; a coasting one its
        last shape at its predicted centre. Velocities are the world-frame estimates
        (capped at ``max_speed``) rotated into B, 0 for unconfirmed tracks: with the
        centres they give ``c_k = c + v k T`` in the (fixed) frame B of this step.

        Args:
            pose: ``(3,)`` robot pose ``(x, y, yaw)``, m and rad, frame W.

        Returns:
            ``(ellipses_b, velocities_b)``: the ellipses and a ``(M, 2)`` array, m/s.
        """
        pose = np.asarray(checks.finite_vector("pose", pose, 3), dtype=np.float64)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot_t = np.array([[c, s], [-s, c]])  # W -> B
        out, vel = [], []
        for t in self.tracks:
            centre_w = t.ellipse.center if t.misses == 0 else t.state[:2]
            centre_b = rot_t @ (centre_w - pose[:2])
            e = t.ellipse
            out.append(Ellipse(centre_b, e.a, e.b, e.theta - float(pose[2]), e.z))
            v = t.state[2:] if t.hits >= self.config.min_hits else np.zeros(2)
            speed = float(np.hypot(*v))
            if speed > self.config.max_speed:
                v = v * (self.config.max_speed / speed)
            vel.append(rot_t @ v)
        return tuple(out), np.array(vel, dtype=np.float64).reshape(-1, 2)
