"""``python -m platform.status``: the run matrix of a store, read from MLflow alone."""
import subprocess
import sys

import yaml

from platform import tracking
from platform.config import job_override_lists
from tests.helpers import ROOT, sqlite_uri


def _job(uri, method, seed, status, metrics=(), tags=None, extra=()):
    # As Hydra hands a job its overrides (and the platform tags the run with them): ':' escaped.
    (overrides,) = job_override_lists([f"method={method}", f"seed={seed}", "budget=smoke", *extra,
                                        f"tracking.uri={uri}"])
    run = tracking.Run(uri, "peg_insertion_side", f"{method}-s{seed}",
                       {"method": method, "seed": seed, "ablation": "none", "total_steps": 300,
                        "overrides": " ".join(overrides)} | (tags or {}),
                       {}, key=f"{method}{seed}", resume=False)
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
    _job(uri, "ppo", 2, "FINISHED", [(300, 1.0)])  # seed 2 exists for ppo only: sac seed 2 is missing

    table = _status("--tracking-uri", uri)
    lines = table.splitlines()
    assert lines[0] == "experiment peg_insertion_side: 2 finished, 1 running, 1 failed, 1 killed, 1 missing"
    assert lines[1].split() == ["method", "/", "ablation", "seed", "0", "seed", "1", "seed", "2"]
    ppo, sac = (line for line in lines[2:4])
    assert "ppo / none" in ppo and "failed" in ppo and "killed 150/300 0.00" in ppo and "finished 1.00" in ppo
    assert "sac / none" in sac and "finished 0.60" in sac and "running 150/300 ETA 0:12:00" in sac
    assert sac.rstrip().endswith("missing")
    assert lines[4] == "  error ppo / none seed 0: ValueError: unknown haptics.source 'bogus'"

    relaunch = _status("--tracking-uri", uri, "--missing").splitlines()
    assert sorted(relaunch) == sorted([" ".join(failed), " ".join(killed),
                                       f"method=sac seed=2 budget=smoke tracking.uri={escaped(uri)}"])


def test_a_sweep_directory_declares_the_jobs_even_those_that_never_started(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    sweep = tmp_path / "multirun"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"overrides": {"task": [
        "method=sac,ppo", "seed=0,1", "budget=smoke", "budget.eval_every=150,300", f"tracking.uri={uri}"]}}}))
    _job(uri, "sac", 0, "FINISHED", [(300, 0.5)], extra=["budget.eval_every=150"])
    _job(uri, "ppo", 1, "FAILED", tags={"error": "RuntimeError: boom"}, extra=["budget.eval_every=300"])
    _job(uri, "ppo", 3, "FINISHED", [(300, 0.5)], extra=["budget.eval_every=300"])  # another sweep's job

    table = _status("--sweep", str(sweep))
    lines = table.splitlines()
    assert lines[0] == "experiment peg_insertion_side: 1 finished, 1 failed, 6 missing"
    assert "seed 3" not in table
    # The swept key besides method, ablation and seed gives each of its values a row.
    rows = [line.split("  ")[1].strip() for line in lines[2:6]]
    assert rows == ["sac / none budget.eval_every=150", "sac / none budget.eval_every=300",
                    "ppo / none budget.eval_every=150", "ppo / none budget.eval_every=300"]
    assert lines[2].split()[-3:] == ["finished", "0.50", "missing"]
    assert lines[5].split()[-2:] == ["missing", "failed"]
    relaunch = _status("--sweep", str(sweep), "--missing").splitlines()
    assert len(relaunch) == 7
    assert f"method=ppo seed=1 budget=smoke budget.eval_every=300 tracking.uri={escaped(uri)}" in relaunch
