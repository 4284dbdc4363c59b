"""Curves on a common step grid, and final-success statistics: mean ± std and rliable's IQM,
probability of improvement and performance profiles with stratified-bootstrap 95% intervals."""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from platform.report.data import CLAIM_METRICS, Design, Row, Runs

STD_DDOF = 0  # the tables' spread: the population std over seeds (ddof=0), defined for n = 1 too
BAND = "95% CI of the mean over seeds (Student's t; none for a single seed)"  # the figures' shading


def step_grid(used: pd.DataFrame) -> np.ndarray:
    """A run evaluates every ``budget.eval_every`` steps and at ``budget.total_steps``: the grid is
    the multiples of the coarsest ``eval_every`` up to the longest budget, plus its last step."""
    every = max(int(p["budget.eval_every"]) for p in used.params)
    total = max(int(p["budget.total_steps"]) for p in used.params)
    grid = np.arange(every, total + 1, every)
    return grid if len(grid) and grid[-1] == total else np.append(grid, total)


def on_grid(points: pd.DataFrame, grid: np.ndarray) -> np.ndarray:
    """One run's evaluations, linearly interpolated at the grid steps between its first and last
    evaluation; NaN outside them (nothing is extrapolated)."""
    steps, values = points.step.to_numpy(float), points.value.to_numpy(float)
    if not len(steps):
        return np.full(len(grid), np.nan)
    out = np.interp(grid, steps, values)
    out[(grid < steps[0]) | (grid > steps[-1])] = np.nan
    return out


def row_runs(runs: Runs, row: Row) -> pd.DataFrame:
    table = runs.table
    return table[table.used & (table.method == row.method) & (table.ablation == row.ablation)].sort_values("seed")


def curve_matrix(runs: Runs, row: Row, key: str, grid: np.ndarray) -> np.ndarray:
    """(runs of the row, grid steps)."""
    return np.array([on_grid(runs.points(key, run_id), grid) for run_id in row_runs(runs, row).run_id]
                    ).reshape(-1, len(grid))


def summarize(design: Design, runs: Runs, key: str, grid: np.ndarray) -> pd.DataFrame:
    """Per row and grid step: mean, std (ddof=0), the BAND (ci_low, ci_high) and n over the row's
    runs; a row without runs has n = 0."""
    from scipy.stats import t

    frames = []
    for row in design.rows:
        values = curve_matrix(runs, row, key, grid)
        n = np.isfinite(values).sum(axis=0)
        empty = np.full(len(grid), np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a step no run reached (or one run only): NaN
            mean = np.nanmean(values, axis=0) if len(values) else empty
            std = np.nanstd(values, axis=0, ddof=STD_DDOF) if len(values) else empty
            sem = np.nanstd(values, axis=0, ddof=1) / np.sqrt(n) if len(values) else empty
            half = np.where(n >= 2, t.ppf(0.975, np.maximum(n - 1, 1)) * sem, np.nan)
        frames.append(pd.DataFrame({"label": row.label, "method": row.method, "ablation": row.ablation,
                                    "step": grid, "mean": mean, "std": std, "ci_low": mean - half,
                                    "ci_high": mean + half, "n": n, "n_declared": design.seeds}))
    return pd.concat(frames, ignore_index=True)


def final_scores(design: Design, runs: Runs, key: str) -> dict[str, np.ndarray]:
    """Per row label: each run's last evaluation, as rliable's (runs, tasks = 1) matrix."""
    scores = {}
    for row in design.rows:
        last = [runs.points(key, run_id).value.iloc[-1] for run_id in row_runs(runs, row).run_id
                if len(runs.points(key, run_id))]
        scores[row.label] = np.asarray(last, float).reshape(-1, 1)
    return scores


def reference(design: Design) -> Row:
    """The row the others are compared with: CG-THWM's full method, else the first row."""
    return next((row for row in design.rows if row.on_top), design.rows[0])


def resample(scores: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """(reps, runs, tasks): runs drawn with replacement within each task (rliable's stratified bootstrap)."""
    runs, tasks = scores.shape
    return scores[rng.integers(runs, size=(reps, runs, tasks)), np.arange(tasks)]


def iqm(samples: np.ndarray) -> np.ndarray:
    """The interquartile mean of each (runs, tasks) sample, as rliable's aggregate_iqm (25% cut at each end)."""
    from scipy.stats import trim_mean

    return trim_mean(samples.reshape(len(samples), -1), 0.25, axis=1)


def improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) of each pair of samples (reps, runs, tasks), ties counting one half, averaged over
    tasks: the Mann-Whitney U statistic over n m, as rliable's probability_of_improvement."""
    greater = (x[:, :, None, :] > y[:, None, :, :]).mean(axis=(1, 2))
    ties = (x[:, :, None, :] == y[:, None, :, :]).mean(axis=(1, 2))
    return (greater + 0.5 * ties).mean(axis=-1)


def interval(estimates: np.ndarray) -> tuple[float, float]:
    """The 95% percentile interval of bootstrap estimates."""
    low, high = np.percentile(estimates, [2.5, 97.5], axis=0)
    return low, high


def results(design: Design, scores: dict[str, np.ndarray], reps: int, seed: int = 0) -> pd.DataFrame:
    """Final success per row: n of the declared seeds, mean ± std, IQM [95% CI] and the probability
    that the reference row improves on it [95% CI]. The point estimates are rliable's; the intervals
    a stratified bootstrap over runs (``reps`` resamples, vectorised; the same as rliable's
    get_interval_estimates, which calls the statistic once per resample)."""
    from rliable import metrics

    ref = reference(design).label
    rows = []
    for row in design.rows:
        x = scores[row.label]
        entry = {"label": row.label, "method": row.method, "ablation": row.ablation, "n": len(x),
                 "n_declared": design.seeds, "mean": np.nan, "std": np.nan, "iqm": np.nan, "iqm_low": np.nan,
                 "iqm_high": np.nan, "p_improve": np.nan, "p_low": np.nan, "p_high": np.nan}
        rng = np.random.default_rng(seed)
        if len(x):
            low, high = interval(iqm(resample(x, reps, rng)))
            entry |= {"mean": x.mean(), "std": x.std(ddof=STD_DDOF), "iqm": metrics.aggregate_iqm(x),
                      "iqm_low": low, "iqm_high": high}
        if len(x) and len(scores[ref]) and row.label != ref:
            y = scores[ref]
            low, high = interval(improvement(resample(y, reps, rng), resample(x, reps, rng)))
            entry |= {"p_improve": metrics.probability_of_improvement(y, x), "p_low": low, "p_high": high}
        rows.append(entry)
    return pd.DataFrame(rows)


def claims(design: Design, runs: Runs, reps: int, seed: int = 0) -> pd.DataFrame:
    """Per declared claim (better row against worse row) and claim metric: each side's n, mean and IQM
    [95% CI] of the final evaluation, and P(better > worse) [95% CI] (the stratified bootstrap of
    ``results``); NaN where a side has no finished run."""
    from rliable import metrics

    out = []
    for name, better, worse in design.claims:
        for key, metric in CLAIM_METRICS.items():
            if key not in runs.curves:
                continue
            scores = final_scores(design, runs, key)
            x, y = scores[better.label], scores[worse.label]
            entry = {"claim": name, "metric": metric, "better": better.label, "worse": worse.label,
                     "n_better": len(x), "n_worse": len(y), "n_declared": design.seeds,
                     "p_improve": np.nan, "p_low": np.nan, "p_high": np.nan}
            rng = np.random.default_rng(seed)
            for side, values in (("better", x), ("worse", y)):
                low, high = interval(iqm(resample(values, reps, rng))) if len(values) else (np.nan, np.nan)
                entry |= {f"{side}_mean": values.mean() if len(values) else np.nan,
                          f"{side}_iqm": metrics.aggregate_iqm(values) if len(values) else np.nan,
                          f"{side}_iqm_low": low, f"{side}_iqm_high": high}
            if len(x) and len(y):
                low, high = interval(improvement(resample(x, reps, rng), resample(y, reps, rng)))
                entry |= {"p_improve": metrics.probability_of_improvement(x, y), "p_low": low, "p_high": high}
            out.append(entry)
    return pd.DataFrame(out)


def performance_profiles(scores: dict[str, np.ndarray], taus: np.ndarray, reps: int,
                         seed: int = 0) -> pd.DataFrame:
    """Per row and threshold tau: the fraction of runs whose final success exceeds tau [95% CI]."""
    frames = []
    for label, x in scores.items():
        if not len(x):
            continue
        fraction = lambda samples: (samples.reshape(len(samples), -1)[:, :, None] > taus).mean(axis=1)
        low, high = interval(fraction(resample(x, reps, np.random.default_rng(seed))))
        frames.append(pd.DataFrame({"label": label, "tau": taus, "fraction": fraction(x[None])[0], "low": low,
                                    "high": high}))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["label", "tau", "fraction",
                                                                                      "low", "high"])
