"""Moving arrays between numpy, torch and Warp without needless copies.

Callers may hand the batched kernels numpy arrays, Warp arrays or torch tensors. Device
arrays are wrapped in place (no host round-trip); numpy arrays are wrapped on the CPU
device and copied into a reused staging buffer for CUDA. Results come back in the
caller's kind: numpy in, numpy out; torch in, torch out; Warp in, Warp out.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Hashable
from typing import Any, Generic, TypeVar

import numpy as np
import warp as wp

from pcbf_gym.utils.lru import LRUCache
from pcbf_gym.utils.warp_init import init_warp

__all__ = [
    "SizeCache",
    "array_kind",
    "batch_shape",
    "check_device",
    "cpu_replay",
    "export",
    "launch_stream",
    "mask_as_uint8",
    "torch_stream",
    "wrap",
]

# torch interop needs Warp's runtime; started here, before any kernel loads, and quietly
# (PCBF_GYM_WARP_VERBOSE=1 shows Warp's banner and module load lines).
init_warp()

V = TypeVar("V")

#: Buffer sets a runtime keeps by default: a sensor whose point count varies per scan
#: would otherwise leave one set per count it ever returned.
SIZE_CACHE_CAPACITY = 8


class SizeCache(Generic[V]):
    """Least-recently-used map from an input size to the buffers built for it.

    The Warp runtimes allocate their buffers per input shape; this bounds how many sets
    stay alive (a :class:`~pcbf_gym.utils.lru.LRUCache` that builds its own values).
    Evicting an entry calls ``on_evict`` first, so that anything holding the evicted
    buffers (recorded launches, cached array views keyed by ``id``) is dropped with them
    and never replays into, or aliases, freed memory.

    Args:
        build: ``build(key) -> value``, called on a miss.
        on_evict: Called with no argument before an entry is evicted.
        capacity: Entries kept, >= 1.
    """

    def __init__(
        self,
        build: Callable[[Any], V],
        on_evict: Callable[[], None],
        capacity: int = SIZE_CACHE_CAPACITY,
    ) -> None:
        self._build = build
        self._lru: LRUCache[V] = LRUCache(capacity, on_evict)
        self.capacity = capacity

    def __len__(self) -> int:
        return len(self._lru)

    def get(self, key: Hashable) -> V:
        """The entry of ``key``, built (evicting the least recently used one) on a miss."""
        return self._lru.get(key, lambda: self._build(key))


_STREAMS: dict[int, wp.Stream] = {}


def torch_stream(device: Any) -> wp.Stream | None:
    """Warp's handle of torch's *current* stream on ``device`` (None on the CPU).

    Launching Warp work there orders it after the torch work queued before it and before
    the torch work queued after, with no host synchronisation, and keeps it on the stream
    that a CUDA graph capture records. Looked up at each launch (a capture switches
    torch's current stream), cached per stream handle.

    Args:
        device: A torch device (or its name).
    """
    import torch

    dev = torch.device(device)
    if dev.type != "cuda":
        return None
    current = torch.cuda.current_stream(dev)
    stream = _STREAMS.get(current.cuda_stream)
    if stream is None:
        stream = _STREAMS[current.cuda_stream] = wp.stream_from_torch(current)
    return stream


def check_device(device: str) -> str:
    """Validate a device name (``"cpu"``, ``"cuda"``, ``"cuda:N"``) and return Warp's name.

    Raises:
        ValueError: If the name is malformed or CUDA is asked for but not available.
    """
    if not isinstance(device, str) or not (
        device == "cpu" or device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit())
    ):
        raise ValueError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise ValueError(f"device {device!r} requested but no CUDA device is available to Warp")
    return str(wp.get_device(device))


def array_kind(x: Any) -> str:
    """``"warp"``, ``"torch"`` or ``"numpy"`` (anything else is converted by numpy)."""
    if isinstance(x, wp.array):
        return "warp"
    if type(x).__module__.startswith("torch"):
        return "torch"
    return "numpy"


#: Warp views of torch's CUDA streams, by (device index, stream handle): built once each.
_TORCH_STREAMS: dict[tuple[int, int], wp.Stream] = {}
#: Torch streams kept before the map starts over (a program uses a handful).
_MAX_TORCH_STREAMS = 16


def launch_stream(x: Any) -> wp.Stream | None:
    """The stream for a launch on ``x``'s data: torch's current one for a CUDA tensor.

    Warp work on a torch tensor then runs in order with the torch work around it (no
    device-wide sync); for anything else, None (Warp's own stream; nothing on the CPU).
    """
    if array_kind(x) != "torch" or x.device.type != "cuda":
        return None
    import torch

    ts = torch.cuda.current_stream(x.device)
    key = (ts.device_index, ts.cuda_stream)
    stream = _TORCH_STREAMS.get(key)
    if stream is None:
        if len(_TORCH_STREAMS) >= _MAX_TORCH_STREAMS:
            _TORCH_STREAMS.clear()
        stream = _TORCH_STREAMS[key] = wp.stream_from_torch(ts)
    return stream


def wrap(
    x: Any, dtype: Any, shape: tuple[int, ...], device: str, name: str, staging: wp.array | None
) -> wp.array:
    """View ``x`` as a Warp array of ``dtype`` on ``device``, copying only numpy-to-CUDA.

    Args:
        x: numpy array, torch tensor or Warp array of the scalar layout of ``dtype``
            (e.g. ``(B, N, 3)`` float32 for ``wp.vec3`` of shape ``(B, N)``).
        dtype: Warp dtype of the result.
        shape: Expected Warp shape of the result.
        device: Warp device name.
        name: Argument name for error messages.
        staging: Preallocated device array of ``shape`` that receives a host numpy ``x``
            when ``device`` is a GPU (unused on the CPU).

    Raises:
        ValueError: On device, dtype or shape mismatch.
    """
    kind = array_kind(x)
    if kind == "warp":
        if str(x.device) != device:
            raise ValueError(f"{name} is on {x.device}, expected {device}")
        arr = x
    elif kind == "torch":
        try:
            arr = wp.from_torch(x.contiguous(), dtype=dtype)
        except (RuntimeError, TypeError, ValueError) as err:
            raise ValueError(
                f"{name}: torch tensor {x.dtype} {tuple(x.shape)} does not fit {dtype}: {err}"
            ) from err
        if str(arr.device) != device:
            raise ValueError(f"{name} is on {arr.device}, expected {device}")
    else:
        scalar = wp.dtype_to_numpy(getattr(dtype, "_wp_scalar_type_", dtype))
        host = np.ascontiguousarray(x, dtype=scalar)
        try:
            arr = wp.array(host, dtype=dtype, device="cpu", copy=False)
        except (RuntimeError, TypeError, ValueError) as err:
            raise ValueError(
                f"{name}: array of shape {host.shape} does not fit {dtype}: {err}"
            ) from err
        if device != "cpu" and tuple(arr.shape) == tuple(shape):
            wp.copy(staging, arr)
            arr = staging
    if arr.dtype != dtype or tuple(arr.shape) != tuple(shape):
        raise ValueError(
            f"{name} has Warp shape {tuple(arr.shape)} and dtype {arr.dtype}, "
            f"expected {tuple(shape)} and {dtype}"
        )
    return arr


def export(arr: wp.array, kind: str, cache: dict[tuple[int, str], Any]) -> Any:
    """Return ``arr`` in the caller's array kind, caching zero-copy views by buffer id."""
    if kind == "warp":
        return arr
    key = (id(arr), kind)
    if kind == "torch":
        view = cache.get(key)
        if view is None:
            view = cache[key] = wp.to_torch(arr)
        return view
    if arr.device.is_cpu:
        view = cache.get(key)
        if view is None:
            view = cache[key] = arr.numpy()
        return view
    return arr.numpy()


def mask_as_uint8(mask: Any) -> Any:
    """Reinterpret a bool mask as uint8 without copying (numpy, torch or Warp)."""
    kind = array_kind(mask)
    if kind == "warp":
        return mask.view(wp.uint8) if mask.dtype == wp.bool else mask
    if kind == "torch":
        import torch

        return mask.view(torch.uint8) if mask.dtype == torch.bool else mask
    m = np.asarray(mask)
    return m.view(np.uint8) if m.dtype == np.bool_ else m


def batch_shape(points: Any) -> tuple[str, int, int]:
    """``(kind, B, N)`` of a batch of clouds: ``(B, N, 3)`` floats or ``(B, N)`` ``wp.vec3``.

    Raises:
        ValueError: On any other shape.
    """
    kind = array_kind(points)
    shape = tuple(points.shape)
    if kind != "warp" and (len(shape) != 3 or shape[2] != 3):
        raise ValueError(f"points_b must have shape (B, N, 3), got {shape}")
    if kind == "warp" and len(shape) != 2:
        raise ValueError(f"points_b must be a (B, N) array of wp.vec3, got shape {shape}")
    return kind, shape[0], shape[1]


def cpu_replay(launch: wp.Launch) -> Callable[[], None]:
    """A zero-argument function that replays a recorded CPU ``launch`` with less overhead.

    ``Launch.launch`` re-packs the kernel's argument struct from its parameters on every
    call (~10 us for two dozen arguments, several times that with cold caches, as
    between two steps of a simulation); the returned function packs it once and calls
    the compiled kernel directly. The arrays stay bound by address, so their contents
    may change between calls, not their identity. This uses Warp internals (the
    launch's ``hooks``/``params`` and the kernel's ``_invoke_cache``); where they are
    missing (another Warp version) it returns ``launch.launch`` itself.
    """
    try:
        if not launch.device.is_cpu or launch.adjoint or launch.block_dim > 1:
            return launch.launch
        params = launch.params
        launch.launch()  # fills the kernel's struct-type cache for these argument types
        struct_type, fields = launch.kernel._invoke_cache[
            (tuple(type(p) for p in params[1:]), False)
        ]
        args = struct_type()
        for (name, _), value in zip(fields, params[1:], strict=True):
            setattr(args, name, value)
        forward, bounds, packed = launch.hooks.forward, ctypes.byref(params[0]), ctypes.byref(args)
    except (AttributeError, KeyError, TypeError, ValueError):
        return launch.launch

    def replay() -> None:
        forward(bounds, packed)

    replay.keepalive = (params, args)  # type: ignore[attr-defined]
    return replay
