"""What the loop logs about training itself: per episode its return, length, success and the mean
of each update metric; per evaluation interval the env steps per second, the time of an update and
of the evaluation; over the run, the time left."""
from __future__ import annotations

import time


class TrainingStats:
    def __init__(self, first_step: int, total_steps: int):
        self.first_step, self.total_steps = first_step, total_steps
        self.started = time.perf_counter()
        self._new_episode()
        self._new_interval()

    def _new_episode(self) -> None:
        self.episode_return, self.episode_len, self.success = 0.0, 0, False
        self.update_sums, self.update_count = {}, 0

    def _new_interval(self) -> None:
        self.interval_start, self.interval_steps = time.perf_counter(), 0
        self.update_seconds, self.timed_updates = 0.0, 0
        self.train_seconds = None

    def transition(self, reward: float, info: dict) -> None:
        self.episode_return += reward
        self.episode_len += 1
        self.success = self.success or bool(info["success"])
        self.interval_steps += 1

    def update(self, agent) -> None:
        """Runs ``agent.update()``, timing it and summing its metrics (an update that did nothing,
        before learning starts, is not counted)."""
        tick = time.perf_counter()
        metrics = agent.update()
        if metrics:
            self.update_seconds += time.perf_counter() - tick
            self.timed_updates += 1
            self.update_count += 1
            for key, value in metrics.items():
                self.update_sums[key] = self.update_sums.get(key, 0.0) + value

    def end_episode(self, info: dict) -> dict[str, float]:
        """The metrics of the episode that just ended; the next one starts from zero."""
        episode = {"train/episode_return": self.episode_return, "train/episode_len": self.episode_len,
                   "train/success_once": float(self.success), "train/success_at_end": float(info["success"])}
        if self.update_count:
            episode |= {f"update/{k.split('/')[-1]}": v / self.update_count for k, v in self.update_sums.items()}
        self._new_episode()
        return episode

    def end_training_interval(self) -> None:
        """Called before an evaluation: what came before it was training."""
        self.train_seconds = time.perf_counter() - self.interval_start

    def end_interval(self) -> dict[str, float]:
        """Called after the evaluation: the interval's speeds."""
        perf = {"perf/env_steps_per_s": self.interval_steps / self.train_seconds,
                "perf/eval_s": time.perf_counter() - self.interval_start - self.train_seconds}
        if self.timed_updates:
            perf["perf/update_ms"] = 1000 * self.update_seconds / self.timed_updates
        return perf

    def start_interval(self) -> None:
        """After an evaluation has been logged: the next interval starts now."""
        self._new_interval()

    def eta_s(self, step: int) -> float:
        elapsed = time.perf_counter() - self.started
        return elapsed / (step - self.first_step + 1) * (self.total_steps - step)


def clock(seconds: float) -> str:
    """h:mm:ss"""
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"
