"""MoDem (Hansen, Lin, Kumar, Rajeswaran, Wang and Tian, ICLR 2023), written from the paper on
TD-MPC2's world model (agents/tdmpc2.py), as the DEMO³ authors also run it.

Its three phases, in one agent: (1) behaviour cloning of the encoder and policy prior on the
demos before any interaction; (2) seeding: the cloned policy, not uniform noise, acts for the
seed steps; (3) interactive learning, every batch drawing a share of the demos that falls
linearly (``demo_fraction``: from, to, over env steps). DEMO³ (agents/demo3.py) builds on it.
Every hyperparameter is in ``conf/method/modem.yaml``. Left out: MoDem's prioritized replay.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from agents.common.buffer import concat_batches
from agents.common.demos import demo_buffer, linear_schedule, load_episodes
from agents.common.obs import flatten_batch
from agents.tdmpc2 import TDMPC2Agent


class MoDemAgent(TDMPC2Agent):
    def __init__(self, obs_space, action_space, params: dict, seed: int, device: str = "cpu"):
        super().__init__(obs_space, action_space, params, seed, device)
        cfg = self.cfg
        episodes = load_episodes(cfg["demo_path"], cfg["demo_count"])
        self.demos = demo_buffer(episodes, self.shapes, self.action_dim, self.horizon, seed + 1)
        # DEMO³ keeps the clone that does best on held-out demos; MoDem trains on all of them
        held_out = cfg["bc_validation_every"] > 0 and len(episodes) > 1
        self.bc_train = demo_buffer(episodes[:-1] if held_out else episodes, self.shapes, self.action_dim,
                                    self.horizon, seed + 2)
        self.bc_validation = demo_buffer(episodes[-1:], self.shapes, self.action_dim, self.horizon,
                                         seed + 3) if held_out else None
        self.bc_iterations = cfg["bc_iterations"]
        if self.bc_iterations is None:  # MoDem: 2 x demos x episode length
            self.bc_iterations = 2 * len(episodes) * cfg["episode_length"]
        self.pretrained, self.bc_losses, self.bc_model = False, [], None

    # -- behaviour cloning -------------------------------------------------------------------------
    def bc_loss(self, batch: dict) -> torch.Tensor:
        """Mean squared error of the policy prior's (reparameterised) action against the demo's, at
        the first step of each sub-trajectory; the prior's std shrinks with it."""
        z = self.model.encode(flatten_batch(batch["obs"], self.shapes)[0])
        return F.mse_loss(self.model.pi(z)[0], batch["action"][0])

    @torch.enable_grad()  # called from act, which runs without gradients
    def pretrain(self) -> None:
        """Behaviour cloning of encoder and policy prior on the demos, before any interaction; with
        ``bc_validation_every`` the clone with the lowest loss on a held-out demo is kept."""
        params = [*self.model._encoder.parameters(), *self.model._pi.parameters()]
        optimizer = torch.optim.Adam(params, lr=self.cfg["bc_lr"])
        best, best_state, every = float("inf"), None, self.cfg["bc_validation_every"]
        self.model.train()
        for i in range(self.bc_iterations):
            loss = self.bc_loss(self.bc_train.sample(self.cfg["batch_size"], self.device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            self.bc_losses.append(float(loss.detach()))
            if self.bc_validation is not None and ((i + 1) % every == 0 or i + 1 == self.bc_iterations):
                with torch.no_grad():
                    validation = float(self.bc_loss(self.bc_validation.sample(self.cfg["batch_size"], self.device)))
                if validation < best:  # only encoder and prior have changed: the whole model is that clone
                    best, best_state = validation, copy.deepcopy(self.model.state_dict())
        if best_state is not None:
            self.model.load_state_dict(best_state)
        self.model.eval()
        # The clone that acts while the planner takes over: a frozen copy, as the model trains on.
        self.bc_model = copy.deepcopy(self.model).requires_grad_(False)
        self.pretrained = True

    def bc_probability(self) -> float:
        """The chance that the cloned policy, not the planner, picks a training action now."""
        if self.steps < self.seed_steps:
            return 1.0
        steps = self.cfg["handover_steps"]
        return max(0.0, (steps - self.steps) / steps) if steps else 0.0

    @torch.no_grad()
    def act(self, obs: dict, explore: bool) -> np.ndarray:
        if not self.pretrained:
            self.pretrain()
        if explore and self.rng.random() < self.bc_probability():
            return self.bc_model.pi(self.encode_obs(obs, self.bc_model))[0][0].cpu().numpy()
        return self.plan(self.encode_obs(obs), explore).cpu().numpy()

    # -- replay with demos -------------------------------------------------------------------------
    def demo_fraction(self) -> float:
        start, end, over = self.cfg["demo_fraction"]
        return linear_schedule(start, end, int(over), self.steps)

    def sample_batch(self) -> dict:
        """A batch of which a Binomial(batch, demo_fraction) share comes from the demos."""
        size = self.cfg["batch_size"]
        n_demo = int(self.rng.binomial(size, self.demo_fraction()))
        parts = [buffer.sample(n, self.device)
                 for buffer, n in ((self.demos, n_demo), (self.buffer, size - n_demo)) if n]
        return concat_batches(parts)

    def extra_state(self) -> dict:
        return super().extra_state() | {
            "pretrained": self.pretrained, "bc_model": None if self.bc_model is None else self.bc_model.state_dict(),
            "bc_losses": self.bc_losses, "demo_rng": self.demos.rng.bit_generator.state}

    def load_extra_state(self, state: dict) -> None:
        super().load_extra_state(state)
        self.pretrained = state["pretrained"]
        if self.pretrained:
            self.bc_model = copy.deepcopy(self.model).requires_grad_(False)
            self.bc_model.load_state_dict(state["bc_model"])
        self.bc_losses = state["bc_losses"]
        self.demos.rng.bit_generator.state = state["demo_rng"]
