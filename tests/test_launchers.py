"""The parallel launcher: a sweep's jobs as separate processes on this machine, max_parallel at a time."""
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from platform import launch
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import run_platform, sqlite_uri

pytestmark = pytest.mark.integration


def test_parallelism_splits_the_cores_between_jobs_and_threads(monkeypatch):
    monkeypatch.setattr(launch, "cores", lambda: 16)
    assert launch.parallelism("parallel", None, None) == (16, 1)
    assert launch.parallelism("parallel", None, 4) == (4, 4)
    assert launch.parallelism("parallel", 2, None) == (2, 8)
    assert launch.parallelism("parallel", 3, 2) == (3, 2)
    assert launch.parallelism("slurm", None, None) == (None, 16)  # a task's cores are its allocation's
    assert launch.parallelism("local", None, None) == (None, 16)  # one job at a time
    assert launch.parallelism("local", None, 3) == (None, 3)


def test_a_four_job_sweep_runs_two_at_a_time_in_their_own_processes(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    sweep = tmp_path / "multirun"
    result = run_platform("-m", "method=sac,ppo", "seed=0-1", "budget=smoke", "budget.total_steps=100",
                          "budget.eval_every=100", "hydra/launcher=parallel", "launch.max_parallel=2",
                          f"tracking.uri={uri}", f"hydra.sweep.dir={sweep}")
    assert result.returncode == 0, result.stderr[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("peg_insertion_side").experiment_id], JOB_RUNS)
    assert sorted((r.data.tags["method"], r.data.tags["seed"]) for r in runs) == [
        ("ppo", "0"), ("ppo", "1"), ("sac", "0"), ("sac", "1")]
    assert all(r.info.status == "FINISHED" and r.data.tags["launcher"] == "parallel" for r in runs)
    threads = str(max(1, launch.cores() // 2))
    assert all(r.data.tags["torch_threads"] == r.data.params["torch_threads"] == threads for r in runs)
    # Each job ran in a submitit process of its own, with its own log.
    job_ids = {r.data.tags["job_id"] for r in runs}
    assert len(job_ids) == 4
    for job_id in job_ids:
        assert "eval success" in (sweep / ".submitit" / job_id / f"{job_id}_0_log.out").read_text()
    # At most max_parallel=2 runs were alive at any moment, and two did overlap.
    spans = [(r.info.start_time, r.info.end_time) for r in runs]
    overlaps = [sum(start <= t < end for start, end in spans) for t, _ in spans]
    assert max(overlaps) == 2


def test_a_failed_job_does_not_stop_the_sweep_and_the_summary_names_it(tmp_path):
    """A job whose env cannot be built (ManiSkill takes the string as a number) fails as it starts,
    the other runs to its end, and the sweep then exits non-zero in one line."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    result = run_platform("-m", "method=sac", "+env.task_kwargs.reconfiguration_freq=nope,1", "budget=smoke", "budget.total_steps=50",
                          "budget.eval_every=50", "hydra/launcher=parallel", "launch.max_parallel=1",
                          f"tracking.uri={uri}", f"hydra.sweep.dir={tmp_path / 'multirun'}")
    assert result.returncode != 0
    lines = result.stderr.splitlines()
    assert f"sweep {tmp_path / 'multirun'}: 2 jobs: 1 failed, 1 finished" in lines
    failed = next(line for line in lines if line.startswith("sac / none / seed 0 +env.task_kwargs.reconfiguration_freq=nope"))
    assert " failed " in failed and "/runs/" in failed
    assert any(line.startswith("error sac / none / seed 0 +env.task_kwargs.reconfiguration_freq=nope: TypeError")
               for line in lines)
    assert lines[-1].startswith("error: 1 of 2 launched jobs failed") and "Traceback" not in result.stderr
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("peg_insertion_side").experiment_id], JOB_RUNS)
    assert sorted(r.info.status for r in runs) == ["FAILED", "FINISHED"]
