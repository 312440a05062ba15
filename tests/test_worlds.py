"""Tests for pcbf_gym.worlds: geometry, occupancy grids, MJCF and YAML."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import assert_yaml_rejected
from scipy.spatial import cKDTree

from pcbf_gym.config import ConfigError
from pcbf_gym.worlds import (
    Box,
    Cylinder,
    OccupancyGrid,
    PaperWorldConfig,
    WallWorldConfig,
    World,
    benchmark_worlds,
    empty_world,
    load_worlds_yaml,
    obstacle_distance,
    obstacle_from_dict,
    paper_world,
    save_worlds_yaml,
    wall_world,
    world_from_dict,
)

REPO = Path(__file__).resolve().parents[1]
N_STAT_SEEDS = 200
ROBOT_HALF = (0.35, 0.15)


@pytest.fixture(scope="module")
def mixed_world() -> World:
    return World(
        obstacles=(
            Box((1.0, 0.5), (0.5, 0.75), yaw=0.4),
            Cylinder((-1.0, -0.5), 0.5),
            Box((0.5, -2.0), (1.0, 0.5)),
            Box((-2.0, 2.0), (0.3, 0.6), yaw=-1.1),
            Cylinder((2.5, 2.5), 0.3),
        ),
        bounds=(-4.0, 4.0, -4.0, 4.0),
        name="mixed",
    )


# ----------------------------------------------------------------- brute-force helpers


def rect_boundary(center, half, yaw, spacing=1e-3) -> np.ndarray:
    """Dense samples on a rotated rectangle's perimeter, (N, 2)."""
    hx, hy = half
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    pts = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        n = max(2, math.ceil(np.linalg.norm(b - a) / spacing))
        t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        pts.append(a + t * (b - a))
    local = np.concatenate(pts)
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center)


def circle_boundary(center, radius, spacing=1e-3) -> np.ndarray:
    n = math.ceil(2 * math.pi * radius / spacing)
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.asarray(center) + radius * np.stack([np.cos(t), np.sin(t)], axis=1)


def obstacle_boundary(obs) -> np.ndarray:
    if isinstance(obs, Box):
        return rect_boundary(obs.center, obs.half_size, obs.yaw)
    return circle_boundary(obs.center, obs.radius)


DIRS = np.stack([np.cos(t := np.linspace(0, 2 * np.pi, 7200, endpoint=False)), np.sin(t)], axis=1)


def brute_signed_distance(foot_boundary, foot_corners, obs) -> float:
    """Brute force: min projection overlap over dense directions, else sample distance."""
    foot_max = (foot_corners @ DIRS.T).max(axis=0)
    if isinstance(obs, Box):
        obs_min = (obs.corners() @ DIRS.T).min(axis=0)
    else:
        obs_min = DIRS @ np.array(obs.center) - obs.radius
    penetration = (foot_max - obs_min).min()  # support of the Minkowski difference
    if penetration > 0.0:
        return -penetration
    tree = cKDTree(obstacle_boundary(obs))
    return float(tree.query(foot_boundary)[0].min())


def footprint_geometry(pose, half, offset):
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    center = (x + c * offset[0] - s * offset[1], y + s * offset[0] + c * offset[1])
    boundary = rect_boundary(center, half, yaw)
    hx, hy = half
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    corners = local @ np.array([[c, s], [-s, c]]) + np.array(center)
    return boundary, corners


# ----------------------------------------------------------------- obstacle geometry


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((1.0, 2.0), -0.25),  # centre
        ((1.2, 2.0), -0.25),  # inside, nearest edge is the long one
        ((1.45, 2.0), -0.05),  # inside, nearest edge is the short one
        ((2.0, 2.0), 0.5),  # face region (+x)
        ((1.0, 3.0), 0.75),  # face region (+y)
        ((2.5, 3.25), math.sqrt(2.0)),  # corner region
        ((0.2, 1.15), math.hypot(0.3, 0.6)),  # other corner region
        ((1.5, 2.1), 0.0),  # on the edge
        ((1.5, 2.25), 0.0),  # on the corner
    ],
)
def test_box_signed_distance_hand_values(point, expected):
    box = Box(center=(1.0, 2.0), half_size=(0.5, 0.25))
    assert box.signed_distance([point])[0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("box", "point", "expected"),
    [
        (Box((0.0, 0.0), (1.0, 0.25), yaw=math.pi / 2), (0.5, 0.0), 0.25),
        (Box((0.0, 0.0), (1.0, 0.25), yaw=math.pi / 2), (0.0, 1.5), 0.5),
        (Box((0.0, 0.0), (1.0, 0.25), yaw=math.pi / 2), (0.55, 1.4), 0.5),
        (Box((0.0, 0.0), (1.0, 1.0), yaw=math.pi / 4), (2.0, 0.0), 2.0 - math.sqrt(2.0)),
        (Box((0.0, 0.0), (1.0, 1.0), yaw=math.pi / 4), (math.sqrt(2.0), math.sqrt(2.0)), 1.0),
        (Box((1.0, 1.0), (1.0, 1.0), yaw=math.pi / 4), (1.0, 1.0), -1.0),
    ],
)
def test_rotated_box_signed_distance(box, point, expected):
    assert box.signed_distance([point])[0] == pytest.approx(expected, abs=1e-12)


def test_box_signed_distance_matches_boundary_sampling():
    rng = np.random.default_rng(0)
    box = Box((0.3, -0.2), (0.7, 0.4), yaw=0.9)
    pts = rng.uniform(-2.0, 2.0, size=(300, 2))
    sd = box.signed_distance(pts)
    unsigned = cKDTree(rect_boundary(box.center, box.half_size, box.yaw)).query(pts)[0]
    np.testing.assert_allclose(np.abs(sd), unsigned, atol=1e-3)
    # Sign: inside <=> |local coords| within the half sizes.
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    local = (pts - box.center) @ np.array([[c, -s], [s, c]])
    inside = np.all(np.abs(local) < box.half_size, axis=1)
    assert inside.any() and (~inside).any()
    np.testing.assert_array_equal(sd < 0, inside)


@pytest.mark.parametrize(
    ("point", "expected"), [((1.0, 1.0), -0.5), ((2.0, 1.0), 0.5), ((1.3, 1.4), 0.0)]
)
def test_cylinder_signed_distance(point, expected):
    cyl = Cylinder(center=(1.0, 1.0), radius=0.5)
    assert cyl.signed_distance([point])[0] == pytest.approx(expected, abs=1e-12)


def test_signed_distance_is_vectorised_and_accepts_empty():
    box = Box((0.0, 0.0), (1.0, 1.0))
    assert box.signed_distance(np.zeros((0, 2))).shape == (0,)
    out = box.signed_distance(np.array([[2.0, 0.0], [0.0, 3.0], [0.0, 0.0]]))
    np.testing.assert_allclose(out, [1.0, 2.0, -1.0])


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (Box((0.0, 0.0), (0.5, 0.5)), Box((3.0, 0.0), (1.0, 0.5)), 1.5),
        (Box((0.0, 0.0), (0.5, 0.5)), Box((2.5, 2.5), (0.5, 0.5)), math.sqrt(2.0) * 1.5),
        (Box((0.0, 0.0), (0.5, 0.5)), Box((0.75, 0.0), (0.5, 0.5)), -0.25),
        (Box((0.0, 0.0), (0.5, 0.5)), Cylinder((2.0, 0.0), 0.5), 1.0),
        (Cylinder((2.0, 2.0), 0.5), Box((0.0, 0.0), (0.5, 0.5)), math.sqrt(4.5) - 0.5),
        (Cylinder((0.0, 0.0), 0.5), Cylinder((3.0, 4.0), 1.0), 3.5),
        (
            Box((0.0, 0.0), (1.0, 1.0), yaw=math.pi / 4),
            Box((3.0, 0.0), (0.5, 0.5)),
            2.5 - math.sqrt(2.0),
        ),
    ],
)
def test_obstacle_distance_hand_values(a, b, expected):
    assert obstacle_distance(a, b) == pytest.approx(expected, abs=1e-12)
    assert obstacle_distance(b, a) == pytest.approx(expected, abs=1e-12)


def test_box_corners_and_aabb():
    box = Box((1.0, 2.0), (0.5, 0.25))
    np.testing.assert_allclose(box.corners(), [[1.5, 2.25], [0.5, 2.25], [0.5, 1.75], [1.5, 1.75]])
    assert box.aabb() == pytest.approx((0.5, 1.5, 1.75, 2.25))
    assert Cylinder((0.0, 1.0), 0.5).aabb() == (-0.5, 0.5, 0.5, 1.5)


# ----------------------------------------------------------------- world distances


def test_world_distance_is_min_over_obstacles(mixed_world):
    pts = np.random.default_rng(1).uniform(-4, 4, size=(500, 2))
    expected = np.min([o.signed_distance(pts) for o in mixed_world.obstacles], axis=0)
    np.testing.assert_array_equal(mixed_world.distance(pts), expected)


def test_empty_world_distances_are_infinite():
    w = empty_world()
    assert w.start == (0.0, 0.0, 0.0) and w.goal == (5.0, 0.0) and w.obstacles == ()
    assert np.all(np.isinf(w.distance([[0.0, 0.0], [1.0, 2.0]])))
    assert math.isinf(w.footprint_distance((0.0, 0.0, 0.0), ROBOT_HALF))


def test_footprint_distance_matches_brute_force(mixed_world):
    rng = np.random.default_rng(2)
    offset = (0.05, -0.02)
    signs = []
    for _ in range(60):
        anchor = mixed_world.obstacles[rng.integers(len(mixed_world.obstacles))].center
        pose = (
            anchor[0] + rng.uniform(-1.8, 1.8),
            anchor[1] + rng.uniform(-1.8, 1.8),
            rng.uniform(-math.pi, math.pi),
        )
        exact = mixed_world.footprint_distance(pose, ROBOT_HALF, offset)
        boundary, corners = footprint_geometry(pose, ROBOT_HALF, offset)
        brute = min(brute_signed_distance(boundary, corners, o) for o in mixed_world.obstacles)
        assert exact == pytest.approx(brute, abs=2e-3), pose
        signs.append(np.sign(exact))
    assert signs.count(-1) >= 5 and signs.count(1) >= 20  # both regimes exercised


def test_footprint_distance_hand_values():
    w = World(obstacles=(Box((2.0, 0.0), (0.5, 0.5)),))
    assert w.footprint_distance((0.0, 0.0, 0.0), (0.5, 0.25)) == pytest.approx(1.0)
    # Turned by 90 degrees the footprint reaches 0.25 m along x.
    assert w.footprint_distance((0.0, 0.0, math.pi / 2), (0.5, 0.25)) == pytest.approx(1.25)
    # A body-frame offset moves the footprint forward.
    assert w.footprint_distance((0.0, 0.0, 0.0), (0.5, 0.25), (0.4, 0.0)) == pytest.approx(0.6)
    # Touching and overlapping.
    assert w.footprint_distance((1.0, 0.0, 0.0), (0.5, 0.25)) == pytest.approx(0.0, abs=1e-12)
    assert w.footprint_distance((1.2, 0.0, 0.0), (0.5, 0.25)) == pytest.approx(-0.2)
    # Corner-to-corner gap with a cylinder.
    wc = World(obstacles=(Cylinder((2.0, 2.0), 0.5),))
    expected = math.hypot(1.5, 1.75) - 0.5
    assert wc.footprint_distance((0.0, 0.0, 0.0), (0.5, 0.25)) == pytest.approx(expected)


def test_footprint_distances_vectorised_matches_scalar(mixed_world):
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-3, 3, (50, 2)), rng.uniform(-3, 3, 50)])
    batch = mixed_world.footprint_distances(poses, ROBOT_HALF, (0.1, 0.0))
    single = [mixed_world.footprint_distance(p, ROBOT_HALF, (0.1, 0.0)) for p in poses]
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-12)
    assert mixed_world.footprint_distances(np.zeros((0, 3)), ROBOT_HALF).shape == (0,)


def test_footprint_distance_agrees_with_mujoco(mixed_world):
    n = len(mixed_world.obstacles)
    hx, hy = ROBOT_HALF
    xml = (
        f"<mujoco><worldbody>{mixed_world.mjcf_geoms()}"
        '<body name="robot" mocap="true" pos="0 0 0.5">'
        f'<geom name="robot" type="box" size="{hx} {hy} 0.1"/></body>'
        "</worldbody></mujoco>"
    )
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(4)
    n_pen = 0
    for _ in range(200):
        x, y, yaw = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)
        data.mocap_pos[0] = (x, y, 0.5)
        data.mocap_quat[0] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_forward(model, data)
        mj = min(mujoco.mj_geomDistance(model, data, i, n, 10.0, None) for i in range(n))
        ours = mixed_world.footprint_distance((x, y, yaw), ROBOT_HALF)
        if ours < -0.3:
            continue  # MuJoCo's 3D depth would push out along z (robot spans 0.4..0.6 m)
        n_pen += ours < 0
        assert ours == pytest.approx(mj, abs=1e-6), (x, y, yaw)
    assert n_pen >= 5


# ----------------------------------------------------------------- occupancy grids


def test_occupancy_grid_known_cells():
    w = World(obstacles=(Box((1.5, 1.25), (0.5, 0.25)),), bounds=(0.0, 3.0, 0.0, 2.0))
    grid = w.occupancy_grid(resolution=0.1)
    assert grid.shape == (20, 30) and grid.origin == (0.0, 0.0)
    expected = np.zeros((20, 30), dtype=bool)
    expected[10:15, 10:20] = True
    np.testing.assert_array_equal(grid.occupied, expected)
    assert grid.bounds == pytest.approx((0.0, 3.0, 0.0, 2.0))
    assert World().occupancy_grid().shape == (240, 240)


def test_occupancy_exclude_removes_exactly_those_obstacles(mixed_world):
    full = mixed_world.occupancy_grid(0.05)
    excl = mixed_world.occupancy_grid(0.05, exclude=[1, 3])
    rest = mixed_world.without_obstacles([1, 3]).occupancy_grid(0.05)
    only = World(
        obstacles=(mixed_world.obstacles[1], mixed_world.obstacles[3]), bounds=mixed_world.bounds
    ).occupancy_grid(0.05)
    assert excl == rest
    np.testing.assert_array_equal(full.occupied, excl.occupied | only.occupied)
    removed = full.occupied & ~excl.occupied
    assert removed.sum() > 100
    centers = full.cell_centers()[removed]
    d = np.minimum(
        mixed_world.obstacles[1].signed_distance(centers),
        mixed_world.obstacles[3].signed_distance(centers),
    )
    assert np.all(d <= 0)


def test_occupancy_inflate_grows(mixed_world):
    g0 = mixed_world.occupancy_grid(0.05)
    g3 = mixed_world.occupancy_grid(0.05, inflate=0.3)
    assert np.all(g3.occupied[g0.occupied]) and g3.occupied.sum() > g0.occupied.sum()
    d = mixed_world.distance(g3.cell_centers().reshape(-1, 2)).reshape(g3.shape)
    np.testing.assert_array_equal(g3.occupied, d <= 0.3)


def test_occupancy_indexing_round_trips(mixed_world):
    grid = mixed_world.occupancy_grid(0.1)
    rng = np.random.default_rng(5)
    pts = rng.uniform(-4.0, 4.0, size=(1000, 2))
    cells = grid.world_to_cell(pts)
    assert cells.dtype == np.int64 and grid.in_grid(cells).all()
    back = grid.cell_to_world(cells)
    assert np.all(np.abs(back - pts) <= 0.05 + 1e-12)
    np.testing.assert_array_equal(grid.world_to_cell(back), cells)
    # Row indexes y, column indexes x.
    ((row, col),) = grid.world_to_cell([[-3.95, 3.95]])
    assert (row, col) == (79, 0)


def test_occupancy_is_free(mixed_world):
    grid = mixed_world.occupancy_grid(0.05)
    pts = np.array([[1.0, 0.5], [-1.0, -0.5], [3.5, -3.5], [10.0, 0.0], [0.0, -4.01]])
    np.testing.assert_array_equal(grid.is_free(pts), [False, False, True, False, False])


def test_occupancy_grid_validation_and_immutability():
    grid = OccupancyGrid(np.zeros((2, 3), dtype=bool), (0.0, 0.0), 0.5)
    with pytest.raises(ValueError, match="read-only"):
        grid.occupied[0, 0] = True
    with pytest.raises(ValueError, match="dtype bool"):
        OccupancyGrid(np.zeros((2, 3)), (0.0, 0.0), 0.5)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        OccupancyGrid(np.zeros(3, dtype=bool), (0.0, 0.0), 0.5)
    with pytest.raises(ValueError, match="integer"):
        grid.cell_to_world([[0.5, 1.0]])


# ----------------------------------------------------------------- MJCF


def test_mjcf_geoms_parse_in_mujoco(mixed_world):
    xml = mixed_world.mjcf_geoms(prefix="o", highlight=[2], highlight_rgba=(1, 0, 0, 1))
    model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{xml}</worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert model.ngeom == len(mixed_world.obstacles)
    for i, obs in enumerate(mixed_world.obstacles):
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"o_{i}")
        assert gid == i
        np.testing.assert_allclose(data.geom_xpos[i], (*obs.center, obs.height / 2))
        assert model.geom_contype[i] == 1 and model.geom_conaffinity[i] == 1
        assert model.geom_group[i] == 0
        if isinstance(obs, Box):
            assert model.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX
            np.testing.assert_allclose(model.geom_size[i], (*obs.half_size, obs.height / 2))
            xmat = data.geom_xmat[i].reshape(3, 3)
            assert math.atan2(xmat[1, 0], xmat[0, 0]) == pytest.approx(obs.yaw)
        else:
            assert model.geom_type[i] == mujoco.mjtGeom.mjGEOM_CYLINDER
            np.testing.assert_allclose(model.geom_size[i, :2], (obs.radius, obs.height / 2))
    np.testing.assert_allclose(model.geom_rgba[2], (1, 0, 0, 1))
    np.testing.assert_allclose(model.geom_rgba[0], (0.55, 0.55, 0.6, 1.0))
    assert empty_world().mjcf_geoms() == ""


def test_mjcf_paper_world_geom_count():
    w = paper_world(11)
    xml = f"<mujoco><worldbody>{w.mjcf_geoms()}</worldbody></mujoco>"
    assert mujoco.MjModel.from_xml_string(xml).ngeom == len(w.obstacles) == 5


# ----------------------------------------------------------------- editing, YAML


def test_with_and_without_obstacles_and_replace(mixed_world):
    extra = Cylinder((0.0, 3.0), 0.2, label="new")
    w2 = mixed_world.with_obstacles(extra)
    assert w2.obstacles[-1] == extra and len(w2.obstacles) == 6
    assert w2.without_obstacles([5]) == mixed_world
    w3 = dataclasses.replace(mixed_world, obstacles=[extra], name="x")
    assert w3.obstacles == (extra,) and isinstance(w3.obstacles, tuple)


def test_dict_round_trip():
    for w in (
        paper_world(4),
        wall_world(),
        empty_world(),
        paper_world(
            0, PaperWorldConfig(vertical_x_range=(0, 0), vertical_y_range=(0, 0), max_retries=0)
        ),
    ):
        assert World.from_dict(w.to_dict()) == w
    rotated = World(obstacles=(Box((0.1, 0.2), (0.3, 0.4), 0.7, 0.123456789, "r"),))
    assert world_from_dict(rotated.to_dict()) == rotated


def test_yaml_round_trip(tmp_path):
    worlds = [*benchmark_worlds(3), wall_world()]
    path = tmp_path / "w.yaml"
    save_worlds_yaml(worlds, path)
    assert load_worlds_yaml(path) == worlds
    path.write_text("worlds:\n  - name: a\n    obstacles: []\n")
    assert load_worlds_yaml(path) == [World(name="a")]


def test_example_yaml_loads():
    worlds = load_worlds_yaml(REPO / "configs" / "worlds" / "example.yaml")
    assert len(worlds) == 2
    assert all(len(w.obstacles) >= 1 for w in worlds)
    assert {type(o) for w in worlds for o in w.obstacles} == {Box, Cylinder}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("- name: a\n  colour: red\n", "unknown World key"),
        (
            "- obstacles:\n  - {type: box, center: [0, 0], half_size: [1, 1], spin: 2}\n",
            "unknown Box key",
        ),
        ("- obstacles:\n  - {type: cone, center: [0, 0]}\n", "type"),
        ("- obstacles:\n  - {center: [0, 0], radius: 1}\n", "type"),
        ("- obstacles:\n  - {type: cylinder, center: [0, 0]}\n", "missing key.*radius"),
        ("worlds: []\nother: 1\n", "exactly one key"),
        ("name: a\n", "exactly one key"),
        ("- 3\n", "must be a mapping"),
    ],
)
def test_yaml_errors(tmp_path, text, match):
    assert_yaml_rejected(load_worlds_yaml, tmp_path / "bad.yaml", text, match)


def test_config_from_dict_rejects_unknown_keys():
    from pcbf_gym.config import from_dict

    cfg = from_dict(PaperWorldConfig, {"min_gap": 1.0, "vertical_box_size": [1, 2]})
    assert cfg.min_gap == 1.0 and cfg.vertical_box_size == (1.0, 2.0)
    with pytest.raises(ConfigError, match="min_gapp"):
        from_dict(PaperWorldConfig, {"min_gapp": 1.0})
    with pytest.raises(ConfigError, match="wall_y"):
        from_dict(WallWorldConfig, {"wall_y": 1.0})


# ----------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: Box((math.nan, 0.0), (1.0, 1.0)), "Box.center must be 2 finite numbers"),
        (lambda: Box((0.0, 0.0), (1.0, -1.0)), "half_size must be > 0"),
        (lambda: Box((0.0, 0.0, 0.0), (1.0, 1.0)), "Box.center must be 2 finite numbers"),
        (lambda: Box((0.0, 0.0), (1.0, 1.0), height=0.0), "height must be a finite number > 0"),
        (lambda: Box((0.0, 0.0), (1.0, 1.0), yaw=math.inf), "yaw must be a finite number"),
        (lambda: Cylinder((0.0, 0.0), 0.0), "radius must be a finite number > 0"),
        (lambda: Cylinder((0.0, 0.0), 1.0, label=3), "label must be a string"),
        (lambda: World(bounds=(1.0, -1.0, 0.0, 1.0)), "xmin < xmax"),
        (lambda: World(start=(0.0, 0.0)), "start must be 3 finite numbers"),
        (lambda: World(goal=(0.0, math.nan)), "goal must be 2 finite numbers"),
        (lambda: World(obstacles=("box",)), r"obstacles\[0\] must be a Box or Cylinder"),
        (lambda: World(seed="abc"), "seed must be an integer"),
        (lambda: World().distance(np.zeros(2)), r"shape \(M, 2\)"),
        (lambda: World().distance([[0.0, math.nan]]), "NaN"),
        (lambda: Box((0, 0), (1, 1)).signed_distance(np.zeros((3, 3))), r"shape \(M, 2\)"),
        (
            lambda: World().footprint_distance((0, 0, math.nan), (1, 1)),
            "pose must be 3 finite numbers",
        ),
        (
            lambda: World().footprint_distance((0, 0, 0), (1, 0)),
            "half_extents must be 2 numbers > 0",
        ),
        (lambda: World().footprint_distances(np.zeros((3, 2)), (1, 1)), r"shape \(T, 3\)"),
        (lambda: World().occupancy_grid(resolution=0.0), "resolution must be a finite number > 0"),
        (lambda: World().occupancy_grid(inflate=-0.1), "inflate must be >= 0"),
        (lambda: paper_world(1).occupancy_grid(exclude=[9]), "exclude index 9"),
        (lambda: paper_world(1).mjcf_geoms(prefix="1 bad"), "prefix"),
        (lambda: paper_world(1).mjcf_geoms(rgba=(1, 1, 1, 2)), r"rgba entries must lie"),
        (lambda: paper_world(1).mjcf_geoms(highlight=[-1]), "highlight index -1"),
        (lambda: paper_world(-1), "seed must be an integer >= 0"),
        (lambda: paper_world(1.5), "seed must be an integer >= 0"),
        (lambda: benchmark_worlds(0), "n must be a positive integer"),
        (
            lambda: PaperWorldConfig(box_probability=1.5),
            r"box_probability must be a number in \[0, 1\]",
        ),
        (lambda: PaperWorldConfig(vertical_x_range=(1.0, -1.0)), "low <= high"),
        (lambda: PaperWorldConfig(horizontal_box_size=(0.0, 1.0)), "horizontal_box_size"),
        (lambda: PaperWorldConfig(min_gap=-1.0), "min_gap must be a finite number >= 0"),
        (lambda: PaperWorldConfig(max_retries=-1), "max_retries"),
        (lambda: WallWorldConfig(n_boxes=0), "n_boxes must be an integer >= 1"),
        (lambda: obstacle_distance(Box((0, 0), (1, 1)), "x"), "b must be a Box or Cylinder"),
        (lambda: obstacle_from_dict({"type": "box", "center": [0, 0]}), "half_size"),
    ],
)
def test_bad_input_raises(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()
