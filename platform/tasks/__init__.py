"""The environments, haptics, and the one observation interface every agent sees."""
from __future__ import annotations

from platform.tasks.maniskill import make_env as make_maniskill_env, make_vector_env
from platform.tasks.point_mass import PointMass


TOY_ENVS = ("PointMass-v0", "PointMassHaptic-v0")  # built in; every other id is a ManiSkill task


def make_env(env_cfg, render: bool = False):
    """One env in the dict interface: a ManiSkill task, or a built-in point mass. ``render``: its
    ``render()`` gives rgb_array frames (the point mass always does)."""
    if env_cfg.id in TOY_ENVS:
        reward_mode = env_cfg.get("reward_mode") or "dense"
        if env_cfg.id == "PointMass-v0":
            return PointMass(env_cfg.max_episode_steps, reward_mode=reward_mode)
        window = env_cfg.haptics.window if env_cfg.haptics.enabled else None
        return PointMass(env_cfg.max_episode_steps, hidden_goal=True, haptics_window=window, reward_mode=reward_mode,
                         haptics_zeroed=env_cfg.haptics.zeroed)
    return make_maniskill_env(env_cfg, render)


__all__ = ["TOY_ENVS", "make_env", "make_vector_env"]
