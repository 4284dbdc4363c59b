"""The flat-vector view of the observation dict, for agents that take one vector."""
from __future__ import annotations

import gymnasium as gym
import numpy as np


def flat_dim(obs_space: gym.spaces.Dict) -> int:
    return sum(int(np.prod(obs_space[key].shape)) for key in sorted(obs_space.keys()))


def flatten_obs(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Concatenates the keys in sorted order (``haptics`` before ``state``), each flattened."""
    return np.concatenate([np.asarray(obs[key], dtype=np.float32).ravel() for key in sorted(obs)])


def obs_shapes(obs_space: gym.spaces.Dict) -> dict[str, tuple]:
    return {key: tuple(obs_space[key].shape) for key in sorted(obs_space.keys())}


def flatten_batch(obs: dict, shapes: dict[str, tuple]):
    """Torch observations with any leading dims -> (..., flat_dim), keys in sorted order."""
    import torch

    parts = [obs[key].reshape(*obs[key].shape[:obs[key].dim() - len(shape)], -1) for key, shape in shapes.items()]
    return torch.cat(parts, dim=-1)
