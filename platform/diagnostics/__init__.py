"""What a run records about itself beyond its metrics, as MLflow artifacts: filmed evaluation
episodes (video.py), CG-THWM's haptic attention (attention.py), the curriculum's timeline
(curriculum.py). ``Diagnostics`` decides, per evaluation, which of them to record."""
from __future__ import annotations

import tempfile
from pathlib import Path

from platform.diagnostics.attention import plot_attention
from platform.diagnostics.curriculum import plot_timeline
from platform.diagnostics.video import EpisodeVideo


class Diagnostics:
    """Every ``video_every``-th evaluation and the last are filmed; at the last, the haptic attention
    of the first evaluation episodes (when the haptic signal is real, not zeroed) and the curriculum's
    timeline are drawn."""

    def __init__(self, cfg, curriculum):
        self.budget, self.curriculum = cfg.budget, curriculum
        self.episode_steps = cfg.env.max_episode_steps
        haptics = cfg.env.get("haptics")
        self.felt = haptics is not None and haptics.enabled and not haptics.get("zeroed")

    def _filmed(self, step: int) -> bool:
        evaluation = -(-step // self.budget.eval_every)  # 1, 2, ... (the last may come early)
        return self.budget.video_every > 0 and (evaluation % self.budget.video_every == 0
                                                or step == self.budget.total_steps)

    def recorders(self, step: int) -> tuple[list | None, EpisodeVideo | None]:
        """(attention trace, video) for the evaluation of ``step``: None for what it does not record."""
        trace = [] if step == self.budget.total_steps and self.felt else None
        return trace, EpisodeVideo(self.episode_steps) if self._filmed(step) else None

    def log(self, run, step: int, trace: list | None, video: EpisodeVideo | None) -> dict[str, float]:
        """Logs what the evaluation of ``step`` recorded; returns its metrics (the video's cost)."""
        metrics = {}
        if video is not None:
            with tempfile.TemporaryDirectory() as tmp:
                run.log_file(video.write(Path(tmp) / f"eval_{step:08d}.mp4"), "videos")
            metrics["perf/video_s"] = video.seconds  # rendering, drawing and encoding
        if trace:
            run.log_figure(plot_attention(trace), "diagnostics/haptic_attention.png")
        if self.curriculum is not None and step == self.budget.total_steps and self.curriculum.history:
            run.log_figure(plot_timeline(self.curriculum), "diagnostics/curriculum_timeline.png")
        return metrics
