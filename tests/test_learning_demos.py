"""On the sparse-reward toy MoDem and DEMO³, from 10 expert demos, learn to reach the goal where
TD-MPC2 alone never finds it: real runs through the platform into MLflow, seed 0."""
import pytest
from mlflow.tracking import MlflowClient

from tests.helpers import sqlite_uri, start_platform

pytestmark = pytest.mark.integration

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


# How much more often than TD-MPC2 each planner must reach the goal at 4,000 steps. MoDem is noisy
# at this budget: 0.6, 0.4, 0.4, 0.3, 0.2, 0.2, 0.2 and once 0.0 over seeds and rounding (README,
# Demonstrations); DEMO³ 0.7-1.0. TD-MPC2 stays at 0-0.1.
MARGINS = {"modem": 0.2, "demo3": 0.3}


def test_demonstrations_make_the_sparse_toy_solvable_where_tdmpc2_alone_finds_nothing(sparse_runs):
    """The planner's own evaluation, not the clone, against TD-MPC2's without demos."""
    client, runs = sparse_runs
    final = {m: client.get_metric_history(runs[m].info.run_id, "eval/success_once") for m in SPARSE_METHODS}
    assert all([p.step for p in history] == [SPARSE_STEPS] for history in final.values())
    baseline = final["tdmpc2"][-1].value
    assert baseline <= 0.1
    for method in DEMO_METHODS:
        assert final[method][-1].value >= baseline + MARGINS[method] - 1e-9, (method, final[method][-1].value,
                                                                            baseline)
