"""Many jobs logging at once to one sqlite store, or to one MLflow server, lose nothing."""
import subprocess
import sys

import pytest
from mlflow.tracking import MlflowClient

from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import ROOT, mlflow_server, sqlite_uri

pytestmark = pytest.mark.integration
JOBS, STEPS, KEYS = 8, 100, ("a", "b", "c")

# One job: a tracking.Run that sends a batch after every step (flush_every_s=0), the worst case.
WRITER = """
import sys
from platform import tracking
uri, job = sys.argv[1], int(sys.argv[2])
run = tracking.Run(uri, "concurrency", f"job{job}", {"job": job, "method": "writer", "seed": job}, {"job": job},
                   key=f"k{job}", resume=False, flush_every_s=0)
for step in range(1, %d + 1):
    run.log_metrics({key: step * 10 + job for key in %r}, step)
run.finish()
""" % (STEPS, KEYS)


def _log_concurrently(uri: str) -> None:
    writers = [subprocess.Popen([sys.executable, "-c", WRITER, uri, str(job)], cwd=ROOT,
                                stderr=subprocess.PIPE, text=True) for job in range(JOBS)]
    for writer in writers:
        _, err = writer.communicate(timeout=600)
        assert writer.returncode == 0, err[-2000:]


def _assert_every_point_arrived(uri: str) -> None:
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("concurrency").experiment_id], JOB_RUNS)
    assert sorted(r.data.tags["job"] for r in runs) == [str(j) for j in range(JOBS)]
    for run in runs:
        job = int(run.data.tags["job"])
        assert run.info.status == "FINISHED"
        for key in KEYS:
            history = client.get_metric_history(run.info.run_id, key)
            assert sorted((m.step, m.value) for m in history) == [(s, s * 10 + job) for s in range(1, STEPS + 1)]


def test_eight_jobs_into_one_sqlite_store_lose_no_point(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    _log_concurrently(uri)
    _assert_every_point_arrived(uri)


def test_eight_jobs_into_one_server_lose_no_point(tmp_path):
    with mlflow_server(tmp_path) as uri:
        _log_concurrently(uri)
        _assert_every_point_arrived(uri)
        # platform.status reads the same matrix through the server.
        status = subprocess.run([sys.executable, "-m", "platform.status", "--tracking-uri", uri], cwd=ROOT,
                                capture_output=True, text=True, timeout=120)
        assert status.returncode == 0, status.stderr
        assert status.stdout.splitlines()[0] == "experiment concurrency: 8 finished"
        assert "writer / none" in status.stdout
