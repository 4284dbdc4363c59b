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


def _check_resumable(cfg, key: str, runs_by_key: dict) -> str:
    """With resume=auto: 'finished', 'resume' or 'new' for this job; a run that cannot resume stops here."""
    if cfg.resume != "auto":
        return "new"
    previous = tracking.resumable(runs_by_key.get(key, []))
    if previous is None:
        return "new"
    if previous.info.status == "FINISHED":
        return "finished"
    if "checkpoint" in previous.data.tags:
        _check_checkpoint(previous.data.tags["checkpoint"],
                          f"run {previous.info.run_id} ({previous.info.run_name}) cannot resume; relaunch "
                          "with resume=never to start it afresh")
    return "resume"


def preflight(argv: list[str]) -> list[str]:
    """Returns the argv Hydra should see; raises UsageError on a bad command line."""
    return _preflight(argv)[0]


def _preflight(argv: list[str]) -> tuple[list[str], list]:
    """The argv Hydra should see and the composed config of every job of the command."""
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
        if uri not in checked_uris:
            tracking.check_reachable(uri)
            checked_uris.add(uri)
        configs.append(cfg)
    outside = sum(outside_design(cfg) for cfg in configs)
    if outside:
        print(f"preflight: {outside} of {len(configs)} jobs of the sweep (methods x ablations) are outside the "
              "experiment's design (experiment.ablations_of): they end at once, without a run", file=sys.stderr)
    # Every job is valid: now look up which have runs to skip or continue.
    runs_by_experiment, commit = {}, tracking.git_commit()
    plan = {"new": 0, "resume": 0, "finished": 0}
    for cfg in configs:
        where = (tracking.resolve_uri(cfg.tracking.uri), cfg.tracking.experiment)
        if cfg.resume == "auto" and where not in runs_by_experiment:
            runs_by_experiment[where] = tracking.find_runs(*where)
        plan[_check_resumable(cfg, tracking.run_key(cfg, commit), runs_by_experiment.get(where, {}))] += 1
    if plan["resume"] or plan["finished"]:
        print(f"preflight: {len(jobs)} jobs: {plan['finished']} already finished (skipped), "
              f"{plan['resume']} resume their runs, {plan['new']} new", file=sys.stderr)
    return flags + overrides, configs


def run_preflight_or_exit(argv: list[str]) -> tuple[list[str], list[tuple[str, str]]]:
    """The checked argv, and the MLflow parent runs (uri, run id) opened for a multirun of it: one
    per experiment its jobs log to, found by ``tracking.multirun_key``, which every job is given."""
    try:
        argv, configs = _preflight(argv)
        runs = [cfg for cfg in configs if not outside_design(cfg)]  # the others end at once, without a run
        if len(configs) < 2 or not runs:  # a single job stays top-level (a study's has a parent of its own)
            return argv, []
        commit = tracking.git_commit()
        key = tracking.multirun_key(argv, commit)
        command = " ".join(a for a in argv if not a.startswith("-"))
        parents = tracking.open_multirun_parents(runs, key, command, commit)
        return [*argv, f"tracking.multirun_key='{key}'"], parents
    except (UsageError, tracking.TrackingUnavailable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2)
