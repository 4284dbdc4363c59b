"""The config schema (platform/schema.py, agents/params.py): bad values generated from the schema
itself, for every key of every group, each stopped by the preflight with exit code 2 and one line
that names the key, before any run exists."""
from __future__ import annotations

import types
import typing

import annotated_types
import pytest
from mlflow.tracking import MlflowClient
from pydantic import BaseModel

from agents.params import VARIANTS
from platform import cli, schema
from tests.helpers import sqlite_uri

# (schema, key prefix, the overrides that select a config holding those keys)
GROUPS = [(model, "method", [f"method={name}"] + ([f"method.backbone={typing.get_args(model.model_fields['backbone'].annotation)[0]}"]
                                                  if len(variants) > 1 else []))
          for name, variants in VARIANTS.items() for model in variants] + [
    (schema.Env, "env", ["env=complex_peg_hole"]),
    (schema.ComplexPegHoleKwargs, "env.task_kwargs", ["env=complex_peg_hole"]),
    (schema.Curriculum, "curriculum", []),
    (schema.Ablation, "ablation", []),
    (schema.Experiment, "experiment", ["+experiment=fig6_ablations"]),
    (schema.Budget, "budget", []),
    (schema.Tracking, "tracking", []),
    (schema.Checkpoint, "checkpoint", []),
    (schema.Launch, "launch", []),
    (schema.Job, "", []),
    (schema.Launcher, "hydra.launcher", ["hydra/launcher=parallel"]),
    (schema.SlurmLauncher, "hydra.launcher", ["hydra/launcher=slurm"]),
]
METHOD_SCHEMAS = {model for variants in VARIANTS.values() for model in variants}
SKIP = {"method.name"}  # the option's own name: `method=NAME` picks it (a bad one is tested below)


def _alternatives(annotation) -> list[tuple[object, list]]:
    """(base type, constraints) of each non-None alternative of an annotation."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        return [alt for arg in args if arg is not type(None) for alt in _alternatives(arg)]
    if origin is typing.Annotated:
        constraints = [m for info in args[1:] for m in getattr(info, "metadata", [info])]
        return [(base, constraints + more) for base, more in _alternatives(args[0])]
    return [(annotation, [])]


def bad_values(annotation, constraints) -> list[str]:
    """Command-line values that the annotation refuses: the wrong type, out of range, an unknown choice."""
    alternatives = [(base, constraints + more) for base, more in _alternatives(annotation)]
    values = []
    for base, found in alternatives:
        origin = typing.get_origin(base) or base
        if origin is typing.Literal:
            values.append("not_a_choice")
        elif base is bool:
            values.append("maybe")
        elif base in (int, float):
            values.append("abc")
            step = 1 if base is int else 0.5
            for c in found:
                if isinstance(c, annotated_types.Ge):
                    values.append(str(c.ge - step))
                elif isinstance(c, annotated_types.Gt):
                    values.append(str(c.gt))
                elif isinstance(c, annotated_types.Le):
                    values.append(str(c.le + step))
                elif isinstance(c, annotated_types.Lt):
                    values.append(str(c.lt))
        elif base is str:
            values.append("12345" if not any(hasattr(c, "pattern") for c in found) else "not_matching")
        elif origin in (list, tuple, dict):
            values.append("abc")
            if any(isinstance(c, annotated_types.MinLen) for c in found):
                values.append("[]")
    if len(alternatives) > 1:  # a value every alternative refuses: the wrong type for each
        values = [v for v in values if v in ("abc", "not_a_choice", "not_matching", "maybe")][:1] or ["[[1]]"]
    return sorted(set(values))


CHECKED: set = set()  # (schema class, field): each definition is checked once, where it is written


def own_fields(model) -> dict:
    """The fields a method's schema writes itself (``__annotations__``), or that a mixin it is the
    first to use does (MoDem's and DEMO³'s demo keys); those inherited from another method's schema
    (CG-THWM's from TD-MPC2's, MoDem's from its backbone's) are checked there, once."""
    fields = {}
    for name, field in model.model_fields.items():
        owner = next(c for c in model.__mro__ if name in getattr(c, "__annotations__", {}))
        if (owner, name) not in CHECKED and (owner is model or owner not in METHOD_SCHEMAS):
            CHECKED.add((owner, name))
            fields[name] = field
    return fields


def cases():
    for model, prefix, base in GROUPS:
        for name, field in own_fields(model).items():
            key = f"{prefix}.{name}" if prefix else name
            if key in SKIP or (model is schema.SlurmLauncher and name in schema.Launcher.model_fields):
                continue
            nested = [a for a, _ in _alternatives(field.annotation) if isinstance(a, type) and issubclass(a, BaseModel)]
            if nested:  # a group of its own in GROUPS, or nested keys
                if nested[0] not in [g[0] for g in GROUPS]:
                    yield from _nested(nested[0], key, base)
                continue
            for value in bad_values(field.annotation, list(field.metadata)):
                yield base, f"{key}={value}"


def _nested(model, prefix, base):
    for name, field in model.model_fields.items():
        for value in bad_values(field.annotation, list(field.metadata)):
            yield base, f"{prefix}.{name}={value}"


CASES = list(cases())


@pytest.fixture(scope="module")
def fresh_store(tmp_path_factory):
    return sqlite_uri(tmp_path_factory.mktemp("store") / "mlflow.db")


@pytest.fixture
def fake_sbatch(tmp_path, monkeypatch):
    """The SLURM launcher's preflight only looks for sbatch on PATH; nothing is submitted."""
    sbatch = tmp_path / "sbatch"
    sbatch.write_text("#!/bin/sh\nexit 1\n")
    sbatch.chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path}:{__import__('os').environ['PATH']}")


def test_the_generator_covers_every_group_and_its_nested_keys():
    keys = {override.partition("=")[0] for _, override in CASES}
    for expected in ("method.num_elites", "method.haptic_dim", "method.ent_coef", "method.n_steps",
                     "method.std_schedule", "env.haptics.source", "env.haptics.bias", "env.task_kwargs.tier",
                     "curriculum.pool.threshold", "budget.eval_every", "tracking.uri", "checkpoint.every",
                     "launch.max_jobs", "seed", "device", "resume", "hydra.launcher.timeout_min",
                     "hydra.launcher.cpus_per_task"):
        assert expected in keys, expected
    assert len(CASES) > 200


def test_every_bad_value_stops_in_one_line_before_any_run(fresh_store, fake_sbatch, capsys):
    failures = []
    for base, override in CASES:
        argv = [*base, override] + ([] if override.startswith("tracking.uri=") else [f"tracking.uri={fresh_store}"])
        try:
            cli.run_preflight_or_exit(argv)
            code = "none: accepted"
        except SystemExit as stopped:
            code = stopped.code
        err = capsys.readouterr().err.strip().splitlines()
        if code != 2 or len(err) != 1 or "Traceback" in err[0] or not err[0].startswith("error: "):
            failures.append(f"{override} ({' '.join(base)}): exit {code}, {err[-3:]}")
    assert not failures, "\n".join(failures) + f"\n({len(failures)} of {len(CASES)})"
    client = MlflowClient(fresh_store)
    assert client.search_runs([e.experiment_id for e in client.search_experiments()]) == []


@pytest.mark.parametrize("argv, expected", [
    (["env.haptics.window=0"], "env.haptics.window=0: Input should be greater than or equal to 1 "
                               "(defined in conf/env/peg_insertion_side.yaml)"),
    (["env=complex_peg_hole", "env.haptics.window=0"], "(defined in conf/env/peg_insertion_side.yaml)"),
    (["env=complex_peg_hole", "env.task_kwargs.tier=impossible"],
     "env.task_kwargs.tier='impossible': Input should be 'easy', 'medium' or 'hard'"),
    (["method=ppo", "method.batch_size=5000"], "batch_size (5000) cannot exceed n_steps"),
    (["method=tdmpc2", "method.num_pi_trajs=64"], "num_pi_trajs (64) must be below num_samples (64)"),
    (["env.sim_freq=33"], "env.sim_freq (33) must be a multiple of env.control_freq (20)"),
    (["env.haptics.lowpass_hz=60"], "must be below half of env.sim_freq (50 Hz)"),
    (["env.haptics.observer_gain=150.0"], "env.haptics.observer_gain (150/s) must not exceed env.sim_freq (100)"),
    (["env.sim_backend=physx_cuda"], "env.haptics.source=observer needs the CPU pinocchio model"),
    (["budget.eval_every=100000"], "budget.eval_every (100000) exceeds budget.total_steps (300)"),
    (["+budget.method_overrides.sac.bogus=1"], "budget.method_overrides.sac: bogus not a sac parameter"),
    (["+env.bogus=1"], "env.bogus=1: not a key of this group"),
    (["device=cuda"], "this machine has no CUDA device"),
    (["method.name=nonexistent"], "method.name='nonexistent' has no conf/method/nonexistent.yaml"),
    (["method=modem", "method.backbone=nope"], "unknown method.backbone 'nope': choose one of tdmpc, tdmpc2"),
    (["method=demo3", "method.backbone=tdmpc"], "method.backbone=tdmpc: demo3 builds on tdmpc2"),
    (["method=tdmpc", "method.backbone=tdmpc2"], "tdmpc has no backbone (only modem, demo3 do)"),
    (["method=demo3", "method.bc_selection_episodes=5"], "500 env steps, not less than budget.total_steps=300"),
    (["method=modem", "method.backbone=tdmpc2", "method.lr=0"], "(defined in conf/method/tdmpc2.yaml)"),
    (["method=modem", "method.lr=0"], "(defined in conf/method/backbone/tdmpc.yaml)"),
])
def test_cross_field_rules_and_the_file_named(fresh_store, argv, expected, capsys):
    import torch

    if argv == ["device=cuda"] and torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    with pytest.raises(SystemExit):
        cli.run_preflight_or_exit([*argv, f"tracking.uri={fresh_store}"])
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1, err


def test_the_paper_configs_pass(fresh_store):
    for argv in (["method=cgthwm", "env=complex_peg_hole", "budget=paper"], ["method=sac", "budget=laptop"],
                 ["method=tdmpc", "env=push_cube", "budget=cpu_hour"], ["method=ppo", "env=point_mass", "budget=toy"],
                 ["method=cgthwm", "env=point_mass_haptic", "budget=toy", "ablation=window_1"]):
        checked, parents, _ = cli.run_preflight_or_exit([*argv, f"tracking.uri={fresh_store}"])
        assert checked == [*argv, f"tracking.uri={fresh_store}"] and parents == []  # one job: as given, no parent run


def test_the_schema_choices_are_the_implementations():
    from platform.tasks.haptics import SOURCES

    assert set(typing.get_args(schema.Haptics.model_fields["source"].annotation)) - {type(None)} == {
        typing.Literal[tuple(SOURCES)]}  # one Literal of the implemented sources
    from platform.tasks.haptics import OBSERVER_METHODS

    assert set(typing.get_args(schema.Haptics.model_fields["observer_method"].annotation)) - {type(None)} == {
        typing.Literal[OBSERVER_METHODS]}
