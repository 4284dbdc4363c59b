"""Relaunching a command continues its runs: a SIGKILLed job resumes from its periodic checkpoint into
the same MLflow run with one continuous metric history; a finished job is skipped."""
import re
import signal
import time

import pytest
from mlflow.tracking import MlflowClient

from tests.helpers import run_platform, sqlite_uri, start_platform

pytestmark = pytest.mark.integration


def assert_continuous(client, run_id: str) -> None:
    """Every metric's steps rise strictly: nothing logged twice."""
    for key in client.get_run(run_id).data.metrics:
        steps = [m.step for m in client.get_metric_history(run_id, key)]
        assert steps == sorted(set(steps)), (key, steps)


def _the_run(client):
    (run,) = client.search_runs([client.get_experiment_by_name("peg_insertion_side").experiment_id])
    return run


def test_a_sigkilled_job_resumes_from_its_periodic_checkpoint_into_the_same_run(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    # Evaluations at 100, 200, 300; checkpoints at 150 and 300; 100-step episodes.
    command = ["method=sac", "budget=smoke", "budget.eval_every=100", "checkpoint.every=150",
               "tracking.flush_every_s=0", f"tracking.uri={uri}"]
    job = start_platform(*command, f"hydra.run.dir={tmp_path / 'first'}", log=tmp_path / "first.log")
    deadline = time.monotonic() + 300
    while "step 200/" not in (tmp_path / "first.log").read_text():  # logged up to 200, checkpointed at 150
        assert job.poll() is None and time.monotonic() < deadline, (tmp_path / "first.log").read_text()[-2000:]
        time.sleep(0.1)
    job.send_signal(signal.SIGKILL)
    job.wait(timeout=60)
    client = MlflowClient(uri)
    killed = _the_run(client)
    assert killed.info.status == "RUNNING"  # SIGKILL leaves no chance to close the run
    assert killed.data.tags["checkpoint_step"] == "150"
    assert [m.step for m in client.get_metric_history(killed.info.run_id, "eval/success_once")] == [100, 200]

    again = run_platform(*command, f"hydra.run.dir={tmp_path / 'second'}")
    assert again.returncode == 0, again.stderr[-3000:]
    assert "1 resume their runs" in again.stderr
    resumed_at = re.search(r"resumed from (\S+) at step (\d+)", again.stderr + again.stdout)
    assert resumed_at and resumed_at.group(2) == "150"
    assert resumed_at.group(1) == killed.data.tags["checkpoint"]  # its own checkpoint, in the first job's dir

    run = _the_run(client)  # still the only run
    assert run.info.run_id == killed.info.run_id and run.info.status == "FINISHED"
    assert run.data.tags["attempts"] == "2"
    assert_continuous(client, run.info.run_id)
    # 151-200 were recomputed but MLflow already held 200: kept once, as first logged.
    assert [m.step for m in client.get_metric_history(run.info.run_id, "eval/success_once")] == [100, 200, 300]
    # The resumed job starts a fresh episode at 151, which ends at 250.
    assert [m.step for m in client.get_metric_history(run.info.run_id, "train/episode_return")] == [100, 200, 250]

    third = run_platform(*command, f"hydra.run.dir={tmp_path / 'third'}")
    assert third.returncode == 0 and "already finished" in third.stderr + third.stdout
    assert _the_run(client).data.tags["attempts"] == "2"


def test_reopening_a_run_drops_points_it_already_holds_and_resume_never_starts_anew(tmp_path):
    from platform import tracking

    uri = sqlite_uri(tmp_path / "mlflow.db")
    first = tracking.Run(uri, "e", "job", {}, {"lr": 1}, key="k", resume=True)
    for step in (10, 20, 30):
        first.log_metrics({"loss": step}, step)
    first.log_metrics({"eval": 1.0}, 20)
    first.finish("KILLED")

    reopened = tracking.Run(uri, "e", "job", {}, {"lr": 1}, key="k", resume=True)
    assert reopened.run_id == first.run_id and not reopened.finished
    for step in (20, 30, 40):  # recomputed after a checkpoint at step 10: 20 and 30 are already there
        reopened.log_metrics({"loss": step + 0.5, "eval": 2.0}, step)
    reopened.finish()
    client = MlflowClient(uri)
    assert [(m.step, m.value) for m in client.get_metric_history(first.run_id, "loss")] == [
        (10, 10), (20, 20), (30, 30), (40, 40.5)]
    assert [(m.step, m.value) for m in client.get_metric_history(first.run_id, "eval")] == [
        (20, 1.0), (30, 2.0), (40, 2.0)]
    assert client.get_run(first.run_id).data.tags["attempts"] == "2"

    assert tracking.Run(uri, "e", "job", {}, {}, key="k", resume=True).finished
    fresh = tracking.Run(uri, "e", "job", {}, {"lr": 1}, key="k", resume=False)
    assert fresh.run_id != first.run_id and not fresh.finished
    assert [r.info.run_id for r in tracking.find_runs(uri, "e")["k"]] == [fresh.run_id, first.run_id]


def test_the_run_key_changes_with_what_a_job_computes_only():
    from platform import tracking
    from platform.config import apply_budget, compose

    def key(*overrides, commit="abc"):
        cfg = compose(list(overrides))
        apply_budget(cfg)
        return tracking.run_key(cfg, commit)

    base = key("method=sac", "seed=1")
    assert base == key("method=sac", "seed=1")
    assert base == key("method=sac", "seed=1", "tracking.uri=http://elsewhere:5000", "torch_threads=1",
                       "resume=never", "launch.max_parallel=3", "checkpoint.every=7")
    for changed in (key("method=sac", "seed=2"), key("method=ppo", "seed=1"), key("method=sac", "seed=1", commit="abd"),
                    key("method=sac", "seed=1", "budget.total_steps=301"), key("method=sac", "seed=1", "ablation=haptic"),
                    key("method=sac", "seed=1", "method.learning_rate=1e-4")):
        assert changed != base
