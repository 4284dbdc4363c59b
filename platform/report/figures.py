"""The paper's figures: a metric against env steps (the mean over seeds, shaded: stats.BAND; steps in
millions or thousands from 0; a colour, line style and marker per row, CG-THWM on top), per tier
where evaluated, and performance profiles. Each figure's heading says the experiment, the budget and
what is shaded; each row's legend entry its seeds."""
from __future__ import annotations

import textwrap

import numpy as np
import pandas as pd

from platform.report.data import Design
from platform.report.stats import BAND


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _legend_label(label: str, n: int, declared: int) -> str:
    return f"{label}: not run (n = 0 of {declared})" if n == 0 else f"{label} (n = {n} of {declared})"


def draw_curves(ax, design: Design, summary: pd.DataFrame, runs_per_row: dict[str, int],
                ylim: tuple[float, float] | None = (-0.03, 1.03)) -> None:
    # Steps in millions for the paper's budgets, in thousands for CPU-scale ones.
    scale, unit = (1e6, "millions") if summary.step.max() >= 1e5 else (1e3, "thousands")
    for row in design.rows:
        curve = summary[summary.label == row.label]
        n = runs_per_row[row.label]
        label = _legend_label(row.label, n, design.seeds)
        zorder = 3 if row.on_top else 2
        if n == 0:  # declared but missing: in the legend, not drawn
            ax.plot([], [], color=row.colour, linestyle=":", label=label)
            continue
        x = curve.step.to_numpy() / scale
        ax.plot(x, curve["mean"], color=row.colour, linestyle=row.linestyle, marker=row.marker, markersize=4,
                label=label, zorder=zorder + 0.5, linewidth=2.0 if row.on_top else 1.5)
        ax.fill_between(x, curve["ci_low"], curve["ci_high"], color=row.colour, alpha=0.15, linewidth=0,
                        zorder=zorder)
    ax.set_xlabel(f"environment steps ({unit})")
    ax.set_xlim(left=0)  # the first evaluation is at eval_every, not at 0: the axis still starts there
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(alpha=0.3)


def curves_figure(design: Design, panels: dict[str, pd.DataFrame], runs_per_row: dict[str, int],
                  budget: str, left_out: str, ylabel: str | list[str],
                  ylim: tuple[float, float] | None = (-0.03, 1.03), floor: float | None = None):
    """One panel per entry of ``panels`` (title -> summary), a shared legend below; ``ylabel``: the
    metric (and tier) each panel shows, one for all or one per panel; ``floor``: holding still's value
    on the same evaluation episodes, drawn as a dashed line."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.6), squeeze=False)
    ylabels = [ylabel] * len(panels) if isinstance(ylabel, str) else ylabel
    for ax, (title, summary), label in zip(axes[0], panels.items(), ylabels):
        draw_curves(ax, design, summary, runs_per_row, ylim)
        if floor is not None:
            ax.axhline(floor, color="0.4", linestyle="--", linewidth=1.0, label="holding still", zorder=1)
        ax.set_title(title)
        ax.set_ylabel(label)
    heading = f"{design.figure + ': ' if design.figure else ''}{design.title} (budget={budget})"
    caption = f"mean over seeds (n per row in the legend); shaded: {BAND}"
    width = 80 * len(panels)  # characters a line at this font size and figure width
    fig.suptitle("\n".join(textwrap.wrap(heading, width) + textwrap.wrap(caption, width)
                           + ([left_out] if left_out else [])), fontsize=9)
    handles, labels = axes[0][0].get_legend_handles_labels()
    order = np.argsort([0 if "(ours)" in lab else 1 for lab in labels], kind="stable")  # ours first
    ncol = min(len(labels), 2 * len(panels))  # two entries across per panel's width
    fig.legend([handles[i] for i in order], [labels[i] for i in order], loc="lower center",
               ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.045 * (-(-len(labels) // ncol)) + 0.01, 1, 1))
    return fig


def profiles_figure(design: Design, profiles: pd.DataFrame, runs_per_row: dict[str, int], title: str):
    """Performance profiles: the fraction of runs whose final success exceeds tau, with 95% CIs."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for row in design.rows:
        profile = profiles[profiles.label == row.label]
        label = _legend_label(row.label, runs_per_row[row.label], design.seeds)
        if profile.empty:
            ax.plot([], [], color=row.colour, linestyle=":", label=label)
            continue
        ax.plot(profile.tau, profile.fraction, color=row.colour, linestyle=row.linestyle, label=label,
                drawstyle="steps-post", marker=row.marker, markevery=10, markersize=4,
                zorder=3 if row.on_top else 2)
        ax.fill_between(profile.tau, profile.low, profile.high, color=row.colour, alpha=0.15, linewidth=0,
                        step="post")
    ax.set_xlabel(r"final success rate $\tau$")
    ax.set_ylabel(r"fraction of runs with success > $\tau$")
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def save(fig, stem) -> list:
    """``stem``.png and .pdf."""
    plt = _pyplot()
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths
