"""World-model agents learn: TD-MPC2 (small) and TD-MPC on the built-in PointMass-v0, through the
platform (real runs into MLflow), with fixed seeds; then a checkpoint resumes where it stopped.
The sparse-reward demonstration tests are in test_learning_demos.py: a module of their own, so that
xdist gives the two long fixtures to the two workers from the start."""
import pytest
from mlflow.tracking import MlflowClient

from tests.helpers import run_platform, sqlite_uri, start_platform

pytestmark = pytest.mark.integration
METHODS = ("tdmpc2", "tdmpc")


@pytest.fixture(scope="module")
def toy_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("toy")
    uri = sqlite_uri(tmp / "mlflow.db")
    jobs = {m: start_platform(f"method={m}", "env=point_mass", "budget=toy", "budget.eval_every=2500", "seed=0",
                              "torch_threads=1",
                              f"tracking.uri={uri}", f"hydra.run.dir={tmp / m}", log=tmp / f"{m}.log")
            for m in METHODS}  # one core each
    for method, job in jobs.items():
        assert job.wait(timeout=1200) == 0, (tmp / f"{method}.log").read_text()[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("point_mass").experiment_id])
    return tmp, uri, client, {r.data.tags["method"]: r for r in runs}


def random_policy_return(episodes: int = 10) -> float:
    from platform.tasks.reference import FixedPolicy
    from platform.config import compose
    from platform.evaluation import evaluate
    from platform.tasks import make_env

    cfg = compose(["env=point_mass"])
    return evaluate(FixedPolicy("random", 2), make_env(cfg.env), episodes, cfg.env.eval_seed)["eval/return"]


def test_world_models_beat_a_random_policy_by_a_wide_margin(toy_runs):
    _, _, client, runs = toy_runs
    baseline = random_policy_return()
    assert baseline < 1.0  # the goal is rarely near the start
    for method in METHODS:
        final = client.get_metric_history(runs[method].info.run_id, "eval/return")[-1]
        assert final.step == 2500
        assert final.value > 5 * baseline + 2, (method, final.value, baseline)


def test_a_single_job_is_a_top_level_run_that_says_what_it_is(toy_runs):
    _, _, _, runs = toy_runs
    for method, run in runs.items():
        assert "mlflow.parentRunId" not in run.data.tags
        assert run.data.tags["mlflow.note.content"].startswith(
            f"{method} on PointMass-v0, ablation none, budget toy (2500 steps), seed 0, commit ")


def test_a_checkpoint_resumes_at_its_step(toy_runs):
    tmp, uri, client, runs = toy_runs
    checkpoint = runs["tdmpc2"].data.tags["checkpoint"]
    result = run_platform("method=tdmpc2", "env=point_mass", "budget=toy", "budget.total_steps=2600",
                          "budget.eval_every=100", "budget.eval_episodes=1", f"checkpoint.resume={checkpoint}",
                          f"tracking.uri={uri}", f"hydra.run.dir={tmp / 'resumed'}")
    assert result.returncode == 0, result.stderr[-3000:]
    resumed = [r for r in client.search_runs([runs["tdmpc2"].info.experiment_id])
               if r.info.run_id not in {x.info.run_id for x in runs.values()}]
    assert len(resumed) == 1
    history = client.get_metric_history(resumed[0].info.run_id, "train/episode_return")
    assert [m.step for m in history] == [2550, 2600]  # two more 50-step episodes, after step 2500
    assert [m.step for m in client.get_metric_history(resumed[0].info.run_id, "eval/return")] == [2600]
