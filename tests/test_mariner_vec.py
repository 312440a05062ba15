"""``MarinerSubgoalVec``: its env ``i`` is ``MarinerSubgoal`` seeded ``s + i``.

On the Warp backend a torch env takes the device path (no host round trip, checked under
``forbid_host_sync``); the numpy backend and numpy vector envs take the host path.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import pcbf_gym  # noqa: F401  (registers the ids)
from pcbf_gym.config import ConfigError
from pcbf_gym.planning import Mariner, mariner_math, mariner_types
from pcbf_gym.planning.mariner_subgoal_warp import WarpSubgoalBatch
from pcbf_gym.utils.frames import to_body, to_world
from pcbf_gym.utils.host_sync import forbid_host_sync
from pcbf_gym.wrappers import MarinerSubgoal, MarinerSubgoalVec, VesselSafetyFilterVec

ID = "pcbf_gym/Go2Nav-v0"
ATOL = 1e-5  # float32 clouds and scales
EPISODE = 25  # short episodes: every env truncates or ends at least twice in 60 steps


def make_vec(n: int, **kw) -> gym.vector.VectorEnv:
    return gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", device="cpu",
                        max_episode_steps=EPISODE, **kw)  # fmt: skip


class _DeviceFinalMask(gym.vector.VectorWrapper):
    """Gives ``info["_final_obs"]`` as a device bool tensor (``Go2NavVecEnv`` gives numpy)."""

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        if "_final_obs" in info:
            info["_final_obs"] = torch.as_tensor(info["_final_obs"], device=term.device)
        return obs, rew, term, trunc, info

    def get_attr(self, name):
        return self.env.get_attr(name)


class _Staged(gym.vector.VectorWrapper):
    """Steps the env ahead (:meth:`stage`), so that :meth:`step` runs no env code: the
    wrapper above it is then the only code inside a ``forbid_host_sync`` block. The
    staged result may be edited before it is stepped (other clouds, terminations)."""

    def stage(self, actions):
        self.staged = list(self.env.step(actions))
        return self.staged

    def step(self, actions):
        return tuple(self.staged)

    def get_attr(self, name):
        return self.env.get_attr(name)


def actions_toward(rng: np.random.Generator, goal_b: np.ndarray) -> np.ndarray:
    """Noisy commands toward the (sub)goal: the robots meet obstacles and reach goals."""
    toward = goal_b / np.maximum(np.linalg.norm(goal_b, axis=1, keepdims=True), 1e-9)
    acts = rng.uniform(-0.5, 0.5, (len(goal_b), 3))
    acts[:, :2] += toward
    return acts.astype(np.float32)


def compare(obs_v: dict, info_v: dict, i: int, obs: dict, info: dict, key: str) -> None:
    """Env ``i`` of the batched step against the single wrapper's step."""
    assert set(obs_v) == set(obs)
    for k in ("goal", key):
        got = obs_v[k][i].numpy()
        assert got.dtype == obs[k].dtype
        np.testing.assert_allclose(got, obs[k], atol=ATOL, err_msg=k)
    mv, ms = info_v["mariner"], info["mariner"]
    assert set(mv) == set(ms)
    for k in ("index", "valid_any", "updated", "valid"):
        np.testing.assert_array_equal(mv[k][i], ms[k], err_msg=k)
    for k in ("scales", "tips_b", "angles", "subgoal_b"):
        assert mv[k][i].shape == np.shape(ms[k]), k
        np.testing.assert_allclose(mv[k][i], ms[k], atol=ATOL, err_msg=k)
    assert info_v["world"][i] == info["world"]
    for k in ("collision", "success"):
        assert bool(info_v[k][i]) == info[k], k


def run_pair(
    backend: str, mode: str, n: int, steps: int, seed: int, wrap=None, **cfg
) -> dict[str, int]:
    """Step ``MarinerSubgoalVec`` and ``n`` ``MarinerSubgoal`` side by side; assert agreement.

    ``wrap``: a vector wrapper put between the batched env and ``MarinerSubgoalVec``.
    """
    env = make_vec(n, autoreset_mode=mode)
    vec = MarinerSubgoalVec(env if wrap is None else wrap(env), backend=backend, **cfg)
    singles = [
        MarinerSubgoal(gym.make(ID, max_episode_steps=EPISODE), backend=backend, **cfg)
        for _ in range(n)
    ]
    key = "subgoal" if vec.config.mode == "add" else "goal"
    obs_v, info_v = vec.reset(seed=seed)
    on_device = isinstance(info_v["mariner"]["scales"], torch.Tensor)
    assert on_device == (backend == "warp")  # a torch env on Warp: the device path
    for i, env in enumerate(singles):
        compare(obs_v, info_v, i, *env.reset(seed=seed + i), key)
    rng = np.random.default_rng(seed)
    done = np.zeros(n, dtype=bool)
    seen = {"resets": 0, "updates": 0, "ended": 0}
    for _ in range(steps):
        acts = actions_toward(rng, obs_v[key].numpy())
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(acts)
        seen["updates"] += int(info_v["mariner"]["updated"].sum())
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP: this step resets env i
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
                seen["resets"] += 1
            else:
                obs, rew, term, trunc, info = env.step(acts[i])
            if mode == "SameStep" and (term or trunc):
                final = info_v["final_obs"]
                assert info_v["_final_obs"][i] and "subgoal" not in final  # left as given
                # the env's own goal (not the subgoal): its norm is the distance to go
                dist = np.linalg.norm(final["goal"][i].numpy())
                assert dist == pytest.approx(info["distance_to_goal"], abs=ATOL)
                np.testing.assert_allclose(info_v["final_info"]["pose"][i], info["pose"])
                obs, info = env.reset()
                seen["resets"] += 1
            compare(obs_v, info_v, i, obs, info, key)
            assert rew_v[i].item() == pytest.approx(rew, abs=1e-4)
            assert bool(term_v[i]) == term and bool(trunc_v[i]) == trunc
            seen["ended"] += term or trunc
            done[i] = (term or trunc) and mode == "NextStep"
    return seen


#: Steps of the side-by-side runs: the device path (warp) runs longer.
STEPS = {"numpy": 60, "warp": 250}


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_matches_single_wrapper_next_step(backend):
    """4 paper worlds, NEXT_STEP autoresets, the default config."""
    steps = STEPS[backend]
    seen = run_pair(backend, "NextStep", n=4, steps=steps, seed=3, timing=False)
    assert seen["resets"] >= 4 * (steps // EPISODE - 1) and seen["ended"] >= 4
    assert seen["updates"] > 4 * steps // 5  # the regular schedule plus the restarts


@pytest.mark.parametrize(
    ("backend", "wrap"), [("numpy", None), ("warp", None), ("warp", _DeviceFinalMask)]
)
def test_matches_single_wrapper_same_step(backend, wrap):
    """3 worlds, SAME_STEP autoresets; replace mode, the paper's tip rule;
    ``info["_final_obs"]`` as numpy (today's env) or a device tensor."""
    cfg = {"every": 3, "mode": "replace", "selection": "tip", "timing": False}
    steps = STEPS[backend]
    seen = run_pair(backend, "SameStep", n=3, steps=steps, seed=11, wrap=wrap, config=cfg)
    assert seen["resets"] >= 3 * (steps // EPISODE - 1)


def test_schedule_restarts_per_env_and_timing():
    """An env that autoresets replans at once and then every ``every`` steps of its own."""
    vec = MarinerSubgoalVec(make_vec(2), every=4)
    obs, info = vec.reset(seed=0)
    assert info["mariner"]["updated"].all() and (info["mariner"]["plan_time"] > 0).all()
    stop = np.zeros((2, 3), np.float32)
    for _ in range(3):
        obs, _, _, _, info = vec.step(stop)
        assert not info["mariner"]["updated"].any()
    obs, _, _, _, info = vec.step(stop)
    assert info["mariner"]["updated"].all()
    assert vec.observation_space["subgoal"].shape == (2, 2)
    assert isinstance(obs["subgoal"], torch.Tensor) and obs["subgoal"].dtype == torch.float32
    np.testing.assert_allclose(
        to_body(vec.subgoal_w, info["pose"].numpy()), obs["subgoal"].numpy(), atol=1e-6
    )


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_inside_safety_filter_no_contact(backend):
    """``VesselSafetyFilterVec(MarinerSubgoalVec(env))``, the single pipeline's order:
    full-speed forward commands over 4 envs x 100 steps never touch an obstacle."""
    env = MarinerSubgoalVec(make_vec(4), backend=backend)
    vec = VesselSafetyFilterVec(env, backend="warp")
    assert vec.hold is not None  # the control period reaches the filter through the wrapper
    vec.reset(seed=0)
    forward = np.tile([vec.single_action_space.high[0], 0.0, 0.0], (4, 1)).astype(np.float32)
    contacts = intervened = 0
    for _ in range(100):
        obs, _, _, _, info = vec.step(forward)
        contacts += int(info["collision"].sum())
        intervened += int(info["safety"]["intervened"].sum())
        assert info["mariner"]["subgoal_b"].shape == (4, 2) and "subgoal" in obs
    assert contacts == 0 and intervened > 0


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_cloud_from_observation(backend):
    """``cloud_source="obs"`` reads the cloud observation (its mask is int8); the plans
    are the same."""
    a = MarinerSubgoalVec(make_vec(2), cloud_source="obs", cloud_key="points", backend=backend)
    b = MarinerSubgoalVec(make_vec(2), backend=backend)
    _, ia = a.reset(seed=5)
    _, ib = b.reset(seed=5)
    np.testing.assert_array_equal(ia["mariner"]["scales"], ib["mariner"]["scales"])
    assert (ia["mariner"]["scales"] < 2.0).any()  # the cloud reached the needles


class _DropInfo(gym.vector.VectorWrapper):
    """Removes one info key (an env that does not report it)."""

    def __init__(self, env: gym.vector.VectorEnv, key: str) -> None:
        super().__init__(env)
        self.key = key

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        info.pop(self.key)
        return obs, info


def test_rejects_bad_input():
    with pytest.raises(TypeError, match="VectorEnv"):
        MarinerSubgoalVec(gym.make(ID))
    with pytest.raises(TypeError, match="'target'"):
        MarinerSubgoalVec(make_vec(2), goal_key="target")
    with pytest.raises(TypeError, match="already has"):
        MarinerSubgoalVec(make_vec(2), subgoal_key="goal")
    with pytest.raises(ConfigError, match="cloud_source"):
        MarinerSubgoalVec(make_vec(2), cloud_source="lidar")
    with pytest.raises(ConfigError, match="every"):
        MarinerSubgoalVec(make_vec(2), config={"every": 0})
    vec = MarinerSubgoalVec(make_vec(2))
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 3)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        vec.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        vec.step(np.zeros(3))
    with pytest.raises(KeyError, match="pose"):
        MarinerSubgoalVec(_DropInfo(make_vec(2), "pose")).reset(seed=0)
    with pytest.raises(KeyError, match="points_b"):
        MarinerSubgoalVec(_DropInfo(make_vec(2), "points_b")).reset(seed=0)
    with pytest.raises(KeyError, match="'scan'"):
        MarinerSubgoalVec(make_vec(2), cloud_source="obs", cloud_key="scan").reset(seed=0)


def test_batched_frames_and_commitment_match_single():
    """``to_body``/``to_world`` with ``(B, 3)`` poses and ``commit_needles`` row by row."""
    rng = np.random.default_rng(0)
    poses, pts = rng.normal(size=(6, 3)), rng.normal(size=(6, 2))
    for fn in (to_body, to_world):
        rows = np.array([fn(p, q) for p, q in zip(pts, poses, strict=True)])
        np.testing.assert_allclose(fn(pts, poses), rows, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="pose"):
        to_body(pts, poses[:, :2])
    angles = np.linspace(-np.pi, np.pi, 9, endpoint=False)
    goals, target = rng.normal(size=(6, 9, 2)), rng.normal(size=(6, 2))
    valid = rng.random((6, 9)) < 0.6
    valid[0] = False
    heading = np.where(rng.random(6) < 0.3, np.nan, rng.uniform(-3, 3, 6))
    got = mariner_math.commit_needles(goals, valid, target, angles, heading, 0.5)
    for i in range(6):
        h = None if np.isnan(heading[i]) else heading[i]
        single = mariner_math.commit_needle(goals[i], valid[i], target[i], angles, h, 0.5)
        assert got[i] == single
    cands = mariner_math.candidate_goals(goals, target, segment=True)
    np.testing.assert_array_equal(
        cands[2], mariner_math.candidate_goals(goals[2], target[2], segment=True)
    )


def test_sync_vector_env_of_single_envs():
    """Gymnasium's ``SyncVectorEnv`` (numpy arrays, per-env clouds padded here) plans as
    the batched env does; the constructor's arguments are recorded."""
    sync = gym.make_vec(ID, num_envs=2, vectorization_mode="sync", max_episode_steps=EPISODE)
    a = MarinerSubgoalVec(sync, backend="warp", every=2)
    b = MarinerSubgoalVec(make_vec(2), backend="warp", every=2)
    assert a._saved_kwargs["every"] == 2 and a._saved_kwargs["backend"] == "warp"
    (oa, ia), (ob, ib) = a.reset(seed=1), b.reset(seed=1)
    for _ in range(6):
        assert isinstance(oa["subgoal"], np.ndarray)
        np.testing.assert_allclose(oa["subgoal"], ob["subgoal"].numpy(), atol=ATOL)
        np.testing.assert_array_equal(ia["mariner"]["index"], ib["mariner"]["index"])
        acts = np.tile([0.6, 0.0, 0.3], (2, 1)).astype(np.float32)
        (oa, *_, ia), (ob, *_, ib) = a.step(acts), b.step(acts)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_device_step_has_no_host_round_trip(mode):
    """The wrapper's step under ``forbid_host_sync`` (the env stepped outside it), over
    autoresets; SAME_STEP with ``info["_final_obs"]`` as a device tensor. (The host path
    fails here at once: ``Tensor.numpy`` in ``host_array``.)"""
    staged = _Staged(_DeviceFinalMask(make_vec(3, autoreset_mode=mode)))
    vec = MarinerSubgoalVec(staged, backend="warp", every=4)
    obs, info = vec.reset(seed=2)
    rng = np.random.default_rng(2)
    restarts = 0
    for _ in range(2 * EPISODE + 2):
        acts = torch.as_tensor(actions_toward(rng, obs["subgoal"].numpy()))
        staged.stage(acts)
        with forbid_host_sync():
            obs, _, _, _, info = vec.step(acts)
        m = info["mariner"]
        fresh = vec._on_device.plan.fresh
        assert bool((m["updated"] | ~fresh).all())  # a restarted env replans at once
        restarts += int(fresh.sum())
    assert restarts >= 3 * 2  # every env restarted at least twice inside the guard
    assert isinstance(obs["subgoal"], torch.Tensor) and obs["subgoal"].dtype == torch.float32
    assert {type(v) for v in m.values()} == {torch.Tensor} and "plan_time" not in m


def test_host_path_fails_the_guard():
    """The guard does catch the host path's round trips (so the test above can fail)."""
    staged = _Staged(make_vec(2))
    vec = MarinerSubgoalVec(staged, backend="numpy")
    vec.reset(seed=0)
    staged.stage(torch.zeros(2, 3))
    with pytest.raises(RuntimeError, match="host round-trip"), forbid_host_sync():
        vec.step(torch.zeros(2, 3))


def _scales_of(vec: MarinerSubgoalVec, points: torch.Tensor, mask: torch.Tensor) -> np.ndarray:
    """``(B, n)`` needle scales of these clouds by the numpy Mariner (the reference)."""
    m = Mariner(vec.mariner.config)
    centered = points.numpy().astype(np.float64) - vec._center
    return m.batch(centered, np.zeros((len(points), 2)), mask.numpy()).scales


def test_only_due_rows_change():
    """A row that is not due keeps its scales, tips, index and world subgoal even when
    its cloud changed; a restarted row replans from its own cloud, alone."""
    staged = _Staged(make_vec(3))
    vec = MarinerSubgoalVec(staged, backend="warp", every=4)
    _, info = vec.reset(seed=4)
    before = {k: info["mariner"][k] for k in ("scales", "tips_b", "index")}
    sub_w = vec.subgoal_w
    stop = torch.zeros(3, 3)
    _, _, term, _, step_info = staged.stage(stop)
    wall = torch.tensor([[0.6, y, 0.25] for y in np.linspace(-1.0, 1.0, 41)])
    step_info["points_b"] = step_info["points_b"].clone()
    step_info["points_b"][:, : len(wall)] = wall  # every env now sees a wall ahead
    step_info["points_b_mask"] = step_info["points_b_mask"].clone()
    step_info["points_b_mask"][:, : len(wall)] = True
    term = term.clone()
    term[1] = True  # env 1 "ends" now: NEXT_STEP restarts it on the next step
    staged.staged[2] = term
    _, _, _, _, info = vec.step(stop)
    assert not info["mariner"]["updated"].any()
    for k, v in before.items():
        torch.testing.assert_close(info["mariner"][k], v, rtol=0, atol=0, msg=k)
    torch.testing.assert_close(vec.subgoal_w, sub_w, rtol=0, atol=0)
    _, _, _, _, step_info = staged.stage(stop)
    points, mask = step_info["points_b"].clone(), step_info["points_b_mask"].clone()
    points[:, : len(wall)], mask[:, : len(wall)] = wall, True
    step_info["points_b"], step_info["points_b_mask"] = points, mask
    _, _, _, _, info = vec.step(stop)
    m = info["mariner"]
    assert m["updated"].tolist() == [False, True, False]
    keep = [0, 2]
    torch.testing.assert_close(m["scales"][keep], before["scales"][keep], rtol=0, atol=0)
    torch.testing.assert_close(vec.subgoal_w[keep], sub_w[keep], rtol=0, atol=0)
    np.testing.assert_allclose(m["scales"][1], _scales_of(vec, points, mask)[1], atol=ATOL)
    assert m["scales"][1].min() < before["scales"][1].min()  # the wall shortened needles
    assert vec._on_device.plan.steps.tolist() == [2, 0, 2]


def test_bad_values_are_flagged_on_the_device():
    """A non-finite valid point or target does not raise on the device path: the env
    keeps its subgoal, ``valid_any`` is False and ``plan_status`` says why."""
    staged = _Staged(make_vec(3))
    vec = MarinerSubgoalVec(staged, backend="warp", every=1)
    vec.reset(seed=1)
    stop = torch.zeros(3, 3)
    obs, _, _, _, info = staged.stage(stop)
    held = vec.subgoal_w
    info["points_b"] = info["points_b"].clone()
    info["points_b"][0, 0] = float("nan")
    info["points_b_mask"] = info["points_b_mask"].clone()
    info["points_b_mask"][0, 0] = True
    obs["goal"] = obs["goal"].clone()
    obs["goal"][1, 0] = float("inf")
    staged.staged[0] = obs
    _, _, _, _, info = vec.step(stop)
    status = vec.plan_status.tolist()
    assert status[:2] == [
        mariner_types.STATUS_NONFINITE_POINT,
        mariner_types.STATUS_NONFINITE_TARGET,
    ]
    assert status[2] == mariner_types.STATUS_OK
    assert info["mariner"]["valid_any"].tolist() == [False, False, True]
    assert info["mariner"]["index"][:2].tolist() == [-1, -1]
    torch.testing.assert_close(vec.subgoal_w[:2], held[:2], rtol=0, atol=0)
    assert torch.isfinite(info["mariner"]["subgoal_b"]).all()


def _edit(key, value, where="info"):
    """A staged-step edit: put ``value(old)`` under ``key`` of the info (or obs)."""

    def apply(staged):
        d = staged.staged[4 if where == "info" else 0]
        d[key] = value(d[key]) if callable(value) else value

    return apply


@pytest.mark.parametrize(
    ("edit", "error", "match"),
    [
        (_edit("pose", lambda p: p.numpy()), TypeError, r"info\['pose'\] must be a torch tensor"),
        (_edit("pose", lambda p: p[:, :2]), ValueError, r"info\['pose'\] must have shape \(2, 3\)"),
        (_edit("pose", lambda p: p.to(torch.int64)), TypeError, "floating"),
        (_edit("points_b_mask", lambda m: m.float()), TypeError, "points_b_mask"),
        (_edit("points_b", lambda p: p[:, :, :2]), ValueError, r"\(2, N, 3\)"),
        (_edit("goal", lambda g: g[:, :1], "obs"), ValueError, r">= 2"),
        (_edit("_final_obs", np.ones(3, bool)), ValueError, "_final_obs"),
        (_edit("_final_obs", torch.ones(2)), TypeError, "_final_obs"),
    ],
)
def test_device_path_rejects_bad_input(edit, error, match):
    """Shapes, dtypes and types are checked on the device path too (metadata only)."""
    staged = _Staged(make_vec(2, autoreset_mode="SameStep"))
    vec = MarinerSubgoalVec(staged, backend="warp")
    vec.reset(seed=0)
    staged.stage(torch.zeros(2, 3))
    edit(staged)
    with pytest.raises(error, match=match):
        vec.step(torch.zeros(2, 3))


def test_device_path_rejects_other_devices_and_planners():
    with pytest.raises(ValueError, match="numpy backend runs on 'cpu'"):
        MarinerSubgoalVec(make_vec(2), device="cuda")
    runtime = Mariner(backend="warp").runtime
    with pytest.raises(TypeError, match="WarpMariner"):
        WarpSubgoalBatch(Mariner(), np.zeros(100), 2, (0, 0, 0), True, 0.5, 5)
    with pytest.raises(ValueError, match=r"angles must have shape \(100,\)"):
        WarpSubgoalBatch(runtime, np.zeros(3), 2, (0, 0, 0), True, 0.5, 5)
    with pytest.raises(ValueError, match="center_b"):
        WarpSubgoalBatch(runtime, np.zeros(100), 2, (0, 0), True, 0.5, 5)
    with pytest.raises(ValueError, match="every"):
        WarpSubgoalBatch(runtime, np.zeros(100), 2, (0, 0, 0), True, 0.5, 0)
    import warp as wp

    def z(shape, dtype):
        return wp.zeros(shape, dtype=dtype, device="cpu")

    pts, scales, bad = z((2, 5), wp.vec3), z((2, 100), float), z(2, int)
    with pytest.raises(ValueError, match="shapes disagree"):
        runtime.record_scales(pts, z((2, 4), wp.uint8), 1, None, scales, bad)
    with pytest.raises(ValueError, match="shapes disagree"):
        runtime.record_scales(pts, z((2, 5), wp.uint8), 1, z(3, wp.uint8), scales, bad)


@pytest.mark.parametrize(("segment", "kernel"), [(True, "window"), (False, "tiled")])
def test_batch_planner_equals_numpy_math(rng, segment, kernel):
    """``WarpSubgoalBatch`` on random clouds, targets, poses and previous headings
    against ``mariner_math`` (scales, ``candidate_goals``, ``commit_needles``) and
    ``frames`` (``to_world``, ``to_body``), over three updates with ``every=2``: all due
    (fresh), none due (new clouds and poses change only ``subgoal_b``), all due."""
    b, k = 8, 300
    m = Mariner(backend="warp", warp_kernel=kernel)
    plan = WarpSubgoalBatch(m.runtime, m.angles, b, (0.0, 0.0, 0.25), segment, 0.5, every=2)
    heading_w = np.full(b, np.nan)
    subgoal_w = np.zeros((b, 2))
    last = {}
    for step in range(3):
        r = rng.uniform(0.3, 3.5, (b, k))
        phi = rng.uniform(-np.pi, np.pi, (b, k))
        points = np.stack((r * np.cos(phi), r * np.sin(phi), rng.uniform(0.1, 0.4, (b, k))), -1)
        mask = rng.random((b, k)) < 0.9
        target = rng.uniform(-4, 4, (b, 2))
        pose = np.column_stack((rng.uniform(-5, 5, (b, 2)), rng.uniform(-3, 3, b)))
        fresh = np.full(b, step == 0)
        t = torch.as_tensor
        plan.update(t(points, dtype=torch.float32), t(mask), t(target), t(pose), t(fresh))
        assert plan.due.tolist() == [step != 1] * b
        if step == 1:  # nobody due: the last update's needles and subgoals stay
            for name, value in last.items():
                np.testing.assert_array_equal(getattr(plan, name).numpy(), value, err_msg=name)
            np.testing.assert_allclose(plan.subgoal_b.numpy(), to_body(subgoal_w, pose), atol=ATOL)
            continue
        scales = mariner_math.needle_scales_batch(
            points.astype(np.float32) - np.float32([0, 0, 0.25]), mask, m.needles,
            m.config.needle_axes, m.config.order, m.config.s_max, dtype=np.float32,
        )  # fmt: skip
        np.testing.assert_allclose(plan.scales.numpy(), scales, atol=ATOL)
        tips = mariner_math.needle_tips(plan.scales.numpy().astype(np.float64), m.needles.dirs, 0.8)
        np.testing.assert_allclose(plan.tips.numpy(), tips, atol=ATOL)
        goals = mariner_math.candidate_goals(tips[..., :2], target, segment)
        valid = plan.scales.numpy() >= m.config.s_min
        index = mariner_math.commit_needles(
            goals, valid, target, m.angles, heading_w - pose[:, 2], 0.5
        )
        np.testing.assert_array_equal(plan.index.numpy(), index)
        ok = index >= 0
        assert ok.sum() >= b // 2
        subgoal_w[~ok & fresh] = pose[~ok & fresh, :2]
        subgoal_w[ok] = to_world(goals[ok, index[ok]], pose[ok])
        heading_w[ok] = m.angles[index[ok]] + pose[ok, 2]
        np.testing.assert_allclose(plan.subgoal_w.numpy(), subgoal_w, atol=ATOL)
        np.testing.assert_allclose(plan.heading_w.numpy(), heading_w, atol=1e-12)
        np.testing.assert_allclose(plan.subgoal_b.numpy(), to_body(subgoal_w, pose), atol=ATOL)
        names = ("scales", "tips", "index", "status", "subgoal_w", "heading_w")
        last = {name: getattr(plan, name).numpy().copy() for name in names}
