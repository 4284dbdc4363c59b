"""An Optuna study through the platform (hydra/sweeper=study, platform/sweep.py), for real: 6 SAC
trials on PointMass-v0, two at a time, killed mid-way and continued by the same command, pruned
by the pruner the test sets, nested under the study's MLflow run; then its best parameters exported
and run."""
import os
import signal
import subprocess
import sys
import time

import optuna
import pytest
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from tests.helpers import ROOT, run_platform, sqlite_uri

pytestmark = pytest.mark.integration


def test_a_study_resumes_to_its_trial_count_prunes_nests_its_runs_and_exports(tmp_path):
    uri, storage = sqlite_uri(tmp_path / "mlflow.db"), f"sqlite:///{tmp_path / 'study.db'}"
    # Evaluations at 50 and 100 steps: the pruner hears the first one.
    command = ["-m", "hydra/sweeper=study", "method=sac", "env=point_mass", "budget=smoke", "budget.total_steps=100",
               "budget.eval_every=50", "hydra/launcher=parallel", "hydra.sweeper.n_trials=6",
               "hydra.sweeper.study_name=toy", f"hydra.sweeper.storage={storage}", f"tracking.uri={uri}"]

    # 1. No pruning; killed (sweeper and jobs) once two trials finished and the next two started.
    first = subprocess.Popen([sys.executable, "-m", "platform.run", *command, "hydra/sweeper/pruner=nop",
                              f"hydra.sweep.dir={tmp_path / 'first'}"], cwd=ROOT, start_new_session=True,
                             stdout=open(tmp_path / "first.log", "w"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 600

    def states():
        try:
            return [t.state for t in optuna.load_study(study_name="toy", storage=storage).trials]
        except KeyError:  # not created yet
            return []

    while not (states().count(TrialState.COMPLETE) == 2 and states().count(TrialState.RUNNING) == 2):
        assert first.poll() is None and time.monotonic() < deadline, (tmp_path / "first.log").read_text()[-3000:]
        time.sleep(1)
    # At once: the next two trials are asked (RUNNING) as their jobs start; waiting longer races the
    # sweeper telling them finished, which would leave nothing killed.
    os.killpg(first.pid, signal.SIGKILL)
    first.wait(timeout=60)

    # 2. The same command goes on to 6 finished trials; this pruner stops any trial at its first evaluation.
    second = run_platform(*command, "hydra/sweeper/pruner=threshold", "hydra.sweeper.pruner.lower=1e9",
                          f"hydra.sweep.dir={tmp_path / 'second'}", timeout=900)
    assert second.returncode == 0, second.stderr[-3000:]
    study = optuna.load_study(study_name="toy", storage=storage)
    by_state = {s: [t for t in study.trials if t.state == s] for s in TrialState}
    assert len(by_state[TrialState.FAIL]) == 2  # the two the kill interrupted...
    finished = by_state[TrialState.COMPLETE] + by_state[TrialState.PRUNED]
    assert len(finished) == 6 and len(by_state[TrialState.PRUNED]) >= 1
    assert len({tuple(sorted(t.params.items())) for t in finished}) == 6  # no trial twice
    killed_params = [t.params for t in by_state[TrialState.FAIL]]
    assert all(any(t.params == p for t in finished) for p in killed_params)  # ...asked again, with their parameters

    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("point_mass").experiment_id])
    (parent,) = [r for r in runs if r.data.tags.get("study") == "toy" and "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    assert len(children) == 6 and all(r.info.status == "FINISHED" for r in children)  # none twice
    assert sorted(r.data.tags["optuna_state"] for r in children) == sorted(
        ["PRUNED" if t.state == TrialState.PRUNED else "COMPLETE" for t in finished])
    for child in children:  # each finished trial's values are one run's params; validation episodes, not the final ones
        assert len([t for t in finished if all(child.data.params[k] == str(v) for k, v in t.params.items())]) == 1
        assert child.data.params["env.eval_seed"] == "2000000"
    best = study.best_trial
    assert parent.data.metrics["study/best_value"] == best.value
    assert all(parent.data.tags[f"best.{k}"] == str(v) for k, v in best.params.items())
    assert {f.path for f in client.list_artifacts(parent.info.run_id, "study")} == {
        "study/optimization_history.png", "study/param_importances.png"}

    # 3. Export, then run the tuned config.
    tuned = tmp_path / "conf"
    exported = subprocess.run([sys.executable, "-m", "platform.sweep", "export", "toy", "--storage", storage,
                               "--out", str(tuned / "method" / "tuned")], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)
    assert exported.returncode == 0, exported.stderr
    text = (tuned / "method" / "tuned" / "sac.yaml").read_text()
    assert text.startswith("# @package method") and "study toy" in text
    ran = run_platform("method=sac", "+method/tuned=sac", f"hydra.searchpath=[file://{tuned}]", "env=point_mass",
                       "budget=smoke", "budget.total_steps=100", "budget.eval_every=100", f"tracking.uri={uri}",
                       f"hydra.run.dir={tmp_path / 'tuned'}")
    assert ran.returncode == 0, ran.stderr[-3000:]
    tuned_run = [r for r in client.search_runs([parent.info.experiment_id])
                 if "mlflow.parentRunId" not in r.data.tags and "study" not in r.data.tags]
    (tuned_run,) = tuned_run
    assert all(tuned_run.data.params[k] == str(v) for k, v in best.params.items())


@pytest.mark.parametrize("override, message", [
    ("hydra.sweeper.storage=postgresql://nobody@127.0.0.1:1/none", "does not answer"),
    ("hydra.sweeper.space=nonexistent", "no search space"),
])
def test_bad_study_input_stops_in_one_line_before_any_trial(tmp_path, override, message):
    result = run_platform("-m", "hydra/sweeper=study", "method=sac", "env=point_mass", "budget=smoke", override,
                          f"tracking.uri={sqlite_uri(tmp_path / 'mlflow.db')}", timeout=120)
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("error: ") and message in line


def test_a_study_run_with_another_space_stops_in_one_line(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(study_name="other", storage=storage, direction="maximize")
    study.set_user_attr("space", {"method.tau": "{}"})
    result = run_platform("-m", "hydra/sweeper=study", "method=sac", "env=point_mass", "budget=smoke",
                          "hydra.sweeper.study_name=other", f"hydra.sweeper.storage={storage}",
                          f"tracking.uri={sqlite_uri(tmp_path / 'mlflow.db')}", timeout=120)
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert "was run with another search space" in line
