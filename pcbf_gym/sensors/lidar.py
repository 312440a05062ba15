"""A ray-cast LiDAR on a MuJoCo site: one ``mj_multiRay`` call per scan.

Frames:
    sensor frame S: the mount site's frame (x forward, y left, z up on the Go2);
    body frame B: the robot's root (base) body frame, x forward, y left, z up. Points are
    returned in B, so with the Go2's mount 0.25 m above the base a ring scan has
    ``points_b[:, 2] == 0.25``.

Ray pattern (:class:`LidarConfig`):
    ``"ring"``: ``n_rays`` azimuths, elevation 0.
    ``"multi"``: ``channels`` elevations evenly over ``vertical_fov`` (both ends
    included) times ``n_rays`` azimuths; ray index = ``channel * n_rays + azimuth``.
    Azimuths: evenly over ``horizontal_fov`` starting at its lower end; a full 360 deg
    excludes the upper end (no duplicate ray), a partial fov includes both ends.

Per scan: the precomputed sensor-frame directions are rotated by the site's world
orientation (one 3x3 matmul into a preallocated buffer), ``mj_multiRay`` casts them
(robot excluded by the geom-group mask and by ``bodyexclude`` = the root body), then
ranges outside ``[range_min, range_max]`` are not valid, noise and dropout are applied,
points are formed in the body frame and ground returns below ``z_min_b`` are removed.

Each ray ends in one of three states (:class:`LidarScan`):
    valid: an obstacle return in ``[range_min, range_max]`` (a point of ``hits_b()``);
    miss: no return within ``range_max``, or a ground return removed by ``z_min_b``:
        the ray saw no obstacle along its length;
    invalid: the ray tells nothing: dropped (``dropout_prob``, drawn for every ray, so
        a ray that would have missed can be dropped too) or returned nearer than
        ``range_min`` (the sensor's blind zone, where an obstacle may be).
A miss is neither valid nor invalid. ``ranges`` holds :data:`MISS` for both misses and
invalid rays, as before; ``invalid`` tells them apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from pcbf_gym.config import Config, require
from pcbf_gym.utils import checks

__all__ = ["MISS", "Lidar", "LidarConfig", "LidarScan", "ray_directions_s"]

_MULTIRAY_HAS_NORMAL = "normal" in (mujoco.mj_multiRay.__doc__ or "")

MISS: float = -1.0
"""Range reported for a ray with no valid return (miss, ground, or an invalid ray)."""


@dataclass(frozen=True)
class LidarConfig(Config):
    """LiDAR configuration (build from a mapping with ``pcbf_gym.config.from_dict``).

    Attributes:
        mode: ``"ring"`` (one horizontal ring) or ``"multi"`` (``channels`` rings).
        n_rays: Rays per ring (azimuths), >= 1.
        horizontal_fov: (min, max) azimuth, deg, sensor frame (0 = forward, + = left);
            span in (0, 360].
        channels: Number of rings in ``"multi"`` mode, >= 1 (ignored for ``"ring"``).
        vertical_fov: (min, max) elevation, deg, in [-90, 90] (``"multi"`` only; + = up).
        range_max: Maximum range, m; farther returns are misses.
        range_min: Minimum range, m (>= 0, < range_max); nearer returns are misses.
        site: Name of the mount site; rays start at its origin, oriented by its frame.
        range_noise_std: Std of zero-mean Gaussian noise added to each valid range, m;
            ``0`` = none. Noisy ranges are clipped to ``[range_min, range_max]``.
        dropout_prob: Probability in [0, 1] that a ray is dropped (invalid: no return,
            whatever it would have seen).
        z_min_b: Ground removal: points with body-frame z below this are removed, m;
            ``None`` = keep all. The default removes floor hits of the Go2 (floor at
            z_b = -0.27) and never touches a ring at z_b = 0.25.
        geomgroup: Per geom group 0..5, 1 = visible to the LiDAR. The default hides
            groups 2 (robot visuals) and 3 (robot collision box).
        flg_static: Whether geoms of the world body (static obstacles, floor) are seen.
    """

    mode: str = "ring"
    n_rays: int = 1024
    horizontal_fov: tuple[float, float] = (-180.0, 180.0)
    channels: int = 16
    vertical_fov: tuple[float, float] = (-15.0, 15.0)
    range_max: float = 10.0
    range_min: float = 0.05
    site: str = "lidar"
    range_noise_std: float = 0.0
    dropout_prob: float = 0.0
    z_min_b: float | None = -0.2
    geomgroup: tuple[int, int, int, int, int, int] = (1, 1, 0, 0, 1, 1)
    flg_static: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        n = "LidarConfig."
        checks.one_of(n + "mode", self.mode, ("ring", "multi"))
        checks.integer(n + "n_rays", self.n_rays, minimum=1)
        checks.integer(n + "channels", self.channels, minimum=1)
        lo, hi = checks.finite_vector(n + "horizontal_fov", self.horizontal_fov, 2, "deg")
        require(
            0.0 < hi - lo <= 360.0,
            n + "horizontal_fov",
            self.horizontal_fov,
            "(min, max) deg with 0 < max - min <= 360",
        )
        vlo, vhi = checks.finite_vector(n + "vertical_fov", self.vertical_fov, 2, "deg")
        require(
            -90.0 <= vlo <= vhi <= 90.0 and (vhi > vlo or self.channels == 1),
            n + "vertical_fov",
            self.vertical_fov,
            "(min, max) deg in [-90, 90], min < max (min == max only with 1 channel)",
        )
        checks.nonnegative(n + "range_min", self.range_min)
        require(
            math.isfinite(self.range_max) and self.range_max > self.range_min,
            n + "range_max",
            self.range_max,
            "a finite range > range_min m",
        )
        require(bool(self.site), n + "site", self.site, "a non-empty site name")
        checks.nonnegative(n + "range_noise_std", self.range_noise_std)
        checks.probability(n + "dropout_prob", self.dropout_prob)
        if self.z_min_b is not None:
            checks.finite(n + "z_min_b", self.z_min_b)
        require(
            all(g in (0, 1) for g in self.geomgroup),
            n + "geomgroup",
            self.geomgroup,
            "6 flags, each 0 or 1",
        )

    @property
    def num_rays(self) -> int:
        """Total rays per scan: ``n_rays`` (ring) or ``channels * n_rays`` (multi)."""
        return self.n_rays * (self.channels if self.mode == "multi" else 1)


def ray_directions_s(config: LidarConfig) -> np.ndarray:
    """Unit ray directions of the pattern, sensor frame.

    Returns:
        (R, 3) float64 unit vectors, sensor frame, ``R = config.num_rays``, ordered
        channel-major (``channel * n_rays + azimuth``).
    """
    lo, hi = (math.radians(a) for a in config.horizontal_fov)
    full = math.isclose(hi - lo, 2.0 * math.pi)
    n = config.n_rays
    az = np.linspace(lo, hi, n, endpoint=not full) if n > 1 else np.array([lo])
    if config.mode == "ring":
        el = np.zeros(1)
    else:
        vlo, vhi = (math.radians(a) for a in config.vertical_fov)
        el = np.linspace(vlo, vhi, config.channels)
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    dirs = np.stack(np.broadcast_arrays(ce * np.cos(az)[None], ce * np.sin(az)[None], se), axis=-1)
    return np.ascontiguousarray(dirs.reshape(-1, 3))


@dataclass(frozen=True)
class LidarScan:
    """One scan; fixed-size arrays (one entry per ray) plus the valid-point view.

    Attributes:
        ranges: (R,) float32, m, distance from the sensor along each ray; :data:`MISS`
            (-1) where not valid (miss, out of range, removed as ground, or invalid).
        points_b: (R, 3) float32, m, body frame (robot base frame, x fwd, y left, z up);
            ``(0, 0, 0)`` where not valid.
        valid: (R,) bool, whether the ray has an obstacle return.
        geom_id: (R,) int32 id of the geom hit, -1 where not valid.
        invalid: (R,) bool, whether the ray tells nothing (dropped, or a return nearer
            than ``range_min``); never set where ``valid`` is. A ray that is neither
            is a miss: free space along the whole ray.
    """

    ranges: np.ndarray
    points_b: np.ndarray
    valid: np.ndarray
    geom_id: np.ndarray
    invalid: np.ndarray

    def hits_b(self) -> np.ndarray:
        """The valid returns, what a safety filter consumes.

        Returns:
            (K, 3) float32, m, body frame, K = ``valid.sum()`` (ray order kept).
        """
        return self.points_b[self.valid]

    @property
    def num_hits(self) -> int:
        """K, the number of valid returns."""
        return int(np.count_nonzero(self.valid))

    @property
    def invalid_fraction(self) -> float:
        """Invalid rays / all rays, in [0, 1] (1.0: a blind scan)."""
        return float(np.count_nonzero(self.invalid)) / max(1, self.invalid.size)


class Lidar:
    """Runtime LiDAR: preallocated buffers, one ``mj_multiRay`` per :meth:`scan`.

    Example:
        >>> lidar = Lidar(LidarConfig())          # doctest: +SKIP
        >>> lidar.bind(model, data)               # doctest: +SKIP
        >>> scan = lidar.scan(rng)                # doctest: +SKIP
        >>> scan.hits_b().shape                   # doctest: +SKIP
        (K, 3)
    """

    def __init__(self, config: LidarConfig | None = None) -> None:
        self.config = LidarConfig() if config is None else config
        if not isinstance(self.config, LidarConfig):
            raise ValueError(f"config must be a LidarConfig, got {type(config).__name__}")
        self.dirs_s = ray_directions_s(self.config)
        r = self.dirs_s.shape[0]
        self.num_rays = r
        self._vec_w = np.empty((r, 3))
        self._vec_flat = self._vec_w.reshape(-1)
        self._dist = np.empty(r)
        self._geomid = np.empty(r, dtype=np.int32)
        self._deff = np.empty(r)
        self._valid = np.empty(r, dtype=bool)
        self._invalid = np.empty(r, dtype=bool)
        self._tmp = np.empty(r, dtype=bool)
        self._rand = np.empty(r)
        self._geomgroup = np.asarray(self.config.geomgroup, dtype=np.uint8)
        self._model: mujoco.MjModel | None = None

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData, body: str | None = None) -> None:
        """Find the mount site and the body frame; precompute body-frame directions.

        Args:
            model: Compiled model holding the site ``config.site``.
            data: Its data; scans read the site pose from it.
            body: Body whose frame ``points_b`` use, and whose geoms rays skip; default
                the root body of the site's body. The site must be rigidly attached to it
                (no joints between them).

        Raises:
            ValueError: If the site or body is missing, or a joint separates them.
        """
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, self.config.site)
        if sid < 0:
            raise ValueError(f"model has no site {self.config.site!r} (LidarConfig.site)")
        site_body = int(model.site_bodyid[sid])
        if body is None:
            bid = int(model.body_rootid[site_body])
        else:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
            if bid < 0:
                raise ValueError(f"model has no body {body!r}")
        _check_rigid(model, site_body, bid)
        mujoco.mj_kinematics(model, data)
        r_wb = data.xmat[bid].reshape(3, 3)
        r_ws = data.site_xmat[sid].reshape(3, 3)
        r_bs = r_wb.T @ r_ws
        self.pos_bs = r_wb.T @ (data.site_xpos[sid] - data.xpos[bid])
        self.dirs_b = np.ascontiguousarray(self.dirs_s @ r_bs.T)
        self._dirs_bT = np.ascontiguousarray(self.dirs_b.T)
        self._dir_nonzero = np.any(self.dirs_b != 0.0, axis=0).tolist()
        z_min = self.config.z_min_b
        lowest = float(self.dirs_b[:, 2].min()) * self.config.range_max + self.pos_bs[2]
        self._ground_check = z_min is not None and (
            (self._dir_nonzero[2] and lowest < z_min) or self.pos_bs[2] < z_min
        )
        self._site_xpos = data.site_xpos[sid]  # live views into data
        self._site_xmat_t = data.site_xmat[sid].reshape(3, 3).T
        self._bodyexclude = bid
        self._model, self._data = model, data

    def scan(self, rng: np.random.Generator | None = None) -> LidarScan:
        """Cast all rays from the site's current pose.

        Reads ``data.site_xpos/site_xmat`` and geom poses, so kinematics must be current
        (the robot bodies run ``mj_kinematics`` after every pose change).

        Args:
            rng: Source of range noise and dropout; required when either is non-zero.

        Returns:
            A :class:`LidarScan` of freshly allocated arrays (later scans do not
            overwrite it).

        Raises:
            RuntimeError: If not bound. ValueError: If rng is needed but missing.
        """
        if self._model is None:
            raise RuntimeError("Lidar is not bound; call bind(model, data) first")
        cfg = self.config
        noisy = cfg.range_noise_std > 0.0 or cfg.dropout_prob > 0.0
        if noisy and not isinstance(rng, np.random.Generator):
            raise ValueError("rng (numpy.random.Generator) is required for noise/dropout")
        np.matmul(self.dirs_s, self._site_xmat_t, out=self._vec_w)
        m, d, pnt, vec, gg = (
            self._model,
            self._data,
            self._site_xpos,
            self._vec_flat,
            self._geomgroup,
        )
        st, ex, gid, dist = cfg.flg_static, self._bodyexclude, self._geomid, self._dist
        if _MULTIRAY_HAS_NORMAL:  # newer MuJoCo: an optional normals output (unused)
            mujoco.mj_multiRay(
                m, d, pnt, vec, gg, st, ex, gid, dist, None, self.num_rays, cfg.range_max
            )
        else:  # pragma: no cover - older MuJoCo
            mujoco.mj_multiRay(m, d, pnt, vec, gg, st, ex, gid, dist, self.num_rays, cfg.range_max)
        valid, tmp, invalid = self._valid, self._tmp, self._invalid
        np.greater_equal(dist, cfg.range_min, out=valid)
        np.less_equal(dist, cfg.range_max, out=tmp)
        valid &= tmp
        np.greater_equal(dist, 0.0, out=invalid)  # mj_multiRay: -1 = no hit
        np.less(dist, cfg.range_min, out=tmp)
        invalid &= tmp  # the blind zone: an obstacle there is not seen
        if noisy:
            self._perturb(rng)
        if self._ground_check:
            z = self._rand
            np.multiply(self._dirs_bT[2], dist, out=z)
            z += self.pos_bs[2]
            np.greater_equal(z, cfg.z_min_b, out=tmp)
            valid &= tmp
        return self._package()

    def _perturb(self, rng: np.random.Generator) -> None:
        """Range noise (clipped to the valid interval) on valid returns, dropout on all rays."""
        cfg = self.config
        if cfg.range_noise_std > 0.0:
            rng.standard_normal(out=self._rand)
            self._rand *= cfg.range_noise_std
            self._rand += self._dist
            np.clip(self._rand, cfg.range_min, cfg.range_max, out=self._rand)
            np.copyto(self._dist, self._rand, where=self._valid)
        if cfg.dropout_prob > 0.0:
            rng.random(out=self._rand)
            np.greater_equal(self._rand, cfg.dropout_prob, out=self._tmp)
            self._valid &= self._tmp
            np.logical_not(self._tmp, out=self._tmp)
            self._invalid |= self._tmp

    def _package(self) -> LidarScan:
        """Fresh output arrays; rays that are not valid get range -1, point 0 and geom -1.

        Works column by column on contiguous (R,) buffers (numpy is slow at
        broadcasting over a length-3 inner axis).
        """
        valid = self._valid.copy()
        invalid = self._tmp
        np.logical_not(valid, out=invalid)
        deff = self._deff
        np.multiply(self._dist, valid, out=deff)
        ranges = np.subtract(deff, invalid, dtype=np.float32)
        points = np.empty((self.num_rays, 3), dtype=np.float32)
        for k in range(3):
            col = points[:, k]
            if self._dir_nonzero[k]:
                np.multiply(self._dirs_bT[k], deff, out=col)
                if self.pos_bs[k] != 0.0:
                    np.multiply(valid, self.pos_bs[k], out=self._rand)
                    col += self._rand
            else:
                np.multiply(valid, self.pos_bs[k], out=col)
        geom = self._geomid.copy()
        np.copyto(geom, -1, where=invalid)
        return LidarScan(
            ranges=ranges, points_b=points, valid=valid, geom_id=geom, invalid=self._invalid.copy()
        )


def _check_rigid(model: mujoco.MjModel, site_body: int, base: int) -> None:
    """Raise unless ``site_body`` is ``base`` or a joint-free descendant of it."""
    b = site_body
    while b != base:
        if b == 0:
            raise ValueError(f"site body {site_body} is not in the subtree of body {base}")
        if model.body_jntnum[b] > 0:
            raise ValueError(f"a joint on body {b} separates the LiDAR site from body {base}")
        b = int(model.body_parentid[b])
