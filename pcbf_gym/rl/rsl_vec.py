"""rsl_rl on the batched env: a ``VecEnv`` adapter and the single-env view of its policy.

`rsl_rl <https://github.com/leggedrobotics/rsl_rl>`_ (6.1) trains PPO on batched torch
environments through its own ``rsl_rl.env.VecEnv`` interface: ``get_observations()``
and ``step(actions) -> (obs, rewards, dones, extras)`` with observations as a
``TensorDict`` of groups, resets within the step that ended an episode, and
``extras["time_outs"]``, ``extras["final_obs"]`` and ``extras["log"]``.

- :class:`ObservationLayout`: a Gymnasium ``Dict`` observation as one flat float32
  vector, in a fixed order: the keys sorted by name (for Go2Nav: ``goal`` (2),
  ``last_action`` (3), then ``sectors`` (K) or ``ranges`` (R), or ``mask`` (R) and
  ``points`` (R x 3, row-major)), each entry flattened row-major, booleans as 0/1.
  The same function serves the batch and the single env.
- :class:`RslVecEnv`: a Gymnasium vector env with ``SAME_STEP`` autoreset (e.g.
  :class:`~pcbf_gym.vector.Go2NavVecEnv` under its filter and learner wrappers) as an
  rsl_rl ``VecEnv``; one observation group, ``policy`` ``(N, D)``.
- :class:`RslPolicy`: an exported rsl_rl actor acting on one env's dict observation,
  through the same layout (with SB3's ``predict`` signature).

This module needs rsl_rl and TensorDict (the ``rsl-rl`` extra:
``pip install 'pcbf-gym[rsl-rl]'``).

Example:
    >>> venv = RslVecEnv(envs, steps_per_log=train_cfg["num_steps_per_env"])  # doctest: +SKIP
    >>> runner = OnPolicyRunner(venv, train_cfg, log_dir="runs/x")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from pcbf_gym.rl.episode_tally import EpisodeTally
from pcbf_gym.rl.sb3_vec import require_same_step
from pcbf_gym.utils.arrays import host_array
from pcbf_gym.utils.checks import integer, require
from pcbf_gym.utils.optional import missing_extra

try:
    from rsl_rl.env import VecEnv
    from tensordict import TensorDict
except ImportError as err:
    raise missing_extra(err, extra="rsl-rl", user="pcbf_gym.rl.rsl_vec") from err

__all__ = ["POLICY_GROUP", "ObservationLayout", "RslPolicy", "RslVecEnv"]

POLICY_GROUP = "policy"
"""The one observation group of :class:`RslVecEnv` (``obs_groups`` maps actor and critic to it)."""


class ObservationLayout:
    """A ``Dict`` observation as one flat float32 vector (keys sorted by name).

    Args:
        shapes: ``{key: shape}`` of the entries (e.g. a ``Dict`` space's ``.spaces``
            mapped to their shapes); :meth:`from_space` builds it from the space.

    Raises:
        ValueError: If ``shapes`` is empty or a shape is not a tuple of integers >= 1.
    """

    def __init__(self, shapes: Mapping[str, Sequence[int]]) -> None:
        require(
            isinstance(shapes, Mapping) and len(shapes) > 0,
            "shapes",
            shapes,
            "a non-empty {key: shape} mapping",
        )
        self.shapes: dict[str, tuple[int, ...]] = {}
        for key in sorted(shapes):
            shape = tuple(shapes[key])
            for d in shape:
                integer(f"shapes[{key!r}]", d, minimum=1)
            self.shapes[key] = shape
        self.sizes = {k: int(np.prod(s)) for k, s in self.shapes.items()}
        self.dim = sum(self.sizes.values())

    @classmethod
    def from_space(cls, space: gym.Space) -> ObservationLayout:
        """The layout of a ``Dict`` of ``Box``/``MultiBinary`` entries (a single env's space).

        Raises:
            TypeError: If ``space`` is not such a ``Dict``.
        """
        boxes = (gym.spaces.Box, gym.spaces.MultiBinary)
        if not isinstance(space, gym.spaces.Dict) or not all(
            isinstance(s, boxes) for s in space.spaces.values()
        ):
            raise TypeError(f"the observation must be a Dict of Box entries, got {space}")
        return cls({k: s.shape for k, s in space.spaces.items()})

    @property
    def keys(self) -> tuple[str, ...]:
        """The entries in the order of the flat vector."""
        return tuple(self.shapes)

    def flatten(self, obs: Mapping[str, Any], device: torch.device | str = "cpu") -> torch.Tensor:
        """``(N, D)`` float32 on ``device`` from a batch of ``N`` observations.

        Args:
            obs: ``{key: (N, *shape)}`` numpy arrays or torch tensors (any device).
            device: Where the result lives.

        Raises:
            ValueError: If a key is missing or an entry's shape is not ``(N, *shape)``.
        """
        missing = sorted(set(self.shapes) - set(obs))
        require(
            not missing, "obs", sorted(obs), f"the keys {list(self.shapes)} (missing {missing})"
        )
        parts = [torch.as_tensor(obs[k], device=device) for k in self.shapes]
        n = parts[0].shape[0] if parts[0].ndim else 0
        for key, part in zip(self.shapes, parts, strict=True):
            want = (n, *self.shapes[key])
            require(tuple(part.shape) == want, f"obs[{key!r}].shape", tuple(part.shape), str(want))
        return torch.cat([p.reshape(n, -1).to(torch.float32) for p in parts], dim=1)

    def flatten_one(
        self, obs: Mapping[str, Any], device: torch.device | str = "cpu"
    ) -> torch.Tensor:
        """``(1, D)`` float32: one env's observation (no batch axis) as a batch of one."""
        require(isinstance(obs, Mapping), "obs", type(obs).__name__, "an observation dict")
        return self.flatten({k: np.asarray(host_array(v))[None] for k, v in obs.items()}, device)

    def to_dict(self) -> dict[str, list[int]]:
        """``{key: shape}`` as plain lists (what :class:`RslPolicy` saves beside the actor)."""
        return {k: list(s) for k, s in self.shapes.items()}


def _bool(x: Any, device: torch.device) -> torch.Tensor:
    """``x`` as a bool tensor on ``device`` (no copy for a bool tensor already there)."""
    return torch.as_tensor(x, device=device).to(torch.bool)


class RslVecEnv(VecEnv):
    """rsl_rl ``VecEnv`` view of a ``SAME_STEP`` Gymnasium vector env with Dict observations.

    ``step`` clips the actor's actions into the env's action box (the learner's
    normalised ``[-1, 1]`` where the stack rescales them to physical units outside the
    filter, as :func:`agents.rsl.make_rsl_vec_env` does) and returns:

    - ``obs``: ``TensorDict({"policy": (N, D) float32})`` on :attr:`device`
      (:class:`ObservationLayout` order); for the envs that ended, the new episode's
      first observation, the last one being ``extras["final_obs"]`` (same group; every
      step, rows of envs that did not end are their current observation; left out when
      a wrapper leaves entries out of ``info["final_obs"]``, as ``MarinerSubgoalVec``
      its subgoal: rsl_rl's PPO does not read it, its SAC does);
    - ``rewards`` ``(N,)`` float32; ``dones`` ``(N,)`` long (terminated or truncated);
    - ``extras["time_outs"]`` ``(N,)`` bool: truncated and not terminated (rsl_rl
      bootstraps the value there);
    - ``extras["log"]``, every ``steps_per_log``-th step (set it to the runner's
      ``num_steps_per_env``: then once per iteration, on its last step): the means
      over the episodes that ended since the previous emission, as 0-d tensors
      (:meth:`~pcbf_gym.rl.episode_tally.EpisodeTally.log`: ``/episode/success``,
      ``/episode/collision`` (any contact), ``/episode/contact_steps`` and, when the
      env reports ``info["safety"]``, ``/episode/intervention_rate``; NaN where no
      episode ended). rsl_rl's logger averages an iteration's ``extras["log"]``
      values, so it logs exactly the iteration's episode means, without reading the
      device per step.

    With a device-batched env (torch tensors in ``obs``, ``info`` and the rewards, e.g.
    :class:`~pcbf_gym.vector.Go2NavVecEnv` with ``rng="device"``) no step reads the
    device on the host: tallies, masks and the log stay on the device. Actions that
    are not finite are counted (:meth:`summary`'s ``nonfinite_actions``) and passed on
    (a device env stops those envs and flags them; a host env raises).
    :meth:`summary` gives the run's totals.

    Args:
        env: A ``gym.vector.VectorEnv`` with ``metadata["autoreset_mode"]`` ``SAME_STEP``,
            a ``Dict`` observation of Box entries and a bounded ``(A,)`` Box action.
        seed: Seed of the first reset (env ``i`` gets ``seed + i``); None: fresh entropy.
        window: Episodes the final success rate of :meth:`summary` averages.
        steps_per_log: Steps between two ``extras["log"]`` (the runner's
            ``num_steps_per_env``).

    Raises:
        ValueError: If the env does not autoreset in the same step, or ``window`` or
            ``steps_per_log`` is < 1.
        TypeError: If the spaces are not as above.
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        seed: int | None = None,
        window: int = 100,
        *,
        steps_per_log: int,
    ) -> None:
        require_same_step(env, "rsl_rl's VecEnv")
        integer("window", window, minimum=1)
        self.steps_per_log = integer("steps_per_log", steps_per_log, minimum=1)
        box = env.single_action_space
        if not isinstance(box, gym.spaces.Box) or len(box.shape) != 1 or not box.is_bounded():
            raise TypeError(f"the single action space must be a bounded (A,) Box, got {box}")
        self.env = env
        self.layout = ObservationLayout.from_space(env.single_observation_space)
        self.num_envs = int(env.num_envs)
        self.num_actions = int(box.shape[0])
        base = env.unwrapped
        self.device = torch.device(getattr(base, "device", "cpu"))
        self.max_episode_length = int(base.config.max_episode_steps)
        self.cfg = dataclasses.asdict(base.config)
        self._low = torch.as_tensor(box.low, dtype=torch.float32, device=self.device)
        self._high = torch.as_tensor(box.high, dtype=torch.float32, device=self.device)
        self._tally = EpisodeTally(self.num_envs, window, self.device)
        self._step_count = 0
        obs, _ = env.reset(seed=seed)
        self._obs = self._group(obs)

    def _group(self, obs: Mapping[str, Any]) -> TensorDict:
        flat = self.layout.flatten(obs, self.device)
        return TensorDict({POLICY_GROUP: flat}, batch_size=[self.num_envs], device=self.device)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """``(N,)`` long: steps taken in each env's current episode (from its ``sim_time``)."""
        base = self.env.unwrapped
        elapsed = torch.as_tensor(base.sim_time, device=self.device)
        return torch.round(elapsed / base.dt).to(torch.long)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        raise ValueError(
            "the episodes' step counters belong to the wrapped env and cannot be set: "
            "call OnPolicyRunner.learn(..., init_at_random_ep_len=False)"
        )

    def get_observations(self) -> TensorDict:
        """The current observations (``policy`` ``(N, D)``), unchanged until the next step."""
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Step every env with ``(N, A)`` actions (clipped into the action box).

        Raises:
            ValueError: If ``actions`` is not ``(N, A)``.
        """
        a = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
        require(
            tuple(a.shape) == (self.num_envs, self.num_actions),
            "actions.shape",
            tuple(a.shape),
            f"({self.num_envs}, {self.num_actions})",
        )
        nonfinite = ~torch.isfinite(a).all(dim=1)
        a = torch.clamp(a, self._low, self._high)  # NaN stays NaN: the env flags it
        obs, reward, terminated, truncated, info = self.env.step(a)
        dev = self.device
        term, trunc = _bool(terminated, dev), _bool(truncated, dev)
        done = term | trunc
        # SAME_STEP: the whole batch's pre-reset info (absent when no env ended)
        final = info.get("final_info", info)

        def stepped(key: str) -> torch.Tensor:
            """The value of the step taken: the ended step's for the envs that ended."""
            return torch.where(done, _bool(final[key], dev), _bool(info[key], dev))

        safety = info.get("safety")
        intervened = None if safety is None else _bool(safety["intervened"], dev)
        self._tally.add(stepped("collision"), stepped("success"), done, intervened, nonfinite)
        extras: dict[str, Any] = {"time_outs": trunc & ~term}
        final_obs = info.get("final_obs", obs)  # absent: no env ended (a host env)
        if set(self.layout.keys) <= set(final_obs):  # not under MarinerSubgoalVec's subgoal
            extras["final_obs"] = self._group(final_obs)
        self._step_count += 1
        if self._step_count % self.steps_per_log == 0:
            extras["log"] = self._tally.log()
        self._obs = self._group(obs)
        rewards = torch.as_tensor(reward, device=dev).to(torch.float32)
        return self._obs, rewards, done.long(), extras

    def summary(self) -> dict[str, Any]:
        """The run so far (reads the device): see :meth:`EpisodeTally.summary`.

        ``steps``, ``episodes``, ``successes``, ``collision_episodes`` (episodes with
        contact), ``contact_steps``, ``interventions`` (filtered steps the QP changed),
        ``nonfinite_actions``, ``final_success_rate`` (the last ``window`` episodes;
        None before the first episode ends) and ``final_window`` (how many that was).
        """
        return self._tally.summary()

    def close(self) -> None:
        """Close the vector env."""
        self.env.close()


class RslPolicy:
    """An exported rsl_rl actor acting on one env's dict observation.

    The actor (``OnPolicyRunner.export_policy_to_jit``'s TorchScript module: observation
    normaliser, MLP, mean action) takes the :class:`ObservationLayout` vector; its
    actions are clipped into ``action_range`` (the learner's normalised box). The
    ``predict`` signature is SB3's, so an SB3-style agent can hold it.

    Args:
        actor: Maps ``(B, D)`` float32 to ``(B, A)`` actions.
        layout: The observation layout the actor was trained on.
        action_range: ``(low, high)`` of the actor's actions.

    Raises:
        ValueError: If ``action_range`` is not ``low < high``.
    """

    def __init__(
        self,
        actor: torch.nn.Module,
        layout: ObservationLayout,
        action_range: tuple[float, float] = (-1.0, 1.0),
    ) -> None:
        lo, hi = action_range
        require(float(lo) < float(hi), "action_range", action_range, "(low, high) with low < high")
        self.actor = actor.eval()
        self.layout = layout
        self.action_range = (float(lo), float(hi))
        boxes = {
            k: gym.spaces.Box(-np.inf, np.inf, s, np.float32) for k, s in layout.shapes.items()
        }
        self.observation_space = gym.spaces.Dict(boxes)

    @classmethod
    def load(
        cls, path: str, layout: ObservationLayout, action_range: tuple[float, float] = (-1.0, 1.0)
    ) -> RslPolicy:
        """Load a TorchScript actor saved by ``export_policy_to_jit`` (on the CPU)."""
        return cls(torch.jit.load(str(path), map_location="cpu"), layout, action_range)

    def __call__(self, obs: Mapping[str, Any]) -> np.ndarray:
        """``(A,)`` float32 action in ``action_range`` for one env's observation."""
        with torch.inference_mode():
            out = self.actor(self.layout.flatten_one(obs))
        return np.clip(out[0].numpy().astype(np.float32), *self.action_range)

    def predict(
        self, obs: Mapping[str, Any], deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """SB3's ``predict``: ``(action, None)``; the exported actor is deterministic.

        Raises:
            ValueError: If ``deterministic`` is False (the export holds only the mean).
        """
        require(
            deterministic is True,
            "deterministic",
            deterministic,
            "True (the exported actor gives the mean action)",
        )
        return self(obs), None
