"""A command's jobs as one table, read from the tracking store: live while a sweep runs, once more
when it ends, and from ``python -m platform.status --sweep DIR [--watch]`` for a sweep elsewhere (a
SLURM job reports only through the store).

A job's row: method / ablation / seed, its state, step / total, the last evaluation's return and
success, the time left at its recent rate, and its run's address. The preflight plans the jobs
(``Job``: what the command launches, and what an earlier launch already finished); the rows
follow each job's run by its run key, the identity ``resume=auto`` uses.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

from platform import tracking
from platform.config import outside_design
from platform.training_stats import clock

UI_ADDRESS = "http://127.0.0.1:5000"  # where `make ui` serves a sqlite store


@dataclass
class Job:
    """One job of a command, as the preflight found it."""
    overrides: list[str]      # the job's own, as Hydra gives them (without the multirun's key)
    method: str
    ablation: str
    seed: int
    env: str
    budget: str
    uri: str                  # the store its run logs to, and the experiment
    experiment: str
    key: str                  # its run key (tracking.run_key)
    total_steps: int
    plan: str = "new"         # new | resume | finished (skipped, not launched) | outside (the design's; no run)
    extra: str = ""           # what else tells it from its siblings (a swept key besides method, ablation, seed)
    previous: object | None = None  # the run it continues or skips

    @property
    def name(self) -> str:
        return " / ".join([self.method, self.ablation, f"seed {self.seed}"]) + (f" {self.extra}" if self.extra else "")


MATRIX_KEYS = {"method", "ablation", "seed"}  # what a job's name says; other swept keys are added to it


def plan_jobs(jobs: list[list[str]], configs: list, overrides: list[str], commit: str) -> list[Job]:
    """Each job (its overrides, its composed config) as a ``Job``, its run key at ``commit``: whether
    it lies outside its experiment's design, or has a run to skip or continue (``resume=auto``)."""
    swept = {o.partition("=")[0] for o in overrides if "," in o.partition("=")[2]} - MATRIX_KEYS
    runs_by_experiment, plan = {}, []
    for job, cfg in zip(jobs, configs):
        where = (tracking.resolve_uri(cfg.tracking.uri), cfg.tracking.experiment)
        if cfg.resume == "auto" and where not in runs_by_experiment:
            runs_by_experiment[where] = tracking.find_runs(*where)
        key = tracking.run_key(cfg, commit)
        previous = tracking.resumable(runs_by_experiment[where].get(key, [])) if cfg.resume == "auto" else None
        state = "new" if previous is None else "finished" if previous.info.status == "FINISHED" else "resume"
        plan.append(Job(job, cfg.method.name, cfg.ablation.name, cfg.seed, cfg.env.name, cfg.budget.name, *where,
                        key, cfg.budget.total_steps, "outside" if outside_design(cfg) else state,
                        " ".join(o for o in job if o.partition("=")[0] in swept), previous))
    return plan


def identity(overrides) -> frozenset[str]:
    """A job's own overrides, as the preflight and Hydra's sweeper both write them: without Hydra's
    (hydra/launcher=..., hydra.sweep.dir=...), which the sweeper never sees, and the multirun's key,
    which is added after the plan."""
    return frozenset(o for o in overrides if not o.lstrip("+~").startswith(("hydra.", "hydra/"))
                     and not o.startswith("tracking.multirun_key="))


def run_address(uri: str, run) -> str:
    base = uri.rstrip("/") if uri.startswith(("http://", "https://")) else UI_ADDRESS
    return f"{base}/#/experiments/{run.info.experiment_id}/runs/{run.info.run_id}"


def browse_hint(uri: str) -> str:
    """How to open the runs' addresses."""
    if uri.startswith(("http://", "https://")):
        return f"run addresses are on the tracking server {uri}"
    return f"run addresses open in `mlflow ui --backend-store-uri {uri}` ({UI_ADDRESS}; `make ui` for the embedded store)"


def next_steps(uri: str, experiment: str) -> str:
    """The commands that show an experiment's runs, each naming the store unless it is the embedded one."""
    elsewhere = uri != tracking.EMBEDDED_URI
    return (f"status: python -m platform.status --experiment {experiment}" + f" --tracking-uri {uri}" * elsewhere
            + f" | figures: make figures EXPERIMENT={experiment}" + f" TRACKING_URI={uri}" * elsewhere
            + " -> reports/figures/index.md")


@dataclass
class Row:
    job: Job
    run: object | None        # the newest run of the job's key; None before it starts
    in_sweep: bool = True     # shown by the sweep itself (a job without a run is pending, not missing)

    @property
    def state(self) -> str:
        if self.run is None:
            return "pending" if self.in_sweep else "missing"
        state = {"FINISHED": "finished", "RUNNING": "running", "SCHEDULED": "running", "FAILED": "failed",
                 "KILLED": "killed"}[self.run.info.status]
        skipped = self.in_sweep and self.job.plan == "finished" and state == "finished"
        return "skipped (finished)" if skipped else state

    def cells(self) -> list[str]:
        if self.run is None:
            return [self.job.name, self.state, f"0/{self.job.total_steps}", "", "", "", ""]
        tags, metrics = self.run.data.tags, self.run.data.metrics
        step = self.job.total_steps if self.run.info.status == "FINISHED" else tags.get("last_step", "0")
        eta = clock(tags.get("eta_s")) if self.state == "running" and tags.get("eta_s") else ""
        ret, success = metrics.get("eval/return"), metrics.get("eval/success_once")
        return [self.job.name, self.state, f"{step}/{self.job.total_steps}", "" if ret is None else f"{ret:.1f}",
                "" if success is None else f"{success:.2f}", eta, run_address(self.job.uri, self.run)]


HEADER = ["job", "state", "step", "return", "success", "ETA", "run"]


def rows(jobs: list[Job], in_sweep: bool = True) -> list[Row]:
    """Each job with its run as the store has it now (one search per experiment)."""
    runs = {}
    for where in dict.fromkeys((j.uri, j.experiment) for j in jobs):
        runs[where] = tracking.find_runs(*where)
    return [Row(j, tracking.resumable(runs[(j.uri, j.experiment)].get(j.key, [])), in_sweep) for j in jobs]


def table(current: list[Row]) -> list[str]:
    grid = [HEADER] + [row.cells() for row in current]
    widths = [max(len(r[i]) for r in grid) for i in range(len(HEADER))]
    return ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in grid]


def counts(current: list[Row]) -> str:
    tally = {}
    for row in current:
        tally[row.state] = tally.get(row.state, 0) + 1
    return ", ".join(f"{n} {state}" for state, n in tally.items())


def summary(jobs: list[Job], in_sweep: bool = True) -> str:
    """The closing table: every job with its final state, metric and run."""
    current = rows(jobs, in_sweep)
    uris = dict.fromkeys(j.uri for j in jobs)
    errors = [f"error {row.job.name}: {row.run.data.tags.get('error') or 'no error recorded'}"
              for row in current if row.state == "failed"]
    where = dict.fromkeys((j.uri, j.experiment) for j in jobs)
    return "\n".join([f"{len(jobs)} jobs: {counts(current)}", *table(current), *errors,
                      *(browse_hint(uri) for uri in uris), *(next_steps(*w) for w in where)])


@dataclass
class Monitor:
    """Shows ``jobs`` every ``every_s`` while they run, from a thread: the whole table redrawn in
    place on a terminal, else one plain line per job whose state or step changed (for a log)."""
    jobs: list[Job]
    every_s: float = 10.0
    stream: object = sys.stderr
    in_place: bool = False
    _stop: threading.Event = field(default_factory=threading.Event)
    _shown: dict = field(default_factory=dict)
    _drawn: int = 0

    def __enter__(self) -> Monitor:
        self._thread = threading.Thread(target=self._loop, name="progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=30)

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                self.show(rows(self.jobs))
            except Exception as error:  # a busy store: the jobs go on, the table waits for the next turn
                print(f"progress: store not read ({type(error).__name__}); retrying in {self.every_s:.0f} s",
                      file=self.stream, flush=True)

    def show(self, current: list[Row]) -> None:
        if self.in_place:
            lines = table(current)
            erase = f"\x1b[{self._drawn}F\x1b[J" if self._drawn else ""
            print(erase + "\n".join(lines), file=self.stream, flush=True)
            self._drawn = len(lines)
            return
        for row in current:
            cells = row.cells()
            if row.run is not None and self._shown.get(row.job.key) != cells[1:3]:
                self._shown[row.job.key] = cells[1:3]
                said = [cells[1] + " " + cells[2]] + [f"{h} {c}" for h, c in zip(HEADER[3:6], cells[3:6]) if c and c != "?"]
                print(f"progress: {row.job.name}: {', '.join(said)}", file=self.stream, flush=True)


def watch(jobs: list[Job], every_s: float, launching, stream=sys.stdout) -> None:
    """``status --watch``: the table until no job runs, nor waits to while ``launching()`` (the sweep's
    parent run is open); Ctrl-C stops watching, not the jobs."""
    monitor = Monitor(jobs, every_s, stream, in_place=stream.isatty())
    while True:
        current = rows(jobs, in_sweep=False)
        monitor.show(current)
        waiting = any(row.state == "missing" for row in current) and launching()
        if not waiting and not any(row.state == "running" for row in current):
            return
        time.sleep(every_s)


def seconds_per_step(uri: str, job: Job) -> tuple[float, int] | None:
    """The median wall seconds per env step (evaluations included) of the newest finished runs of the
    job's method, env and budget in the store that ran in one go, and how many there were."""
    client = tracking.open_client(uri)
    query = (f"tags.method = '{job.method}' and tags.env = '{job.env}' and tags.budget = '{job.budget}' "
             "and attributes.status = 'FINISHED' and tags.attempts = '1'")
    found = client.search_runs([e.experiment_id for e in client.search_experiments()], query, max_results=10,
                               order_by=["attributes.start_time DESC"])
    per_step = sorted((r.info.end_time - r.info.start_time) / 1000 / int(r.data.tags["total_steps"]) for r in found
                      if r.info.end_time and int(r.data.tags.get("total_steps", 0)) > 0)
    return (per_step[len(per_step) // 2], len(per_step)) if per_step else None


def dry_run(jobs: list[Job], at_once: int | None, threads: int) -> str:
    """What the command would do: each job's plan and estimated time, then the totals (wall time
    with ``at_once`` jobs at a time, None: all at once, and core-hours at ``threads`` a job)."""
    shown = [j for j in jobs if j.plan != "outside"]
    current = rows(shown)
    rates, lines, total_s, unknown = {}, [], 0.0, []
    for row in current:
        job = row.job
        left = 0 if job.plan == "finished" else job.total_steps - int(
            row.run.data.tags.get("last_step", 0) if job.plan == "resume" and row.run is not None else 0)
        what = (job.method, job.env, job.budget)
        if left and what not in rates:
            rates[what] = seconds_per_step(job.uri, job)
        rate = rates.get(what)
        estimate = ""
        if left and rate:
            total_s += left * rate[0]
            estimate = f"{clock(left * rate[0])} ({rate[0]:.2f} s/step, median of {rate[1]} earlier runs)"
        elif left:
            unknown.append(job)
            estimate = "no earlier finished run of this method, env and budget here"
        lines.append([job.name, {"finished": "skip (finished)"}.get(job.plan, job.plan), f"{left} steps", estimate])
    launched = [j for j in shown if j.plan != "finished"]
    widths = [max(len(r[i]) for r in lines) for i in range(4)] if lines else []
    out = [f"dry run: {len(jobs)} jobs: {len(launched)} to launch, {len(shown) - len(launched)} already finished"
           + (f", {len(jobs) - len(shown)} outside the experiment's design" if len(jobs) > len(shown) else "")
           + "; nothing is launched"]
    out += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in lines]
    if launched:
        slots = min(at_once or len(launched), len(launched))
        known = len(launched) - len(unknown)
        out.append(f"estimate for the {known} of {len(launched)} jobs with a measured rate: {clock(total_s)} of "
                   f"job time, ~{clock(total_s / slots)} wall at {slots} at a time, "
                   f"{total_s * threads / 3600:.1f} core-hours at {threads} threads a job")
    return "\n".join(out)
