"""The slurm launcher on a real single-node SLURM (slurmctld, slurmd, munge, slurmdbd on MariaDB),
which this module starts and stops (tests/slurm/cluster.sh): a 4-job sweep, one job preempted
mid-run the way SLURM does it, requeued, resumed, and finished as one continuous MLflow run."""
import subprocess
import time

import pytest

from platform import tracking
from platform.progress import summary
from platform.status import sweep_jobs
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import ROOT, sqlite_uri, start_platform

pytestmark = pytest.mark.integration
CLUSTER = ["bash", str(ROOT / "tests" / "slurm" / "cluster.sh")]


@pytest.fixture(scope="module")
def slurm():
    for step in ("install", "start"):
        done = subprocess.run(CLUSTER + [step], capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    yield
    subprocess.run(CLUSTER + ["stop", "--purge"], capture_output=True, text=True, timeout=300)


def _status(sweep, uri) -> str:
    done = subprocess.run([ROOT / ".venv" / "bin" / "python", "-m", "platform.status", "--sweep", str(sweep),
                           "--tracking-uri", uri], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def _runs(client):
    experiment = client.get_experiment_by_name("peg_insertion_side")
    return client.search_runs([experiment.experiment_id], JOB_RUNS) if experiment else []


def test_a_preempted_job_requeues_resumes_and_finishes_as_one_run(slurm, tmp_path):
    uri, sweep = sqlite_uri(tmp_path / "mlflow.db"), tmp_path / "multirun"
    client = tracking.open_client(uri)  # creates the store now, not racing the jobs to it
    # One CPU per job: two jobs at a time on these two cores. SAC seed 0 is the third job: SLURM
    # 22.05 refuses to signal an array task while tasks of its array are pending, so it is preempted
    # once the last two run.
    sweep_job = start_platform(
        "-m", "method=ppo,sac", "seed=0-1", "budget=smoke", "budget.eval_every=100",
        "hydra/launcher=slurm", "hydra.launcher.partition=debug", "hydra.launcher.cpus_per_task=1",
        "hydra.launcher.gpus_per_node=null", "hydra.launcher.mem_gb=null", "tracking.flush_every_s=0",
        f"tracking.uri={uri}", f"hydra.sweep.dir={sweep}", log=tmp_path / "sweep.log")
    deadline = time.monotonic() + 600
    while True:  # sac seed 0 has evaluated at step 100 and is still running
        target = [r for r in _runs(client) if (r.data.tags["method"], r.data.tags["seed"]) == ("sac", "0")]
        if target and target[0].data.tags.get("last_step") == "100" and target[0].info.status == "RUNNING":
            break
        assert sweep_job.poll() is None and time.monotonic() < deadline, (tmp_path / "sweep.log").read_text()[-3000:]
        time.sleep(0.2)
    job_id = target[0].data.tags["job_id"]
    # Preemption as SLURM does it and as submitit expects it (submitit's own SlurmJob._interrupt):
    # SIGTERM, then SIGUSR2; the job checkpoints, requeues itself with scontrol and exits.
    for signal_name in ("SIGTERM", "USR2"):
        subprocess.run(["scancel", job_id, "--signal", signal_name], check=True, timeout=60)
    while client.get_run(target[0].info.run_id).info.status != "KILLED":  # checkpointed, about to requeue
        assert sweep_job.poll() is None and time.monotonic() < deadline, (tmp_path / "sweep.log").read_text()[-3000:]
        time.sleep(0.2)
    # Read here, not by a status process: the requeued job is back RUNNING within seconds, and a new
    # process's start-up lost that race in a slow hour. `after` goes through the command.
    before = summary(sweep_jobs(sweep, uri), in_sweep=False)

    assert sweep_job.wait(timeout=900) == 0, (tmp_path / "sweep.log").read_text()[-3000:]
    after = _status(sweep, uri)
    runs = _runs(client)
    assert sorted((r.data.tags["method"], r.data.tags["seed"]) for r in runs) == [
        ("ppo", "0"), ("ppo", "1"), ("sac", "0"), ("sac", "1")]
    assert all(r.info.status == "FINISHED" and r.data.tags["launcher"] == "slurm" for r in runs)
    preempted = next(r for r in runs if r.info.run_id == target[0].info.run_id)
    assert preempted.data.tags["attempts"] == "2"
    assert {r.data.tags["attempts"] for r in runs if r is not preempted} == {"1"}
    # The resumed job went on from the checkpoint written on the signal: one history, no gap, no repeat.
    for key in preempted.data.metrics:
        steps = [m.step for m in client.get_metric_history(preempted.info.run_id, key)]
        assert steps == sorted(set(steps)), (key, steps)
    assert [m.step for m in client.get_metric_history(preempted.info.run_id, "eval/success_once")] == [100, 200, 300]
    assert preempted.data.tags["checkpoint_step"] == "300"  # the last checkpoint is the final one
    # SLURM's accounting saw the requeue.
    states = subprocess.run(["sacct", "-j", job_id, "-D", "-X", "-n", "-o", "State"], capture_output=True,
                            text=True, timeout=60).stdout.split()
    assert "REQUEUED" in states and states[-1] == "COMPLETED", states

    assert "1 killed" in before.splitlines()[0] and "missing" not in before, before
    assert any(line.startswith("sac / none / seed") and " killed " in line and " 100/300 " in line
               for line in before.splitlines()), before
    assert "4 finished" in after, after
    print("status before the preemption:\n" + before + "\nafter:\n" + after)
