"""``make figures``: evaluation curves against env steps, a line per method, mean +- 1 std over seeds.

Reads the finished runs of one MLflow experiment (the newest run per method and seed) and
writes, for each figure below, ``reports/figures/<name>.{png,pdf}`` and ``<name>.csv`` with
the plotted numbers.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from platform import tracking

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = REPO_ROOT / "reports" / "figures"
# figure name -> (MLflow metric, y-axis label)
FIGURES = {"success_rate": ("eval/success_once", "evaluation success rate"),
           "eval_return": ("eval/return", "evaluation return")}


class ReportError(Exception):
    """Nothing to plot; the message says what to run."""


def load_curves(experiment: str, uri: str, metric: str) -> pd.DataFrame:
    """One row per (run, evaluation): label, run_id, seed, step, value."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    found = client.get_experiment_by_name(experiment)
    if found is None:
        known = ", ".join(sorted(e.name for e in client.search_experiments())) or "none"
        raise ReportError(f"no MLflow experiment '{experiment}' in {uri} (known: {known}); "
                          f"run 'python -m platform.run' first or pass EXPERIMENT=<name>")
    runs = client.search_runs([found.experiment_id], filter_string="attributes.status = 'FINISHED'",
                              order_by=["attributes.start_time DESC"], max_results=50000)
    rows, seen = [], set()
    for run in runs:
        tags = run.data.tags
        label = tags.get("method", "?")
        if tags.get("ablation", "none") != "none":
            label += f" ({tags['ablation']})"
        if (label, tags.get("seed")) in seen:  # a rerun of a seed replaces the older run
            continue
        seen.add((label, tags.get("seed")))
        for point in client.get_metric_history(run.info.run_id, metric):
            rows.append({"label": label, "run_id": run.info.run_id, "seed": tags.get("seed"),
                         "step": point.step, "value": point.value})
    if not rows:
        raise ReportError(f"experiment '{experiment}' has no finished run with '{metric}'; "
                          f"run 'python -m platform.run' first")
    return pd.DataFrame(rows)


def summarize(curves: pd.DataFrame) -> pd.DataFrame:
    """Mean and population std (ddof=0) over seeds at each step; n is the seed count there."""
    grouped = curves.groupby(["label", "step"])["value"]
    return grouped.agg(mean="mean", std=lambda v: v.std(ddof=0), n="count").reset_index()


def plot_curves(summary: pd.DataFrame, curves: pd.DataFrame, title: str, ylabel: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, group in summary.groupby("label"):
        seeds = curves.loc[curves.label == label, "run_id"].nunique()
        line, = ax.plot(group.step, group["mean"], label=f"{label} (n={seeds} seeds)")
        ax.fill_between(group.step, group["mean"] - group["std"], group["mean"] + group["std"],
                        color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    if "success" in ylabel:
        ax.set_ylim(-0.05, 1.05)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def write_figure(name: str, experiment: str, uri: str, out_dir: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    metric, ylabel = FIGURES[name]
    curves = load_curves(experiment, uri, metric)
    summary = summarize(curves)
    fig = plot_curves(summary, curves, f"{experiment}: mean ± 1 std over seeds", ylabel)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.pdf", out_dir / f"{name}.csv"]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    plt.close(fig)
    summary.to_csv(paths[2], index=False)
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", help="MLflow experiment (default: the config's tracking.experiment)")
    parser.add_argument("--tracking-uri", help="default: the config's tracking.uri (the embedded store)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if not (args.experiment and args.tracking_uri):
        from platform.cli import compose

        defaults = compose([])
        args.experiment = args.experiment or defaults.tracking.experiment
        args.tracking_uri = args.tracking_uri or defaults.tracking.uri
    uri = tracking.resolve_uri(args.tracking_uri)
    try:
        tracking.check_reachable(uri)
        paths = [p for name in FIGURES for p in write_figure(name, args.experiment, uri, args.out)]
    except (ReportError, tracking.TrackingUnavailable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2)
    for path in paths:
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
