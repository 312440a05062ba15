"""A device-batched step recorded once as a CUDA graph and replayed.

A step of ``Go2NavVecEnv(rng="device")`` under its Warp filter and Mariner is a few
hundred small kernels (torch's and Warp's); at a few thousand envs launching them costs
the host more time than the GPU needs to run them. :class:`CapturedStep` records the
whole step once with ``torch.cuda.graph`` (Warp's launches go on torch's current stream,
:func:`~pcbf_gym.cbf.warp_interop.torch_stream`, so the capture records them too) and
replays it: one launch per step.

What capture needs, and the device path provides: no host round trip inside the step
(:func:`~pcbf_gym.utils.host_sync.forbid_host_sync`), no Python branch on data, and state
updated in place (a tensor rebound inside the step would be read at its recorded
address forever after). The replayed step writes its results into the tensors the
capture produced: the observations, rewards, flags and info returned by :meth:`step` are
the same objects every step, overwritten by the next replay (clone what you keep).

Only a CUDA device can capture; the legged body's MuJoCo Warp graph is not nested into
it (capture the kinematic body).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch

from pcbf_gym.utils.checks import integer, require

__all__ = ["CapturedStep"]


class CapturedStep:
    """``env.step`` as a replayed CUDA graph (module docstring).

    Args:
        env: A vector env whose step is device-resident (e.g. ``Go2NavVecEnv(rng=
            "device")`` under ``MarinerSubgoalVec``/``VesselSafetyFilterVec`` with
            ``backend="warp"``), already reset, on a CUDA device.
        actions: ``(N, A)`` example actions on that device: the dtype and shape every
            :meth:`step` takes.
        warmup: Eager steps before the capture (kernels load and buffers are allocated
            there, not in the graph); they advance the envs.

    Raises:
        ValueError: On a CPU tensor, a bad ``warmup``, or a step that cannot be captured
            (the error names what broke the capture).
    """

    def __init__(self, env: gym.vector.VectorEnv, actions: torch.Tensor, warmup: int = 3) -> None:
        require(isinstance(actions, torch.Tensor) and actions.is_cuda, "actions",
                type(actions).__name__, "a CUDA tensor")  # fmt: skip
        integer("warmup", warmup, minimum=1)
        self.env = env
        self.actions = actions.clone()
        side = torch.cuda.Stream(device=actions.device)
        side.wait_stream(torch.cuda.current_stream(actions.device))
        with torch.cuda.stream(side):
            for _ in range(warmup):
                env.step(self.actions)
        torch.cuda.current_stream(actions.device).wait_stream(side)
        self.graph = torch.cuda.CUDAGraph()
        try:
            with torch.cuda.graph(self.graph):
                self._out = env.step(self.actions)
        except RuntimeError as err:
            raise ValueError(f"the step cannot be captured as a CUDA graph: {err}") from err

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Copy ``actions`` into the graph's input and replay one step.

        Returns:
            The captured step's outputs (the same tensors every call).
        """
        self.actions.copy_(actions)
        self.graph.replay()
        return self._out
