"""``python -m platform.status``: the run matrix, read from MLflow alone (a sqlite store or a server).

Rows are method / ablation, columns seeds; each cell is the newest run of that job: finished,
running (last step, ETA), failed (its error is listed below the table), killed, with its last
evaluation success. A cell the experiment declares (conf/experiment/) that has no run is missing;
in an experiment without a declaration, a cell no job was launched for stays blank (-).
``--sweep DIR`` shows the jobs a Hydra sweep directory declares (its multirun.yaml) as the sweep
itself does, a row each, matched to runs by run key; ``--watch`` redraws that table until the sweep
ends (a SLURM sweep's jobs report only through the store). ``--missing`` prints, one job a line, the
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

from platform import progress, tracking
from platform.config import UsageError, apply_budget, compose, compose_job, experiment_pairs, group_options, \
    job_override_lists


@dataclass
class Cell:
    experiment: str
    row: str                  # "method / ablation"
    seed: str
    overrides: list[str]      # what relaunches this job
    run: object | None = None
    declared: bool = True     # the experiment's design has this cell (so without a run it is missing)

    @property
    def state(self) -> str:
        if self.run is None:
            return "missing" if self.declared else "-"
        return {"FINISHED": "finished", "RUNNING": "running", "SCHEDULED": "running", "FAILED": "failed",
                "KILLED": "killed"}[self.run.info.status]

    def text(self) -> str:
        if self.run is None:
            return self.state
        tags, metrics = self.run.data.tags, self.run.data.metrics
        success = metrics.get("eval/success_once")
        parts = [self.state]
        if self.state in ("running", "killed") and "last_step" in tags:
            parts.append(f"{tags['last_step']}/{tags.get('total_steps', '?')}")
        if self.state == "running" and tags.get("eta_s"):
            parts.append(f"ETA {_duration(int(tags['eta_s']))}")
            if "heartbeat" in tags:
                parts.append(f"({_duration(int(time.time()) - int(tags['heartbeat']))} ago)")
        if success is not None:
            parts.append(f"{success:.2f}")
        return " ".join(parts)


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


def declared_cells(experiment: str) -> set[tuple[str, str]] | None:
    """The (row, seed) cells conf/experiment/<experiment>.yaml declares; None without such a file."""
    if experiment not in group_options("experiment"):
        return None
    design = compose([f"+experiment={experiment}"]).experiment
    return {(f"{m} / {a}", str(seed)) for m, a in experiment_pairs(design) for seed in range(design.seeds)}


def experiment_cells(client, experiment) -> list[Cell]:
    """The newest run of each (method / ablation, seed) in the experiment, on the grid of the rows and
    seeds found and declared; a declared cell without a run is missing."""
    newest = {}
    for run in tracking.all_runs(client, experiment.experiment_id, tracking.JOB_RUNS):  # newest first
        tags = run.data.tags
        if "method" in tags and "seed" in tags:
            newest.setdefault((_row(tags), tags["seed"]), run)
    declared = declared_cells(experiment.name) or set()
    grid = set(newest) | declared
    seeds = sorted({seed for _, seed in grid}, key=int)
    cells = []
    for row in sorted({row for row, _ in grid}):
        sibling = next((run for (r, _), run in newest.items() if r == row), None)
        for seed in seeds:
            run = newest.get((row, seed))
            if run is not None:
                overrides = run.data.tags.get("overrides", "").split()
            elif sibling is not None:
                overrides = _with_seed(sibling.data.tags.get("overrides", "").split(), seed)
            else:  # a declared row nothing ran for yet: relaunched by the experiment's command
                method, _, ablation = row.partition(" / ")
                overrides = [f"+experiment={experiment.name}", f"method={method}", f"ablation={ablation}", f"seed={seed}"]
            cells.append(Cell(experiment.name, row, seed, overrides, run, (row, seed) in declared))
    return cells


def sweep_jobs(sweep_dir: Path, uri: str | None) -> list[progress.Job]:
    """Every job the sweep declares (its multirun.yaml), planned as its launch planned it: run keys
    at the commit the sweep ran at (its parent run's), the store of ``uri`` or each job's own."""
    declared = sweep_dir / "multirun.yaml"
    if not declared.is_file():
        raise UsageError(f"{declared} not found; pass the sweep directory Hydra printed (multirun/<date>/<time>)")
    overrides = [o for o in OmegaConf.load(declared).hydra.overrides.task
                 if not o.startswith("tracking.multirun_key=")]
    if uri:
        overrides = [o for o in overrides if not o.startswith("tracking.uri=")] + [f"tracking.uri={uri}"]
    jobs, configs = job_override_lists(overrides), []
    for job in jobs:
        cfg = compose_job(job)[0]
        apply_budget(cfg, job)
        configs.append(cfg)
    return [job for job in progress.plan_jobs(jobs, configs, overrides, _sweep_commit(sweep_dir, configs))
            if job.plan != "outside"]


def _sweep_parent(sweep_dir: Path, where: set[tuple[str, str]]):
    """The sweep's parent run (the one its jobs tagged with the directory), or None before any job started."""
    for uri, name in where:
        client = tracking.open_client(uri)
        found = client.get_experiment_by_name(name)
        for parent in tracking.all_runs(client, found.experiment_id, "tags.multirun_key != ''") if found else []:
            tagged = parent.data.tags.get("hydra_sweep_dir")
            if tagged and Path(tagged).resolve() == sweep_dir.resolve():
                return parent
    return None


def _sweep_commit(sweep_dir: Path, configs: list) -> str:
    """The git commit the sweep's jobs ran at: its parent run's, or this checkout's if none started."""
    parent = _sweep_parent(sweep_dir, {(tracking.resolve_uri(c.tracking.uri), c.tracking.experiment) for c in configs})
    return parent.data.tags["git_commit"] if parent is not None else tracking.git_commit()


def _sweep_open(sweep_dir: Path, jobs: list[progress.Job]):
    """Whether the sweep's parent run is open (its launcher may still start jobs), asked anew each time."""
    def launching() -> bool:
        parent = _sweep_parent(sweep_dir, {(j.uri, j.experiment) for j in jobs})
        return parent is not None and parent.info.status == "RUNNING"
    return launching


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m platform.status", description=__doc__.split("\n\n")[0])
    parser.add_argument("--experiment", help="one MLflow experiment (default: every experiment in the store)")
    parser.add_argument("--sweep", type=Path, help="a Hydra sweep directory: its declared jobs, a row each")
    parser.add_argument("--watch", action="store_true", help="with --sweep: redraw its table until the sweep ends")
    parser.add_argument("--every", type=float, default=10.0, help="seconds between reads with --watch")
    parser.add_argument("--tracking-uri", help="MLflow store or server (default: the embedded store)")
    parser.add_argument("--missing", action="store_true",
                        help="print the overrides that relaunch missing, failed and killed jobs, one job a line")
    args = parser.parse_args(argv)
    if args.watch and args.sweep is None:
        parser.error("--watch follows a sweep: pass --sweep multirun/<date>/<time>")
    try:
        if args.sweep is not None:
            jobs = sweep_jobs(args.sweep, args.tracking_uri)
            if args.missing:
                print("\n".join(" ".join(r.job.overrides) for r in progress.rows(jobs, in_sweep=False)
                                if r.state in ("missing", "failed", "killed")))
            elif args.watch:
                progress.watch(jobs, args.every, _sweep_open(args.sweep, jobs))
            else:
                print(f"sweep {args.sweep}: {progress.summary(jobs, in_sweep=False)}")
            return 0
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
    except (tracking.TrackingUnavailable, UsageError) as error:
        raise SystemExit(f"error: {error}")
    except KeyboardInterrupt:  # --watch: stop watching; the jobs go on
        return 0
    if args.missing:
        print("\n".join(" ".join(c.overrides) for c in cells if c.state in ("missing", "failed", "killed")))
    else:
        print(render(cells) or "no runs yet")
    return 0


if __name__ == "__main__":
    sys.exit(main())
