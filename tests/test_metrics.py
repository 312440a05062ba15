"""Tests for pcbf_gym.benchmark.metrics: path metrics, aggregation and the table."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math

import numpy as np
import pytest

from pcbf_gym.benchmark import (
    CSV_FIELDS,
    PAPER_TABLE,
    EpisodeMetrics,
    MetricsConfig,
    episode_metrics,
    episode_rows,
    format_table,
    min_distance,
    path_length,
    relative_metrics,
    smoothness,
    to_csv_rows,
)
from pcbf_gym.robots.go2_model import FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B
from pcbf_gym.worlds import Box, Cylinder, World


def arc(radius: float, angle: float, spacing: float, start: float = 0.0) -> np.ndarray:
    """(T, 2) points on a circular arc of ``radius`` with about ``spacing`` m between them."""
    n = max(2, math.ceil(radius * angle / spacing))
    s = np.linspace(start, start + angle, n + 1)
    return radius * np.stack([np.cos(s), np.sin(s)], axis=1)


def line(p0, p1, n: int) -> np.ndarray:
    return np.linspace(np.asarray(p0, float), np.asarray(p1, float), n)


def ep(
    success: bool = True,
    length: float = 10.0,
    smooth: float = 0.5,
    dmin: float = 0.3,
    t_cbf: float | None = 1e-4,
    t_lp: float | None = 2e-4,
    collision: bool = False,
    timeout: bool = False,
) -> EpisodeMetrics:
    return EpisodeMetrics(
        success=success,
        collision=collision,
        timeout=timeout,
        path_length=length,
        smoothness=smooth,
        min_distance=dmin,
        mean_t_cbf=t_cbf,
        mean_t_lp=t_lp,
        steps=100,
        sim_time=10.0,
    )


# --------------------------------------------------------------------------- path length


def test_path_length_straight_line_and_single_point():
    xy = line((-4.0, -4.0), (5.0, 5.0), 37)
    assert path_length(xy) == pytest.approx(9.0 * math.sqrt(2.0), rel=1e-12)
    assert path_length([[1.0, 2.0]]) == 0.0
    # Standing still adds nothing; an out-and-back counts both ways.
    assert path_length([[0, 0], [1, 0], [1, 0], [0, 0]]) == pytest.approx(2.0)


def test_path_length_of_arc():
    assert path_length(arc(2.0, math.pi, 0.001)) == pytest.approx(2.0 * math.pi, rel=1e-6)


# --------------------------------------------------------------------------- smoothness


@pytest.mark.parametrize("radius", [0.5, 2.0, 5.0])
@pytest.mark.parametrize("spacing", [0.001, 0.01, 0.04, 0.1, 0.3])
def test_smoothness_of_circle_arc_is_inverse_radius(radius, spacing):
    xy = arc(radius, 0.75 * math.pi, spacing, start=0.3)
    assert smoothness(xy) == pytest.approx(1.0 / radius, rel=0.02)


@pytest.mark.parametrize("ds", [0.01, 0.05, 0.2])
def test_smoothness_of_arc_independent_of_ds(ds):
    xy = arc(1.5, math.pi, 0.005)
    assert smoothness(xy, ds=ds) == pytest.approx(1.0 / 1.5, rel=0.02)


def test_smoothness_is_mean_over_path_not_max():
    # Half straight, half arc of radius 1 (equal arc lengths): mean curvature ~ 1/2.
    r = 1.0
    a = arc(r, math.pi, 0.005, start=-math.pi / 2)  # from (0, -1) to (0, 1) via +x
    straight = line((-math.pi * r, -1.0), (0.0, -1.0), 600)
    xy = np.concatenate([straight, a[1:]])
    assert smoothness(xy) == pytest.approx(0.5, rel=0.02)


def test_smoothness_straight_line_is_zero():
    assert smoothness(line((0, 0), (3, 4), 500)) == pytest.approx(0.0, abs=1e-9)
    assert smoothness(line((0, 0), (3, 4), 3)) == pytest.approx(0.0, abs=1e-9)


def test_smoothness_turning_direction_does_not_cancel():
    # An S-curve: left arc then right arc, both radius 1; signed turning cancels,
    # absolute curvature does not.
    left = arc(1.0, math.pi / 2, 0.005, start=-math.pi / 2)  # (0,-1) -> (1,0), heading +y
    right = (np.array([2.0, 0.0]) + arc(1.0, math.pi / 2, 0.005, start=math.pi / 2))[::-1]
    xy = np.concatenate([left, right[1:]])  # (1, 0) -> (2, 1)
    assert np.allclose(left[-1], right[0])
    assert smoothness(xy) == pytest.approx(1.0, rel=0.02)


def test_smoothness_standing_still_does_not_change_curvature():
    xy = arc(2.0, math.pi / 2, 0.02)
    k = smoothness(xy)
    stalled = np.concatenate([xy[:5], np.repeat(xy[5:6], 40, axis=0), xy[6:], xy[-1:]])
    stalled = np.concatenate([np.repeat(xy[:1], 10, axis=0), stalled])
    assert len(stalled) > len(xy) + 40
    assert smoothness(stalled) == pytest.approx(k, rel=1e-12)
    # Time sampling (speed changes) does not matter either.
    dense = arc(2.0, math.pi / 2, 0.002)
    assert smoothness(dense) == pytest.approx(k, rel=0.01)


def test_smoothness_degenerate_paths_are_zero():
    assert smoothness([[1.0, 1.0]]) == 0.0
    assert smoothness([[0.0, 0.0], [1.0, 0.0]]) == 0.0
    assert smoothness([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [1.0, 1.0]]) == 0.0
    assert smoothness(np.zeros((50, 2))) == 0.0


def test_smoothness_of_a_corner():
    # Right-angle turn between two unit segments: turning pi/2 over the arc between the
    # segments' midpoints (1 m).
    assert smoothness([[0, 0], [1, 0], [1, 1]]) == pytest.approx(math.pi / 2, rel=1e-9)


def test_smoothness_out_and_back_counts_reversal():
    xy = np.concatenate([line((0, 0), (1, 0), 21), line((1, 0), (0, 0), 21)[1:]])
    assert smoothness(xy) > 1.0


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((0, 2)),
        np.zeros((5, 3)),
        np.zeros(4),
        [[0.0, 0.0], [np.nan, 1.0], [2.0, 2.0]],
        [[0.0, 0.0], [np.inf, 1.0]],
        "path",
    ],
)
def test_path_metrics_reject_bad_paths(bad):
    with pytest.raises(ValueError):
        path_length(bad)
    with pytest.raises(ValueError):
        smoothness(bad)


@pytest.mark.parametrize("kw", [{"ds": 0.0}, {"ds": -0.1}, {"ds": np.nan}, {"min_step": 0.0}])
def test_smoothness_rejects_bad_parameters(kw):
    with pytest.raises(ValueError):
        smoothness(arc(1.0, 1.0, 0.01), **kw)


def test_smoothness_rejects_absurdly_small_ds():
    with pytest.raises(ValueError, match="too small"):
        smoothness([[0, 0], [100, 0], [100, 1e-3], [0, 0]], ds=1e-9)


# --------------------------------------------------------------------------- clearance


def straight_poses(y: float, yaw: float = 0.0, n: int = 121) -> np.ndarray:
    x = np.linspace(0.0, 6.0, n)
    return np.stack([x, np.full(n, y), np.full(n, yaw)], axis=1)


def test_min_distance_box_robot_passing_box_obstacle():
    world = World(obstacles=(Box((3.0, 1.0), (0.5, 0.25)),), start=(0, 0, 0), goal=(6, 0))
    half = (0.3, 0.1)
    # Box bottom face at y = 0.75, robot top at y = 0.1: gap 0.65 m.
    assert min_distance(world, straight_poses(0.0), half, (0.0, 0.0)) == pytest.approx(
        0.65, abs=1e-6
    )
    # Footprint shifted 0.02 m to the robot's left (toward the box): gap 0.63 m.
    assert min_distance(world, straight_poses(0.0), half, (0.05, 0.02)) == pytest.approx(
        0.63, abs=1e-6
    )
    # Driving along +x with yaw pi: body +y points to -y, so that offset moves away.
    assert min_distance(
        world, straight_poses(0.0, yaw=math.pi), half, (0.05, 0.02)
    ) == pytest.approx(0.67, abs=1e-6)
    # Facing +y (yaw pi/2): the long side is across the path, half width along y 0.3.
    assert min_distance(
        world, straight_poses(0.0, yaw=math.pi / 2), half, (0.0, 0.0)
    ) == pytest.approx(0.45, abs=1e-6)


def test_min_distance_cylinder_and_penetration():
    world = World(obstacles=(Cylinder((3.0, 2.0), 0.5),), start=(0, 0, 0), goal=(6, 0))
    half = (0.3, 0.1)
    assert min_distance(world, straight_poses(0.0), half) == pytest.approx(1.4, abs=1e-6)
    # Through the cylinder's edge: the footprint overlaps it -> negative distance.
    assert min_distance(world, straight_poses(1.6), half) < 0.0


def test_min_distance_matches_world_and_go2_defaults():
    world = World(obstacles=(Box((3.0, 1.0), (0.5, 0.25), yaw=0.4),), goal=(6, 0))
    poses = straight_poses(0.0)
    expected = world.footprint_distances(poses, FOOTPRINT_HALF_EXTENTS, FOOTPRINT_OFFSET_B).min()
    assert min_distance(world, poses) == pytest.approx(expected, abs=1e-12)
    assert min_distance(World(), poses) == math.inf


@pytest.mark.parametrize(
    "bad", [np.zeros((0, 3)), np.zeros((4, 2)), [[0.0, 0.0, np.nan]], np.zeros(3)]
)
def test_min_distance_rejects_bad_poses(bad):
    with pytest.raises(ValueError):
        min_distance(World(), bad)


# --------------------------------------------------------------------------- episodes


def test_episode_metrics_combines_everything():
    world = World(obstacles=(Box((3.0, 1.0), (0.5, 0.25)),), goal=(6, 0))
    poses = np.concatenate([straight_poses(0.0), straight_poses(0.0)[-1:]])  # final stop
    cfg = MetricsConfig(half_extents=(0.3, 0.1), offset=(0.0, 0.0))
    m = episode_metrics(world, poses, True, False, False, [1e-4, 3e-4], [2e-3], dt=0.05, config=cfg)
    assert m.success and not m.collision and not m.timeout
    assert m.path_length == pytest.approx(6.0)
    assert m.smoothness == pytest.approx(0.0, abs=1e-9)
    assert m.min_distance == pytest.approx(0.65, abs=1e-6)
    assert m.mean_t_cbf == pytest.approx(2e-4)
    assert m.mean_t_lp == pytest.approx(2e-3)
    assert m.steps == len(poses) - 1
    assert m.sim_time == pytest.approx(m.steps * 0.05)
    no_lp = episode_metrics(world, poses, False, False, True, [1e-4], None, dt=0.05)
    assert no_lp.mean_t_lp is None and no_lp.timeout
    assert dataclasses.is_dataclass(m)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.success = False  # type: ignore[misc]


def test_episode_metrics_single_pose():
    m = episode_metrics(World(), [[0.0, 0.0, 0.0]], False, True, False, [], None, dt=0.1)
    assert m.steps == 0 and m.sim_time == 0.0 and m.path_length == 0.0
    assert m.smoothness == 0.0 and m.mean_t_cbf is None and m.min_distance == math.inf


@pytest.mark.parametrize(
    "kw",
    [
        {"poses": np.zeros((0, 3))},
        {"poses": np.zeros((3, 2))},
        {"poses": [[0.0, np.nan, 0.0]]},
        {"dt": 0.0},
        {"dt": np.nan},
        {"t_cbf": [1e-4, np.nan]},
        {"t_cbf": [-1e-4]},
        {"t_lp": [np.inf]},
        {"success": True, "collision": True},
        {"success": True, "timeout": True},
        {"success": 1},
    ],
)
def test_episode_metrics_rejects_bad_input(kw):
    args = {
        "world": World(),
        "poses": np.zeros((3, 3)),
        "success": False,
        "collision": False,
        "timeout": False,
        "t_cbf": [1e-4],
        "t_lp": None,
        "dt": 0.1,
    }
    args.update(kw)
    with pytest.raises(ValueError):
        episode_metrics(**args)


def test_episode_metrics_dict_round_trip_is_json_friendly():
    m = ep(dmin=math.inf, t_lp=None)
    d = m.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert EpisodeMetrics.from_dict(json.loads(text)) == m
    with pytest.raises(ValueError, match="unknown"):
        EpisodeMetrics.from_dict({**d, "extra": 1})


@pytest.mark.parametrize(
    "kw",
    [{"length": -1.0}, {"smooth": np.nan}, {"dmin": np.nan}, {"t_cbf": -1.0}, {"length": "1"}],
)
def test_episode_metrics_dataclass_validates(kw):
    with pytest.raises(ValueError):
        ep(**kw)


@pytest.mark.parametrize(
    "kw", [{"curvature_ds": 0.0}, {"min_step": -1.0}, {"half_extents": (0.3, 0.0)}, {"offset": 1}]
)
def test_metrics_config_validates(kw):
    with pytest.raises(ValueError):
        MetricsConfig(**kw)


# --------------------------------------------------------------------------- aggregation


def hand_built() -> dict[str, list[EpisodeMetrics]]:
    return {
        "ours": [
            ep(length=10.0, smooth=0.2, dmin=0.4, t_cbf=1e-4, t_lp=3e-4),
            ep(length=8.0, smooth=0.5, dmin=0.2, t_cbf=3e-4, t_lp=5e-4),
        ],
        "baseline": [
            ep(length=12.0, smooth=0.6, dmin=0.6, t_cbf=2e-3, t_lp=None),
            ep(length=10.0, smooth=2.0, dmin=0.5, t_cbf=4e-3, t_lp=None),
        ],
    }


def test_relative_metrics_hand_computed_ratios():
    s = relative_metrics(hand_built())
    b = s["baseline"]
    assert b["rel_path_length"] == pytest.approx((12 / 10 + 10 / 8) / 2)
    assert b["rel_smoothness"] == pytest.approx((0.6 / 0.2 + 2.0 / 0.5) / 2)
    assert b["rel_min_distance"] == pytest.approx((0.6 / 0.4 + 0.5 / 0.2) / 2)
    assert b["mean_t_cbf_ms"] == pytest.approx(3.0)
    assert b["mean_t_lp_ms"] is None
    assert b["success_rate"] == 1.0 and b["n_compared"] == 2 and b["n_rel_smoothness"] == 2
    o = s["ours"]
    assert o["rel_path_length"] == o["rel_smoothness"] == o["rel_min_distance"] == 1.0
    assert o["mean_t_cbf_ms"] == pytest.approx(0.2)
    assert o["mean_t_lp_ms"] == pytest.approx(0.4)
    assert list(s) == ["ours", "baseline"]
    json.dumps(s, allow_nan=False)


def test_relative_metrics_uses_only_worlds_both_succeeded():
    data = hand_built()
    data["baseline"][1] = ep(
        success=False, collision=True, length=3.0, smooth=9.0, dmin=-0.1, t_cbf=4e-3
    )
    s = relative_metrics(data)
    b = s["baseline"]
    assert b["n_compared"] == 1 and b["n_rel_path_length"] == 1
    assert b["rel_path_length"] == pytest.approx(1.2)
    assert b["rel_smoothness"] == pytest.approx(3.0)
    assert b["rel_min_distance"] == pytest.approx(1.5)
    assert b["success_rate"] == 0.5 and b["collisions"] == 1 and b["timeouts"] == 0
    # The failed episode still counts for timing (every world weighted equally).
    assert b["mean_t_cbf_ms"] == pytest.approx(3.0)
    # When the reference fails in world 0, nothing is left to compare.
    data["ours"][0] = ep(success=False, timeout=True)
    s = relative_metrics(data)
    assert s["baseline"]["n_compared"] == 0
    assert s["baseline"]["rel_path_length"] is None
    assert s["ours"]["n_compared"] == 1 and s["ours"]["timeouts"] == 1
    assert s["ours"]["success_rate"] == 0.5


def test_relative_metrics_skips_undefined_ratios_per_metric():
    data = hand_built()
    data["ours"][0] = ep(length=10.0, smooth=0.0, dmin=math.inf)  # straight, no obstacles
    b = relative_metrics(data)["baseline"]
    assert b["n_compared"] == 2
    assert b["n_rel_path_length"] == 2 and b["n_rel_smoothness"] == 1
    assert b["n_rel_min_distance"] == 1
    assert b["rel_smoothness"] == pytest.approx(4.0)
    assert b["rel_min_distance"] == pytest.approx(2.5)


@pytest.mark.parametrize(
    "data, kw",
    [
        ({}, {}),
        ({"baseline": [ep()]}, {}),
        ({"ours": [ep(), ep()], "baseline": [ep()]}, {}),
        ({"ours": [], "baseline": []}, {}),
        ({"ours": [ep()], "baseline": [{"success": True}]}, {}),
        ({"ours": [ep()]}, {"reference": "nope"}),
    ],
)
def test_relative_metrics_rejects_bad_input(data, kw):
    with pytest.raises(ValueError):
        relative_metrics(data, **kw)


def test_csv_and_episode_rows():
    data = hand_built()
    rows = to_csv_rows(relative_metrics(data))
    assert [r["method"] for r in rows] == ["ours", "baseline"]
    assert all(tuple(r) == CSV_FIELDS for r in rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    assert buf.getvalue().count("\n") == 3
    per_world = episode_rows(data, world_names=["paper_000", "paper_001"])
    assert len(per_world) == 4 and per_world[1]["world"] == "paper_001"
    assert per_world[2]["method"] == "baseline" and per_world[2]["path_length"] == 12.0
    assert episode_rows(data)[0]["world"] == "world_000"
    with pytest.raises(ValueError):
        episode_rows(data, world_names=["only_one"])
    with pytest.raises(ValueError):
        to_csv_rows({"ours": {"n_worlds": 1}})


# --------------------------------------------------------------------------- table


def test_paper_table_numbers():
    assert PAPER_TABLE["ours"].t_cbf_ms == 0.78 and PAPER_TABLE["ours"].t_lp_ms == 0.37
    assert PAPER_TABLE["ours"].success_rate == 1.0
    nmpc = PAPER_TABLE["nmpc_ellipse"]
    assert (nmpc.rel_path_length, nmpc.rel_smoothness, nmpc.rel_min_distance) == (
        1.11,
        4.60,
        1.33,
    )
    assert (nmpc.t_cbf_ms, nmpc.t_lp_ms, nmpc.success_rate) == (7.68, 174.86, None)
    sdf = PAPER_TABLE["sdf_circulation"]
    assert (sdf.rel_path_length, sdf.rel_smoothness, sdf.rel_min_distance) == (1.11, 4.37, 1.53)
    assert sdf.t_cbf_ms == 0.65 and sdf.t_lp_ms is None and not sdf.has_local_planner
    assert sdf.success_rate is None


def test_format_table_has_paper_numbers_beside_ours():
    data = hand_built()
    data["nmpc_ellipse"] = [
        ep(length=11.0, smooth=0.9, dmin=0.5, t_cbf=7e-3, t_lp=0.1),
        ep(length=9.0, smooth=1.5, dmin=0.3, t_cbf=9e-3, t_lp=0.3),
    ]
    data["sdf_circulation"] = data.pop("baseline")
    data["my_method"] = [ep(), ep(success=False, timeout=True)]
    table = format_table(relative_metrics(data))
    lines = table.splitlines()
    assert len(lines) == 2 + 4
    assert lines[0].startswith("| method | rel. length | rel. smoothness | rel. min distance")
    assert all(line.count("|") == lines[0].count("|") for line in lines)
    ours, nmpc, sdf, mine = lines[2:]
    assert "1.00 (paper 1.00)" in ours
    assert "0.20 (paper 0.78)" in ours and "0.40 (paper 0.37)" in ours
    assert "100% (paper 100%)" in ours
    rel_len = (11 / 10 + 9 / 8) / 2
    assert f"{rel_len:.2f} (paper 1.11)" in nmpc
    assert f"{(0.9 / 0.2 + 1.5 / 0.5) / 2:.2f} (paper 4.60)" in nmpc
    assert "(paper 1.33)" in nmpc and "8.00 (paper 7.68)" in nmpc
    assert "200.00 (paper 174.86)" in nmpc
    assert "| 100% |" in nmpc  # no paper success rate for the baselines
    assert "(paper 4.37)" in sdf and "(paper 1.53)" in sdf and "3.00 (paper 0.65)" in sdf
    assert "no LP (paper no LP)" in sdf
    assert mine.startswith("| my_method |") and "paper" not in mine and "| 50% |" in mine
    assert mine.rstrip().endswith("| 0 | 1 | 1/2 |")
    plain = format_table(relative_metrics(hand_built()), extras=False)
    assert plain.splitlines()[0].count("|") == 8


def test_format_table_marks_undefined_values():
    data = hand_built()
    data["baseline"] = [ep(success=False, collision=True), ep(success=False, collision=True)]
    table = format_table(relative_metrics(data))
    row = table.splitlines()[-1]
    assert "| baseline | — | — | — |" in row and "| 0% |" in row
