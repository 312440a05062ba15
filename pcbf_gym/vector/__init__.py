"""Device-batched environments: N worlds stepped in one call (Warp kernels, torch state).

:class:`~pcbf_gym.vector.go2_nav_vec.Go2NavVecEnv` is the ``vector_entry_point`` of the
Go2Nav ids: ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``.
"""

from __future__ import annotations

from pcbf_gym.vector.go2_nav_vec import Go2NavVecEnv

__all__ = ["Go2NavVecEnv"]
