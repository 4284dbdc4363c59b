"""Wall time of the same multirun with the local (one after another) and parallel launchers.

    python -m platform.bench.launchers [--jobs "method=sac,ppo seed=0-1"] [--budget smoke] [--rounds 1]

Each round runs the sweep once per launcher, alternating which goes first, each into a store of
its own, and checks every job finished. Prints the wall times and the speed-up. The local
launcher keeps torch's default threads (all cores for one job); the parallel one gives each job
cores // max_parallel threads.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from platform import launch
from platform.config import REPO_ROOT



def _sweep_seconds(launcher: str, jobs: list[str], budget: str, tmp: Path) -> float:
    uri = f"sqlite:///{tmp / launcher / 'mlflow.db'}"
    command = [sys.executable, "-m", "platform.run", "-m", *jobs, f"budget={budget}", f"hydra/launcher={launcher}",
               f"tracking.uri={uri}", f"hydra.sweep.dir={tmp / launcher / 'multirun'}", "resume=never"]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=REPO_ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{launcher} sweep failed:\n{done.stderr[-3000:]}")
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    runs = [r for e in client.search_experiments() for r in client.search_runs([e.experiment_id])]
    if not runs or any(r.info.status != "FINISHED" for r in runs):
        raise SystemExit(f"{launcher}: not every job finished: {[r.info.status for r in runs]}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", default="method=sac,ppo seed=0-1", help="the sweep's overrides")
    parser.add_argument("--budget", default="smoke")
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    jobs = args.jobs.split()
    max_parallel, threads = launch.parallelism("parallel", None, None)
    print(f"{launch.cores()} cores; parallel launcher: {max_parallel} jobs at once, {threads} torch thread(s) each")
    times = {"local": [], "parallel": []}
    for round_ in range(args.rounds):
        order = ["local", "parallel"] if round_ % 2 == 0 else ["parallel", "local"]
        for launcher in order:
            with tempfile.TemporaryDirectory() as tmp:
                times[launcher].append(_sweep_seconds(launcher, jobs, args.budget, Path(tmp)))
            print(f"round {round_ + 1}: {launcher:8s} {times[launcher][-1]:7.1f} s", flush=True)
    local, parallel = statistics.median(times["local"]), statistics.median(times["parallel"])
    print(f"sweep '{args.jobs}' budget={args.budget}: local {local:.1f} s, parallel {parallel:.1f} s, "
          f"speed-up {local / parallel:.2f}x (median of {args.rounds} round(s))")


if __name__ == "__main__":
    main()
