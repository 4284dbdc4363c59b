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


def _replay_state(buffer: ReplayBuffer) -> dict:
    """Only the filled rows: SB3 preallocates all buffer_size of them (1M rows of zeros by default).
    Like a module's state_dict it references the live arrays: save it before stepping on."""
    n = buffer.buffer_size if buffer.full else buffer.pos
    rows = {k: v[:n] for k, v in vars(buffer).items() if isinstance(v, np.ndarray)}
    return {"rows": rows, "pos": buffer.pos, "full": buffer.full}


def _load_replay(buffer: ReplayBuffer, state: dict) -> None:
    for name, rows in state["rows"].items():
        getattr(buffer, name)[: len(rows)] = rows
    buffer.pos, buffer.full = state["pos"], state["full"]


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

    def state_dict(self) -> dict:
        return {"stage": self.stage, "rng": self.rng.bit_generator.state,
                "buffers": [_replay_state(b) for b in self.buffers]}

    def load_state_dict(self, state: dict) -> None:
        self.stage, self.rng.bit_generator.state = state["stage"], state["rng"]
        for buffer, buffer_state in zip(self.buffers, state["buffers"]):
            _load_replay(buffer, buffer_state)


COUNTERS = ("num_timesteps", "_n_updates", "_current_progress_remaining")  # SB3's, kept by checkpoints


class SB3Agent:
    resolved_params = staticmethod(dict)  # SB3's values are all explicit

    def __init__(self, obs_space: gym.spaces.Dict, action_space: gym.spaces.Box,
                 params: dict, seed: int, device: str = "cpu"):
        params = dict(params)
        name = params.pop("name")  # sac | ppo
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

    @property
    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.model.policy.parameters() if p.requires_grad)

    def attention(self, obs: dict) -> None:
        return None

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

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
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

    # Checkpoints: everything the continuation depends on, so that a resumed run takes the same
    # actions and makes the same updates as the one that was stopped.
    def _optimizers(self) -> dict:
        if self.name == "ppo":
            return {"policy": self.model.policy.optimizer}
        optimizers = {"actor": self.model.actor.optimizer, "critic": self.model.critic.optimizer}
        if self.model.ent_coef_optimizer is not None:  # ent_coef: auto
            optimizers["ent_coef"] = self.model.ent_coef_optimizer
        return optimizers

    def state_dict(self) -> dict:
        model = self.model
        state = {"policy": model.policy.state_dict(),  # SAC: actor, critics, target critics; PPO: policy and value
                 "optimizers": {k: o.state_dict() for k, o in self._optimizers().items()},
                 "steps": self.steps,  # when SAC's random actions and updates start
                 # train() reads the progress for its schedules (learning rate, PPO's clip range)
                 "counters": {k: getattr(model, k) for k in COUNTERS},
                 # SB3 samples batches and PPO's minibatch order with numpy's global RNG, actions with
                 # torch's, and SAC's learning_starts actions with the action space's own
                 "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                         "action_space": model.action_space.np_random.bit_generator.state}}
        if model.device.type == "cuda":  # Gaussian samples of tensors on the GPU come from its generator
            state["rng"]["cuda"] = torch.cuda.get_rng_state(model.device)
        if self.name == "sac":
            replay = model.replay_buffer
            state["replay"] = replay.state_dict() if isinstance(replay, StagedSB3Replay) else _replay_state(replay)
            state["log_ent_coef"] = model.log_ent_coef  # a tensor outside the policy; None for a fixed ent_coef
        else:  # the rollout collected so far (n_steps rows); _pending is consumed within each step
            rollout = model.rollout_buffer
            state["rollout"] = {k: v for k, v in vars(rollout).items() if isinstance(v, np.ndarray)} | {
                "pos": rollout.pos, "full": rollout.full, "generator_ready": rollout.generator_ready}
            state["episode_start"] = self._episode_start
        return state

    def load_state_dict(self, state: dict) -> None:
        model = self.model
        model.policy.load_state_dict(state["policy"])  # in place: the optimizers keep their parameters
        for name, optimizer in self._optimizers().items():
            optimizer.load_state_dict(state["optimizers"][name])
        self.steps = state["steps"]
        for name, value in state["counters"].items():
            setattr(model, name, value)
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        model.action_space.np_random.bit_generator.state = state["rng"]["action_space"]
        if "cuda" in state["rng"] and model.device.type == "cuda":
            torch.cuda.set_rng_state(state["rng"]["cuda"], model.device)
        if self.name == "sac":
            replay = model.replay_buffer
            if isinstance(replay, StagedSB3Replay):
                replay.load_state_dict(state["replay"])
            else:
                _load_replay(replay, state["replay"])
            if state["log_ent_coef"] is not None:
                with torch.no_grad():  # in place: the entropy optimizer holds this very tensor
                    model.log_ent_coef.copy_(state["log_ent_coef"])
        else:
            rollout = model.rollout_buffer
            for name, value in state["rollout"].items():
                setattr(rollout, name, value.copy() if isinstance(value, np.ndarray) else value)
            self._episode_start = state["episode_start"]
