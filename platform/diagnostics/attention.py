"""CG-THWM's haptic attention over the window, beside the force it attends to (an MLflow artifact)."""
from __future__ import annotations

import numpy as np


def plot_attention(trace: list):
    """``trace``: (episode, attention (k,), |force| per frame (k,)) per step, from evaluation.evaluate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = sorted({e for e, _, _ in trace})
    fig, axes = plt.subplots(2, len(episodes), figsize=(5 * len(episodes), 5.5), squeeze=False, sharex="col")
    for column, episode in enumerate(episodes):
        attention = np.array([a for e, a, _ in trace if e == episode])      # (steps, k)
        force = np.array([f for e, _, f in trace if e == episode])          # (steps, k)
        frames = attention.shape[1]
        top, bottom = axes[0, column], axes[1, column]
        image = top.imshow(attention.T, aspect="auto", origin="lower", cmap="viridis", vmin=0, vmax=1,
                           extent=(-0.5, len(attention) - 0.5, -0.5, frames - 0.5))
        top.set_ylabel("frame in window (newest on top)")
        top.set_title(f"evaluation episode {episode}: attention over the window")
        fig.colorbar(image, ax=top, fraction=0.05)
        bottom.plot(force[:, -1], color="tab:red", label="|force| of the newest frame")
        bottom.plot((attention * force).sum(1), color="tab:blue", label="attention-weighted |force|")
        bottom.set_xlabel("env step")
        bottom.set_ylabel("N")
        bottom.legend(fontsize=8)
    fig.tight_layout()
    return fig
