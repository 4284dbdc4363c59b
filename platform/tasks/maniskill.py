"""ManiSkill3 environments behind one interface.

Every agent gets the same observation, a dict: ``state`` (ManiSkill's state vector, the paper's
s_prop) and, when haptics are on, ``haptics`` (k x 6, see haptics.py). Actions are ManiSkill's,
in [-1, 1]. ``make_env`` gives one CPU env; ``make_vector_env`` N envs, in subprocesses on the
CPU or batched on the GPU.
"""
from __future__ import annotations

import functools
import gc

import gymnasium as gym
import numpy as np
import torch

from platform.tasks.haptics import HapticStream

_GC_FROZEN = False


def _freeze_imported_objects() -> None:
    """Makes ManiSkill's gc.collect() on every reconfigure ~100x cheaper, safely.

    A reconfiguring reset calls gc.collect(), which traverses every tracked object in the process,
    mostly those of imported libraries (~110 of a ~165 ms reset). gc.freeze() moves the objects that
    exist now, before any env, out of the collector's view; scenes built later stay collectable.
    """
    global _GC_FROZEN
    if not _GC_FROZEN:
        gc.collect()
        gc.freeze()
        _GC_FROZEN = True


def _render_backend(requested: str) -> str:
    if requested != "auto":
        return requested
    return "gpu" if torch.cuda.is_available() else "cpu"


def _make_maniskill(env_cfg, num_envs: int):
    import mani_skill.envs  # noqa: F401  (registers the ManiSkill tasks)

    _freeze_imported_objects()
    return gym.make(
        env_cfg.id,
        obs_mode=env_cfg.obs_mode,
        control_mode=env_cfg.control_mode,
        reward_mode=env_cfg.reward_mode,
        max_episode_steps=env_cfg.max_episode_steps,
        sim_backend=env_cfg.sim_backend,
        render_backend=_render_backend(env_cfg.render_backend),
        sim_config={"sim_freq": env_cfg.sim_freq, "control_freq": env_cfg.control_freq},
        num_envs=num_envs,
    )


class TaskObservation(gym.Wrapper):
    """ManiSkill's flat state -> ``{"state": vector}`` plus ``"haptics"`` when enabled (one env)."""

    def __init__(self, env: gym.Env, haptics_cfg):
        super().__init__(env)
        spaces = {"state": env.observation_space}
        self.haptics = None
        if haptics_cfg.enabled:
            self.haptics = HapticStream(env.unwrapped, haptics_cfg)
            spaces["haptics"] = gym.spaces.Box(-np.inf, np.inf, (haptics_cfg.window, 6), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def _observation(self, state) -> dict:
        obs = {"state": np.asarray(state, dtype=np.float32)}
        if self.haptics is not None:
            obs["haptics"] = self.haptics.window[0].cpu().numpy().copy()
        return obs

    def reset(self, *, seed=None, options=None):
        state, info = self.env.reset(seed=seed, options=options)
        if self.haptics is not None:
            self.haptics.reset(seed)
        return self._observation(state), info

    def step(self, action):
        state, reward, terminated, truncated, info = self.env.step(action)
        return self._observation(state), reward, terminated, truncated, info


def make_env(env_cfg) -> gym.Env:
    """One CPU-simulated env with numpy observations in the dict interface."""
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    # Fixed-length episodes (the paper's 100 steps): success does not end an episode, so
    # success_once and success_at_end are both meaningful and time limits are truncations.
    env = CPUGymWrapper(_make_maniskill(env_cfg, num_envs=1), ignore_terminations=True)
    return TaskObservation(env, env_cfg.haptics)


class BatchedTaskObservation(gym.Wrapper):
    """The same dict interface for N GPU-batched envs: torch tensors with a leading N."""

    def __init__(self, env, base_env, haptics_cfg):
        super().__init__(env)
        self.haptics = HapticStream(base_env, haptics_cfg) if haptics_cfg.enabled else None

    def _observation(self, state) -> dict:
        obs = {"state": state}
        if self.haptics is not None:
            obs["haptics"] = self.haptics.window.clone()
        return obs

    def reset(self, *, seed=None, options=None):
        state, info = self.env.reset(seed=seed, options=options)
        if self.haptics is not None:
            self.haptics.reset(seed)
        return self._observation(state), info

    def step(self, action):
        state, reward, terminated, truncated, info = self.env.step(action)
        done = torch.as_tensor(terminated | truncated)
        if self.haptics is not None and done.any():  # those envs were auto-reset: a fresh window
            self.haptics.reset(None, env_mask=done.to(self.haptics.window.device))
        return self._observation(state), reward, terminated, truncated, info


def make_vector_env(env_cfg, num_envs: int) -> gym.Env:
    """N envs: subprocesses on the CPU (numpy, leading N), or one GPU-batched scene (torch)."""
    if env_cfg.sim_backend == "physx_cpu":
        from omegaconf import OmegaConf

        plain = OmegaConf.create(OmegaConf.to_container(env_cfg, resolve=True))
        # spawn: SAPIEN and PhysX do not survive a fork of a process that already made an env.
        return gym.vector.AsyncVectorEnv([functools.partial(make_env, plain)] * num_envs, context="spawn")
    from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

    base = _make_maniskill(env_cfg, num_envs=num_envs)
    vector = ManiSkillVectorEnv(base, num_envs, auto_reset=True, ignore_terminations=True)
    return BatchedTaskObservation(vector, base.unwrapped, env_cfg.haptics)
