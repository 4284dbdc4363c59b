"""A job killed with SIGTERM (kill, scancel) checkpoints, and ends its run as KILLED, keeping what it logged."""
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from tests.helpers import ROOT, sqlite_uri, start_platform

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


def test_the_requeue_command_outlives_the_sigterm_that_its_requeue_sends():
    """submitit requeues from inside the job (`scontrol requeue` in its SIGUSR2 handler), and SLURM then
    SIGTERMs every process of the job: a CI run lost a requeue when that reached scontrol first."""
    script = textwrap.dedent("""
        import os, signal, subprocess, conftest
        from platform import launch
        def requeue(signum, frame):  # submitit's handler; for scontrol, a child that gets its SIGTERM mid-call
            done = subprocess.run(["sh", "-c", "kill -TERM $$; echo finished"], capture_output=True, text=True)
            print(done.stdout.strip() or f"killed ({done.returncode})")
        signal.signal(signal.SIGUSR2, requeue)
        with launch.StopRequest() as stop:
            os.kill(os.getpid(), signal.SIGUSR2)
            assert stop.signum == signal.SIGUSR2
            stop.chain()
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "finished", done.stdout + done.stderr[-2000:]
