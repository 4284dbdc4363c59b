"""``python -m platform.status``: the run matrix of a store, read from MLflow alone."""
import subprocess
import sys

import yaml

from platform import tracking
from platform.config import apply_budget, compose_job, job_override_lists
from tests.helpers import ROOT, sqlite_uri


def _job(uri, method, seed, status, metrics=(), tags=None, extra=()):
    # As Hydra hands a job its overrides (and the platform tags the run with them): ':' escaped.
    (overrides,) = job_override_lists([f"method={method}", f"seed={seed}", "budget=smoke", *extra,
                                        f"tracking.uri={uri}"])
    cfg = compose_job(overrides)[0]
    apply_budget(cfg, overrides)
    run = tracking.Run(uri, "peg_insertion_side", f"{method}-s{seed}",
                       {"method": method, "seed": seed, "ablation": "none", "total_steps": 300,
                        "overrides": " ".join(overrides)} | (tags or {}),
                       {}, key=tracking.run_key(cfg, tracking.git_commit()), resume=False)
    for step, value in metrics:
        run.log_metrics({"eval/success_once": value}, step)
    if status == "RUNNING":
        run.flush()
    else:
        run.finish(status, error=(tags or {}).get("error"))
    return overrides


def escaped(uri):
    return uri.replace(":", "\\:")


def _status(*args):
    done = subprocess.run([sys.executable, "-m", "platform.status", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_matrix_shows_every_state_and_relaunches_what_did_not_finish(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    _job(uri, "sac", 0, "FINISHED", [(150, 0.2), (300, 0.6)])
    _job(uri, "sac", 1, "RUNNING", [(150, 0.4)], {"last_step": 150, "eta_s": 720, "heartbeat": 0})
    failed = _job(uri, "ppo", 0, "FAILED", tags={"error": "ValueError: unknown haptics.source 'bogus'"})
    killed = _job(uri, "ppo", 1, "KILLED", [(150, 0.0)], {"last_step": 150})
    _job(uri, "ppo", 2, "FINISHED", [(300, 1.0)])  # seed 2 ran for ppo only: no design says sac should have

    table = _status("--tracking-uri", uri)
    lines = table.splitlines()
    assert lines[0] == "experiment peg_insertion_side: 2 finished, 1 running, 1 failed, 1 killed"
    assert lines[1].split() == ["method", "/", "ablation", "seed", "0", "seed", "1", "seed", "2"]
    ppo, sac = (line for line in lines[2:4])
    assert "ppo / none" in ppo and "failed" in ppo and "killed 150/300 0.00" in ppo and "finished 1.00" in ppo
    assert "sac / none" in sac and "finished 0.60" in sac and "running 150/300 ETA 0:12:00" in sac
    assert sac.split()[-1] == "-"  # never launched, never declared: not missing
    assert lines[4] == "  error ppo / none seed 0: ValueError: unknown haptics.source 'bogus'"

    relaunch = _status("--tracking-uri", uri, "--missing").splitlines()
    assert sorted(relaunch) == sorted([" ".join(failed), " ".join(killed)])


def test_an_experiments_declared_cells_without_runs_are_missing(tmp_path):
    """cpu_claims declares 5 seeds of each of its rows: those with no run are missing, and relaunchable."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    run = tracking.Run(uri, "cpu_claims", "sac-s0", {"method": "sac", "seed": 0, "ablation": "none",
                       "total_steps": 300, "overrides": "+experiment=cpu_claims method=sac seed=0"}, {}, key="k", resume=False)
    run.finish("FINISHED")
    lines = _status("--tracking-uri", uri).splitlines()
    assert lines[0] == "experiment cpu_claims: 1 finished, 44 missing"  # 9 rows x 5 seeds
    assert lines[1].split()[-1] == "4"
    relaunch = _status("--tracking-uri", uri, "--missing").splitlines()
    assert len(relaunch) == 44 and "+experiment=cpu_claims method=sac seed=1" in relaunch
    assert "+experiment=cpu_claims method=demo3 ablation=none seed=4" in relaunch


def test_a_sweep_directory_declares_the_jobs_even_those_that_never_started(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    sweep = tmp_path / "multirun"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"overrides": {"task": [
        "method=sac,ppo", "seed=0,1", "budget=smoke", "budget.eval_every=150,300", f"tracking.uri={uri}",
        "tracking.multirun_key='abc'"]}}}))
    _job(uri, "sac", 0, "FINISHED", [(300, 0.5)], extra=["budget.eval_every=150"])
    _job(uri, "ppo", 1, "FAILED", tags={"error": "RuntimeError: boom"}, extra=["budget.eval_every=300"])
    _job(uri, "ppo", 3, "FINISHED", [(300, 0.5)], extra=["budget.eval_every=300"])  # another sweep's job

    lines = _status("--sweep", str(sweep)).splitlines()
    assert lines[0] == f"sweep {sweep}: 8 jobs: 1 finished, 6 missing, 1 failed"
    assert lines[1].split() == ["job", "state", "step", "return", "success", "ETA", "run"]
    assert "seed 3" not in "\n".join(lines)
    # The swept key besides method, ablation and seed is part of each job's name.
    assert lines[2].split()[:8] == ["sac", "/", "none", "/", "seed", "0", "budget.eval_every=150", "finished"]
    assert "/#/experiments/1/runs/" in lines[2] and lines[2].split()[-2] == "0.50"
    failed = next(line for line in lines[2:] if "failed" in line)
    assert failed.startswith("ppo / none / seed 1 budget.eval_every=300")
    assert "error ppo / none / seed 1 budget.eval_every=300: RuntimeError: boom" in lines
    relaunch = _status("--sweep", str(sweep), "--missing").splitlines()
    assert len(relaunch) == 7
    assert f"method=ppo seed=1 budget=smoke budget.eval_every=300 tracking.uri={escaped(uri)}" in relaunch


def test_a_sweep_finished_by_an_earlier_launch_is_matched_by_run_key_not_by_its_launch(tmp_path):
    """A job an earlier launch finished is the same job (same run key) in a later launch's sweep
    directory, whose overrides carry another multirun key."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    _job(uri, "sac", 0, "FINISHED", [(300, 0.5)], extra=["tracking.multirun_key=first"])
    sweep = tmp_path / "second"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"overrides": {"task": [
        "method=sac", "seed=0,1", "budget=smoke", f"tracking.uri={uri}", "tracking.multirun_key=second"]}}}))
    lines = _status("--sweep", str(sweep)).splitlines()
    assert lines[0] == f"sweep {sweep}: 2 jobs: 1 finished, 1 missing"


def test_watch_follows_a_sweep_until_no_job_runs(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    sweep = tmp_path / "multirun"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"overrides": {"task": [
        "method=sac", "seed=0", "budget=smoke", f"tracking.uri={uri}"]}}}))
    _job(uri, "sac", 0, "FINISHED", [(300, 0.5)])
    out = _status("--sweep", str(sweep), "--watch", "--every", "0.1")  # not a terminal: plain lines
    assert out.splitlines() == ["progress: sac / none / seed 0: finished 300/300, success 0.50"]
    done = subprocess.run([sys.executable, "-m", "platform.status", "--watch"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2 and "--watch follows a sweep: pass --sweep" in done.stderr
