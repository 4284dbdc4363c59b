"""The ManiSkill side: environments, haptics, and the one observation interface every agent sees."""
from platform.tasks.maniskill import make_env, make_vector_env

__all__ = ["make_env", "make_vector_env"]
