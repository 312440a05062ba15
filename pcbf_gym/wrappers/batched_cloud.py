"""Where a vector-env wrapper finds the ``B`` body-frame clouds of the latest step.

The batched form of :mod:`pcbf_gym.wrappers.cloud_source`'s protocol:

- ``"obs"``: ``obs[key]`` ``(B, N, 3)`` with ``obs[mask_key]`` ``(B, N)`` validity
  (pcbf_gym's ``observation.mode="cloud"``);
- ``"info"``: ``info[key]`` ``(B, R, 3)`` padded clouds with ``info[key + "_mask"]``
  ``(B, R)`` (``Go2NavVecEnv``), or, without that mask, ``B`` clouds of any sizes (a
  Gymnasium vector env of single envs: an object array of ``(K_i, 3)`` clouds), padded
  here.

Arrays keep their kind (numpy or torch, on their device) until the caller copies them
to the host (:func:`pcbf_gym.utils.arrays.host_array`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pcbf_gym.sensors.point_cloud import as_points

__all__ = ["pad_clouds", "read_batched_cloud"]

SOURCES = ("obs", "info")


def pad_clouds(clouds: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(B, Kmax, 3)`` float32 points and ``(B, Kmax)`` mask from ``B`` variable-size clouds."""
    arrays = [as_points(c) for c in clouds]
    k = max(1, *(len(a) for a in arrays))
    pts = np.zeros((len(arrays), k, 3), np.float32)
    mask = np.zeros((len(arrays), k), bool)
    for i, a in enumerate(arrays):
        pts[i, : len(a)] = a
        mask[i, : len(a)] = True
    return pts, mask


def read_batched_cloud(
    source: str, key: str, mask_key: str, obs: Any, info: dict[str, Any]
) -> tuple[Any, Any]:
    """``(points (B, N, 3), mask (B, N))`` of this step, in the env's array kind.

    Args:
        source: ``"obs"`` or ``"info"`` (module docstring).
        key: Key of the points.
        mask_key: Key of the mask in the observation (``source="obs"``).
        obs: The batched observation.
        info: The batched info.

    Raises:
        KeyError: If a key the source needs is missing (the message names it).
    """
    if source == "obs":
        if not isinstance(obs, dict) or key not in obs or mask_key not in obs:
            raise KeyError(f"observation has no {key!r} and {mask_key!r} entries")
        return obs[key], obs[mask_key]
    if key not in info:
        raise KeyError(f"info has no {key!r} point clouds")
    padded_mask = info.get(f"{key}_mask")
    if padded_mask is not None:
        return info[key], padded_mask
    return pad_clouds(info[key])
