"""PPO for :class:`~pcbf_gym.locomotion.batched.BatchedLocomotion`, in torch, on the device.

Stable-Baselines3 steps one env per process; here thousands of worlds live on one GPU,
so rollouts, advantages and updates stay on the device. The algorithm is the standard
clipped PPO with GAE, an adaptive learning rate from the KL divergence, bootstrapping
on time-outs, and a running observation normaliser; optionally (``symmetry_coef``) the
mirror loss of :mod:`~pcbf_gym.locomotion.symmetry`, which keeps the policy left-right
symmetric. Training saves a checkpoint
(:meth:`PPOTrainer.save`) that :meth:`PPOTrainer.load` resumes exactly (networks,
optimiser, normaliser, learning rate, iteration, environment step counter), so a long
run fits in commands of a few minutes each; :meth:`PPOTrainer.export` writes the small
``.npz`` that :class:`~pcbf_gym.robots.legged_policy.LocomotionPolicy` runs with numpy.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pcbf_gym.config import Config, ConfigError, NonNegative, Positive, PositiveInt, Probability
from pcbf_gym.utils.checks import (
    in_range,
    require,
)
from pcbf_gym.utils.optional import missing_extra

try:
    import torch
    from torch import nn
except ImportError as err:
    raise missing_extra(err, extra="locomotion", user=__name__) from err

__all__ = ["ActorCritic", "PPOConfig", "PPOTrainer", "RunningNorm"]


@dataclass(frozen=True)
class PPOConfig(Config):
    """PPO hyper-parameters (values usual for legged velocity tracking).

    Attributes:
        steps_per_env: Rollout length per world and iteration.
        epochs: Passes over each rollout.
        minibatches: Minibatches per pass.
        lr: Initial learning rate (adapted to keep the KL near ``desired_kl``).
        desired_kl: KL target of the adaptive learning rate.
        gamma, lam: Discount and GAE parameter.
        clip: PPO ratio clip.
        value_coef, entropy_coef: Loss weights (0.01 of entropy let the action std climb
            from 0.5 to 0.67 in 10 M steps while the policy learnt to step).
        max_grad_norm: Gradient clipping.
        hidden: Hidden layer sizes of actor and critic (ELU).
        init_std: Initial action standard deviation.
        max_std: Upper bound of the action standard deviation, enforced after every
            optimiser step and on :meth:`PPOTrainer.load`. 0.5 at the default 0.5 rad
            action scale is 0.25 rad of joint-target noise, legged_gym's starting
            exploration; unbounded, the std drifted to 0.84 and the noisy gait that
            the policy learnt to survive kept it from tracking precisely.
        symmetry_coef: Weight of the mirror loss, the mean squared difference between
            the actor's mean on mirrored observations and the mirrored mean (plus the
            same for the log std); the env must then have a ``mirror``
            (:class:`~pcbf_gym.locomotion.symmetry.Mirror`), and the normalisers also
            see the mirrored observations, so their statistics are symmetric too. 0
            turns it off; unchecked, a run learnt a lopsided gait that yawed at
            0.3 rad/s when walking straight.
    """

    steps_per_env: PositiveInt = 24
    epochs: PositiveInt = 5
    minibatches: PositiveInt = 4
    lr: Positive = 1e-3
    desired_kl: Positive = 0.01
    gamma: float = 0.99
    lam: Probability = 0.95
    clip: Positive = 0.2
    value_coef: NonNegative = 1.0
    entropy_coef: NonNegative = 0.005
    max_grad_norm: Positive = 1.0
    hidden: tuple[PositiveInt, ...] = (512, 256, 128)
    init_std: Positive = 0.5
    max_std: Positive = 0.5
    symmetry_coef: NonNegative = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(len(self.hidden) >= 1, "hidden", self.hidden, "one or more layer widths")
        require(self.init_std <= self.max_std, "init_std", self.init_std,
                f"at most max_std ({self.max_std})")  # fmt: skip
        require(in_range("gamma", self.gamma, 0.0, 1.0) > 0, "gamma", self.gamma, "in (0, 1]")


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.ELU()]
        n_in = h
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class RunningNorm(nn.Module):
    """Running mean and variance of the observations (Chan's parallel update)."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("var", torch.ones(size))
        self.register_buffer("count", torch.tensor(1e-4))

    def update(self, x: torch.Tensor) -> None:
        """Fold a ``(B, size)`` batch into the statistics."""
        b_mean, b_var, b = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta, total = b_mean - self.mean, self.count + b
        self.mean += delta * b / total
        self.var = (self.var * self.count + b_var * b + delta**2 * self.count * b / total) / total
        self.count = total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised and clipped to +-5 standard deviations."""
        return torch.clamp((x - self.mean) / torch.sqrt(self.var + 1e-8), -5.0, 5.0)


class ActorCritic(nn.Module):
    """Gaussian actor (state-independent std) and critic on normalised observations.

    The critic may read more than the actor (``n_critic_obs`` >= ``n_obs``: the
    asymmetric actor-critic of legged_gym-style training): it is used only to train,
    so it may see what the robot cannot measure, like the trunk's linear velocity.
    """

    def __init__(
        self,
        n_obs: int,
        n_act: int,
        hidden: tuple[int, ...],
        init_std: float,
        n_critic_obs: int | None = None,
    ) -> None:
        super().__init__()
        n_critic_obs = n_critic_obs or n_obs
        self.norm = RunningNorm(n_obs)
        self.critic_norm = RunningNorm(n_critic_obs)
        self.actor = _mlp(n_obs, hidden, n_act)
        self.critic = _mlp(n_critic_obs, hidden, 1)
        self.log_std = nn.Parameter(torch.full((n_act,), float(np.log(init_std))))

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """The action distribution for raw actor observations ``(B, n_obs)``."""
        return torch.distributions.Normal(self.actor(self.norm(obs)), self.log_std.exp())

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """``(B,)`` state values for raw critic observations ``(B, n_critic_obs)``."""
        return self.critic(self.critic_norm(critic_obs))[:, 0]


class PPOTrainer:
    """Clipped PPO on a batched env (see the module docstring).

    Args:
        env: An env with ``num_envs``, ``obs`` (n, k) and ``step(action, validate) -> (obs, reward,
            terminated, truncated, info)`` on torch tensors (e.g. ``BatchedLocomotion``).
            If it also has ``critic_obs`` (n, k'), the critic reads that instead; with
            ``config.symmetry_coef > 0`` it must have a ``mirror`` too.
        config: Hyper-parameters.
        seed: Seed of the network initialisation and the action sampling.
    """

    def __init__(self, env: Any, config: PPOConfig | None = None, seed: int = 0) -> None:
        self.env, self.cfg = env, config or PPOConfig()
        self.device = env.obs.device
        self.mirror = getattr(env, "mirror", None)
        self._symmetric = self.cfg.symmetry_coef > 0
        if self._symmetric and self.mirror is None:
            raise ConfigError("symmetry_coef > 0 needs an env with a `mirror` (its symmetry maps)")
        torch.manual_seed(seed)
        n_obs, n_critic = env.obs.shape[1], self._critic_obs().shape[1]
        self.ac = ActorCritic(n_obs, 12, self.cfg.hidden, self.cfg.init_std, n_critic)
        self.ac.to(self.device)
        self.opt = torch.optim.Adam(self.ac.parameters(), lr=self.cfg.lr)
        self.lr = self.cfg.lr
        self.iteration = 0
        self.env_steps = 0

    # --------------------------------------------------------------- rollouts
    def _critic_obs(self) -> torch.Tensor:
        return getattr(self.env, "critic_obs", self.env.obs)

    @torch.no_grad()
    def _rollout(self) -> dict[str, torch.Tensor]:
        t, n = self.cfg.steps_per_env, self.env.num_envs
        keys = ("obs", "cobs", "act", "logp", "val", "rew", "done")
        buf: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
        ep_rew, term_means, names = [], [], []
        for _ in range(t):
            obs, cobs = self.env.obs.clone(), self._critic_obs().clone()
            self._update_norms(obs, cobs)
            dist = self.ac.dist(obs)
            act = dist.sample()
            val = self.ac.value(cobs)
            _, rew, term, trunc, info = self.env.step(act, validate=False)
            if terms := info.get("reward_terms"):  # one reduction for all terms
                names = list(terms)
                term_means.append(torch.stack(list(terms.values())).mean(1))
            rew = rew + self.cfg.gamma * val * trunc.float()  # bootstrap at time-outs
            done = (term | trunc).float()
            for k, v in zip(
                keys, (obs, cobs, act, dist.log_prob(act).sum(-1), val, rew, done), strict=True
            ):
                buf[k].append(v)
            ep_rew.append(rew.mean())
        out = {k: torch.stack(v) for k, v in buf.items()}
        last = self.ac.value(self._critic_obs())
        adv = torch.zeros_like(out["rew"])
        gae = torch.zeros(n, device=self.device)
        for i in reversed(range(t)):
            nv = last if i == t - 1 else out["val"][i + 1]
            nonterm = 1.0 - out["done"][i]
            delta = out["rew"][i] + self.cfg.gamma * nv * nonterm - out["val"][i]
            gae = delta + self.cfg.gamma * self.cfg.lam * nonterm * gae
            adv[i] = gae
        out["ret"] = adv + out["val"]
        out["adv"] = (adv - adv.mean()) / (adv.std() + 1e-8)
        out["mean_reward"] = torch.stack(ep_rew).mean()
        means = torch.stack(term_means).mean(0) if names else []
        out["terms"] = dict(zip(names, means, strict=True))
        self.env_steps += t * n
        return out

    def _update_norms(self, obs: torch.Tensor, cobs: torch.Tensor) -> None:
        if self._symmetric:  # symmetric statistics: mirrored states are as likely
            obs = torch.cat([obs, self.mirror.obs(obs)])
            cobs = torch.cat([cobs, self.mirror.critic_obs(cobs)])
        self.ac.norm.update(obs)
        self.ac.critic_norm.update(cobs)

    def mirror_loss(self, obs: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """Mean squared asymmetry of the actor on raw observations ``obs`` (B, n_obs).

        ``mean`` (B, 12) is the actor's mean on ``obs``; the loss compares the mean on
        the mirrored observations with the mirrored ``mean``, and the log std with its
        mirror. Zero exactly when the policy is left-right symmetric on ``obs``. Needs
        an env with a ``mirror``, whatever ``symmetry_coef``.
        """
        m = self.mirror
        mirrored = self.ac.actor(self.ac.norm(m.obs(obs)))
        std_gap = self.ac.log_std - m.action.permute(self.ac.log_std)
        return ((mirrored - m.action(mean)) ** 2).mean() + (std_gap**2).mean()

    def _update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.cfg
        flat = {k: b[k].flatten(0, 1) for k in ("obs", "cobs", "act", "logp", "ret", "adv")}
        total = flat["obs"].shape[0]
        size = total // cfg.minibatches
        stats = []
        for _ in range(cfg.epochs):
            perm = torch.randperm(total, device=self.device)
            for j in range(cfg.minibatches):
                i = perm[j * size : (j + 1) * size]
                dist = self.ac.dist(flat["obs"][i])
                logp = dist.log_prob(flat["act"][i]).sum(-1)
                ratio = torch.exp(logp - flat["logp"][i])
                a = flat["adv"][i]
                pg = -torch.min(
                    ratio * a, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * a
                ).mean()
                v_loss = ((self.ac.value(flat["cobs"][i]) - flat["ret"][i]) ** 2).mean()
                ent = dist.entropy().sum(-1).mean()
                loss = pg + cfg.value_coef * v_loss - cfg.entropy_coef * ent
                sym = self.mirror_loss(flat["obs"][i], dist.mean) if self._symmetric else pg * 0
                loss = loss + cfg.symmetry_coef * sym
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.ac.parameters(), cfg.max_grad_norm)
                self.opt.step()
                self._bound_std()
                with torch.no_grad():
                    kl = (flat["logp"][i] - logp).mean().item()
                self._adapt_lr(kl)
                stats.append((pg.item(), v_loss.item(), kl, sym.item()))
        pg, vl, kl, sym = np.mean(stats, axis=0)
        out = {"policy_loss": float(pg), "value_loss": float(vl), "kl": float(kl)}
        return out | ({"symmetry_loss": float(sym)} if self._symmetric else {})

    @torch.no_grad()
    def _bound_std(self) -> None:
        self.ac.log_std.clamp_(max=math.log(self.cfg.max_std))

    def _adapt_lr(self, kl: float) -> None:
        if kl > 2.0 * self.cfg.desired_kl:
            self.lr = max(1e-5, self.lr / 1.5)
        elif 0.0 <= kl < 0.5 * self.cfg.desired_kl:
            self.lr = min(1e-2, self.lr * 1.5)
        for g in self.opt.param_groups:
            g["lr"] = self.lr

    def iterate(self) -> dict[str, float]:
        """One rollout and one update; returns its statistics."""
        t0 = time.perf_counter()
        batch = self._rollout()
        stats = self._update(batch)
        self.iteration += 1
        return {
            **stats,
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "mean_reward": float(batch["mean_reward"]),
            "terms": {k: float(v) for k, v in batch["terms"].items()},
            "lr": self.lr,
            "std": float(self.ac.log_std.detach().exp().mean()),
            "command_scale": float(getattr(self.env, "command_scale", 1.0)),
            "seconds": time.perf_counter() - t0,
        }

    # ------------------------------------------------------------ checkpoints
    def save(self, path: str | Path) -> None:
        """Write everything :meth:`load` needs to continue exactly."""
        torch.save(
            {
                "model": self.ac.state_dict(),
                "optimizer": self.opt.state_dict(),
                "lr": self.lr,
                "iteration": self.iteration,
                "env_steps": self.env_steps,
                "ppo": dataclasses.asdict(self.cfg),
                "env": self.env.state_dict() if hasattr(self.env, "state_dict") else {},
            },
            path,
        )

    def load(self, path: str | Path) -> None:
        """Resume from a :meth:`save` file (same network sizes)."""
        ck = torch.load(path, map_location=self.device, weights_only=False)
        saved = tuple(ck.get("ppo", {}).get("hidden", self.cfg.hidden))
        if saved != tuple(self.cfg.hidden):
            raise ConfigError(f"{path} has hidden layers {saved}, this trainer {self.cfg.hidden}")
        self.ac.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.lr, self.iteration, self.env_steps = ck["lr"], ck["iteration"], ck["env_steps"]
        if ck.get("env") and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(ck["env"])
        self._adapt_lr(-1.0)  # re-applies self.lr to the optimiser
        self._bound_std()  # this run's bound may be tighter than the saved run's

    def export(self, path: str | Path, metadata: dict[str, Any]) -> None:
        """The deterministic policy (normaliser + actor weights) as a numpy ``.npz``."""
        arrays = {"obs_mean": self.ac.norm.mean, "obs_var": self.ac.norm.var}
        linears = [m for m in self.ac.actor if isinstance(m, nn.Linear)]
        for k, lin in enumerate(linears):
            arrays[f"w{k}"], arrays[f"b{k}"] = lin.weight, lin.bias
        np.savez(
            path,
            **{k: v.detach().cpu().numpy().astype(np.float32) for k, v in arrays.items()},
            n_layers=np.array(len(linears)),
            metadata=np.array(repr(metadata)),
        )
