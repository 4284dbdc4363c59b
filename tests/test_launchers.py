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
    assert launch.parallelism("slurm", None, None) == (None, None)  # SLURM and torch decide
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
    assert all(r.data.tags["torch_threads"] == str(max(1, launch.cores() // 2)) for r in runs)
    # Each job ran in a submitit process of its own, with its own log.
    job_ids = {r.data.tags["job_id"] for r in runs}
    assert len(job_ids) == 4
    for job_id in job_ids:
        assert "eval success" in (sweep / ".submitit" / job_id / f"{job_id}_0_log.out").read_text()
    # At most max_parallel=2 runs were alive at any moment, and two did overlap.
    spans = [(r.info.start_time, r.info.end_time) for r in runs]
    overlaps = [sum(start <= t < end for start, end in spans) for t, _ in spans]
    assert max(overlaps) == 2
