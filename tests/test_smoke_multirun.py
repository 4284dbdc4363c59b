"""The acceptance run: a real ManiSkill3 multirun into MLflow, then ``make figures`` from it."""
import subprocess

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import ROOT, run_platform, sqlite_uri

pytestmark = pytest.mark.integration
TAGS = {"method", "env", "ablation", "seed", "git_commit", "hydra_sweep_dir", "hydra_job_num", "launcher", "host"}


@pytest.fixture(scope="module")
def smoke_multirun(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("smoke")
    uri = sqlite_uri(tmp / "mlflow.db")
    result = run_platform("-m", "method=sac,ppo", "seed=0-1", "budget=smoke", f"tracking.uri={uri}",
                          f"hydra.sweep.dir={tmp / 'multirun'}")
    assert result.returncode == 0, result.stderr[-3000:]
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("peg_insertion_side")
    return tmp, uri, client, client.search_runs([experiment.experiment_id], JOB_RUNS), result


def test_four_finished_runs_with_identity_tags(smoke_multirun):
    tmp, _, _, runs, _ = smoke_multirun
    assert len(runs) == 4
    assert all(r.info.status == "FINISHED" for r in runs)
    assert all(TAGS <= set(r.data.tags) for r in runs)
    assert sorted((r.data.tags["method"], r.data.tags["seed"]) for r in runs) == [
        ("ppo", "0"), ("ppo", "1"), ("sac", "0"), ("sac", "1")]
    assert {r.data.tags["hydra_sweep_dir"] for r in runs} == {str(tmp / "multirun")}
    assert sorted(r.data.tags["hydra_job_num"] for r in runs) == ["0", "1", "2", "3"]
    assert {r.data.tags["env"] for r in runs} == {"peg_insertion_side"}


def test_the_multirun_is_one_parent_run_of_its_four_jobs(smoke_multirun):
    _, _, client, runs, _ = smoke_multirun
    (parent,) = client.search_runs([runs[0].info.experiment_id], "tags.multirun_key != ''")
    assert {r.data.tags["mlflow.parentRunId"] for r in runs} == {parent.info.run_id}
    assert parent.info.status == "FINISHED" and parent.data.tags["jobs"] == "4"
    assert (parent.data.tags["method"], parent.data.tags["seed"]) == ("ppo,sac", "0,1")
    assert parent.info.run_name == "ppo,sac-peg_insertion_side multirun method=sac,ppo seed=0,1"


def test_params_are_the_resolved_config_with_budget_overrides(smoke_multirun):
    _, _, _, runs, _ = smoke_multirun
    sac = next(r for r in runs if r.data.tags["method"] == "sac")
    assert sac.data.params["env.id"] == "PegInsertionSide-v1"
    assert sac.data.params["env.control_mode"] == "pd_ee_delta_pose"
    assert sac.data.params["method.learning_starts"] == "100"  # smoke budget shrinks it
    assert sac.data.params["budget.total_steps"] == "300"


def test_metrics_keyed_by_env_step(smoke_multirun):
    _, _, client, runs, _ = smoke_multirun
    for run in runs:
        evals = client.get_metric_history(run.info.run_id, "eval/success_once")
        assert [m.step for m in evals] == [150, 300]
        for key in ("eval/success_at_end", "eval/return", "eval/episode_len", "perf/env_steps_per_s",
                    "train/episode_return", "train/success_once"):
            assert client.get_metric_history(run.info.run_id, key), key
        assert [m.step for m in client.get_metric_history(run.info.run_id, "train/episode_return")] == [100, 200, 300]
        assert client.get_metric_history(run.info.run_id, "eval/episode_len")[0].value == 100
        assert client.get_metric_history(run.info.run_id, "perf/update_ms"), "the agent never updated"


def test_config_and_overrides_are_artifacts(smoke_multirun, tmp_path):
    _, _, client, runs, _ = smoke_multirun
    names = {a.path for a in client.list_artifacts(runs[0].info.run_id)}
    assert {"config.yaml", "overrides.txt"} <= names
    local = client.download_artifacts(runs[0].info.run_id, "overrides.txt", str(tmp_path))
    text = open(local).read()
    assert f"seed={runs[0].data.tags['seed']}" in text and f"method={runs[0].data.tags['method']}" in text


def test_progress_is_printed_per_evaluation(smoke_multirun):
    *_, result = smoke_multirun
    progress = [line for line in result.stderr.splitlines() + result.stdout.splitlines() if "steps/s" in line]
    assert len(progress) == 8 and all("eval success" in line and "ETA" in line for line in progress)


def test_the_sweep_ends_with_a_table_of_its_jobs_and_their_runs(smoke_multirun):
    tmp, uri, _, runs, result = smoke_multirun
    lines = result.stderr.splitlines()
    start = lines.index(f"sweep {tmp / 'multirun'}: 4 jobs: 4 finished")
    assert lines[start + 1].split() == ["job", "state", "step", "return", "success", "ETA", "run"]
    table = lines[start + 2:start + 6]
    assert [line.split("  ")[0] for line in table] == ["sac / none / seed 0", "sac / none / seed 1",
                                                         "ppo / none / seed 0", "ppo / none / seed 1"]
    assert all(" finished " in line and " 300/300 " in line for line in table)
    addresses = {line.split()[-1].rpartition("/")[2] for line in table}
    assert addresses == {r.info.run_id for r in runs}
    hints = "\n".join(lines[start + 6:])
    assert f"--backend-store-uri {uri}" in hints and f"TRACKING_URI={uri}" in hints  # not the default store


def test_a_relaunch_starts_no_job_for_finished_runs(smoke_multirun):
    tmp, uri, *_ = smoke_multirun
    result = run_platform("-m", "method=sac,ppo", "seed=0-1", "budget=smoke", f"tracking.uri={uri}",
                          f"hydra.sweep.dir={tmp / 'multirun'}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "preflight: 4 jobs: 4 already finished (not launched), 0 resume their runs, 0 new" in result.stderr
    assert "Launching" not in result.stderr + result.stdout  # Hydra's launcher was never called
    assert f"sweep {tmp / 'multirun'}: 4 jobs: 4 skipped (finished)" in result.stderr


def test_a_dry_run_lists_the_plan_and_estimates_it_from_the_finished_runs(smoke_multirun):
    tmp, uri, client, runs, _ = smoke_multirun
    result = run_platform("--dry-run", "method=sac,ppo", "seed=0-2", "budget=smoke", f"tracking.uri={uri}")
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert lines[0] == "dry run: 6 jobs: 2 to launch, 4 already finished; nothing is launched"
    sac_new = next(line for line in lines if line.strip().startswith("sac / none / seed 2"))
    assert "new" in sac_new and "300 steps" in sac_new and "median of 2 earlier runs" in sac_new
    assert lines[-1].startswith("estimate for the 2 of 2 jobs with a measured rate:")
    experiment = runs[0].info.experiment_id
    assert len(client.search_runs([experiment], "tags.multirun_key != ''")) == 1  # no parent run opened for it


def _expected_curves(client, runs, metric):
    """Mean and population std over seeds, straight from MLflow."""
    by_method = {}
    for run in runs:
        history = {m.step: m.value for m in client.get_metric_history(run.info.run_id, metric)}
        by_method.setdefault(run.data.tags["method"], []).append([history[s] for s in sorted(history)])
    return {m: (np.mean(v, axis=0), np.std(v, axis=0)) for m, v in by_method.items()}


def test_make_figures_draws_mlflow_means_and_stds_of_a_sweep_without_an_experiment(smoke_multirun):
    """The user's own sweep (no +experiment): its MLflow experiment is reported with the rows it holds."""
    import pandas as pd

    tmp, uri, client, runs, _ = smoke_multirun
    out = tmp / "figures"
    made = subprocess.run(["make", "figures", "EXPERIMENT=peg_insertion_side", f"TRACKING_URI={uri}", f"OUT={out}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    target = out / "peg_insertion_side" / "smoke"
    assert (target / "peg_insertion_side.png").stat().st_size > 0 and (target / "peg_insertion_side.pdf").stat().st_size > 0
    expected = _expected_curves(client, runs, "eval/success_once")
    written = pd.read_csv(target / "peg_insertion_side.csv")
    for method, label in (("sac", "SAC"), ("ppo", "PPO")):
        rows = written[written.label == label].sort_values("step")
        mean, std = expected[method]
        np.testing.assert_allclose(rows["mean"], mean, rtol=1e-6)
        np.testing.assert_allclose(rows["std"], std, rtol=1e-6, atol=1e-9)
        assert list(rows["n"]) == [2, 2] and list(rows["step"]) == [150, 300]
    assert "| SAC | MFRL | PegInsertionSide-v1 | dense | 0 | 300 | 100 | 1 | 2 of 2 |" in (target / "table1.md").read_text()
