"""Runs that are reproducible and lose nothing: the same command and seed give the same metric
history step for step; the config a job saves is the one it logs; a crash mid-run keeps what was
logged, tags the cause and puts the traceback in the job's log file."""
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from platform.tracking import flatten
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import run_platform, sqlite_uri

pytestmark = pytest.mark.integration
TIMING = ("perf/", "system/")  # wall-clock and machine measurements, the only metrics allowed to differ


def _histories(uri: str) -> dict[str, dict[str, list]]:
    client = MlflowClient(uri)
    out = {}
    for run in client.search_runs([e.experiment_id for e in client.search_experiments()], JOB_RUNS):
        out[run.data.tags["method"]] = {
            key: [(m.step, m.value) for m in sorted(client.get_metric_history(run.info.run_id, key),
                                                    key=lambda m: (m.step, m.timestamp))]
            for key in run.data.metrics if not key.startswith(TIMING)}
    return out


def test_the_same_command_twice_gives_the_same_metric_history(tmp_path):
    histories = []
    for attempt in range(2):
        uri = sqlite_uri(tmp_path / f"store{attempt}" / "mlflow.db")
        result = run_platform("-m", "method=sac,tdmpc2", "budget=smoke", "budget.total_steps=150", "seed=3",
                              f"tracking.uri={uri}",
                              f"hydra.sweep.dir={tmp_path}/sweep{attempt}", timeout=900)
        assert result.returncode == 0, result.stderr[-3000:]
        histories.append(_histories(uri))
    assert set(histories[0]) == {"sac", "tdmpc2"}
    for method in ("sac", "tdmpc2"):
        first, second = histories[0][method], histories[1][method]
        assert "eval/return" in first and "train/episode_return" in first
        assert first == second, method


def test_the_saved_config_is_the_effective_one_and_matches_the_params(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    out = tmp_path / "out"
    result = run_platform("method=cgthwm", "budget=smoke", f"tracking.uri={uri}", f"hydra.run.dir={out}",
                          "budget.total_steps=150", timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    saved = OmegaConf.load(out / ".hydra" / "config.yaml")
    assert saved.method.haptic_dim == 32 and saved.method.model_size == 1   # the smoke budget, applied
    assert saved.method.num_enc_layers == 2 and saved.method.discount == 0.95  # derived values, filled in
    run = MlflowClient(uri).search_runs([MlflowClient(uri).get_experiment_by_name("peg_insertion_side").experiment_id], JOB_RUNS)[0]
    params = run.data.params
    for key, value in flatten(OmegaConf.to_container(saved)).items():
        assert params[key] == str(value), key


def test_a_crash_mid_run_keeps_the_logged_metrics_and_writes_the_traceback_to_the_log(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    out = tmp_path / "out"
    # The checkpoint after the first evaluation cannot be written: an I/O failure mid-run.
    result = run_platform("method=sac", "budget=smoke", f"tracking.uri={uri}", f"hydra.run.dir={out}",
                          "checkpoint.path=/proc/no_such_dir/checkpoint.pt", timeout=600)
    assert result.returncode != 0
    client = MlflowClient(uri)
    run = client.search_runs([client.get_experiment_by_name("peg_insertion_side").experiment_id], JOB_RUNS)[0]
    assert run.info.status == "FAILED"
    error = run.data.tags["error"]
    assert "\n" not in error and error.startswith(("FileNotFoundError", "PermissionError", "OSError")), error
    assert [m.step for m in client.get_metric_history(run.info.run_id, "eval/return")] == [150]
    log = Path(out / "run.log").read_text()
    assert "Traceback (most recent call last)" in log and "save_checkpoint" in log
    assert f"run {run.info.run_id} FAILED: {error}" in log
