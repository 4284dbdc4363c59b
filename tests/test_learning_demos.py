"""On the sparse-reward toy MoDem and DEMO³, from 10 expert demos, learn to reach the goal where
TD-MPC2 alone rarely finds it: real runs through the platform into MLflow."""
import pytest
from mlflow.tracking import MlflowClient

from tests.helpers import sqlite_uri, start_platform

pytestmark = pytest.mark.integration

SPARSE_STEPS = 4000
EVAL_EPISODES = 30  # 10 left MoDem's evaluation noise (sd ~0.15) as large as the margin it is asked for
# MoDem's evaluation varies most from seed to seed (0.23-0.63 over seeds 0-3), so it runs two seeds, pooled.
SPARSE_RUNS = (("tdmpc2", 0), ("modem", 0), ("modem", 1), ("demo3", 0))
DEMO_METHODS = ("modem", "demo3")


@pytest.fixture(scope="module")
def sparse_runs(tmp_path_factory):
    """TD-MPC2, MoDem and DEMO³ on the sparse toy (reward 1 at the goal, else 0), 4,000 steps, one
    evaluation of 30 episodes at the end; MoDem and DEMO³ from 10 expert demos, TD-MPC2 without."""
    from platform.config import compose
    from platform.demos import record

    tmp = tmp_path_factory.mktemp("sparse")
    uri = sqlite_uri(tmp / "mlflow.db")
    demos = tmp / "point_mass_sparse.h5"
    record(compose(["env=point_mass", "env.reward_mode=sparse"]), 10, demos, seed=0)
    jobs = {(m, s): start_platform(f"method={m}", "env=point_mass", "env.reward_mode=sparse", "budget=toy",
                                   f"budget.total_steps={SPARSE_STEPS}", f"budget.eval_every={SPARSE_STEPS}",
                                   f"budget.eval_episodes={EVAL_EPISODES}", f"seed={s}", "torch_threads=1",
                                   f"demos.path={demos}", f"tracking.uri={uri}", f"hydra.run.dir={tmp / f'{m}-{s}'}",
                                   log=tmp / f"{m}-{s}.log")
            for m, s in SPARSE_RUNS}
    for (method, seed), job in jobs.items():
        assert job.wait(timeout=2400) == 0, (tmp / f"{method}-{seed}.log").read_text()[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("point_mass").experiment_id])
    by_method = {}
    for run in runs:
        by_method.setdefault(run.data.tags["method"], []).append(run)
    assert sorted((m, len(r)) for m, r in by_method.items()) == [("demo3", 1), ("modem", 2), ("tdmpc2", 1)]
    return client, by_method


def seed_phase_success(client, run) -> float:
    history = client.get_metric_history(run.info.run_id, "train/success_once")
    return sum(m.value for m in history if m.step <= 500) / len([m for m in history if m.step <= 500])


def test_demonstrations_seed_the_replay_with_successes_that_random_seeding_does_not_find(sparse_runs):
    client, runs = sparse_runs
    baseline = seed_phase_success(client, runs["tdmpc2"][0])  # uniform random actions for 500 steps
    assert baseline <= 0.1
    for method in DEMO_METHODS:
        for run in runs[method]:
            assert seed_phase_success(client, run) >= 0.5 + baseline, method  # the clone of the expert acts


# How much more often than TD-MPC2 each planner must reach the goal at 4,000 steps, over 30 evaluation
# episodes (MoDem: the mean of its two seeds). Measured (docs/methods.md, "Demonstrations on the toy, measured"): MoDem 0.23 / 0.63 /
# 0.43 / 0.33 on seeds 0-3 (so 0.43 and 0.38 for the seed pairs), DEMO³ 0.7-1.0, TD-MPC2 0.03-0.13.
MARGINS = {"modem": 0.2, "demo3": 0.3}


def test_demonstrations_make_the_sparse_toy_solvable_where_tdmpc2_alone_rarely_finds_it(sparse_runs):
    """The planner's own evaluation, not the clone, against TD-MPC2's without demos."""
    client, runs = sparse_runs
    final = {m: [client.get_metric_history(r.info.run_id, "eval/success_once") for r in rs] for m, rs in runs.items()}
    assert all([p.step for p in history] == [SPARSE_STEPS] for histories in final.values() for history in histories)
    baseline = final["tdmpc2"][0][-1].value
    assert baseline <= 0.2
    for method in DEMO_METHODS:
        success = sum(history[-1].value for history in final[method]) / len(final[method])
        assert success >= baseline + MARGINS[method] - 1e-9, (method, success, baseline)
