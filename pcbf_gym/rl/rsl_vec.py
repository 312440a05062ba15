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
    >>> venv = RslVecEnv(envs)  # doctest: +SKIP
    >>> runner = OnPolicyRunner(venv, train_cfg, log_dir="runs/x")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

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


def _batch_value(info: Mapping[str, Any], key: str, done: np.ndarray) -> np.ndarray:
    """``(N,)`` host values of the step just taken: ``final_info``'s for the envs that ended."""
    value = host_array(info[key])
    final = info.get("final_info")
    if final is None or not done.any():
        return value
    return np.where(done, host_array(final[key]), value)


class _EpisodeTally:
    """Per-env episode sums of the safety quantities, and the totals of the run."""

    def __init__(self, n: int, window: int) -> None:
        self.contact = np.zeros(n, np.int64)
        self.intervened = np.zeros(n, np.int64)
        self.length = np.zeros(n, np.int64)
        self.episodes = self.successes = self.collided = 0
        self.contact_steps = self.interventions = self.steps = 0
        self.recent: deque[bool] = deque(maxlen=window)

    def add(self, collision: np.ndarray, intervened: np.ndarray | None) -> None:
        self.contact += collision
        self.length += 1
        self.steps += collision.size
        self.contact_steps += int(collision.sum())
        if intervened is not None:
            self.intervened += intervened
            self.interventions += int(intervened.sum())

    def close(self, ids: np.ndarray, success: np.ndarray, filtered: bool) -> dict[str, np.ndarray]:
        """End the episodes of envs ``ids``; their per-episode values for ``extras["log"]``."""
        log = {
            "/episode/success": success[ids].astype(np.float32),
            "/episode/collision": (self.contact[ids] > 0).astype(np.float32),
            "/episode/contact_steps": self.contact[ids].astype(np.float32),
        }
        if filtered:
            log["/episode/intervention_rate"] = (self.intervened[ids] / self.length[ids]).astype(
                np.float32
            )
        self.episodes += ids.size
        self.successes += int(success[ids].sum())
        self.collided += int((self.contact[ids] > 0).sum())
        self.recent.extend(bool(s) for s in success[ids])
        self.contact[ids] = self.intervened[ids] = self.length[ids] = 0
        return log


class RslVecEnv(VecEnv):
    """rsl_rl ``VecEnv`` view of a ``SAME_STEP`` Gymnasium vector env with Dict observations.

    ``step`` clips the actor's actions into the env's action box (the learner's
    normalised ``[-1, 1]`` where the stack rescales them to physical units outside the
    filter, as :func:`agents.sb3.make_batched_vec_env` does) and returns:

    - ``obs``: ``TensorDict({"policy": (N, D) float32})`` on :attr:`device`
      (:class:`ObservationLayout` order); for the envs that ended, the new episode's
      first observation, the last one being ``extras["final_obs"]`` (same group);
    - ``rewards`` ``(N,)`` float32; ``dones`` ``(N,)`` long (terminated or truncated);
    - ``extras["time_outs"]`` ``(N,)`` bool: truncated and not terminated (rsl_rl
      bootstraps the value there);
    - ``extras["log"]``, on steps where episodes ended: per ended episode
      ``/episode/success``, ``/episode/collision`` (any contact),
      ``/episode/contact_steps`` and, when the env reports ``info["safety"]``,
      ``/episode/intervention_rate`` (filtered steps the QP changed / steps); rsl_rl
      logs their means per iteration (console and TensorBoard).

    :meth:`summary` gives the run's totals (episodes, successes, contacts,
    interventions and the success rate of the last ``window`` episodes).

    Args:
        env: A ``gym.vector.VectorEnv`` with ``metadata["autoreset_mode"]`` ``SAME_STEP``,
            a ``Dict`` observation of Box entries and a bounded ``(A,)`` Box action.
        seed: Seed of the first reset (env ``i`` gets ``seed + i``); None: fresh entropy.
        window: Episodes the final success rate of :meth:`summary` averages.

    Raises:
        ValueError: If the env does not autoreset in the same step, or ``window < 1``.
        TypeError: If the spaces are not as above.
    """

    def __init__(
        self, env: gym.vector.VectorEnv, seed: int | None = None, window: int = 100
    ) -> None:
        require_same_step(env, "rsl_rl's VecEnv")
        integer("window", window, minimum=1)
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
        self._tally = _EpisodeTally(self.num_envs, window)
        obs, _ = env.reset(seed=seed)
        self._obs = self._group(obs)

    def _group(self, obs: Mapping[str, Any]) -> TensorDict:
        flat = self.layout.flatten(obs, self.device)
        return TensorDict({POLICY_GROUP: flat}, batch_size=[self.num_envs], device=self.device)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """``(N,)`` long: steps taken in each env's current episode."""
        base = self.env.unwrapped
        steps = np.rint(np.asarray(base.sim_time) / base.dt).astype(np.int64)
        return torch.as_tensor(steps, device=self.device)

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
            ValueError: If ``actions`` is not ``(N, A)`` or holds non-finite values.
        """
        a = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
        require(
            tuple(a.shape) == (self.num_envs, self.num_actions),
            "actions.shape",
            tuple(a.shape),
            f"({self.num_envs}, {self.num_actions})",
        )
        require(bool(torch.isfinite(a).all()), "actions", "non-finite values", "finite values")
        a = torch.clamp(a, self._low, self._high)
        obs, reward, terminated, truncated, info = self.env.step(host_array(a))
        term, trunc = host_array(terminated, bool), host_array(truncated, bool)
        done = term | trunc
        safety = info.get("safety")
        intervened = None if safety is None else host_array(safety["intervened"], bool)
        self._tally.add(_batch_value(info, "collision", done).astype(bool), intervened)
        extras: dict[str, Any] = {
            "time_outs": torch.as_tensor(trunc & ~term, device=self.device),
        }
        ended = np.flatnonzero(done)
        if ended.size:
            success = _batch_value(info, "success", done).astype(bool)
            log = self._tally.close(ended, success, safety is not None)
            extras["log"] = {k: torch.as_tensor(v, device=self.device) for k, v in log.items()}
            extras["final_obs"] = self._group(info["final_obs"])
        self._obs = self._group(obs)
        rewards = torch.as_tensor(host_array(reward, np.float32), device=self.device)
        dones = torch.as_tensor(done, dtype=torch.long, device=self.device)
        return self._obs, rewards, dones, extras

    def summary(self) -> dict[str, Any]:
        """The run so far: env steps, episodes, successes, contacts and interventions.

        Returns:
            ``steps``, ``episodes``, ``successes``, ``collision_episodes`` (episodes with
            contact), ``contact_steps``, ``interventions`` (filtered steps the QP
            changed), ``final_success_rate`` (the last ``window`` episodes; None
            before the first episode ends) and ``final_window`` (how many that was).
        """
        t = self._tally
        recent = list(t.recent)
        return {
            "steps": t.steps,
            "episodes": t.episodes,
            "successes": t.successes,
            "collision_episodes": t.collided,
            "contact_steps": t.contact_steps,
            "interventions": t.interventions,
            "final_success_rate": float(np.mean(recent)) if recent else None,
            "final_window": len(recent),
        }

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
