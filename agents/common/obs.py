"""The flat-vector view of the observation dict, for agents that take one vector."""
from __future__ import annotations

import gymnasium as gym
import numpy as np


def flat_dim(obs_space: gym.spaces.Dict) -> int:
    return sum(int(np.prod(obs_space[key].shape)) for key in sorted(obs_space.keys()))


def flatten_obs(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Concatenates the keys in sorted order (``haptics`` before ``state``), each flattened."""
    return np.concatenate([np.asarray(obs[key], dtype=np.float32).ravel() for key in sorted(obs)])
