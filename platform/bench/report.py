"""``python -m platform.bench.report``: how long ``make figures`` takes on a store of 100 runs with
500 evaluations each (overall and per tier), with batched MLflow reads against one read per run
and metric (the earlier loader), in the same process.

    python -m platform.bench.report [--runs 100] [--points 500] [--store DIR]
"""
from __future__ import annotations

import argparse
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from agents import AGENTS
from platform import tracking
from platform.report.build import report
from platform.report.data import MlflowSource, SUCCESS, TIERS, load_runs


def log_run(client, experiment_id: str, tags: dict, params: dict, curves: dict, status: str = "FINISHED") -> str:
    """One job's run as the platform logs it: ``curves`` maps a metric to (steps, values). It gets a
    ``run_key`` of its own, as every job's run has (a multirun's parent has none)."""
    from mlflow.entities import Metric, Param, RunTag

    tags = {"run_key": uuid.uuid4().hex[:16]} | tags
    run = client.create_run(experiment_id, tags={k: str(v) for k, v in tags.items()})
    now = int(time.time() * 1000)
    metrics = [Metric(key, float(v), now, int(s)) for key, (steps, values) in curves.items()
               for s, v in zip(steps, values)]
    params = [Param(k, str(v)) for k, v in params.items()]
    for i in range(0, max(len(metrics), 1), 1000):  # MLflow's batch limit
        client.log_batch(run.info.run_id, metrics=metrics[i:i + 1000], params=params if i == 0 else [],
                         tags=[RunTag("mlflow.runName", f"{tags['method']}-s{tags['seed']}")] if i == 0 else [])
    client.set_terminated(run.info.run_id, status)
    return run.info.run_id


def build_store(uri: str, n_runs: int, n_points: int, experiment: str = "bench_report") -> None:
    """``n_runs`` runs (every method x 4 ablations x seeds) of noisy rising success curves."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    experiment_id = client.create_experiment(experiment)
    rng = np.random.default_rng(0)
    every, steps = 1000, np.arange(1, n_points + 1) * 1000
    rows = [(m, a) for m in AGENTS for a in ("none", "haptic", "curriculum", "window_1")]
    for i in range(n_runs):
        method, ablation = rows[i % len(rows)]
        curves = {f"eval/{k}": (steps, np.clip(steps / steps[-1] + rng.normal(0, 0.1, n_points), 0, 1))
                  for k in [SUCCESS] + [f"{t}/{SUCCESS}" for t in TIERS]}
        log_run(client, experiment_id, {"method": method, "ablation": ablation, "seed": i // len(rows),
                                        "budget": "bench", "git_commit": "bench"},
                {"budget.eval_every": every, "budget.total_steps": steps[-1], "env.id": "ComplexPegHole-v1",
                 "env.reward_mode": "dense", "env.max_episode_steps": 100, "budget.eval_episodes": 20}, curves)


def per_run_reads(uri: str, experiment: str) -> int:
    """The earlier loader: one get_metric_history per run and metric."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    found = client.get_experiment_by_name(experiment)
    points = 0
    for run in tracking.all_runs(client, found.experiment_id):
        for key in [f"eval/{SUCCESS}"] + [f"eval/{t}/{SUCCESS}" for t in TIERS]:
            points += len(client.get_metric_history(run.info.run_id, key))
    return points


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--store", type=Path, help="a directory to keep the store in (default: a temporary one)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.store or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        uri = f"sqlite:///{root / 'mlflow.db'}"
        tick = time.perf_counter()
        from mlflow.tracking import MlflowClient

        if MlflowClient(uri).get_experiment_by_name("bench_report") is None:  # a kept --store is reused
            build_store(uri, args.runs, args.points)
        print(f"store: {args.runs} runs x {args.points} evaluations x {1 + len(TIERS)} metrics, "
              f"ready in {time.perf_counter() - tick:.1f} s")
        tick = time.perf_counter()
        points = per_run_reads(uri, "bench_report")
        per_run = time.perf_counter() - tick
        tick = time.perf_counter()
        source = MlflowSource(uri)
        runs = load_runs(source, source.run_table("bench_report"))
        batched = time.perf_counter() - tick
        assert sum(len(c) for c in runs.curves.values()) == points
        print(f"reading {points} points: per run and metric {per_run:.2f} s, batched {batched:.2f} s "
              f"({per_run / batched:.1f}x)")
        tick = time.perf_counter()
        paths = report(["bench_report"], source, root / "figures", reps=2000)
        print(f"make figures (read, statistics, {len(paths)} files): {time.perf_counter() - tick:.2f} s")


if __name__ == "__main__":
    main()
