"""SAC and PPO from stable-baselines3, with SB3's networks, buffers and ``train()``.

The platform loop owns the environment: it calls ``act``/``observe``/``update`` here
exactly as for every other agent, so logging and evaluation are identical across methods.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from agents.common.buffer import mixture_counts
from agents.common.obs import flat_dim, flatten_obs


class _Spaces(gym.Env):
    """Carries the spaces SB3 needs at construction; the platform loop does the stepping."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("stepped by the platform loop, not by stable-baselines3")

    def step(self, action):
        raise RuntimeError("stepped by the platform loop, not by stable-baselines3")


class StagedSB3Replay:
    """SAC's replay under the curriculum: one SB3 buffer per stage, batches mixed by eq. (6)."""

    def __init__(self, template: ReplayBuffer, mix, seed: int):
        self.mix, self.stage, self.rng = [tuple(m) for m in mix], 0, np.random.default_rng(seed)
        self.buffers = [ReplayBuffer(template.buffer_size, template.observation_space, template.action_space,
                                     device=template.device,
                                     handle_timeout_termination=template.handle_timeout_termination)
                        for _ in self.mix]
        self.last_counts: np.ndarray | None = None

    def size(self) -> int:
        return sum(b.size() for b in self.buffers)

    def add(self, *args) -> None:
        self.buffers[self.stage].add(*args)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        available = [b.size() > 0 for b in self.buffers]
        self.last_counts = mixture_counts(self.rng, batch_size, self.stage, self.mix, available)
        parts = [self.buffers[i].sample(int(n), env) for i, n in enumerate(self.last_counts) if n]
        return ReplayBufferSamples(*(None if field[0] is None else torch.cat(field) for field in zip(*parts)))


class SB3Agent:
    def __init__(self, name: str, obs_space: gym.spaces.Dict, action_space: gym.spaces.Box,
                 params: dict, seed: int, device: str = "cpu"):
        params = dict(params)
        params.pop("name", None)
        net_arch = list(params.pop("net_arch"))
        flat_space = gym.spaces.Box(-np.inf, np.inf, (flat_dim(obs_space),), np.float32)
        env = _Spaces(flat_space, action_space)
        self.name = name
        if name == "sac":
            self.learning_starts = params.pop("learning_starts")
            self.gradient_steps = params.pop("gradient_steps")
            self.model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": net_arch}, seed=seed,
                             device=device, learning_starts=self.learning_starts, **params)
        elif name == "ppo":
            self.model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": net_arch}, seed=seed,
                             device=device, **params)
            self._episode_start = True
            self._pending = None  # value and log-prob of the last exploring action
        else:
            raise ValueError(f"SB3Agent has no algorithm {name!r}")
        self.model.set_logger(Logger(folder=None, output_formats=[]))
        self.steps = 0

    def _tensor(self, obs: dict) -> torch.Tensor:
        return torch.as_tensor(flatten_obs(obs)[None], device=self.model.device)

    def reset(self, explore: bool) -> None:
        pass  # SAC and PPO keep no per-episode state

    def stage_replay(self, mix) -> None:
        if self.name == "sac":  # PPO is on-policy: nothing is replayed
            self.model.replay_buffer = StagedSB3Replay(self.model.replay_buffer, mix, self.model.seed or 0)

    def set_replay_stage(self, stage: int) -> None:
        if self.name == "sac":
            self.model.replay_buffer.stage = stage

    def act(self, obs: dict, explore: bool) -> np.ndarray:
        if not explore:
            return self.model.predict(flatten_obs(obs), deterministic=True)[0]
        if self.name == "sac":
            if self.steps < self.learning_starts:
                return self.model.action_space.sample()
            return self.model.predict(flatten_obs(obs), deterministic=False)[0]
        self.model.policy.set_training_mode(False)
        with torch.no_grad():
            action, value, log_prob = self.model.policy(self._tensor(obs))
        self._pending = (action.cpu().numpy()[0], value, log_prob)
        # The Gaussian is unbounded: the env gets the clipped action, the buffer the sample.
        return np.clip(self._pending[0], self.model.action_space.low, self.model.action_space.high)

    def observe(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        self.steps += 1
        if self.name == "sac":
            self.model.replay_buffer.add(flatten_obs(obs)[None], flatten_obs(next_obs)[None],
                                         np.asarray(action)[None], np.array([reward]),
                                         np.array([terminated]), [{}])
            return
        raw_action, value, log_prob = self._pending
        if truncated and not terminated:  # a time limit is not a terminal state: bootstrap
            with torch.no_grad():
                reward += self.model.gamma * self.model.policy.predict_values(self._tensor(next_obs)).item()
        buffer = self.model.rollout_buffer
        buffer.add(flatten_obs(obs)[None], raw_action[None], np.array([reward]),
                   np.array([self._episode_start]), value, log_prob)
        self._episode_start = terminated or truncated
        if buffer.full:
            with torch.no_grad():
                last_value = self.model.policy.predict_values(self._tensor(next_obs))
            buffer.compute_returns_and_advantage(last_values=last_value,
                                                 dones=np.array([terminated or truncated]))

    def update(self) -> dict[str, float]:
        if self.name == "sac":
            if self.steps < self.learning_starts:
                return {}
            self.model.train(gradient_steps=self.gradient_steps, batch_size=self.model.batch_size)
        else:
            if not self.model.rollout_buffer.full:
                return {}
            self.model.train()
            self.model.rollout_buffer.reset()
        metrics = {k: float(v) for k, v in self.model.logger.name_to_value.items()
                   if isinstance(v, (int, float, np.floating))}
        self.model.logger.dump()  # clears SB3's accumulated values
        return metrics
