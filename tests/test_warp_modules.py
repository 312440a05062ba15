"""Every Warp kernel module of the package builds forward only (no backward pass)."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import pytest
import warp as wp

from pcbf_gym.utils.warp_init import MODULE_OPTIONS, forward_only

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _bench_compile():
    spec = importlib.util.spec_from_file_location("bench_compile", SCRIPTS / "bench_compile.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


KERNEL_MODULES = _bench_compile().kernel_modules()


def test_the_scan_finds_the_kernel_modules():
    assert {"pcbf_gym.cbf.intersample_kernels", "pcbf_gym.vector.raycast_kernels",
            "pcbf_gym.vector.row_copy"} <= set(KERNEL_MODULES)  # fmt: skip


@pytest.mark.parametrize("name", KERNEL_MODULES)
def test_each_kernel_module_has_the_package_options(name):
    importlib.import_module(name)
    options = wp.get_module(name).options
    assert all(options[k] == v for k, v in MODULE_OPTIONS.items()), name


def test_forward_only_leaves_other_modules_alone():
    forward_only("tests.some_user_module")
    assert wp.get_module("tests.some_user_module").options["enable_backward"] is False
    assert wp.get_module("tests.another_user_module").options["enable_backward"] == (
        wp.config.enable_backward
    )


def test_bench_compile_times_a_module_and_names_bad_arguments(run_script, tmp_path):
    import json

    out = tmp_path / "compile.json"
    r = run_script("bench_compile.py", "--modules", "pcbf_gym.vector.row_copy", "--targets",
                   "cpu", "--baseline", "--json", out)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(out.read_text())["rows"]
    assert row["module"] == "vector.row_copy" and row["target"] == "cpu"
    assert row["seconds"] >= 0.0 and row["with_backward_s"] >= 0.0
    bad_args = [(("--modules", "pcbf_gym.nope"), "--modules"),
                (("--targets", "tpu"), "--targets"), (("--arch", "7"), "--arch")]  # fmt: skip
    for args, flag in bad_args:
        bad = run_script("bench_compile.py", *args)
        assert bad.returncode != 0 and flag in bad.stderr
