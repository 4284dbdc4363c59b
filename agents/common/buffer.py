"""Replay of sub-trajectories: what every world-model agent trains on.

Slot i holds the observation o_i, and, unless o_i ends its episode, the action a_i taken there,
the reward r_i received and the task stage reached by it (``task_stage``, the step's
``info["stage"]``; DEMO³ rewards from it, the others ignore it). A sample is H+1 consecutive
observations of one episode with the H actions and rewards between them, as (H+1, B, ...) and (H, B, ...) tensors. Priorities
(TD-MPC's prioritized replay) are optional; without them sampling is uniform.
"""
from __future__ import annotations

import numpy as np
import torch


class ReplayBuffer:
    def __init__(self, capacity: int, obs_shapes: dict[str, tuple], action_dim: int, horizon: int,
                 seed: int = 0, prioritized: bool = False, alpha: float = 0.6, beta: float = 0.4):
        self.capacity, self.horizon = capacity, horizon
        self.obs = {k: np.zeros((capacity, *shape), np.float32) for k, shape in obs_shapes.items()}
        self.action = np.zeros((capacity, action_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.task_stage = np.zeros(capacity, np.int8)
        self.has_action = np.zeros(capacity, bool)
        self.episode = np.full(capacity, -1, np.int64)
        self.episode_best = np.zeros(1024, np.int8)  # per episode id: the highest task stage reached so far
        self.size = self.cursor = self.episode_count = 0
        self._open = False  # whether the current episode has an observation in the buffer
        self.rng = np.random.default_rng(seed)
        self.prioritized, self.alpha, self.beta = prioritized, alpha, beta
        self.priority = np.zeros(capacity, np.float64) if prioritized else None
        self.last_indices: np.ndarray | None = None

    def _write(self, obs: dict, action=None, reward: float = 0.0, task_stage: int = 0) -> None:
        i = self.cursor
        for key, store in self.obs.items():
            store[i] = obs[key]
        self.has_action[i] = action is not None
        if action is not None:
            self.action[i], self.reward[i], self.task_stage[i] = action, reward, task_stage
        self.episode[i] = self.episode_count
        if self.prioritized:
            self.priority[i] = self.priority[: self.size].max() if self.size else 1.0
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add(self, obs: dict, action: np.ndarray, reward: float, next_obs: dict, done: bool, task_stage: int = 0) -> None:
        """One transition; ``done`` ends the episode (terminated or truncated)."""
        if not self._open:
            self._write(obs, action, reward, task_stage)
            self._open = True
        else:  # o_i was written as the previous transition's next_obs: complete its slot
            previous = (self.cursor - 1) % self.capacity
            self.action[previous], self.reward[previous], self.has_action[previous] = action, reward, True
            self.task_stage[previous] = task_stage
        if self.episode_count >= len(self.episode_best):
            self.episode_best = np.concatenate([self.episode_best, np.zeros_like(self.episode_best)])
        self.episode_best[self.episode_count] = max(self.episode_best[self.episode_count], task_stage)
        self._write(next_obs)
        if done:
            self._open = False
            self.episode_count += 1

    def _valid(self, starts: np.ndarray) -> np.ndarray:
        """Whether slots start .. start+H are one episode, written in order, with H actions."""
        offsets = np.arange(self.horizon + 1)
        slots = (starts[:, None] + offsets) % self.capacity
        # Slots are written in order: the window must not cross the write cursor.
        age = (self.cursor - 1 - starts) % self.capacity
        same = (self.episode[slots] == self.episode[slots[:, :1]]).all(1)
        return (age >= self.horizon) & (age < self.size) & same & self.has_action[slots[:, :-1]].all(1)

    def sample(self, batch_size: int, device: str = "cpu") -> dict:
        """A batch of sub-trajectories: obs {k: (H+1, B, ...)}, action (H, B, A), reward (H, B, 1),
        task_stage (H, B) (int64) and episode_best_stage (H, B) (the highest stage of each
        transition's episode so far), and with priorities the importance weights (B, 1)."""
        starts = np.empty(0, np.int64)
        for _ in range(100):
            if self.prioritized:
                p = self.priority[: self.size] ** self.alpha
                candidates = self.rng.choice(self.size, 2 * batch_size, p=p / p.sum())
            else:
                candidates = self.rng.integers(0, self.size, 2 * batch_size)
            starts = np.concatenate([starts, candidates[self._valid(candidates)]])
            if len(starts) >= batch_size:
                break
        else:
            raise RuntimeError(f"the buffer holds no sub-trajectory of {self.horizon + 1} steps yet")
        starts = starts[:batch_size]
        self.last_indices = starts
        slots = (starts[None, :] + np.arange(self.horizon + 1)[:, None]) % self.capacity  # (H+1, B)
        batch = {"obs": {k: torch.from_numpy(v[slots]).to(device) for k, v in self.obs.items()},
                 "action": torch.from_numpy(self.action[slots[:-1]]).to(device),
                 "reward": torch.from_numpy(self.reward[slots[:-1]]).unsqueeze(-1).to(device),
                 "task_stage": torch.from_numpy(self.task_stage[slots[:-1]].astype(np.int64)).to(device),
                 "episode_best_stage": torch.from_numpy(
                     self.episode_best[self.episode[slots[:-1]]].astype(np.int64)).to(device)}
        if self.prioritized:
            p = self.priority[: self.size] ** self.alpha
            weights = (self.size * p[starts] / p.sum()) ** -self.beta
            batch["weight"] = torch.from_numpy((weights / weights.max()).astype(np.float32)).unsqueeze(-1).to(device)
        return batch

    def update_priorities(self, priorities: np.ndarray) -> None:
        """New priorities for the starts of the last sample (TD-MPC: its value errors)."""
        self.priority[self.last_indices] = np.maximum(priorities, 1e-6)

    def state_dict(self) -> dict:
        n = self.size  # only the filled slots: a fresh 1M-slot buffer would be ~200 MB of zeros
        arrays = {"obs": {k: v[:n] for k, v in self.obs.items()}, "action": self.action[:n],
                  "reward": self.reward[:n], "task_stage": self.task_stage[:n], "has_action": self.has_action[:n],
                  "episode": self.episode[:n],
                  "priority": None if self.priority is None else self.priority[:n]}
        arrays["episode_best"] = self.episode_best[:self.episode_count + 1]
        return arrays | {"size": n, "cursor": self.cursor, "episode_count": self.episode_count,
                         "open": self._open, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        n = state["size"]
        for key, store in self.obs.items():
            store[:n] = state["obs"][key]
        self.action[:n], self.reward[:n], self.task_stage[:n] = state["action"], state["reward"], state["task_stage"]
        self.has_action[:n], self.episode[:n] = state["has_action"], state["episode"]
        if self.priority is not None:
            self.priority[:n] = state["priority"]
        self.size, self.cursor, self.episode_count = n, state["cursor"], state["episode_count"]
        best = state["episode_best"]
        self.episode_best = np.zeros(max(1024, 2 * len(best)), np.int8)
        self.episode_best[:len(best)] = best
        self._open = state["open"]
        self.rng.bit_generator.state = state["rng"]


def concat_batches(parts: list[dict]) -> dict:
    """One batch from several buffers' samples, along the batch dimension."""
    batch = {"obs": {k: torch.cat([p["obs"][k] for p in parts], 1) for k in parts[0]["obs"]}}
    for key in ("action", "reward", "task_stage", "episode_best_stage"):
        batch[key] = torch.cat([p[key] for p in parts], 1)
    if "weight" in parts[0]:
        batch["weight"] = torch.cat([p["weight"] for p in parts], 0)
    return batch


def mixture_counts(rng: np.random.Generator, batch_size: int, stage: int, mix, available) -> np.ndarray:
    """Eq. (6): how many of a batch each stage's buffer gives, drawn from the stage's proportions
    (current, previous, earliest) and renormalised over the buffers that hold samples yet."""
    current, previous, early = mix[stage]
    p = np.zeros(len(available))
    p[stage] += current
    if stage >= 1:
        p[stage - 1] += previous
    if stage >= 2:
        p[0] += early
    p = p * np.asarray(available, dtype=float)
    if p.sum() == 0:
        raise RuntimeError("no curriculum stage's replay buffer holds a sample yet")
    return rng.multinomial(batch_size, p / p.sum())


class StagedReplay:
    """The curriculum's replay: one ReplayBuffer per stage, the current stage's gets new episodes,
    batches are mixed across stages by ``mix`` (a (current, previous, earliest) row per stage)."""

    def __init__(self, template: ReplayBuffer, mix, seed: int = 0):
        self.mix, self.stage, self.horizon = [tuple(m) for m in mix], 0, template.horizon
        shapes = {k: v.shape[1:] for k, v in template.obs.items()}
        self.buffers = [ReplayBuffer(template.capacity, shapes, template.action.shape[1], template.horizon,
                                     seed=seed + 1 + i, prioritized=template.prioritized, alpha=template.alpha,
                                     beta=template.beta) for i in range(len(self.mix))]
        self.rng = np.random.default_rng(seed)
        self.last_counts: np.ndarray | None = None

    @property
    def size(self) -> int:
        return sum(b.size for b in self.buffers)

    def add(self, obs: dict, action: np.ndarray, reward: float, next_obs: dict, done: bool, task_stage: int = 0) -> None:
        self.buffers[self.stage].add(obs, action, reward, next_obs, done, task_stage)

    def sample(self, batch_size: int, device: str = "cpu") -> dict:
        available = [b.size >= self.horizon + 2 for b in self.buffers]  # one whole sub-trajectory at least
        self.last_counts = mixture_counts(self.rng, batch_size, self.stage, self.mix, available)
        return concat_batches([self.buffers[i].sample(int(n), device) for i, n in enumerate(self.last_counts) if n])

    def update_priorities(self, priorities: np.ndarray) -> None:
        offsets = np.cumsum([0, *self.last_counts])
        for i, buffer in enumerate(self.buffers):
            if self.last_counts[i]:
                buffer.update_priorities(priorities[offsets[i]:offsets[i + 1]])

    def state_dict(self) -> dict:
        return {"stage": self.stage, "rng": self.rng.bit_generator.state,
                "buffers": [b.state_dict() for b in self.buffers]}

    def load_state_dict(self, state: dict) -> None:
        self.stage, self.rng.bit_generator.state = state["stage"], state["rng"]
        for buffer, buffer_state in zip(self.buffers, state["buffers"]):
            buffer.load_state_dict(buffer_state)
