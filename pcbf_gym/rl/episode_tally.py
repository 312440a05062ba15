"""Per-env episode tallies of a batched env, kept on its device: no host sync per step.

:class:`EpisodeTally` adds one batched step at a time (``(N,)`` bool tensors: contact,
success, done, filter intervention) to per-env episode sums, closes the episodes that
ended with masks (never with the ids of the ended envs, whose count only the host could
know), and keeps three things, all device tensors:

- the run's totals (episodes, successes, episodes with contact, contact steps,
  interventions, non-finite actions), read by :meth:`EpisodeTally.summary`;
- the sums over the episodes that ended since the last :meth:`EpisodeTally.log`, which
  turns them into episode means (0-d tensors) and starts a new window;
- a ring of the last ``window`` episodes' successes (episodes of one step in env order),
  for the final success rate.

Only :meth:`EpisodeTally.summary` reads values on the host.
"""

from __future__ import annotations

from typing import Any

import torch

from pcbf_gym.utils.checks import integer

__all__ = ["LOG_KEYS", "EpisodeTally"]

LOG_KEYS = (
    "/episode/success",
    "/episode/collision",
    "/episode/contact_steps",
    "/episode/intervention_rate",
)
"""The episode means of :meth:`EpisodeTally.log` (the last one only with a filter)."""


class EpisodeTally:
    """Episode sums of N envs on ``device`` (see the module docstring).

    Args:
        n: Number of envs.
        window: Episodes of the final success rate.
        device: Where every tally lives.

    Raises:
        ValueError: If ``n`` or ``window`` is not an integer >= 1.
    """

    def __init__(self, n: int, window: int, device: torch.device | str) -> None:
        self.num_envs = integer("n", n, minimum=1)
        self.window = integer("window", window, minimum=1)
        # as tensors name it ("cuda" -> "cuda:0"), for the device checks of add()
        self.device = torch.zeros(0, device=device).device
        self.filtered = False
        """Whether a step reported interventions (then :meth:`log` has the intervention rate)."""
        self.steps = 0
        """Env steps added (N per step; a host count, known without the data)."""

        def zeros(size: int | tuple[()] = (), dtype: torch.dtype = torch.int64) -> torch.Tensor:
            return torch.zeros(size, dtype=dtype, device=self.device)

        # per env, the episode so far
        self._contact, self._intervened, self._length = zeros(n), zeros(n), zeros(n)
        # the run: episodes, successes, collided, contact steps, interventions, non-finite
        self._totals = zeros(6)
        # since the last log: episodes, then the sums of the LOG_KEYS' per-episode values
        self._since = zeros(1 + len(LOG_KEYS), torch.float64)
        # the last `window` successes; slot `window` takes the writes of envs that did not end
        self._ring = zeros(self.window + 1, torch.bool)
        self._ring_head = zeros()  # episodes written so far
        self._zero = zeros()  # a step's count without a filter (never written)

    def add(
        self,
        contact: torch.Tensor,
        success: torch.Tensor,
        done: torch.Tensor,
        intervened: torch.Tensor | None = None,
        nonfinite: torch.Tensor | None = None,
    ) -> None:
        """Add one step of every env and close the episodes that ended with it.

        Args:
            contact: ``(N,)`` bool, the step's collision (the ended step's for ended envs).
            success: ``(N,)`` bool, reached the goal on this step.
            done: ``(N,)`` bool, the episode ended on this step (terminated or truncated).
            intervened: ``(N,)`` bool, the filter changed the command; None: no filter.
            nonfinite: ``(N,)`` bool, the policy's action was not finite; None: all finite.

        Raises:
            ValueError: If a tensor is not ``(N,)`` on the tally's device.
        """
        flags = {"contact": contact, "success": success, "done": done,
                 "intervened": intervened, "nonfinite": nonfinite}  # fmt: skip
        for name, t in flags.items():
            ok = t is None or (t.shape == (self.num_envs,) and t.dtype == torch.bool
                               and t.device == self.device)  # fmt: skip
            if not ok:
                raise ValueError(
                    f"{name} must be a ({self.num_envs},) bool tensor on {self.device}, got "
                    f"{tuple(t.shape)} {t.dtype} on {t.device}"
                )
        self.steps += self.num_envs
        self._contact += contact
        self._length += 1
        if intervened is not None:
            self.filtered = True
            self._intervened += intervened
        counts = (contact.sum(), self._zero if intervened is None else intervened.sum(),
                  self._zero if nonfinite is None else nonfinite.sum())  # fmt: skip
        self._close(success & done, done, torch.stack(counts))

    def _close(self, won: torch.Tensor, done: torch.Tensor, counts: torch.Tensor) -> None:
        """Fold the ended episodes into the totals, the log window and the ring; restart them."""
        collided = done & (self._contact > 0)
        ended = done.sum()
        self._totals += torch.cat((torch.stack((ended, won.sum(), collided.sum())), counts))
        rate = self._intervened / self._length  # >= 1 step in every episode
        per_episode = torch.stack((won.double(), collided.double(), self._contact.double(), rate))
        sums = torch.where(done, per_episode, 0.0).sum(dim=1)
        self._since += torch.cat((ended.double()[None], sums))
        self._remember(won, done, ended)
        for tally in (self._contact, self._intervened, self._length):
            tally.masked_fill_(done, 0)

    def _remember(self, won: torch.Tensor, done: torch.Tensor, ended: torch.Tensor) -> None:
        """Write the ended episodes' successes into the ring, in env order.

        Of more than ``window`` episodes ending together only the last ``window`` are
        written (each slot once); the others write the spare slot.
        """
        rank = torch.cumsum(done, 0) - 1  # the episode's place among this step's
        keep = done & (rank >= ended - self.window)
        slot = torch.where(keep, (self._ring_head + rank) % self.window, self.window)
        self._ring.scatter_(0, slot, won)
        self._ring_head += ended

    def log(self) -> dict[str, torch.Tensor]:
        """Episode means since the last call, as 0-d float32 tensors; starts a new window.

        ``/episode/success`` (reached the goal), ``/episode/collision`` (any contact),
        ``/episode/contact_steps`` and, once a filter reported, ``/episode/intervention_rate``
        (filtered steps the filter changed / steps): each the mean over the episodes that
        ended in the window; NaN when none did. No host sync.
        """
        means = (self._since[1:] / self._since[0]).to(torch.float32)
        keys = LOG_KEYS if self.filtered else LOG_KEYS[:-1]
        out = {k: means[i].clone() for i, k in enumerate(keys)}
        self._since.zero_()
        return out

    def summary(self) -> dict[str, Any]:
        """The run so far (reads the device once).

        Returns:
            ``steps``, ``episodes``, ``successes``, ``collision_episodes`` (episodes with
            contact), ``contact_steps``, ``interventions`` (filtered steps the filter
            changed), ``nonfinite_actions`` (env steps whose action was not finite),
            ``final_success_rate`` (the last ``window`` episodes; None before the
            first episode ends) and ``final_window`` (how many that was).
        """
        totals = self._totals.tolist()
        head = int(self._ring_head)
        recent = self._ring[: min(head, self.window)]
        keys = ("episodes", "successes", "collision_episodes", "contact_steps",
                "interventions", "nonfinite_actions")  # fmt: skip
        return {
            "steps": self.steps,
            **dict(zip(keys, (int(v) for v in totals), strict=True)),
            "final_success_rate": float(recent.double().mean()) if head else None,
            "final_window": min(head, self.window),
        }
