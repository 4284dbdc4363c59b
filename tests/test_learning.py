"""World-model agents learn: TD-MPC2 (small) and TD-MPC on the built-in PointMass-v0, through the
platform (real runs into MLflow), with fixed seeds; then a checkpoint resumes where it stopped; and
on the sparse-reward toy MoDem and DEMO³, from 10 expert demos, learn to reach the goal where
TD-MPC2 alone never finds it."""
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
    from platform.bench.floor import FixedPolicy
    from platform.cli import compose
    from platform.loop import evaluate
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


SPARSE_STEPS = 4000
SPARSE_METHODS = ("tdmpc2", "modem", "demo3")
DEMO_METHODS = ("modem", "demo3")


@pytest.fixture(scope="module")
def sparse_runs(tmp_path_factory):
    """TD-MPC2, MoDem and DEMO³ on the sparse toy (reward 1 at the goal, else 0), 4,000 steps, seed 0,
    one evaluation at the end; MoDem and DEMO³ from 10 expert demos, TD-MPC2 without."""
    from platform.cli import compose
    from platform.demos import record

    tmp = tmp_path_factory.mktemp("sparse")
    uri = sqlite_uri(tmp / "mlflow.db")
    demos = tmp / "point_mass_sparse.h5"
    record(compose(["env=point_mass", "env.reward_mode=sparse"]), 10, demos, seed=0)
    jobs = {m: start_platform(f"method={m}", "env=point_mass", "env.reward_mode=sparse", "budget=toy",
                              f"budget.total_steps={SPARSE_STEPS}", f"budget.eval_every={SPARSE_STEPS}", "seed=0",
                              "torch_threads=1", f"demos.path={demos}", f"tracking.uri={uri}",
                              f"hydra.run.dir={tmp / m}", log=tmp / f"{m}.log")
            for m in SPARSE_METHODS}
    for method, job in jobs.items():
        assert job.wait(timeout=2400) == 0, (tmp / f"{method}.log").read_text()[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("point_mass").experiment_id])
    return client, {r.data.tags["method"]: r for r in runs}


def seed_phase_success(client, run) -> float:
    history = client.get_metric_history(run.info.run_id, "train/success_once")
    return sum(m.value for m in history if m.step <= 500) / len([m for m in history if m.step <= 500])


def test_demonstrations_seed_the_replay_with_successes_that_random_seeding_does_not_find(sparse_runs):
    client, runs = sparse_runs
    baseline = seed_phase_success(client, runs["tdmpc2"])  # uniform random actions for 500 steps
    assert baseline <= 0.1
    for method in DEMO_METHODS:
        assert seed_phase_success(client, runs[method]) >= 0.5 + baseline, method  # the clone of the expert acts


def test_demonstrations_make_the_sparse_toy_solvable_where_tdmpc2_alone_finds_nothing(sparse_runs):
    """The planner's own evaluation, not the clone: in the pilot MoDem's reached the goal in 0.6 of the
    episodes at 4,000 steps and DEMO³'s in 0.8, where TD-MPC2 never did (README, Demonstrations)."""
    client, runs = sparse_runs
    final = {m: client.get_metric_history(runs[m].info.run_id, "eval/success_once") for m in SPARSE_METHODS}
    assert all([p.step for p in history] == [SPARSE_STEPS] for history in final.values())
    baseline = final["tdmpc2"][-1].value
    assert baseline <= 0.1
    for method in DEMO_METHODS:
        assert final[method][-1].value >= baseline + 0.3, (method, final[method][-1].value, baseline)
