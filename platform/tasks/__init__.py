"""The ManiSkill side: environments and the one observation interface every agent sees."""
from platform.tasks.maniskill import make_env

__all__ = ["make_env"]
