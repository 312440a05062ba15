"""Ray executors: the benchmark grid and training sweeps, against the local pool."""

from __future__ import annotations

import csv

import pytest

from pcbf_gym.benchmark.executors import run_tasks


def _square(x: int) -> int:
    return x * x


def test_pool_runs_every_task_and_rejects_bad_settings():
    assert sorted(run_tasks(_square, [1, 2, 3], workers=2)) == [1, 4, 9]
    assert list(run_tasks(_square, [])) == []
    with pytest.raises(ValueError, match="executor"):
        list(run_tasks(_square, [1], executor="dask"))
    with pytest.raises(ValueError, match="address"):
        list(run_tasks(_square, [1], address="auto"))
    with pytest.raises(ValueError, match="workers"):
        list(run_tasks(_square, [1], workers=0))


def test_benchmark_on_ray_matches_the_pool(tmp_path, run_script):
    pytest.importorskip("ray")
    common = ["--worlds", 2, "--methods", "ours", "--max-steps", 80, "--workers", 2, "--no-plots"]
    outs = {}
    for name, extra in (("pool", []), ("ray", ["--ray"])):
        res = run_script(
            "benchmark.py", *common, "--cache", tmp_path / name, "--out", tmp_path / f"{name}_out",
            *extra,
        )  # fmt: skip
        assert res.returncode == 0, res.stderr[-2000:]
        with open(tmp_path / f"{name}_out" / "episodes.csv") as f:
            outs[name] = list(csv.DictReader(f))
    # identical episodes; only the wall-clock timing columns may differ
    strip = [{k: v for k, v in row.items() if not k.startswith("mean_t")} for row in outs["pool"]]
    assert strip == [
        {k: v for k, v in row.items() if not k.startswith("mean_t")} for row in outs["ray"]
    ]
    assert len(strip) == 2


def test_sweep_trains_every_seed_and_config_and_resumes(tmp_path, run_script):
    config = tmp_path / "tiny.yaml"
    config.write_text(
        "algo: PPO\nn_envs: 1\nvec_env: dummy\n"
        "hyperparameters: {n_steps: 32, batch_size: 32, n_epochs: 1}\n"
        "policy_kwargs: {net_arch: [8]}\nfilter: {enabled: false}\n"
        "env: {kwargs: {lidar: {n_rays: 32}, observation: {mode: sectors}}}\n"
        "eval: {freq: 0}\n"
    )
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(
        f"configs: [{config}]\nseeds: [0, 1]\nout: {tmp_path / 'runs'}\n"
        "args: [--timesteps, '32', --checkpoint-freq, '0']\n"
    )
    res = run_script("train.py", "--sweep", sweep, "--workers", 2)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"| {config} | 0 |" in res.stdout and f"| {config} | 1 |" in res.stdout
    summaries = sorted((tmp_path / "runs").glob("*/summary.json"))
    assert [p.parent.name for p in summaries] == ["tiny_s0", "tiny_s1"]
    mtimes = [p.stat().st_mtime for p in summaries]
    again = run_script("train.py", "--sweep", sweep)
    assert again.returncode == 0 and [p.stat().st_mtime for p in summaries] == mtimes
    bad = run_script("train.py", "--sweep", sweep, "--config", config)
    assert bad.returncode == 2 and "--sweep" in bad.stderr
    assert run_script("train.py", "--ray").returncode == 2


def test_sweep_config_is_validated():
    from agents.sweep import SweepConfig

    with pytest.raises(ValueError, match="seeds"):
        SweepConfig(seeds=(0, 0))
    with pytest.raises(ValueError, match="args"):
        SweepConfig(args=("--seed", "3"))
    with pytest.raises(ValueError, match="configs"):
        SweepConfig(configs=())
