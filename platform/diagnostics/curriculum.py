"""One run's curriculum timeline (an MLflow artifact): stage, bucket weights, success, hard pool."""
from __future__ import annotations

import numpy as np

from platform.curriculum import BUCKETS

COLOURS = {"easy": "tab:green", "medium": "tab:orange", "hard": "tab:red"}


def plot_timeline(curriculum):
    """From ``curriculum.history`` (the metrics of every training episode) and its promotions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = {"step": 0, "curriculum/stage": 1, "curriculum/hard_pool_size": 0} | {
        f"curriculum/weight_{name}": w for name, w in zip(BUCKETS, curriculum.stage_weights[0])}
    history = [start, *curriculum.history]  # the record of an episode is taken at its end
    steps = np.array([h["step"] for h in history])
    fig, (stage_ax, weight_ax, success_ax) = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    stage_ax.step(steps, [h["curriculum/stage"] for h in history], where="post", color="black")
    stage_ax.set_ylabel("stage")
    stage_ax.set_yticks(range(1, curriculum.n_stages + 1))
    pool_ax = stage_ax.twinx()
    pool_ax.step(steps, [h["curriculum/hard_pool_size"] for h in history], where="post", color="tab:purple",
                 alpha=0.7)
    pool_ax.set_ylabel("hard-case pool", color="tab:purple")
    for name in BUCKETS:
        weight_ax.plot(steps, [h[f"curriculum/weight_{name}"] for h in history], color=COLOURS[name], label=name)
        key = f"curriculum/success_{name}"
        seen = [(h["step"], h[key]) for h in history if key in h]
        if seen:
            success_ax.plot(*zip(*seen), color=COLOURS[name], label=f"{name} (last episodes)")
    evaluations = [(h["step"], h["curriculum/stage_success"]) for h in history if "curriculum/stage_success" in h]
    if evaluations:
        success_ax.plot(*zip(*evaluations), "ko", markersize=3, label="stage evaluations")
    weight_ax.set_ylabel("bucket weight")
    weight_ax.set_ylim(-0.05, 1.05)
    weight_ax.legend(fontsize=8, loc="upper right")
    success_ax.set_ylabel("training success")
    success_ax.set_ylim(-0.05, 1.05)
    success_ax.set_xlabel("env steps")
    success_ax.legend(fontsize=8, loc="upper left")
    for step, stage in curriculum.promotions:
        for ax in (stage_ax, weight_ax, success_ax):
            ax.axvline(step, color="grey", linestyle="--", linewidth=0.8)
        stage_ax.annotate(f"stage {stage}", (step, stage), textcoords="offset points", xytext=(3, -12), fontsize=8)
    stage_ax.set_title("contact-geometry curriculum")
    fig.tight_layout()
    return fig
