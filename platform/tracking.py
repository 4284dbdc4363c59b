"""MLflow, and nothing else in the project talks to it: run identity, batched logging.

One job is one MLflow run. Metrics are buffered and sent with ``log_batch`` (per-step
``log_metric`` over HTTP is ~30x slower); params are the flattened resolved config.
"""
from __future__ import annotations

import os
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
EMBEDDED_DIR = REPO_ROOT / "mlruns"
EMBEDDED_URI = f"sqlite:///{EMBEDDED_DIR / 'mlflow.db'}"
MAX_METRICS_PER_BATCH = 1000  # MLflow's limits for one log_batch call
MAX_PARAMS_PER_BATCH = 100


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


def _client(uri: str):
    """An MlflowClient whose store exists. Creating a sqlite store (MLflow's schema migrations) is
    serialised with a file lock, so jobs started at once on a fresh store do not race."""
    import fcntl

    from mlflow.tracking import MlflowClient

    if not uri.startswith("sqlite:///"):
        return MlflowClient(tracking_uri=uri)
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


def _experiment_id(client, name: str, uri: str) -> str:
    """The experiment's id, created if missing; parallel jobs may race to create it."""
    from mlflow.exceptions import MlflowException

    found = client.get_experiment_by_name(name)
    if found is not None:
        return found.experiment_id
    try:
        return client.create_experiment(name, artifact_location=_artifact_location(uri))
    except MlflowException:
        found = client.get_experiment_by_name(name)  # another job created it first
        if found is None:
            raise
        return found.experiment_id


class Run:
    """One MLflow run: ``log_metrics`` buffers, ``flush`` sends, ``finish`` closes."""

    def __init__(self, uri: str | None, experiment: str, run_name: str, tags: dict, params: dict,
                 flush_every_s: float = 10.0):
        self.uri = resolve_uri(uri)
        check_reachable(self.uri)
        self.client = _client(self.uri)
        self.run_id = self.client.create_run(_experiment_id(self.client, experiment, self.uri), run_name=run_name,
                                             tags={k: str(v) for k, v in tags.items()}).info.run_id
        self._log_params(params)
        self.flush_every_s = flush_every_s
        self._pending = []
        self._last_flush = time.monotonic()

    def _log_params(self, params: dict) -> None:
        from mlflow.entities import Param

        items = [Param(k, str(v)[:6000]) for k, v in sorted(params.items())]
        for i in range(0, len(items), MAX_PARAMS_PER_BATCH):
            self.client.log_batch(self.run_id, params=items[i:i + MAX_PARAMS_PER_BATCH])

    def log_metrics(self, metrics: dict, step: int) -> None:
        from mlflow.entities import Metric

        now_ms = int(time.time() * 1000)
        self._pending += [Metric(k, float(v), now_ms, int(step)) for k, v in metrics.items()]
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        while self._pending:
            chunk = self._pending[:MAX_METRICS_PER_BATCH]
            self.client.log_batch(self.run_id, metrics=chunk)
            del self._pending[:len(chunk)]
        self._last_flush = time.monotonic()

    def set_tag(self, key: str, value) -> None:
        self.client.set_tag(self.run_id, key, str(value))

    def log_text(self, text: str, artifact_file: str) -> None:
        self.client.log_text(self.run_id, text, artifact_file)

    def log_figure(self, figure, artifact_file: str) -> None:
        import matplotlib.pyplot as plt

        self.client.log_figure(self.run_id, figure, artifact_file)
        plt.close(figure)

    def log_file(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(path), artifact_path)

    def finish(self, status: str = "FINISHED") -> None:
        """Sends what is buffered, then closes the run; buffered metrics survive a failed job."""
        try:
            self.flush()
        finally:
            self.client.set_terminated(self.run_id, status=status)
