"""Ranges on the command line, and bad input rejected in one line before any run exists."""
import pytest
from mlflow.tracking import MlflowClient

from platform.cli import expand_aliases, expand_ranges, split_argv
from platform.config import UsageError
from tests.helpers import run_platform, sqlite_uri


def test_range_expands_inclusive():
    assert expand_ranges(["seed=0-4"], {"seed"}) == (["seed=0,1,2,3,4"], True)


def test_range_inside_a_list_and_on_any_integer_key():
    assert expand_ranges(["seed=0-1,7", "budget.total_steps=3-3"], {"seed"}) == (
        ["seed=0,1,7", "budget.total_steps=3"], True)


def test_the_window_ablation_alias_expands_to_its_five_windows():
    assert expand_aliases(["ablation=haptic,window", "seed=0"]) == (
        ["ablation=haptic,window_1,window_2,window_4,window_6,window_10", "seed=0"], True)
    assert expand_aliases(["ablation=window_4", "env.haptics.window=3"]) == (
        ["ablation=window_4", "env.haptics.window=3"], False)


def test_values_that_are_not_ranges_pass_unchanged():
    overrides = ["method=sac,ppo", "method.learning_rate=1e-4", "seed=3", "env.id=PegInsertionSide-v1",
                 "method.net_arch=[64,64]", "seed=range(0,3)"]
    assert expand_ranges(overrides, {"seed"}) == (overrides, False)


@pytest.mark.parametrize("bad", ["seed=4-0", "seed=a-b", "seed=0-", "seed=1,0-", "budget.total_steps=1-x"])
def test_malformed_ranges_raise(bad):
    with pytest.raises(UsageError):
        expand_ranges([bad], {"seed", "budget.total_steps"})


def test_flags_and_their_values_are_not_overrides():
    flags, overrides = split_argv(["-m", "--config-name", "config", "seed=0-1", "--cfg", "job"])
    assert flags == ["-m", "--config-name", "config", "--cfg", "job"]
    assert overrides == ["seed=0-1"]


@pytest.fixture
def store_with_one_run(tmp_path):
    """A tracking store that already holds a run: bad input must neither add nor lose runs."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    client = MlflowClient(uri)
    run_id = client.create_run(client.create_experiment("peg_insertion_side")).info.run_id
    client.log_metric(run_id, "eval/success_once", 0.5, step=10)
    return uri, client


def _all_runs(client):
    return client.search_runs([e.experiment_id for e in client.search_experiments()])


@pytest.mark.parametrize("bad, expected", [
    (["seed=4-0"], "descending"),
    (["seed=a-b"], "not an integer"),
    (["seed=0-"], "not an integer"),
    (["-m", "method=sac,nonexistent", "seed=0-1"], "unknown method 'nonexistent'"),
    (["env=nonexistent"], "unknown env"),
    (["tracking.uri=http://127.0.0.1:9"], "unreachable"),
    (["not_a_key=3"], "not_a_key: no such key in the config"),
    (["method=tdmpc2", "checkpoint.resume=/nonexistent/checkpoint.pt"], "does not exist"),
    (["method=tdmpc2", f"checkpoint.resume={__file__}"], "not a readable checkpoint"),
    (["method=sac", f"checkpoint.resume={__file__}"], "not a readable checkpoint"),
    (["hydra/launcher=bogus"], "unknown hydra/launcher 'bogus': choose one of local, parallel, slurm"),
    (["-m", "hydra/launcher=parallel", "launch.max_parallel=0", "seed=0-1"], "launch.max_parallel=0: Input should be greater than or equal to 1 (defined in conf/config.yaml)"),
    (["-m", "seed=0-600"], "601 jobs, more than launch.max_jobs=500"),
    (["launch.max_jobs=0"], "launch.max_jobs=0: Input should be greater than or equal to 1"),
    (["torch_threads=0"], "torch_threads=0: Input should be greater than or equal to 1"),
    (["resume=sometimes"], "resume='sometimes': Input should be 'auto' or 'never'"),
    (["env=push_cube", "curriculum.enabled=true"], "the curriculum needs ComplexPegHole-v1 or ComplexPegInsertion-v1 or"),
    (["env=push_cube", "env.finger_coupling=drives"], "env.finger_coupling=drives exists on the peg tasks"),
    (["curriculum.thresholds=[0.7]"], "curriculum.thresholds needs 2 values"),
    (["curriculum=nonexistent"], "unknown curriculum"),
    (["env.haptics.source=bogus"], "env.haptics.source='bogus': Input should be 'observer' or 'ft_sensor' "
                                   "(defined in conf/env/peg_insertion_side.yaml)"),
    (["method=tdmpc2", "method.num_elites=5000"], "num_elites (5000) cannot exceed num_samples (64)"),
])
def test_bad_input_fails_in_one_line_and_creates_no_run(store_with_one_run, bad, expected):
    uri, client = store_with_one_run
    before = _all_runs(client)
    args = bad if any(a.startswith("tracking.uri=") for a in bad) else [*bad, f"tracking.uri={uri}"]
    result = run_platform(*args, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], result.stderr
    after = _all_runs(client)
    assert [r.info.run_id for r in after] == [r.info.run_id for r in before]
    assert client.get_metric_history(before[0].info.run_id, "eval/success_once")[0].value == 0.5


def test_the_slurm_launcher_without_sbatch_stops_before_any_job(store_with_one_run):
    import os

    uri, client = store_with_one_run
    result = run_platform("-m", "hydra/launcher=slurm", "seed=0-1", f"tracking.uri={uri}", timeout=120,
                          env=os.environ | {"PATH": "/nonexistent"})  # no sbatch (nor anything else) on PATH
    assert result.returncode == 2
    assert result.stderr.strip() == ("error: hydra/launcher=slurm needs SLURM's sbatch on PATH; run from a "
                                     "cluster login node or pick hydra/launcher=parallel")
    assert len(_all_runs(client)) == 1


def test_an_unfinished_run_with_a_corrupt_checkpoint_stops_before_any_job(store_with_one_run, tmp_path):
    from platform import tracking
    from platform.config import apply_budget, compose

    uri, client = store_with_one_run
    overrides = ["method=sac", "budget=smoke", f"tracking.uri={uri}"]
    cfg = compose(overrides)
    apply_budget(cfg)
    corrupt = tmp_path / "checkpoint.pt"
    corrupt.write_bytes(b"not a checkpoint")
    experiment = client.get_experiment_by_name("peg_insertion_side").experiment_id
    run = client.create_run(experiment, tags={"run_key": tracking.run_key(cfg, tracking.git_commit()),
                                              "checkpoint": str(corrupt)})
    client.set_terminated(run.info.run_id, "KILLED")
    result = run_platform(*overrides, timeout=120)
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"error: run {run.info.run_id}") and "cannot resume" in line
    assert "relaunch with resume=never" in line and "not a readable checkpoint" in line
    assert client.get_run(run.info.run_id).info.status == "KILLED" and len(_all_runs(client)) == 2


def test_cgthwm_gets_the_budget_values_of_tdmpc2_which_it_builds_on():
    from platform.config import apply_budget, compose, method_lineage

    assert method_lineage("cgthwm") == ["tdmpc2", "cgthwm"] and method_lineage("sac") == ["sac"]
    for budget in ("smoke", "toy", "cpu_hour"):
        cgthwm = compose(["method=cgthwm", f"budget={budget}"])
        apply_budget(cgthwm)
        shrunk = cgthwm.budget.method_overrides.tdmpc2
        assert shrunk and all(cgthwm.method[key] == value for key, value in shrunk.items()), budget
    # cpu_hour names only tdmpc2, yet the default method is no longer run at paper size.
    assert (cgthwm.method.model_size, cgthwm.method.num_samples, cgthwm.method.batch_size) == (1, 128, 128)
    smoke = compose(["method=cgthwm", "budget=smoke"])
    apply_budget(smoke)
    assert smoke.method.haptic_dim == 32  # its own values on top


def test_the_preflight_checks_a_sweep_without_loading_torch_or_maniskill(tmp_path):
    """A command line's check (and its one-line error) costs ~1 s, not the seconds torch and
    ManiSkill take to import: they load only once a job starts."""
    import subprocess
    import sys

    from platform.config import REPO_ROOT

    code = ("import sys; from platform import cli; "
            f"cli.preflight(['method=sac,cgthwm', 'seed=0-1', 'env=insertion', 'tracking.uri={sqlite_uri(tmp_path / 'm.db')}']); "
            "print(sorted(m for m in ('torch', 'mani_skill', 'sapien', 'matplotlib') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_help_opens_no_store(tmp_path):
    store = tmp_path / "help.db"
    done = run_platform("--help", f"tracking.uri={sqlite_uri(store)}")
    assert done.returncode == 0 and "== Configuration groups ==" in done.stdout
    assert not store.exists()


def test_cfg_job_prints_what_the_job_runs_after_its_budget(tmp_path):
    store = tmp_path / "cfg.db"
    done = run_platform("method=tdmpc2", "budget=cpu_hour", "method.batch_size=64", "--cfg", "job",
                        f"tracking.uri={sqlite_uri(store)}")
    assert done.returncode == 0, done.stderr
    import yaml

    printed = yaml.safe_load(done.stdout)
    # cpu_hour shrinks TD-MPC2's search (conf/budget/cpu_hour.yaml); the command line beats the budget
    assert (printed["method"]["num_samples"], printed["method"]["iterations"], printed["method"]["batch_size"]) == (128, 4, 64)
    assert not store.exists()
    refused = run_platform("--cfg", "all", f"tracking.uri={sqlite_uri(store)}")
    assert refused.returncode == 2 and "use --cfg job (what runs) or --cfg hydra" in refused.stderr


@pytest.mark.parametrize("override, message", [
    ("budget.totl_steps=5", "budget.totl_steps: no such key in the config; did you mean budget.total_steps?"),
    ("method.fooo=1", "method.fooo: no such key in the config; check its spelling"),
])
def test_an_unknown_key_is_named_with_its_nearest_key_not_a_plus(override, message, tmp_path):
    with pytest.raises(UsageError, match=message.replace(".", r"\.").replace("?", r"\?")):
        from platform.cli import preflight

        preflight([override, f"tracking.uri={sqlite_uri(tmp_path / 'm.db')}"])


def test_a_command_of_several_jobs_is_a_multirun(tmp_path):
    from platform.cli import preflight

    assert preflight(["seed=range(0,3)", f"tracking.uri={sqlite_uri(tmp_path / 'm.db')}"])[0] == "--multirun"
    assert "--multirun" not in preflight(["seed=2", f"tracking.uri={sqlite_uri(tmp_path / 'm.db')}"])
