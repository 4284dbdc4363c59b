"""``python -m platform.status``: the run matrix, read from MLflow alone (a sqlite store or a server).

Rows are method / ablation, columns seeds; each cell is the newest run of that job: finished,
running (last step, ETA), failed (its error is listed below the table), killed, or missing, with its
last evaluation success. ``--sweep DIR`` takes the jobs a Hydra sweep directory declares (its
multirun.yaml), so jobs that never started show as missing; without it the matrix is every
method / ablation and seed found in the experiment. ``--missing`` prints, one job a line, the
overrides that relaunch every job that is missing, failed or killed (``resume=auto`` then skips
what finished and continues what has a checkpoint):

    python -m platform.status --sweep multirun/2026-12-16/10-00-00 --missing | xargs -L1 python -m platform.run
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from platform import tracking
from platform.config import apply_budget, compose, job_override_lists


@dataclass
class Cell:
    experiment: str
    row: str                  # "method / ablation"
    seed: str
    overrides: list[str]      # what relaunches this job
    run: object | None = None

    @property
    def state(self) -> str:
        if self.run is None:
            return "missing"
        return {"FINISHED": "finished", "RUNNING": "running", "SCHEDULED": "running", "FAILED": "failed",
                "KILLED": "killed"}[self.run.info.status]

    def text(self) -> str:
        if self.run is None:
            return "missing"
        tags, metrics = self.run.data.tags, self.run.data.metrics
        success = metrics.get("eval/success_once")
        parts = [self.state]
        if self.state in ("running", "killed") and "last_step" in tags:
            parts.append(f"{tags['last_step']}/{tags.get('total_steps', '?')}")
        if self.state == "running" and "eta_s" in tags:
            parts.append(f"ETA {_duration(int(tags['eta_s']))}")
            if "heartbeat" in tags:
                parts.append(f"({_duration(int(time.time()) - int(tags['heartbeat']))} ago)")
        if success is not None:
            parts.append(f"{success:.2f}")
        return " ".join(parts)


MATRIX_KEYS = {"method", "ablation", "seed"}  # rows are method / ablation, columns seeds


def _duration(seconds: int) -> str:
    hours, rest = divmod(max(0, seconds), 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}"


def _row(tags: dict) -> str:
    return f"{tags.get('method', '?')} / {tags.get('ablation', 'none')}"


def _with_seed(overrides: list[str], seed: str) -> list[str]:
    """A sibling job's overrides, for this seed."""
    if not any(o.partition("=")[0] == "seed" for o in overrides):
        return overrides + [f"seed={seed}"]
    return [f"seed={seed}" if o.partition("=")[0] == "seed" else o for o in overrides]


def experiment_cells(client, experiment) -> list[Cell]:
    """The newest run of each (method / ablation, seed) in the experiment; holes in that grid are missing."""
    newest = {}
    for run in tracking.all_runs(client, experiment.experiment_id, tracking.JOB_RUNS):  # newest first
        tags = run.data.tags
        if "method" in tags and "seed" in tags:
            newest.setdefault((_row(tags), tags["seed"]), run)
    seeds = sorted({seed for _, seed in newest}, key=int)
    cells = []
    for row in sorted({row for row, _ in newest}):
        sibling = next(run for (r, _), run in newest.items() if r == row)
        for seed in seeds:
            run = newest.get((row, seed))
            overrides = (run or sibling).data.tags.get("overrides", "").split()
            cells.append(Cell(experiment.name, row, seed, overrides if run else _with_seed(overrides, seed), run))
    return cells


def sweep_cells(sweep_dir: Path, uri: str | None) -> list[Cell]:
    """Every job the sweep declares, matched to the newest run launched with the same overrides."""
    declared = sweep_dir / "multirun.yaml"
    if not declared.is_file():
        raise SystemExit(f"error: {declared} not found; pass the sweep directory Hydra printed "
                         "(multirun/<date>/<time>)")
    task_overrides = list(OmegaConf.load(declared).hydra.overrides.task)
    # Keys the sweep varies besides the matrix's own axes: each value gets a row of its own.
    swept = {o.partition("=")[0] for o in task_overrides if "," in o.partition("=")[2]} - MATRIX_KEYS
    cells, runs_by_experiment = [], {}
    for job in job_override_lists(task_overrides):
        cfg = compose(job)
        apply_budget(cfg, job)
        where = (tracking.resolve_uri(uri or cfg.tracking.uri), cfg.tracking.experiment)
        if where not in runs_by_experiment:
            client = tracking.open_client(where[0])
            found = client.get_experiment_by_name(where[1])
            newest = {}
            for run in tracking.all_runs(client, found.experiment_id, tracking.JOB_RUNS) if found else []:
                newest.setdefault(tuple(sorted(run.data.tags.get("overrides", "").split())), run)
            runs_by_experiment[where] = newest
        run = runs_by_experiment[where].get(tuple(sorted(job)))
        row = " ".join([f"{cfg.method.name} / {cfg.ablation.name}"] + [o for o in job if o.partition("=")[0] in swept])
        cells.append(Cell(cfg.tracking.experiment, row, str(cfg.seed), job, run))
    return cells


def render(cells: list[Cell]) -> str:
    """One table per experiment, then the failed runs' errors."""
    lines = []
    for experiment in dict.fromkeys(c.experiment for c in cells):
        mine = [c for c in cells if c.experiment == experiment]
        seeds = sorted(dict.fromkeys(c.seed for c in mine), key=int)
        rows = list(dict.fromkeys(c.row for c in mine))
        grid = {(c.row, c.seed): c.text() for c in mine}
        header = ["method / ablation"] + [f"seed {s}" for s in seeds]
        table = [header] + [[row] + [grid.get((row, s), "") for s in seeds] for row in rows]
        widths = [max(len(r[i]) for r in table) for i in range(len(header))]
        counts = {state: sum(c.state == state for c in mine)
                  for state in ("finished", "running", "failed", "killed", "missing")}
        lines.append(f"experiment {experiment}: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n))
        lines += ["  " + "  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in table]
        for c in mine:
            if c.state == "failed":
                lines.append(f"  error {c.row} seed {c.seed}: {c.run.data.tags.get('error') or 'no error recorded'}")
    return "\n".join(lines)


def relaunch_lines(cells: list[Cell]) -> list[str]:
    return [" ".join(c.overrides) for c in cells if c.state in ("missing", "failed", "killed")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m platform.status", description=__doc__.split("\n\n")[0])
    parser.add_argument("--experiment", help="one MLflow experiment (default: every experiment in the store)")
    parser.add_argument("--sweep", type=Path, help="a Hydra sweep directory: its declared jobs make the matrix")
    parser.add_argument("--tracking-uri", help="MLflow store or server (default: the embedded store)")
    parser.add_argument("--missing", action="store_true",
                        help="print the overrides that relaunch missing, failed and killed jobs, one job a line")
    args = parser.parse_args(argv)
    try:
        if args.sweep is not None:
            cells = sweep_cells(args.sweep, args.tracking_uri)
        else:
            uri = tracking.resolve_uri(args.tracking_uri)
            tracking.check_reachable(uri)
            client = tracking.open_client(uri)
            experiments = client.search_experiments()
            if args.experiment:
                experiments = [e for e in experiments if e.name == args.experiment]
                if not experiments:
                    raise SystemExit(f"error: no experiment '{args.experiment}' in {uri}; "
                                     "drop --experiment to see every experiment")
            cells = [c for e in experiments for c in experiment_cells(client, e)]
    except tracking.TrackingUnavailable as error:
        raise SystemExit(f"error: {error}")
    if args.missing:
        print("\n".join(relaunch_lines(cells)))
    else:
        print(render(cells) or "no runs yet")
    return 0


if __name__ == "__main__":
    sys.exit(main())
