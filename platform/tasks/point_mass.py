"""PointMass-v0: a 2-D point mass that must reach a goal. Built in, thousands of steps per second:
the environment of the fast learning tests, with the same observation dict and `success` info as
the ManiSkill tasks.

PointMassHaptic-v0 hides the goal from ``state``; it can only be felt: the ``haptics`` window
(k x 6, newest last, zeros before the first step) carries a spring force towards the goal. An
agent without haptics cannot do better than a guess, which is what the haptic ablation tests.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

DT, DAMPING, GOAL_RADIUS = 0.1, 0.5, 0.05
NEAR_RADIUS = 0.3  # stage 1 of info["stage"] (2 is success)
SPRING = 5.0  # N per unit of distance: the felt pull towards the hidden goal


class PointMass(gym.Env):
    """State: position, velocity, goal (6) or, hidden, position and velocity (4). Action: a force in
    [-1, 1]^2. Reward: 1 - tanh(4 d), or with ``reward_mode="sparse"`` 1 at the goal, else 0. Stages (info["stage"]): 1 within NEAR_RADIUS, 2 at the goal."""
    tiers: dict[str, float] = {}  # no object tiers (see TaskObservation.tiers)
    render_mode = "rgb_array"

    def __init__(self, max_episode_steps: int = 50, hidden_goal: bool = False, haptics_window: int | None = None,
                 reward_mode: str = "dense", haptics_zeroed: bool = False):
        self.max_episode_steps, self.hidden_goal, self.window = max_episode_steps, hidden_goal, haptics_window
        self.zeroed = haptics_zeroed  # the matched haptic ablation: the window is there, and all zeros
        self.sparse = reward_mode == "sparse"  # 1 at the goal, else 0: what demonstrations are for
        spaces = {"state": gym.spaces.Box(-np.inf, np.inf, (4 if hidden_goal else 6,), np.float32)}
        if haptics_window:
            spaces["haptics"] = gym.spaces.Box(-np.inf, np.inf, (haptics_window, 6), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._rng = np.random.default_rng()

    def _obs(self) -> dict:
        parts = [self.position, self.velocity] + ([] if self.hidden_goal else [self.goal])
        obs = {"state": np.concatenate(parts).astype(np.float32)}
        if self.window:
            obs["haptics"] = self.haptics.copy()
        return obs

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.position, self.goal = self._rng.uniform(-1, 1, 2), self._rng.uniform(-1, 1, 2)
        self.velocity, self.t = np.zeros(2), 0
        if self.window:
            self.haptics = np.zeros((self.window, 6), np.float32)
        return self._obs(), {}

    def step(self, action):
        force = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        self.velocity = self.velocity + DT * (force - DAMPING * self.velocity)
        self.position = np.clip(self.position + DT * self.velocity, -1.5, 1.5)
        self.t += 1
        if self.window:
            self.haptics = np.roll(self.haptics, -1, axis=0)
            self.haptics[-1] = 0
            self.haptics[-1, :2] = 0.0 if self.zeroed else SPRING * (self.goal - self.position)
        distance = float(np.linalg.norm(self.position - self.goal))
        reward = float(distance < GOAL_RADIUS) if self.sparse else 1.0 - np.tanh(4.0 * distance)
        info = {"success": distance < GOAL_RADIUS, "stage": 2 if distance < GOAL_RADIUS else int(distance < NEAR_RADIUS)}
        return self._obs(), reward, False, self.t >= self.max_episode_steps, info

    def render(self, size: int = 256) -> np.ndarray:
        """A top view (size x size x 3, uint8): the goal's radius in green, the near zone's outline
        and the point in white, on the [-1.5, 1.5]^2 arena."""
        import cv2

        image = np.full((size, size, 3), 30, np.uint8)
        scale = size / 3.0
        pixel = lambda p: (int((p[0] + 1.5) * scale), int((1.5 - p[1]) * scale))  # noqa: E731  (y up)
        cv2.circle(image, pixel(self.goal), max(1, int(NEAR_RADIUS * scale)), (60, 120, 60), 1, cv2.LINE_AA)
        cv2.circle(image, pixel(self.goal), max(2, int(GOAL_RADIUS * scale)), (80, 220, 80), -1, cv2.LINE_AA)
        cv2.circle(image, pixel(self.position), 5, (255, 255, 255), -1, cv2.LINE_AA)
        return image


class PointMassExpert:
    """The toy's scripted demonstrator: a PD controller on the (privileged) goal, settling inside
    GOAL_RADIUS well within an episode."""

    def __init__(self, env: PointMass, kp: float = 3.0, kd: float = 2.0):
        self.env, self.kp, self.kd = env, kp, kd

    def reset(self) -> None:
        pass

    def act(self) -> np.ndarray:
        env = self.env
        return np.clip(self.kp * (env.goal - env.position) - self.kd * env.velocity, -1, 1).astype(np.float32)
