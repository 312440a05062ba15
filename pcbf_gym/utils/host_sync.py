"""A guard that fails on any host round-trip inside a block of device code.

On a GPU every conversion of a device tensor to a host value (``.item()``, ``.cpu()``,
``bool(t)``, ``np.asarray(t)``, a boolean-mask index whose result size depends on the
data, ...) stalls the Python thread until the device has caught up; a step with a
handful of them runs at the speed of the host. On the CPU the same conversions are free
views, so ordinary tests never notice them. :func:`forbid_host_sync` makes them visible
on any device: inside the block, each one raises :class:`HostSyncError` naming the call,
and on CUDA ``torch.cuda.set_sync_debug_mode("error")`` also catches syncs that torch
makes on its own.

What is intercepted:

- torch: ``Tensor.__array__``, ``numpy``, ``item``, ``tolist``, ``__bool__``,
  ``__float__``, ``__int__``, ``__index__``, ``cpu``, ``to`` a CPU device,
  ``nonzero``/``argwhere``/``masked_select``/``unique``/one-argument ``where`` (their
  output size needs the data), indexing or assigning through a boolean tensor, and
  ``torch.as_tensor``/``torch.tensor``/``torch.from_numpy``/``Tensor.new_tensor`` of host
  data (numpy arrays, lists, scalars) and a CPU tensor's ``.to(device)``/``.cuda()``: a
  host-to-device copy per call;
- Warp: ``wp.array.numpy``, ``list``, ``assign`` of host data, ``wp.synchronize*``.

Allowed: creating tensors from shapes (``torch.zeros(n, device=...)``), Python scalars as
kernel arguments (``torch.where(m, x, 0.0)``), and anything between device tensors.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.overrides import TorchFunctionMode

__all__ = ["HostSyncError", "forbid_host_sync"]


class HostSyncError(RuntimeError):
    """A device value was read on the host (or host data copied in) where none may be."""


_Tensor = torch.Tensor
#: Tensor methods that move a value to the host.
_TO_HOST = {
    _Tensor.__array__: "Tensor.__array__ (np.asarray of a tensor)",
    _Tensor.numpy: "Tensor.numpy",
    _Tensor.item: "Tensor.item",
    _Tensor.tolist: "Tensor.tolist",
    _Tensor.__bool__: "Tensor.__bool__ (a tensor in an if/and/or/assert)",
    _Tensor.__float__: "Tensor.__float__",
    _Tensor.__int__: "Tensor.__int__",
    _Tensor.__index__: "Tensor.__index__ (a tensor used as a Python index)",
    _Tensor.cpu: "Tensor.cpu",
    torch.nonzero: "torch.nonzero (data-dependent size)",
    _Tensor.nonzero: "Tensor.nonzero (data-dependent size)",
    torch.argwhere: "torch.argwhere (data-dependent size)",
    torch.masked_select: "torch.masked_select (data-dependent size)",
    _Tensor.masked_select: "Tensor.masked_select (data-dependent size)",
    torch.unique: "torch.unique (data-dependent size)",
    _Tensor.unique: "Tensor.unique (data-dependent size)",
}
#: Constructors that copy host data to the device.
_FROM_HOST = {torch.as_tensor: "torch.as_tensor", torch.tensor: "torch.tensor",
              _Tensor.new_tensor: "Tensor.new_tensor"}  # fmt: skip


def _is_host_data(x: Any) -> bool:
    return not isinstance(x, torch.Tensor)


def _bool_index(index: Any) -> bool:
    items = index if isinstance(index, tuple) else (index,)
    return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in items)


def _targets(args: tuple, kwargs: dict) -> list[torch.device]:
    """The devices a ``Tensor.to`` call names."""
    return [torch.device(t) for t in (*args[1:], kwargs.get("device"))
            if isinstance(t, (str, torch.device))]  # fmt: skip


def _to_cpu(args: tuple, kwargs: dict) -> bool:
    """Whether a ``Tensor.to`` call names a CPU device (a copy to the host on a GPU)."""
    return any(t.type == "cpu" for t in _targets(args, kwargs))


def _from_host(args: tuple, kwargs: dict) -> bool:
    """Whether a ``Tensor.to`` call copies a CPU tensor to another device."""
    src = args[0]
    return isinstance(src, torch.Tensor) and src.device.type == "cpu" and any(
        t.type != "cpu" for t in _targets(args, kwargs))  # fmt: skip


class _Trap(TorchFunctionMode):
    def __torch_function__(self, func: Any, types: Any, args: tuple = (), kwargs: Any = None):
        kwargs = kwargs or {}
        name = _TO_HOST.get(func)
        if name is not None:
            raise HostSyncError(f"host round-trip inside a device step: {name}")
        if func in _FROM_HOST:
            data = args[1] if func is _Tensor.new_tensor else (args[0] if args else None)
            if _is_host_data(data):
                raise HostSyncError(
                    f"host data copied to the device inside a device step: {_FROM_HOST[func]}"
                )
        if func is torch.where and len(args) + len(kwargs) == 1:
            raise HostSyncError("host round-trip inside a device step: torch.where(cond)")
        if func in (_Tensor.__getitem__, _Tensor.__setitem__) and _bool_index(args[1]):
            raise HostSyncError(
                "host round-trip inside a device step: indexing with a boolean tensor "
                "(data-dependent size; use torch.where or a multiplication by the mask)"
            )
        if func is _Tensor.to and _to_cpu(args, kwargs):
            raise HostSyncError("host round-trip inside a device step: Tensor.to('cpu')")
        if (func is _Tensor.to and _from_host(args, kwargs)) or (
            func is _Tensor.cuda and args[0].device.type == "cpu"
        ):
            raise HostSyncError("host data copied to the device inside a device step: "
                                "a CPU tensor's .to(device) / .cuda()")  # fmt: skip
        return func(*args, **kwargs)


def _raiser(name: str) -> Any:
    def trap(*args: Any, **kwargs: Any) -> Any:
        raise HostSyncError(f"host round-trip inside a device step: {name}")

    return trap


@contextlib.contextmanager
def _patched(obj: Any, name: str, value: Any) -> Iterator[None]:
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, old)


def _warp_patches(stack: contextlib.ExitStack) -> None:
    import warp as wp

    assign = wp.array.assign

    def guarded_assign(self: Any, src: Any) -> Any:
        if isinstance(src, (np.ndarray, list, tuple, int, float)):
            raise HostSyncError("host data copied to the device inside a device step: "
                                "wp.array.assign")  # fmt: skip
        return assign(self, src)

    stack.enter_context(_patched(wp.array, "numpy", _raiser("wp.array.numpy")))
    stack.enter_context(_patched(wp.array, "list", _raiser("wp.array.list")))
    stack.enter_context(_patched(wp.array, "assign", guarded_assign))
    for name in ("synchronize", "synchronize_device", "synchronize_stream"):
        stack.enter_context(_patched(wp, name, _raiser(f"wp.{name}")))


@contextlib.contextmanager
def forbid_host_sync(cuda_debug: bool = True) -> Iterator[None]:
    """Raise :class:`HostSyncError` on any host round-trip inside the block.

    Args:
        cuda_debug: On a machine with CUDA, also run the block under
            ``torch.cuda.set_sync_debug_mode("error")`` (torch's own syncs).

    Example:
        >>> with forbid_host_sync():  # doctest: +SKIP
        ...     obs, rew, term, trunc, info = envs.step(actions)
    """
    with contextlib.ExitStack() as stack:
        stack.enter_context(_patched(torch, "from_numpy", _raiser("torch.from_numpy")))
        _warp_patches(stack)
        stack.enter_context(_Trap())
        debug = cuda_debug and torch.cuda.is_available()
        old = torch.cuda.get_sync_debug_mode() if debug else 0
        if debug:
            torch.cuda.set_sync_debug_mode("error")
        try:
            yield
        finally:
            if debug:
                torch.cuda.set_sync_debug_mode(old)
