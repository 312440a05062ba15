"""Tests for pcbf_gym.worlds' generators: the paper and wall worlds, their cache and statistics."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import ndimage, stats

from pcbf_gym.worlds import (
    Box,
    Cylinder,
    PaperWorldConfig,
    WallWorldConfig,
    World,
    benchmark_worlds,
    obstacle_distance,
    paper_world,
    wall_world,
)

N_STAT_SEEDS = 200


@pytest.fixture(scope="module")
def stat_worlds() -> list[World]:
    return benchmark_worlds(N_STAT_SEEDS, base_seed=1000)


# ----------------------------------------------------------------- generators


def test_paper_world_is_reproducible_and_seed_dependent():
    a, b = paper_world(7), paper_world(7)
    assert a == b and hash(a) == hash(b)
    assert a.seed == 7 and a.name == "paper_007"
    assert paper_world(8) != a
    worlds = benchmark_worlds(5, base_seed=10)
    assert [w.seed for w in worlds] == [10, 11, 12, 13, 14]
    assert worlds[3] == paper_world(13)
    assert len({w.obstacles for w in benchmark_worlds(20)}) == 20


def test_paper_world_cache_returns_the_generated_world():
    """Cached per (seed, config): the same immutable World again; another config is
    another entry, and a cleared cache regenerates an equal world."""
    from pcbf_gym.worlds import generators

    cfg = PaperWorldConfig(n_vertical=4, name_prefix="cached")
    first = paper_world(11, cfg)
    assert paper_world(11, PaperWorldConfig(n_vertical=4, name_prefix="cached")) is first
    assert paper_world(11) is not first and paper_world(11).name == "paper_011"
    generators._CACHE.clear()
    again = paper_world(11, cfg)
    assert again == first and again is not first
    with pytest.raises(Exception, match=r"frozen|cannot assign"):
        first.name = "changed"  # what the cache hands out cannot be altered


@pytest.mark.parametrize("workers", [1, 2])
def test_prefetch_paper_worlds_fills_the_cache(workers):
    from pcbf_gym.worlds import generators, prefetch_paper_worlds

    cfg = PaperWorldConfig(name_prefix=f"prefetch{workers}")
    generators._CACHE.clear()
    assert prefetch_paper_worlds([3, 4, 5, 4], cfg, workers=workers) == 3
    assert prefetch_paper_worlds(range(3, 7), cfg, workers=workers) == 1  # 6 only
    cached = paper_world(4, cfg)
    assert cached is paper_world(4, cfg) and cached == generators._generate(4, cfg)
    with pytest.raises(ValueError, match="workers"):
        prefetch_paper_worlds([1], cfg, workers=0)
    with pytest.raises(ValueError, match="seed"):
        prefetch_paper_worlds([-1], cfg)
    with pytest.raises(ValueError, match="at most"):
        prefetch_paper_worlds(range(generators.PAPER_WORLD_CACHE_SIZE + 1), cfg)


def test_lru_cache_evicts_the_least_recently_used():
    from pcbf_gym.utils.lru import LRUCache

    evicted = []
    cache = LRUCache(2, on_evict=lambda: evicted.append(1))
    cache.put("a", 1)
    cache.put("b", 2)
    assert cache.get("a", lambda: 0) == 1  # "a" is now the most recent
    assert cache.get("c", lambda: 3) == 3  # built, evicts "b"
    assert "b" not in cache and "a" in cache and len(cache) == 2 and evicted == [1]
    cache.put("a", 4)  # a kept key is replaced, nothing evicted
    assert cache.get("a", lambda: 0) == 4 and evicted == [1]
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="capacity"):
            LRUCache(bad)


def test_generator_gap_test_equals_the_exact_distance():
    """The bounding-disc shortcut decides every pair as obstacle_distance >= gap does."""
    from pcbf_gym.worlds.generators import _gap_at_least

    rng = np.random.default_rng(0)

    def draw():
        c = tuple(rng.uniform(-2.0, 2.0, 2))
        if rng.random() < 0.5:
            return Cylinder(c, rng.uniform(0.1, 0.8))
        return Box(c, tuple(rng.uniform(0.1, 1.0, 2)), yaw=rng.uniform(-np.pi, np.pi))

    decided = 0
    for _ in range(3000):
        a, b, gap = draw(), draw(), rng.uniform(0.0, 1.5)
        exact = obstacle_distance(a, b) >= gap
        assert _gap_at_least(a, b, gap) == exact
        decided += exact
    assert 300 < decided < 2700  # both outcomes are well represented


def test_paper_world_ignores_global_numpy_state():
    legacy = np.random.mtrand._rand  # the global RandomState behind np.random.*
    legacy.seed(0)
    a = paper_world(3)
    legacy.seed(1)
    legacy.random_sample(10)
    assert paper_world(3) == a


def test_benchmark_defaults():
    worlds = benchmark_worlds()
    assert len(worlds) == 50 and worlds[0].seed == 0 and worlds[-1].seed == 49


def test_generator_attempts_and_sizes(stat_worlds):
    expected_labels = {"vertical_0", "vertical_1", "horizontal_0", "horizontal_1", "horizontal_2"}
    for w in stat_worlds:
        assert w.start == (-4.0, -4.0, 0.0) and w.goal == (5.0, 5.0)
        labels = [o.label for o in w.obstacles] + list(w.dropped)
        assert len(labels) == 5 and set(labels) == expected_labels
        for obs in w.obstacles:
            vertical = obs.label.startswith("vertical")
            xr, yr = ((-3.75, 3.75), (-4.25, 4.25)) if vertical else ((-4.25, 4.25), (-3.75, 3.75))
            assert xr[0] <= obs.center[0] <= xr[1] and yr[0] <= obs.center[1] <= yr[1]
            assert obs.height == 1.0
            if isinstance(obs, Box):
                assert obs.half_size == ((0.5, 0.75) if vertical else (1.0, 0.5))
                assert obs.yaw == 0.0
            else:
                assert obs.radius == 0.5
    # Placement never fails with the paper's generator numbers (100 retries): every world is full.
    assert sum(len(w.dropped) for w in stat_worlds) == 0


def test_generator_gaps_and_clearance(stat_worlds):
    min_gap, min_clear = np.inf, np.inf
    for w in stat_worlds:
        obs = w.obstacles
        for i in range(len(obs)):
            for j in range(i):
                min_gap = min(min_gap, obstacle_distance(obs[i], obs[j]))
        anchors = np.array([w.start[:2], w.goal])
        min_clear = min(min_clear, w.distance(anchors).min())
    assert min_gap >= 1.25 - 1e-12
    assert min_clear >= 1.0 - 1e-12
    assert min_gap < 1.5  # the constraint is active, not trivially satisfied


def test_generator_box_fraction_and_spread(stat_worlds):
    kinds = [isinstance(o, Box) for w in stat_worlds for o in w.obstacles]
    result = stats.binomtest(sum(kinds), len(kinds), 0.5)
    assert result.pvalue > 1e-3, (sum(kinds), len(kinds))
    for family, (xr, yr) in {
        "vertical": ((-3.75, 3.75), (-4.25, 4.25)),
        "horizontal": ((-4.25, 4.25), (-3.75, 3.75)),
    }.items():
        c = np.array(
            [o.center for w in stat_worlds for o in w.obstacles if o.label.startswith(family)]
        )
        assert c[:, 0].min() < xr[0] + 0.5 and c[:, 0].max() > xr[1] - 0.5
        assert c[:, 1].min() < yr[0] + 0.5 and c[:, 1].max() > yr[1] - 0.5


def test_generator_drops_and_records_unplaceable_obstacles():
    cfg = PaperWorldConfig(
        vertical_x_range=(0.0, 0.0),
        vertical_y_range=(0.0, 0.0),
        horizontal_x_range=(0.0, 0.0),
        horizontal_y_range=(0.0, 0.0),
        max_retries=3,
    )
    w = paper_world(0, cfg)
    assert [o.label for o in w.obstacles] == ["vertical_0"]
    assert w.dropped == ("vertical_1", "horizontal_0", "horizontal_1", "horizontal_2")


def test_generator_config_overrides_and_box_probability():
    all_boxes = paper_world(5, PaperWorldConfig(box_probability=1.0))
    assert all(isinstance(o, Box) for o in all_boxes.obstacles)
    cfg = PaperWorldConfig(
        n_vertical=0,
        n_horizontal=1,
        box_probability=0.0,
        horizontal_cylinder_radius=0.25,
        name_prefix="x",
    )
    w = paper_world(12, cfg)
    assert w.name == "x_012" and len(w.obstacles) == 1
    assert isinstance(w.obstacles[0], Cylinder) and w.obstacles[0].radius == 0.25


def test_wall_world_blocks_line_but_has_detour():
    w = wall_world()
    assert w.start == (0.0, 0.0, 0.0) and w.goal == (6.0, 0.0)
    boxes = w.obstacles
    assert len(boxes) == 3 and all(b.half_size == (0.2, 0.4) for b in boxes)
    assert all(b.center[0] == 3.0 for b in boxes)
    for a, b in itertools.pairwise(boxes):
        assert obstacle_distance(a, b) == pytest.approx(0.0, abs=1e-12)  # no gaps
    ys = [b.aabb()[2] for b in boxes] + [b.aabb()[3] for b in boxes]
    assert min(ys) == pytest.approx(-1.2) and max(ys) == pytest.approx(1.2)
    line = np.column_stack([np.linspace(0, 6, 601), np.zeros(601)])
    assert w.distance(line).min() < 0  # the straight path hits the wall
    grid = w.occupancy_grid(resolution=0.05, inflate=0.4)  # inflated by a robot radius
    labels, _ = ndimage.label(~grid.occupied)
    (rs, cs), (rg, cg) = grid.world_to_cell([w.start[:2], w.goal])
    assert labels[rs, cs] != 0 and labels[rs, cs] == labels[rg, cg]
    longer = wall_world(WallWorldConfig(n_boxes=7, box_size=(0.4, 1.0), wall_x=2.0))
    assert len(longer.obstacles) == 7
    assert longer.obstacles[-1].aabb()[3] == pytest.approx(3.5)
