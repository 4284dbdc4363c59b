"""What the loop logs about training itself: per episode its return, length, success and the mean
of each update metric; per evaluation interval the env steps per second, the time of an update and
of the evaluation; while it runs, its progress: the step, the recent rate and the time left."""
from __future__ import annotations

import math
import time
from collections import deque

RATE_WINDOW_S = 300  # the ETA's rate: steps over the last five minutes, evaluations included (seeding
                     # and warm-up run faster than learning: a rate since the start promises too early)


class TrainingStats:
    def __init__(self, first_step: int, total_steps: int):
        self.first_step, self.total_steps = first_step, total_steps
        self.marks = deque([(time.perf_counter(), first_step - 1)])  # (time, step): the rate's window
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

    def progress(self, step: int) -> dict:
        """The job's progress at ``step``, as the run's tags: the rate over the last RATE_WINDOW_S
        and the time left at that rate."""
        now = time.perf_counter()
        self.marks.append((now, step))
        while len(self.marks) > 2 and now - self.marks[1][0] >= RATE_WINDOW_S:
            self.marks.popleft()
        then, step_then = self.marks[0]
        rate = (step - step_then) / (now - then) if now > then else 0.0
        eta = (self.total_steps - step) / rate if rate > 0 else math.nan
        return {"last_step": step, "steps_per_s": round(rate, 2), "eta_s": "" if math.isnan(eta) else int(eta),
                "heartbeat": int(time.time())}

    def progress_due(self, every_s: float) -> bool:
        return time.perf_counter() - self.marks[-1][0] >= every_s


def clock(seconds) -> str:
    """h:mm:ss; "?" for an unknown time."""
    if seconds in ("", None) or (isinstance(seconds, float) and math.isnan(seconds)):
        return "?"
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"
