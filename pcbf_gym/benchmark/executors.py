"""Where independent tasks run: a local process pool (default) or a Ray cluster.

:func:`run_tasks` maps a picklable module-level function over task arguments and yields
each result as it finishes (in completion order). Both executors give the same results
for the same tasks: the function must be deterministic in its arguments (the
benchmark's episodes are: worlds and sensor noise are seeded per task).

- ``"pool"``: ``multiprocessing`` with the ``spawn`` start method (fresh interpreters,
  so MuJoCo and Warp initialise cleanly in each worker).
- ``"ray"``: Ray tasks (extra ``pcbf-gym[distributed]``), on a local Ray instance by
  default or on an existing cluster given its address (``"auto"`` or
  ``"ray://head:10001"``). Every node of a cluster needs pcbf_gym (and the plugin
  modules, e.g. ``agents``) installed in the Python that Ray runs; results travel back
  to the caller, so nothing is written on the worker nodes.

Plugin modules (those that register benchmark methods) are imported in every worker
before its first task.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from pcbf_gym.benchmark.registry import load_plugins
from pcbf_gym.utils import checks

__all__ = ["EXECUTORS", "run_tasks"]

EXECUTORS = ("pool", "ray")


def _call_with_plugins(fn: Callable[[Any], Any], plugins: Sequence[str], arg: Any) -> Any:
    load_plugins(plugins)  # cached after the first task of a worker
    return fn(arg)


def run_tasks(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    *,
    executor: str = "pool",
    workers: int | None = None,
    address: str | None = None,
    plugins: Sequence[str] = (),
    cpus_per_task: int = 1,
) -> Iterator[Any]:
    """Yield ``fn(task)`` for every task, in parallel, as each finishes.

    Args:
        fn: A module-level (picklable) function of one argument.
        tasks: Its arguments (picklable).
        executor: ``"pool"`` or ``"ray"``.
        workers: Pool processes, or the CPUs of a local Ray instance (default: all
            cores). Ignored when joining an existing cluster (``address``).
        address: Ray cluster address (``executor="ray"`` only); None starts a local
            instance (shut down again when the tasks are done).
        plugins: Modules to import in every worker first.
        cpus_per_task: CPUs Ray reserves for each task (e.g. a training run's envs).

    Raises:
        ValueError: On an unknown executor, ``workers < 1`` or an address without Ray.
        ImportError: If ``executor="ray"`` and Ray is not installed.
    """
    checks.one_of("executor", executor, EXECUTORS)
    if workers is not None:
        checks.integer("workers", workers, minimum=1)
    checks.integer("cpus_per_task", cpus_per_task, minimum=1)
    if address is not None and executor != "ray":
        raise ValueError(f"address={address!r} needs executor='ray'")
    if not tasks:
        return
    plugins = tuple(plugins)
    if executor == "pool":
        yield from _pool(fn, tasks, workers, plugins)
    else:
        yield from _ray(fn, tasks, workers, address, plugins, cpus_per_task)


def _pool(fn: Callable, tasks: Sequence[Any], workers: int | None, plugins: tuple) -> Iterator:
    n = min(workers or os.cpu_count() or 1, len(tasks))
    # spawned workers import only the library: they load the plugins themselves
    with mp.get_context("spawn").Pool(n, initializer=load_plugins, initargs=(plugins,)) as pool:
        yield from pool.imap_unordered(fn, tasks)


def _ray(
    fn: Callable,
    tasks: Sequence[Any],
    workers: int | None,
    address: str | None,
    plugins: tuple,
    cpus: int,
) -> Iterator:
    try:
        import ray
    except ImportError as err:
        raise ImportError("executor='ray' needs Ray: pip install 'pcbf-gym[distributed]'") from err
    started = not ray.is_initialized()
    if started:
        n = max(cpus, workers or os.cpu_count() or 1)
        local = {"num_cpus": n} if address is None else {}
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
            **local,
        )
    try:
        remote = ray.remote(num_cpus=cpus)(_call_with_plugins)
        pending = [remote.remote(fn, plugins, task) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()
