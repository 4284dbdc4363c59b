"""The contact-geometry curriculum (paper, Sec. IV-C): which task each training episode gets.

Two axes advance together, stage by stage: geometry buckets (ComplexPeg-Hole's easy, medium and
hard tiers) and initial perturbations of peg and socket (three non-overlapping, increasing
fractions of PegInsertionSide-v1's randomization ranges). Bucket b pairs tier b with interval b.

- Promotion out of stage s: at least ``dwell_steps`` env steps in it, and over the last K
  evaluations (an evaluation = the success rate of ``episodes_per_evaluation`` training episodes
  of the stage) the mean reaches eta_s and at least M of the K reach eta_s.
- Weight smoothing (eq. 7): after a promotion the bucket weights move linearly from the old
  stage's to the new stage's over ``smoothing_steps``.
- Configurations: a configuration is (bucket, reset seed), the same object and poses again. An
  episode draws a fresh one (a new 2^31 seed, as diverse as a run without the curriculum) or, with
  probability ``recurring_share``, one of its bucket's fixed set of ``configurations_per_bucket``
  (drawn once per run), so that configurations recur and their success can be measured over tries.
- Hard-case pool: a recurring configuration is tracked from its first failure; it is hard, and in
  the pool, once its success over its last ``pool.attempts`` tries is below ``pool.threshold``, and
  it leaves when that rises to the threshold. With probability ``pool.probability`` an episode
  replays a hard configuration instead of drawing one; configurations not yet hard are not replayed.
- Mixed replay (eq. 6) is the agents' side: ``replay_mix`` says how much of each batch comes
  from the current, previous and earliest stage's buffer.

Nothing here touches the simulator: the loop turns a ``Task`` into ``env.reset`` arguments.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from agents import PAPER_METHOD
from platform.tiers import TIERS as BUCKETS  # a bucket per clearance tier
CURRICULUM_ENVS = {"ComplexPegHole-v1": ("geometry", "perturbation"), "ComplexPegInsertion-v1": ("geometry", "perturbation"),
                   "PegInsertionSide-v1": ("perturbation",)}


def curriculum_enabled(cfg) -> bool:
    """``curriculum.enabled``: true/false as set; null: on for CG-THWM (the paper's method) on the
    peg tasks, off for the baselines and elsewhere."""
    enabled = cfg.curriculum.enabled
    if enabled is None:
        return cfg.method.name == PAPER_METHOD and cfg.env.id in CURRICULUM_ENVS
    return bool(enabled)


@dataclass(frozen=True)
class Task:
    bucket: int        # 0 easy, 1 medium, 2 hard
    seed: int          # the reset seed: with the bucket it fixes the object and the initial poses
    replay: bool       # drawn from the hard-case pool
    recurring: bool    # one of the bucket's fixed configurations (a pool replay is one too)


class HardCasePool:
    """Configurations that keep failing, replayed until they are solved often enough."""

    def __init__(self, threshold: float, attempts: int, probability: float, capacity: int):
        self.threshold, self.attempts, self.probability, self.capacity = threshold, attempts, probability, capacity
        self.tracked: dict[tuple[int, int], deque] = {}  # (bucket, seed) -> last outcomes, oldest first

    def is_hard(self, history: deque) -> bool:
        return len(history) == self.attempts and np.mean(history) < self.threshold

    @property
    def hard(self) -> list[tuple[int, int]]:
        """Configurations in the pool proper: below the threshold over their last `attempts` tries."""
        return [k for k, h in self.tracked.items() if self.is_hard(h)]

    @property
    def size(self) -> int:
        return len(self.hard)

    def record(self, key: tuple[int, int], success: bool) -> None:
        history = self.tracked.get(key)
        if history is None:
            if success:
                return
            if len(self.tracked) >= self.capacity:  # forget the oldest tracked configuration
                del self.tracked[next(iter(self.tracked))]
            history = self.tracked[key] = deque(maxlen=self.attempts)
        history.append(float(success))
        if np.mean(history) >= self.threshold:
            del self.tracked[key]  # solved often enough: it leaves

    def draw(self, rng: np.random.Generator, stage: int) -> tuple[int, int] | None:
        """A hard configuration of a bucket the stage has reached, with the pool's probability."""
        keys = [k for k in self.hard if k[0] <= stage]
        if not keys or rng.random() >= self.probability:
            return None
        return keys[rng.integers(len(keys))]


class Curriculum:
    def __init__(self, cfg, seed: int):
        self.cfg = cfg
        self.stage_weights = np.asarray(cfg.stage_weights, dtype=float)
        self.n_stages = len(self.stage_weights)
        if self.stage_weights.shape != (self.n_stages, len(BUCKETS)) or not np.allclose(self.stage_weights.sum(1), 1):
            raise ValueError("curriculum.stage_weights needs one row of 3 weights summing to 1 per stage")
        if len(cfg.thresholds) != self.n_stages - 1:
            raise ValueError(f"curriculum.thresholds needs {self.n_stages - 1} values, one per promotion")
        mix = np.asarray(cfg.replay_mix, dtype=float)
        if mix.shape != (self.n_stages, 3) or not np.allclose(mix.sum(1), 1):
            raise ValueError("curriculum.replay_mix needs one (current, prev, early) row summing to 1 per stage")
        intervals = np.asarray(cfg.perturbation_intervals, dtype=float)
        if intervals.shape != (len(BUCKETS), 2) or not ((0 <= intervals) & (intervals <= 1)).all() \
                or (intervals[:, 0] > intervals[:, 1]).any():
            raise ValueError("curriculum.perturbation_intervals needs one [low, high] within [0, 1] per bucket")
        if not 1 <= cfg.m_of_k <= cfg.window:
            raise ValueError(f"curriculum.m_of_k must be between 1 and window ({cfg.window})")
        if cfg.configurations_per_bucket < 1:
            raise ValueError("curriculum.configurations_per_bucket must be at least 1")
        if not 0 <= cfg.recurring_share <= 1:
            raise ValueError("curriculum.recurring_share must be a fraction in [0, 1]")
        self.rng = np.random.default_rng(seed)
        self.configurations = np.random.default_rng((seed, len(BUCKETS))).integers(
            2**31, size=(len(BUCKETS), cfg.configurations_per_bucket))
        self.pool = HardCasePool(cfg.pool.threshold, cfg.pool.attempts, cfg.pool.probability, cfg.pool.capacity)
        self.stage, self.stage_start = 0, 0
        self.weights_from = self.weights_to = self.stage_weights[0]
        self.evaluations: deque = deque(maxlen=cfg.window)         # K
        self.block: list[float] = []                               # the evaluation being filled
        self.bucket_outcomes = [deque(maxlen=cfg.episodes_per_evaluation) for _ in BUCKETS]
        self.history: list[dict] = []                              # the metrics of every episode, for the timeline

    @property
    def promotions(self) -> list[tuple[int, int]]:
        """(env step, new stage) of every promotion so far."""
        return [(h["step"], h["curriculum/promotion"]) for h in self.history if "curriculum/promotion" in h]

    def weights(self, step: int) -> np.ndarray:
        """Bucket sampling weights at `step` (eq. 7)."""
        T = self.cfg.smoothing_steps
        lam = 1.0 if T <= 0 else min(1.0, (step - self.stage_start) / T)
        return (1 - lam) * self.weights_from + lam * self.weights_to

    def next_task(self, step: int) -> Task:
        replay = self.pool.draw(self.rng, self.stage)
        if replay is not None:
            return Task(replay[0], replay[1], True, True)
        bucket = int(self.rng.choice(len(BUCKETS), p=self.weights(step)))
        if self.rng.random() < self.cfg.recurring_share:
            return Task(bucket, int(self.configurations[bucket, self.rng.integers(self.configurations.shape[1])]),
                        False, True)
        return Task(bucket, int(self.rng.integers(2**31)), False, False)

    def replay_mix(self) -> tuple[float, float, float]:
        """(alpha_current, alpha_prev, alpha_early) of eq. 6 in the current stage."""
        return tuple(self.cfg.replay_mix[self.stage])

    def record(self, task: Task, success: bool, step: int) -> dict[str, float]:
        """One finished training episode; returns the curriculum's metrics for the logs."""
        if task.recurring:  # a fresh configuration never comes back: nothing to track
            self.pool.record((task.bucket, task.seed), success)
        metrics = {}
        if not task.replay:  # pool replays are hard by selection: they would bias the stage's success
            self.bucket_outcomes[task.bucket].append(float(success))
            self.block.append(float(success))
            if len(self.block) == self.cfg.episodes_per_evaluation:
                self.evaluations.append(float(np.mean(self.block)))
                self.block = []
                metrics["curriculum/stage_success"] = self.evaluations[-1]
                if self._may_promote(step):
                    self._promote(step)
                    metrics["curriculum/promotion"] = self.stage + 1
        weights = self.weights(step)
        metrics |= {"curriculum/stage": self.stage + 1, "curriculum/episode_bucket": task.bucket + 1,
                    "curriculum/episode_replayed": float(task.replay), "curriculum/hard_pool_size": self.pool.size,
                    "curriculum/hard_pool_tracked": len(self.pool.tracked)}
        for b, name in enumerate(BUCKETS):
            metrics[f"curriculum/weight_{name}"] = float(weights[b])
            if self.bucket_outcomes[b]:
                metrics[f"curriculum/success_{name}"] = float(np.mean(self.bucket_outcomes[b]))
        self.history.append({"step": step} | metrics)
        return metrics

    def _may_promote(self, step: int) -> bool:
        cfg = self.cfg
        if self.stage == self.n_stages - 1 or step - self.stage_start < cfg.dwell_steps:
            return False
        if len(self.evaluations) < cfg.window:
            return False
        eta = cfg.thresholds[self.stage]
        above = sum(e >= eta for e in self.evaluations)
        return float(np.mean(self.evaluations)) >= eta and above >= cfg.m_of_k

    def _promote(self, step: int) -> None:
        self.weights_from = self.weights(step)  # from wherever the last transition had got to
        self.stage += 1
        self.weights_to = self.stage_weights[self.stage]
        self.stage_start = step
        self.evaluations.clear()
        self.block = []

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "configurations": self.configurations.tolist(),
                "stage": self.stage, "stage_start": self.stage_start,
                "weights_from": self.weights_from, "weights_to": self.weights_to,
                "evaluations": list(self.evaluations), "block": list(self.block),
                "bucket_outcomes": [list(d) for d in self.bucket_outcomes],
                "history": list(self.history),
                "pool": {k: list(v) for k, v in self.pool.tracked.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.configurations = np.asarray(state["configurations"], dtype=np.int64)
        self.stage, self.stage_start = state["stage"], state["stage_start"]
        self.weights_from, self.weights_to = np.asarray(state["weights_from"]), np.asarray(state["weights_to"])
        self.evaluations = deque(state["evaluations"], maxlen=self.cfg.window)
        self.block = list(state["block"])
        self.bucket_outcomes = [deque(o, maxlen=self.cfg.episodes_per_evaluation) for o in state["bucket_outcomes"]]
        self.history = list(state["history"])
        self.pool.tracked = {tuple(k): deque(v, maxlen=self.pool.attempts) for k, v in state["pool"].items()}


def reset_options(task: Task, env_id: str, intervals) -> dict:
    """``env.reset`` options for a task: the tier (ComplexPeg-Hole) and the perturbation interval."""
    options = {"perturbation": list(intervals[task.bucket])}
    if "geometry" in CURRICULUM_ENVS[env_id]:
        options["tier"] = BUCKETS[task.bucket]
    return options
