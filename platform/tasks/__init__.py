"""The environments, haptics, and the one observation interface every agent sees."""
from __future__ import annotations

from platform.tasks.maniskill import make_vector_env


def make_env(env_cfg):
    """One env in the dict interface: a ManiSkill task, or the built-in PointMass-v0."""
    if env_cfg.id == "PointMass-v0":
        from platform.tasks.point_mass import PointMass

        return PointMass(env_cfg.max_episode_steps)
    from platform.tasks.maniskill import make_env as make_maniskill_env

    return make_maniskill_env(env_cfg)


__all__ = ["make_env", "make_vector_env"]
