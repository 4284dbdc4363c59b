"""MLflow, and nothing else in the project talks to it: run identity, batched logging, resume.

One job is one MLflow run. Metrics are buffered and sent with ``log_batch`` (per-step
``log_metric`` over HTTP is ~30x slower); params are the flattened resolved config.

A run is found again by its run key (tag ``run_key``): a hash of everything that decides what it
computes (the config minus where it logs, checkpoints and launches) and of the code's git commit.
A resumed job reopens that run. Its metric history stays one series per metric: points at or
below the step MLflow already holds for that metric are dropped, so the steps between the last
checkpoint and an interruption are kept once (as first logged) and never logged twice.
"""
from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

from omegaconf import OmegaConf

from platform.config import REPO_ROOT

EMBEDDED_DIR = REPO_ROOT / "mlruns"
EMBEDDED_URI = f"sqlite:///{EMBEDDED_DIR / 'mlflow.db'}"
MAX_METRICS_PER_BATCH = 1000  # MLflow's limits for one log_batch call
MAX_PARAMS_PER_BATCH = 100
MAX_TAGS_PER_BATCH = 100
# Config keys that do not change what a job computes: where it logs, checkpoints and launches.
# trial: a killed study trial, asked again with its parameters, continues its own run
NOT_IDENTITY = ("tracking", "checkpoint.path", "checkpoint.every", "resume", "launch", "torch_threads", "device",
                "trial", "fused_kernels")  # fused_kernels: the two paths agree to ~1e-5


JOB_RUNS = "tags.run_key != ''"  # a filter for the runs of jobs: not a multirun's or a study's parent
# MLflow 3's UI opens an experiment without this tag in its GenAI view (traces, prompts): ours are
# classic ML experiments (runs, metrics, charts)
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}


class TrackingUnavailable(Exception):
    """The tracking store cannot be reached; the message says how to fix it."""


def resolve_uri(uri: str | None) -> str:
    return EMBEDDED_URI if uri in (None, "", "embedded") else str(uri)


def check_reachable(uri: str) -> None:
    """Fails fast, before any run exists, when the store cannot be used."""
    if uri.startswith(("http://", "https://")):
        try:
            with urllib.request.urlopen(uri.rstrip("/") + "/health", timeout=5) as response:
                if response.status == 200:
                    return
                reason = f"HTTP {response.status}"
        except (urllib.error.URLError, socket.timeout, ConnectionError) as exc:
            reason = str(getattr(exc, "reason", exc))
        raise TrackingUnavailable(
            f"MLflow server {uri} is unreachable ({reason}); start it with "
            f"'mlflow server --host 127.0.0.1 --port 5000' or drop tracking.uri to use the embedded store")
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):])
        try:
            db.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TrackingUnavailable(f"cannot create the MLflow store directory {db.parent} ({exc}); "
                                      f"pass a writable tracking.uri=sqlite:////path/to/mlflow.db") from exc
        return
    raise TrackingUnavailable(f"unsupported tracking.uri {uri!r}; use http(s)://host:port, "
                              f"sqlite:////abs/path.db, or leave it null for the embedded store")


def open_client(uri: str):
    """An MlflowClient whose store exists. Creating a sqlite store (MLflow's schema migrations) is
    serialised with a file lock, so jobs started at once on a fresh store do not race."""
    from mlflow.tracking import MlflowClient

    if not uri.startswith("sqlite:///"):
        return MlflowClient(tracking_uri=uri)
    import fcntl  # POSIX only: imported where a sqlite store is opened, not at import

    with open(Path(uri[len("sqlite:///"):]).with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        client = MlflowClient(tracking_uri=uri)
        client.search_experiments(max_results=1)  # creates and migrates the database if needed
    return client


def _artifact_location(uri: str) -> str | None:
    """Beside a sqlite file (MLflow's default would be ./mlruns in the job's directory); a server decides its own."""
    if uri.startswith("sqlite:///"):
        return (Path(uri[len("sqlite:///"):]).parent / "artifacts").as_uri()
    return None


def flatten(tree: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                             text=True, timeout=5)
        commit = out.stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return (commit + ("-dirty" if dirty else "")) if commit else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def experiment_id(client, name: str, uri: str) -> str:
    """The experiment's id, created if missing; parallel jobs may race to create it."""
    from mlflow.exceptions import MlflowException

    found = client.get_experiment_by_name(name)
    if found is not None:
        if "mlflow.experimentKind" not in found.tags:  # one created before the tag, or by hand
            _retrying(client.set_experiment_tag, found.experiment_id, *next(iter(EXPERIMENT_KIND.items())))
        return found.experiment_id
    try:
        return client.create_experiment(name, artifact_location=_artifact_location(uri), tags=EXPERIMENT_KIND)
    except MlflowException:
        found = client.get_experiment_by_name(name)  # another job created it first
        if found is None:
            raise
        return found.experiment_id


def _is_identity(key: str) -> bool:
    return not any(key == p or key.startswith(p + ".") for p in NOT_IDENTITY)


def run_key(cfg, commit: str) -> str:
    """The run's identity: what it computes (its config, minus NOT_IDENTITY) and the code's commit."""
    identity = {}
    for key in flatten(OmegaConf.to_container(cfg, resolve=False)):
        if _is_identity(key):
            value = OmegaConf.select(cfg, key)
            identity[key] = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
    text = json.dumps({"config": identity, "commit": commit}, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _retrying(call, *args, **kwargs):
    """Many jobs writing to one sqlite file can still meet 'database is locked' past MLflow's busy
    timeout; such a write is retried, never dropped."""
    from mlflow.exceptions import MlflowException

    for attempt in range(8):
        try:
            return call(*args, **kwargs)
        except MlflowException as error:
            if "locked" not in str(error) or attempt == 7:
                raise
            time.sleep(0.5 * 2 ** attempt)


def all_runs(client, experiment_id: str, filter_string: str = "") -> list:
    """Every run of the experiment that matches, newest first (all result pages)."""
    runs, token = [], None
    while True:
        page = client.search_runs([experiment_id], filter_string=filter_string, max_results=1000,
                                  order_by=["attributes.start_time DESC"], page_token=token)
        runs += list(page)
        token = page.token
        if not token:
            return runs


def find_runs(uri: str, experiment: str) -> dict[str, list]:
    """run key -> that key's runs in the experiment, newest first (runs without a key are left out)."""
    client = open_client(resolve_uri(uri))
    found = client.get_experiment_by_name(experiment)
    by_key = {}
    for run in all_runs(client, found.experiment_id, JOB_RUNS) if found else []:
        by_key.setdefault(run.data.tags["run_key"], []).append(run)
    return by_key


def resumable(runs: list):
    """The run a job with these runs' key continues: the newest one (None if there is none)."""
    return runs[0] if runs else None


def multirun_key(argv: list[str], commit: str) -> str:
    """A multirun's identity: its command line (after the preflight) and the code's commit. The
    same command run again (to resume it) finds its parent run again."""
    text = json.dumps({"argv": sorted(argv), "commit": commit})
    return hashlib.sha1(text.encode()).hexdigest()[:16]


PARENT_TAGS = {"method": "method.name", "env": "env.name", "ablation": "ablation.name", "seed": "seed",
               "budget": "budget.name"}  # a parent's tag: its jobs' values, comma-separated


def _values(configs: list, field: str) -> str:
    return ",".join(sorted({str(OmegaConf.select(c, field)) for c in configs}))


def find_run(client, experiment_id: str, **tags: str):
    """The newest run of the experiment whose tags have these values, or None: how a multirun's parent
    and a study's run are found again when the same command runs a second time."""
    query = " and ".join(f"tags.{name} = '{value}'" for name, value in tags.items())
    found = client.search_runs([experiment_id], query, max_results=1)
    return found[0] if found else None


def open_multirun_parents(configs: list, key: str, command: str, commit: str) -> list[tuple[str, str]]:
    """A parent run per (store, experiment) the jobs log to, created before they start (so parallel
    jobs never race to create it) or reopened when the same command runs again: (uri, run id)."""
    groups = {}
    for cfg in configs:
        groups.setdefault((resolve_uri(cfg.tracking.uri), cfg.tracking.experiment), []).append(cfg)
    parents = []
    for (uri, name), jobs in groups.items():
        client = open_client(uri)
        experiment = experiment_id(client, name, uri)
        previous = find_run(client, experiment, multirun_key=key)
        tags = {"multirun_key": key, "overrides": command, "jobs": len(jobs), "git_commit": commit,
                **{tag: _values(jobs, field) for tag, field in PARENT_TAGS.items()},
                "mlflow.note.content": f"Multirun of {len(jobs)} jobs: `{command}`. Each job is a child run; "
                                       "its hydra_output_dir tag is where its log and checkpoint are."}
        if previous is None:
            swept = " ".join(o for o in command.split() if "," in o)  # what varies between the children
            run_name = f"{tags['method']}-{tags['env']} multirun {swept}"[:250]
            run_id = _retrying(client.create_run, experiment, run_name=run_name,
                               tags={k: str(v) for k, v in tags.items()}).info.run_id
        else:
            run_id = previous.info.run_id
            _retrying(client.update_run, run_id, status="RUNNING")
        parents.append((uri, run_id))
    return parents


def multirun_parent(uri: str | None, experiment: str, key: str, hydra_sweep_dir: str) -> str | None:
    """The run id of the parent the preflight opened for this job's multirun (None if it is gone);
    every job records the sweep's directory on it (one value: the same for all)."""
    uri = resolve_uri(uri)
    client = open_client(uri)
    parent = find_run(client, experiment_id(client, experiment, uri), multirun_key=key)
    if parent is None:
        return None
    _retrying(client.set_tag, parent.info.run_id, "hydra_sweep_dir", hydra_sweep_dir)
    return parent.info.run_id


def finish_parents(parents: list[tuple[str, str]], status: str) -> None:
    for uri, run_id in parents:
        _retrying(open_client(uri).set_terminated, run_id, status=status)


class Run:
    """One MLflow run: ``log_metrics`` buffers, ``flush`` sends, ``finish`` closes.

    With ``resume``, the newest run of ``key`` is reopened instead of creating one: a finished run is
    left untouched (``finished`` is True and the job has nothing to do), an unfinished one is set
    RUNNING again and its ``checkpoint`` tag says where to continue from."""

    def __init__(self, uri: str | None, experiment: str, run_name: str, tags: dict, params: dict,
                 key: str, resume: bool, flush_every_s: float = 10.0):
        self.uri = resolve_uri(uri)
        check_reachable(self.uri)
        self.client = open_client(self.uri)
        previous = resumable(find_runs(self.uri, experiment).get(key, [])) if resume else None
        self.finished = previous is not None and previous.info.status == "FINISHED"
        self.reopened = previous is not None and not self.finished
        self.checkpoint = previous.data.tags.get("checkpoint") if previous is not None else None
        self._logged_up_to: dict[str, int] = {}
        tags = {k: str(v) for k, v in tags.items()} | {"run_key": key}
        if previous is None:
            self.run_id = _retrying(self.client.create_run, experiment_id(self.client, experiment, self.uri),
                                    run_name=run_name, tags=tags | {"attempts": "1"}).info.run_id
            self._log_params(params)
        else:
            self.run_id = previous.info.run_id
            if self.reopened:  # params stay as first logged (MLflow forbids changing them)
                attempts = int(previous.data.tags.get("attempts", "1")) + 1
                self._log_tags(tags | {"attempts": str(attempts), "error": ""})
                _retrying(self.client.update_run, self.run_id, status="RUNNING")
                self._logged_up_to = self._last_steps(previous.data.metrics)
        self.flush_every_s = flush_every_s
        self._system_metrics = None
        self._pending = []
        self._last_flush = time.monotonic()

    def _last_steps(self, metric_names) -> dict[str, int]:
        return {name: max(m.step for m in _retrying(self.client.get_metric_history, self.run_id, name))
                for name in metric_names}

    def _log_params(self, params: dict) -> None:
        from mlflow.entities import Param

        items = [Param(k, str(v)[:6000]) for k, v in sorted(params.items())]
        for i in range(0, len(items), MAX_PARAMS_PER_BATCH):
            _retrying(self.client.log_batch, self.run_id, params=items[i:i + MAX_PARAMS_PER_BATCH])

    def _log_tags(self, tags: dict) -> None:
        from mlflow.entities import RunTag

        items = [RunTag(k, str(v)) for k, v in tags.items()]
        for i in range(0, len(items), MAX_TAGS_PER_BATCH):
            _retrying(self.client.log_batch, self.run_id, tags=items[i:i + MAX_TAGS_PER_BATCH])

    def log_metrics(self, metrics: dict, step: int) -> None:
        from mlflow.entities import Metric

        now_ms = int(time.time() * 1000)
        self._pending += [Metric(k, float(v), now_ms, int(step)) for k, v in metrics.items()
                          if step > self._logged_up_to.get(k, -1)]
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        while self._pending:
            chunk = self._pending[:MAX_METRICS_PER_BATCH]
            _retrying(self.client.log_batch, self.run_id, metrics=chunk)
            del self._pending[:len(chunk)]
        self._last_flush = time.monotonic()

    def set_tags(self, tags: dict) -> None:
        self._log_tags(tags)

    def set_tag(self, key: str, value) -> None:
        self._log_tags({key: value})

    def log_text(self, text: str, artifact_file: str) -> None:
        self.client.log_text(self.run_id, text, artifact_file)

    def log_figure(self, figure, artifact_file: str) -> None:
        import matplotlib.pyplot as plt

        self.client.log_figure(self.run_id, figure, artifact_file)
        plt.close(figure)

    def log_file(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(path), artifact_path)

    def log_system_metrics(self, every_s: float) -> None:
        """CPU, memory, disk, network (and GPU) as ``system/*`` metrics every ``every_s`` seconds,
        from MLflow's own monitor thread, until ``finish``; 0: off."""
        if every_s <= 0:
            return
        from mlflow.system_metrics.system_metrics_monitor import SystemMetricsMonitor

        self._system_metrics = SystemMetricsMonitor(self.run_id, sampling_interval=every_s,
                                                    resume_logging=self.reopened, tracking_uri=self.uri)
        self._system_metrics.start()

    def finish(self, status: str = "FINISHED", error: str | None = None) -> None:
        """Sends what is buffered, then closes the run; buffered metrics survive a failed job.
        ``error``: a failed job's one-line reason, shown by ``platform.status``."""
        try:
            if self._system_metrics is not None:
                self._system_metrics.finish()
            self.flush()
            if error:
                self.set_tag("error", error)
        finally:
            _retrying(self.client.set_terminated, self.run_id, status=status)
