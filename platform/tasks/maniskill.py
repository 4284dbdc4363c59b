"""ManiSkill3 environments behind one interface.

Every agent gets the same observation, a dict: ``state`` (ManiSkill's state vector, the
paper's s_prop); later issues add ``haptics`` (k x 6). Actions are ManiSkill's, in [-1, 1].
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np


class StateDict(gym.ObservationWrapper):
    """ManiSkill's flat state vector -> ``{"state": vector}``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Dict({"state": env.observation_space})

    def observation(self, observation):
        return {"state": np.asarray(observation, dtype=np.float32)}


def _render_backend(requested: str) -> str:
    if requested != "auto":
        return requested
    import torch

    return "gpu" if torch.cuda.is_available() else "cpu"


def make_env(env_cfg) -> gym.Env:
    """One CPU-simulated ManiSkill env with numpy observations and the dict interface."""
    import mani_skill.envs  # noqa: F401  (registers the ManiSkill tasks)
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    env = gym.make(
        env_cfg.id,
        obs_mode=env_cfg.obs_mode,
        control_mode=env_cfg.control_mode,
        reward_mode=env_cfg.reward_mode,
        max_episode_steps=env_cfg.max_episode_steps,
        sim_backend=env_cfg.sim_backend,
        render_backend=_render_backend(env_cfg.render_backend),
        num_envs=1,
    )
    # Fixed-length episodes (the paper's 100 steps): success does not end an episode, so
    # success_once and success_at_end are both meaningful and time limits are truncations.
    return StateDict(CPUGymWrapper(env, ignore_terminations=True))
