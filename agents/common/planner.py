"""MPPI in a learned latent space (TD-MPC, TD-MPC2): one planner for every world-model agent.

The model supplies ``next(z, a)``, ``reward(z, a)`` (a scalar), ``pi(z)`` (an action sample) and
``Q(z, a, reduce)``; the planner searches H-step action sequences that maximise
sum_t discount^t r_t + discount^H Q(z_H, pi(z_H)). ``next`` and ``reward`` take a z of a's rows or
one z (1, L) for all of them (the search's starting latent, which every sequence shares), and return
a's rows. The policy prior's sequences are the same in every iteration, so their rollout is computed
once per plan; only their bootstrap (a fresh policy sample and Q) is drawn anew.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.common.nets import maybe_compile


@dataclass
class MPPIConfig:
    horizon: int = 3
    iterations: int = 6
    num_samples: int = 512       # action sequences per iteration, policy-prior ones included
    num_pi_trajs: int = 24       # of which rolled out by the policy prior
    num_elites: int = 64
    temperature: float = 0.5     # score = exp(temperature * (value - max value))
    min_std: float = 0.05
    max_std: float = 2.0
    momentum: float = 0.0        # TD-MPC: mean <- momentum * previous mean + (1 - momentum) * new
    value_reduce: str = "avg"    # how Q combines two random ensemble members: avg (TD-MPC2) | min (TD-MPC)


class MPPI:
    def __init__(self, cfg: MPPIConfig, action_dim: int, discount: float, generator: torch.Generator | None = None,
                 compile_mode: str | None = None):
        """``compile_mode``: None runs eagerly; otherwise the search is torch.compile'd in that mode
        ("reduce-overhead" on a GPU replays it as a CUDA graph)."""
        self.cfg, self.action_dim, self.discount = cfg, action_dim, discount
        self.generator = generator
        self.previous_mean: dict[str, torch.Tensor | None] = {}  # per stream (training, evaluation)
        self._search = maybe_compile(self.search, compile_mode)

    def reset(self, stream: str) -> None:
        """A new episode in `stream`: no warm start from the last one."""
        self.previous_mean[stream] = None

    def _randn(self, *shape, device) -> torch.Tensor:
        return torch.randn(*shape, device=device, generator=self.generator)

    def rollout(self, model, z: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, L) latents or one (1, L) for all, (H, N, A) action sequences -> the (N, 1) discounted
        sums of the H rewards and the (N, L) latents after them: the latents rolled out, then
        ``returns``."""
        zs = [model.next(z, actions[0])]
        for t in range(1, actions.shape[0]):
            zs.append(model.next(zs[-1], actions[t]))
        return self.returns(model, z, zs, actions), zs[-1]

    def returns(self, model, z: torch.Tensor, zs: list[torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        """The discounted sums of the rewards along latents ``zs`` (the H after ``z``): the first
        step's from one call, all later steps' from another (their latents stacked)."""
        rewards = [model.reward(z, actions[0])]
        if len(zs) > 1:
            rewards.extend(model.reward(torch.stack(zs[:-1]), actions[1:]).unbind(0))
        returns, weight = 0.0, 1.0
        for reward in rewards:
            returns = returns + weight * reward
            weight *= self.discount
        return returns

    def bootstrap(self, model, returns: torch.Tensor, z: torch.Tensor, horizon: int) -> torch.Tensor:
        """H-step returns plus discount^H Q(z_H, pi(z_H)): the values of the sequences."""
        return returns + self.discount ** horizon * model.Q(z, model.pi(z)[0], self.cfg.value_reduce)

    @torch.no_grad()
    def plan(self, model, z: torch.Tensor, stream: str, explore: bool, horizon: int | None = None,
             min_std: float | None = None) -> torch.Tensor:
        """The first action of the best sequence from latent `z` (1, L); ``explore`` adds the
        elites' spread as noise. ``horizon`` and ``min_std`` override the config (TD-MPC's schedules)."""
        cfg, device = self.cfg, z.device
        horizon = horizon or cfg.horizon
        min_std = torch.tensor(cfg.min_std if min_std is None else min_std, device=device)  # a tensor: no recompiles
        mean = torch.zeros(horizon, self.action_dim, device=device)
        previous = self.previous_mean.get(stream)
        if previous is not None:  # warm start: last step's plan, shifted by one step
            keep = min(horizon, previous.shape[0]) - 1
            mean[:keep] = previous[1:keep + 1]
        mean, action = self._search(model, z, mean, min_std, explore)
        self.previous_mean[stream] = mean.clone()  # a CUDA graph reuses its output memory on the next call
        return action.clone()

    def search(self, model, z: torch.Tensor, mean: torch.Tensor, min_std: torch.Tensor, explore: bool):
        """MPPI iterations from an initial mean (H, A): -> (the final mean, the action to take)."""
        cfg, device, (horizon, _) = self.cfg, z.device, mean.shape
        n_pi, n = cfg.num_pi_trajs, cfg.num_samples
        actions = torch.empty(horizon, n, self.action_dim, device=device)
        if n_pi:  # the policy prior's own trajectories, fixed over the iterations: rolled out once
            pz, prior_zs = z.expand(n_pi, -1), []
            for t in range(horizon):
                actions[t, :n_pi] = model.pi(pz)[0]
                pz = model.next(pz, actions[t, :n_pi])
                prior_zs.append(pz)
            prior_returns, prior_last = self.returns(model, z, prior_zs, actions[:, :n_pi]), pz
        std = torch.full((horizon, self.action_dim), cfg.max_std, device=device)
        for _ in range(cfg.iterations):
            noise = self._randn(horizon, n - n_pi, self.action_dim, device=device)
            actions[:, n_pi:] = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1, 1)
            returns, last = self.rollout(model, z, actions[:, n_pi:])
            if n_pi:  # one bootstrap for all: its policy and Q samples are drawn as for one batch
                returns, last = torch.cat([prior_returns, returns]), torch.cat([prior_last, last])
            value = self.bootstrap(model, returns, last, horizon).nan_to_num(0).squeeze(1)
            elite_value, elites = torch.topk(value, cfg.num_elites)
            elite_actions = actions[:, elites]
            score = torch.exp(cfg.temperature * (elite_value - elite_value.max()))
            score = score / score.sum()
            new_mean = torch.einsum("e,hea->ha", score, elite_actions)
            new_std = torch.einsum("e,hea->ha", score, (elite_actions - new_mean.unsqueeze(1)) ** 2).sqrt()
            mean = cfg.momentum * mean + (1 - cfg.momentum) * new_mean
            std = torch.maximum(new_std, min_std).clamp(max=cfg.max_std)
        pick = torch.multinomial(score, 1, generator=self.generator)
        action = elite_actions[0, pick[0]]
        if explore:
            action = (action + std[0] * self._randn(self.action_dim, device=device)).clamp(-1, 1)
        return mean, action
