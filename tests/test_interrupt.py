"""A job killed with SIGTERM (kill, scancel) checkpoints, and ends its run as KILLED, keeping what it logged."""
import signal
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from tests.helpers import sqlite_uri, start_platform

pytestmark = pytest.mark.integration


def test_sigterm_marks_the_run_killed_and_keeps_its_metrics(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    job = start_platform("method=sac", "budget=smoke", "budget.total_steps=100000", "budget.eval_every=50",
                         "tracking.flush_every_s=0", f"tracking.uri={uri}", f"hydra.run.dir={tmp_path / 'run'}",
                         log=tmp_path / "job.log")
    deadline = time.monotonic() + 300
    while "step 50/" not in (tmp_path / "job.log").read_text():  # the first evaluation is logged and flushed
        assert job.poll() is None and time.monotonic() < deadline, (tmp_path / "job.log").read_text()[-2000:]
        time.sleep(1)
    job.send_signal(signal.SIGTERM)
    job.wait(timeout=60)
    client = MlflowClient(uri)
    (run,) = client.search_runs([client.get_experiment_by_name("peg_insertion_side").experiment_id])
    assert run.info.status == "KILLED"
    assert client.get_metric_history(run.info.run_id, "eval/success_once")[0].step == 50
    # It stopped at the end of a step after the first evaluation, with a checkpoint of that step.
    assert int(run.data.tags["checkpoint_step"]) >= 50 and Path(run.data.tags["checkpoint"]).is_file()
