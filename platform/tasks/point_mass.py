"""PointMass-v0: a 2-D point mass that must reach a goal. Built in, thousands of steps per second:
the environment of the fast learning tests, with the same observation dict and `success` info as
the ManiSkill tasks."""
from __future__ import annotations

import gymnasium as gym
import numpy as np

DT, DAMPING, GOAL_RADIUS = 0.1, 0.5, 0.05


class PointMass(gym.Env):
    """State: position, velocity, goal (6). Action: a force in [-1, 1]^2. Reward: 1 - tanh(4 d)."""

    def __init__(self, max_episode_steps: int = 50):
        self.max_episode_steps = max_episode_steps
        self.observation_space = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._rng = np.random.default_rng()

    def _obs(self) -> dict:
        return {"state": np.concatenate([self.position, self.velocity, self.goal]).astype(np.float32)}

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.position, self.goal = self._rng.uniform(-1, 1, 2), self._rng.uniform(-1, 1, 2)
        self.velocity, self.t = np.zeros(2), 0
        return self._obs(), {}

    def step(self, action):
        force = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        self.velocity = self.velocity + DT * (force - DAMPING * self.velocity)
        self.position = np.clip(self.position + DT * self.velocity, -1.5, 1.5)
        self.t += 1
        distance = float(np.linalg.norm(self.position - self.goal))
        reward = 1.0 - np.tanh(4.0 * distance)
        info = {"success": distance < GOAL_RADIUS}
        return self._obs(), reward, False, self.t >= self.max_episode_steps, info
