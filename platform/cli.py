"""Command-line handling that runs before Hydra: integer ranges and a preflight check.

Hydra has no ``seed=0-4`` syntax, so ranges (and aliases such as ``ablation=window``) are
rewritten to explicit lists first.
The preflight then composes every job of the sweep and checks it (known method, env,
..., integer seed, reachable tracking store), so a bad input fails with one line
before any job starts or any run is created.
"""
from __future__ import annotations

import functools
import re
import shutil
import sys

from omegaconf import OmegaConf

from agents.common.checkpoint import CheckpointError, check_readable
from agents import AGENTS
from agents.params import backbones, learns_from_demos
from platform import tracking
from platform.launch import parallelism
from platform.progress import Job, dry_run, plan_jobs
from platform.config import (CONF_DIR, UsageError, apply_budget, compose, compose_job, group_options,
                             OPTION_KEYS, job_override_lists, option_overrides, outside_design, plain)
from platform.demos import DemoError, check as check_demos
from platform.schema import GROUPS, SchemaError, validate, validate_experiment  # GROUPS: the config groups of conf/
from platform.sweep import SweepError, check_study

# Hydra flags that take the next argv item as their value.
FLAGS_WITH_VALUE = {"-c", "--cfg", "-p", "--package", "-cn", "--config-name",
                    "-cp", "--config-path", "-cd", "--config-dir", "-i", "--info"}
INT_RANGE = re.compile(r"^(\d+)-(\d+)$")
DANGLING_RANGE = re.compile(r"^(\d+-|-|\d+-\D.*)$")  # 0-, -, 0-x


def split_argv(argv: list[str]) -> tuple[list[str], list[str]]:
    """Separates Hydra flags (with their values) from ``key=value`` overrides."""
    flags, overrides = [], []
    it = iter(argv)
    for item in it:
        if item.startswith("-") and "=" not in item:
            flags.append(item)
            if item in FLAGS_WITH_VALUE:
                flags.append(next(it, ""))
        elif item.startswith("--") and "=" in item:  # --config-name=x
            flags.append(item)
        else:
            overrides.append(item)
    return flags, overrides


def _is_int(text: str) -> bool:
    try:
        int(text)
        return True
    except ValueError:
        return False


# Group options that stand for several: `ablation=window` is the paper's window sweep.
ALIASES = {("ablation", "window"): ["window_1", "window_2", "window_4", "window_6", "window_10"]}


def expand_aliases(overrides: list[str]) -> tuple[list[str], bool]:
    """Rewrites alias options (also inside comma lists); returns whether any was expanded."""
    expanded_any, result = False, []
    for item in overrides:
        key, sep, value = item.partition("=")
        elements = []
        for element in value.split(",") if sep else []:
            alias = ALIASES.get((key.lstrip("+~"), element.strip()))
            elements += alias or [element]
            expanded_any = expanded_any or alias is not None
        result.append(f"{key}={','.join(elements)}" if sep else item)
    return result, expanded_any


def expand_ranges(overrides: list[str], int_keys: set[str]) -> tuple[list[str], bool]:
    """Rewrites ``key=A-B`` (inclusive, A <= B, also inside comma lists) to ``key=A,...,B``.

    ``int_keys`` are the config keys whose default is an integer: a value for them that is
    neither an integer nor a range is an error. Returns the overrides and whether any
    range was expanded (which implies a multirun).
    """
    expanded_any = False
    result = []
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or value.startswith(("[", "{")) or "(" in value:
            result.append(item)  # lists, dicts and sweep functions pass to Hydra as they are
            continue
        plain_key = key.lstrip("+~")
        elements = []
        for element in value.split(","):
            element = element.strip()
            match = INT_RANGE.match(element)
            if match:
                start, stop = int(match.group(1)), int(match.group(2))
                if start > stop:
                    raise UsageError(f"'{item}': the range {element} is descending; "
                                     f"write {plain_key}={stop}-{start}")
                elements += [str(i) for i in range(start, stop + 1)]
                expanded_any = True
            elif (plain_key in int_keys and not _is_int(element)) or DANGLING_RANGE.match(element):
                raise UsageError(f"'{item}': {element!r} is not an integer or a range A-B; "
                                 f"write e.g. {plain_key}=0-4 (inclusive) or {plain_key}=3")
            else:
                elements.append(element)
        result.append(f"{key}={','.join(elements)}")
    return result, expanded_any


@functools.lru_cache(maxsize=32)
def _int_keys(group_selection: tuple[str, ...]) -> frozenset[str]:
    """The integer keys of the config these group choices compose (cached: a sweep, or the schema
    test's hundreds of command lines, asks again for the same few selections)."""
    flat = tracking.flatten(OmegaConf.to_container(compose(list(group_selection)), resolve=False))
    return frozenset(k for k, v in flat.items() if isinstance(v, int) and not isinstance(v, bool))


def _check_backbone(overrides: list[str]) -> None:
    """``method.backbone`` belongs to the methods that have one (MoDem, DEMO³)."""
    if not any(o.startswith(OPTION_KEYS["method.backbone"] + "=") for o in overrides):
        return
    methods = [o.partition("=")[2] for o in overrides if o.partition("=")[0].lstrip("+~") == "method"]
    without = [m for m in (methods[-1].split(",") if methods else [compose([]).method.name])
               if m in AGENTS and not backbones(m)]
    if without:
        raise UsageError(f"method.backbone: {', '.join(without)} has no backbone (only "
                         f"{', '.join(m for m in AGENTS if backbones(m))} do); drop method.backbone")


def _backbone_per_job(overrides: list[str]) -> list[str]:
    """With the method swept, a backbone is each job's (``choice(X)``, a sweep of one): Hydra composes
    a sweep's shared overrides on the default method, which has none to override."""
    key = OPTION_KEYS["method.backbone"]
    swept = any(o.partition("=")[0].lstrip("+~") == "method" and "," in o for o in overrides)
    return [f"{key}=choice({o.partition('=')[2]})" if swept and o.startswith(key + "=") and "," not in o
            and "(" not in o else o for o in overrides]


def _check_group_choices(overrides: list[str]) -> None:
    """Each option chosen for a config group (or an option key such as method.backbone) is a file of it."""
    option_names = {hydra_key: name for name, hydra_key in OPTION_KEYS.items()}
    for item in overrides:
        key, _, value = item.partition("=")
        key = key.lstrip("+~")
        if (key not in GROUPS and key not in option_names) or not value or "(" in value:
            continue  # not a group, a deletion, or a sweeper's own syntax
        group = key.partition("@")[0]
        for choice in value.split(","):
            if choice not in group_options(group):
                raise UsageError(f"unknown {option_names.get(key, key)} '{choice}': choose one of "
                                 f"{', '.join(group_options(group))} (files in conf/{group}/)")


def declared_matrix(group_selection: list[str], overrides: list[str]) -> list[str]:
    """The sweep an experiment declares (``hydra.sweeper.params``, conf/experiment/), as overrides for
    the keys the command line leaves open: ``seed=0-1`` on the command line beats the experiment's seeds."""
    for item in group_selection:
        key = item.partition("=")[0]
        if key.lstrip("~") == "experiment":
            raise UsageError(f"'{item}': an experiment is added to the config, not swapped in; "
                             f"write +{item.lstrip('~')}")
    if not any(item.partition("=")[0].lstrip("+") == "experiment" for item in group_selection):
        return []
    cfg = compose(group_selection + [o for o in overrides if o.partition("=")[0].startswith("experiment.")],
                  return_hydra_config=True)
    try:
        validate_experiment(cfg.experiment, dict(cfg.hydra.runtime.choices))
    except SchemaError as exc:
        raise UsageError(str(exc)) from None
    params = cfg.hydra.sweeper.params
    given = {item.partition("=")[0].lstrip("+~") for item in overrides}
    return [f"{key}={value}" for key, value in params.items() if key not in given]


def _check_checkpoint(path, what: str) -> None:
    try:
        check_readable(path)
    except CheckpointError as exc:
        raise UsageError(f"{what}: {exc}") from None


def _check_study(job: list[str]) -> None:
    """hydra/sweeper=study: the search space, the storage and the study (platform/sweep.py)."""
    try:
        check_study(plain(compose(job, return_hydra_config=True).hydra.sweeper))
    except SweepError as exc:
        raise UsageError(str(exc)) from None


def _check_demos(cfg) -> None:
    try:
        check_demos(cfg)
    except DemoError as exc:
        raise UsageError(f"demos: {exc}") from None


def check_job(cfg, choices: dict, launcher=None) -> None:
    """The schema (platform/schema.py) on one composed job, budget applied; each job checks it
    again at its start. ``choices``: the group options (``hydra.runtime.choices``)."""
    try:
        validate(cfg, choices, launcher)
    except SchemaError as exc:
        raise UsageError(str(exc)) from None


def _check_launcher(launcher: str) -> None:
    known = group_options("hydra/launcher")
    if launcher not in known:
        raise UsageError(f"unknown hydra/launcher '{launcher}': choose one of {', '.join(known)} "
                         "(files in conf/hydra/launcher/)")
    if launcher == "slurm" and shutil.which("sbatch") is None:
        raise UsageError("hydra/launcher=slurm needs SLURM's sbatch on PATH; run from a cluster login node "
                         "or pick hydra/launcher=parallel")


def _check_sweep_size(n_jobs: int, max_jobs: int) -> None:
    if n_jobs > max_jobs:
        raise UsageError(f"this sweep has {n_jobs} jobs, more than launch.max_jobs={max_jobs} (a guard against "
                         f"a typo launching thousands); check the command or add launch.max_jobs={n_jobs}")


def _launcher_choice(overrides: list[str]) -> str:
    """The hydra/launcher option the command selects (the default is in conf/config.yaml)."""
    for item in overrides:
        key, _, value = item.partition("=")
        if key.lstrip("+~") == "hydra/launcher":
            return value
    defaults = OmegaConf.load(CONF_DIR / "config.yaml").defaults
    return next(d["override hydra/launcher"] for d in defaults if "override hydra/launcher" in d)


def _check_resumable(plan: list[Job]) -> None:
    """A job that would continue a run whose checkpoint cannot be read stops here."""
    for job in plan:
        if job.plan == "resume" and "checkpoint" in job.previous.data.tags:
            _check_checkpoint(job.previous.data.tags["checkpoint"],
                              f"run {job.previous.info.run_id} ({job.previous.info.run_name}) cannot resume; "
                              "relaunch with resume=never to start it afresh")


def preflight(argv: list[str]) -> list[str]:
    """Returns the argv Hydra should see; raises UsageError on a bad command line."""
    return _preflight(argv)[0]


def _preflight(argv: list[str], store: bool = True) -> tuple[list[str], list[list[str]], list, list[str]]:
    """The argv Hydra should see, the command's jobs (each its overrides) and their composed configs,
    and the overrides they came from. ``store``: also check that each job's tracking store is reachable."""
    flags, overrides = split_argv(argv)
    overrides, aliased = expand_aliases(option_overrides(overrides))
    group_selection = [o for o in overrides if o.partition("=")[0].lstrip("+~") in GROUPS
                       and "," not in o]
    _check_group_choices(overrides)
    _check_backbone(overrides)
    _check_launcher(_launcher_choice(overrides))
    matrix = declared_matrix(group_selection, overrides)
    overrides, expanded = expand_ranges(overrides + matrix, _int_keys(tuple(group_selection)))
    if (expanded or aliased or matrix) and not ({"-m", "--multirun"} & set(flags)):
        flags = ["--multirun"] + flags
    overrides = _backbone_per_job(overrides)

    try:
        jobs = job_override_lists(overrides)
    except Exception:  # sweep syntax of another sweeper (e.g. Optuna's interval()): check defaults
        jobs = [[o for o in overrides if "(" not in o]]
    checked_uris, configs = set(), []
    for job in jobs:
        _check_group_choices(job)
        cfg, choices, launcher = compose_job(job)
        apply_budget(cfg, job)
        check_job(cfg, choices, launcher)
        if job is jobs[0]:
            _check_sweep_size(len(jobs), cfg.launch.max_jobs)
            if choices.get("hydra/sweeper") == "study":
                if len(jobs) > 1:
                    raise UsageError(f"a study sweeps its search space (sweeps/{cfg.method.name}.yaml), not the "
                                     f"command line's {len(jobs)} jobs; give one value per key (e.g. seed=0)")
                _check_study(job)
        if cfg.checkpoint.resume:
            _check_checkpoint(cfg.checkpoint.resume, "checkpoint.resume")
        # A method that learns from demonstrations, in a job that runs (one outside the design ends at once)
        if learns_from_demos(cfg.method.name) and not outside_design(cfg):
            _check_demos(cfg)
        uri = tracking.resolve_uri(cfg.tracking.uri)
        if store and uri not in checked_uris:
            tracking.check_reachable(uri)
            checked_uris.add(uri)
        configs.append(cfg)
    if len(jobs) > 1 and not ({"-m", "--multirun"} & set(flags)):  # seed=range(0,3), a comma list
        flags = ["--multirun"] + flags
    return flags + overrides, jobs, configs, overrides


INFO_FLAGS = {"-h", "--help", "--hydra-help", "-i", "--info", "-sc", "--shell-completion"}  # Hydra's; they run nothing


def run_preflight_or_exit(argv: list[str]) -> tuple[list[str], list[tuple[str, str]], list[Job]]:
    """The checked argv, the MLflow parent runs (uri, run id) opened for a multirun of it (one per
    experiment its jobs log to, found by ``tracking.multirun_key``, which every job is given) and
    the plan of its jobs. Hydra's help and info flags pass untouched (no store is opened);
    ``--cfg job`` prints each job's config as it runs (its budget applied) and ``--dry-run`` the plan
    with its cost, and both exit, launching nothing."""
    flags = split_argv(argv)[0]
    cfg_flag = next((flags[i + 1] for i, f in enumerate(flags[:-1]) if f in ("-c", "--cfg")), None)
    if INFO_FLAGS & set(flags) or cfg_flag == "hydra":
        return argv, [], []
    try:
        if cfg_flag is not None:
            print_job_configs(*_preflight(argv, store=False)[1:3], cfg_flag, resolve="--resolve" in flags)
            raise SystemExit(0)
        argv, jobs, configs, overrides = _preflight(argv)
        plan = plan_jobs(jobs, configs, overrides, tracking.git_commit())
        _check_resumable(plan)
        _say_plan(plan)
        if "--dry-run" in argv:
            launcher = _launcher_choice(argv)
            at_once, threads = parallelism(launcher, configs[0].launch.max_parallel, configs[0].torch_threads)
            print(dry_run(plan, 1 if launcher == "local" else at_once, threads))  # local: one after another
            raise SystemExit(0)
        runs = [cfg for cfg in configs if not outside_design(cfg)]  # the others are not launched
        if len(configs) < 2 or not runs:  # a single job stays top-level (a study's has a parent of its own)
            return argv, [], plan
        commit = tracking.git_commit()
        key = tracking.multirun_key(argv, commit)
        command = " ".join(a for a in argv if not a.startswith("-"))
        parents = tracking.open_multirun_parents(runs, key, command, commit)
        return [*argv, f"tracking.multirun_key='{key}'"], parents, plan
    except (UsageError, tracking.TrackingUnavailable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2)


def _say_plan(plan: list[Job]) -> None:
    states = [job.plan for job in plan]
    if "outside" in states:
        print(f"preflight: {states.count('outside')} of {len(plan)} jobs of the sweep (methods x ablations) are "
              "outside the experiment's design (experiment.ablations_of): not launched", file=sys.stderr)
    if "resume" in states or "finished" in states:
        print(f"preflight: {len(plan)} jobs: {states.count('finished')} already finished (not launched), "
              f"{states.count('resume')} resume their runs, {states.count('new')} new", file=sys.stderr)


def print_job_configs(jobs: list[list[str]], configs: list, which: str, resolve: bool) -> None:
    """``--cfg job``: each job's config as the job runs it, after its budget (Hydra's own print comes
    before the budget's values, which the job applies when it starts)."""
    if which != "job":
        raise UsageError(f"--cfg {which}: the job part Hydra prints comes before the budget applies; "
                         "use --cfg job (what runs) or --cfg hydra")
    for job, cfg in zip(jobs, configs):
        if len(jobs) > 1:
            print(f"# job: {' '.join(job)}")
        print(OmegaConf.to_yaml(OmegaConf.create(plain(cfg)) if resolve else cfg), end="")
