"""The composed config: where ``conf/`` is, how a job's config is built, and what an experiment declares.

Everything that composes a config (the preflight, a job, the report, a benchmark, the demo recorder)
asks this module, which imports nothing of the project above ``launch``. The schema of a composed
job (what each value may be) is ``platform/schema.py``.
"""
from __future__ import annotations

import difflib
import re
from pathlib import Path

from hydra import compose as hydra_compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

from platform.launch import sweep_batch

REPO_ROOT = Path(__file__).resolve().parents[1]
CONF_DIR = REPO_ROOT / "conf"
SWEEPS_DIR = REPO_ROOT / "sweeps"        # a method's Optuna search space: sweeps/<method>.yaml


class UsageError(Exception):
    """A bad command line; the message is one line and names the fix."""


def group_options(group: str) -> list[str]:
    """The options of a config group: the files in conf/<group>/."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


# --- an experiment's design (conf/experiment/) -------------------------------------------------

def experiment_pairs(experiment) -> list[tuple[str, str]]:
    """The (method, ablation) pairs an experiment declares, in its order: its ablations for each
    method, or the method's own list in ``ablations_of`` (a baseline without the curriculum ablation)."""
    per_method = experiment.get("ablations_of") or {}
    return [(m, a) for m in experiment.methods for a in per_method.get(m, experiment.ablations)]


def outside_design(cfg) -> bool:
    """True for a job of an experiment's sweep (methods x ablations) that its design leaves out."""
    experiment = cfg.get("experiment")
    return experiment is not None and (cfg.method.name, cfg.ablation.name) not in experiment_pairs(experiment)


def experiment_matrix(experiment) -> dict[str, str]:
    """An experiment's jobs as Hydra sweep parameters: its methods, its ablations, seeds 0..seeds-1.
    A sweep is a product: the jobs of pairs outside ``experiment_pairs`` start, log nothing and end
    (``outside_design``)."""
    methods = list(experiment.methods)
    ablations = list(dict.fromkeys(a for _, a in experiment_pairs(experiment)))
    return {"method": ",".join(methods), "ablation": ",".join(ablations),
            "seed": ",".join(str(s) for s in range(experiment.seeds))}


def register_resolvers() -> None:
    """``${sweep_batch:...}`` (conf/config.yaml), ``${experiment_matrix:...}`` (conf/experiment/),
    ``${if_null:value,default}`` and ``${repo_root:}`` (conf/hydra/launcher/slurm.yaml)."""
    if not OmegaConf.has_resolver("sweep_batch"):
        OmegaConf.register_resolver("sweep_batch", sweep_batch)
        OmegaConf.register_resolver("experiment_matrix", experiment_matrix)
        OmegaConf.register_resolver("if_null", lambda value, default: default if value is None else value)
        OmegaConf.register_resolver("repo_root", lambda: str(REPO_ROOT))


# --- composing -----------------------------------------------------------------------------------

# Config values that choose a file: `method.backbone=tdmpc2` takes conf/method/backbone/tdmpc2.yaml's values.
OPTION_KEYS = {"method.backbone": "method/backbone@method"}


def option_overrides(overrides: list[str]) -> list[str]:
    """``overrides`` with each OPTION_KEYS value written as the group choice Hydra needs."""
    rewritten = []
    for item in overrides:
        key, sep, value = item.partition("=")
        rewritten.append(f"{OPTION_KEYS[key]}={value}" if sep and key in OPTION_KEYS else item)
    return rewritten


def compose(overrides: list[str], return_hydra_config: bool = False) -> DictConfig:
    """conf/config.yaml with ``overrides``, outside a running job; a bad override is a UsageError."""
    overrides = option_overrides(overrides)
    register_resolvers()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR)):
            return hydra_compose(config_name="config", overrides=overrides, return_hydra_config=return_hydra_config)
    except Exception as exc:  # Hydra's messages are multi-line; keep the first paragraph
        paragraph = str(exc).strip().split("\n\n")[0] or type(exc).__name__
        unknown = UNKNOWN_KEY.search(paragraph)
        if unknown:  # Hydra suggests +key=value, which adds a key that nothing reads (the schema refuses it)
            raise UsageError(_unknown_key(unknown.group(1), overrides, return_hydra_config)) from None
        raise UsageError("bad override: " + " ".join(paragraph.split())) from exc
    finally:
        GlobalHydra.instance().clear()


UNKNOWN_KEY = re.compile(r"Could not override '([^']+)'")


def _unknown_key(key: str, overrides: list[str], return_hydra_config: bool) -> str:
    others = [o for o in overrides if o.partition("=")[0].lstrip("+~") != key]
    parent, _, leaf = key.rpartition(".")
    siblings = [k.rpartition(".")[2] for k in _keys(compose(others, return_hydra_config)) if k.rpartition(".")[0] == parent]
    close = difflib.get_close_matches(leaf, siblings, n=1, cutoff=0.7)
    hint = f"did you mean {parent + '.' if parent else ''}{close[0]}?" if close else "check its spelling"
    return f"{key}: no such key in the config; {hint} (`python -m platform.run --cfg job` prints a job's keys)"


def _keys(node, prefix: str = "") -> list[str]:
    keys = []
    for key in node:
        value = node._get_node(key)
        name = f"{prefix}{key}"
        keys += _keys(value, name + ".") if isinstance(value, DictConfig) else [name]
    return keys


def plain(node):
    """The config as plain values, interpolations resolved where they can be outside a job
    (``${hydra:...}`` stays as written)."""
    if isinstance(node, DictConfig):
        out = {}
        for key in node:
            try:
                out[key] = plain(node[key])
            except Exception:  # an interpolation that only a running job can resolve
                out[key] = OmegaConf.to_container(node, resolve=False)[key]
        return out
    if isinstance(node, ListConfig):
        return [plain(item) for item in node]
    return node


def compose_job(overrides: list[str]):
    """One job's config as the job sees it (no ``hydra`` node), its group choices and its launcher's values."""
    cfg = compose(overrides, return_hydra_config=True)
    choices, launcher = dict(cfg.hydra.runtime.choices), plain(cfg.hydra.launcher)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices, launcher


def job_override_lists(overrides: list[str]) -> list[list[str]]:
    """All jobs of a basic sweep (``seed=0,1 method=a,b``), each as its list of overrides."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    jobs = BasicSweeper.split_arguments(parsed, max_batch_size=None)
    return [job for batch in jobs for job in batch]


# --- a method's lineage and the budget ---------------------------------------------------------

def method_lineage(name: str, backbone: str | None = None) -> list[str]:
    """The config files under conf/method/ that method ``name`` is built from (its defaults list),
    the base first: cgthwm -> ["tdmpc2", "cgthwm"]; modem -> ["tdmpc", "backbone/tdmpc", "modem"].
    ``backbone``: the world model chosen for a method that has one (default: its config's)."""
    path = CONF_DIR / "method" / f"{name}.yaml"
    if not path.is_file():
        raise UsageError(f"method.name={name!r} has no conf/method/{name}.yaml; pick the method with "
                         f"method=NAME, one of {', '.join(group_options('method'))}")
    defaults = OmegaConf.to_container(OmegaConf.load(path)).get("defaults", [])
    entries = [next(iter(d.items())) if isinstance(d, dict) else (d, None) for d in defaults]
    backbone = backbone or next((v for k, v in entries if k.startswith("override backbone")), None)
    lineage = []
    for key, value in entries:
        if value is None and key != "_self_":  # another method's file: "tdmpc2", "/method/tdmpc@_here_"
            lineage += method_lineage(key.removeprefix("/method/").partition("@")[0], backbone)
        elif key.startswith("backbone"):
            lineage += method_lineage(f"backbone/{backbone or value}")
    return lineage + [name]


def apply_budget(cfg, overrides: list[str] = ()) -> None:
    """The budget shrinks some method and curriculum values (e.g. SAC's learning_starts), in place.
    A method gets the budget's values for the methods it builds on too (CG-THWM those of TD-MPC2).
    A value the command line sets (``overrides``, e.g. ``method.num_elites=32``) beats the budget's.
    The budget's other values are checked with the whole job (``schema.validate``)."""
    budget = cfg.budget
    for key in ("method_overrides", "curriculum_overrides"):
        if not isinstance(budget.get(key), DictConfig):
            raise UsageError(f"budget.{key} must be a mapping (conf/budget/{budget.get('name')}.yaml); write {key}: {{}}")
    for method, values in budget.method_overrides.items():
        if not isinstance(values, DictConfig):
            raise UsageError(f"budget.method_overrides.{method} must be a mapping of method keys to values "
                             f"(conf/budget/{budget.name}.yaml)")
    explicit = {item.partition("=")[0].lstrip("+~") for item in overrides}

    def unless_explicit(group: str, values) -> dict:
        return {k: v for k, v in values.items() if f"{group}.{k}" not in explicit}

    with open_dict(cfg):
        for name in method_lineage(cfg.method.name, cfg.method.get("backbone")):
            cfg.method = OmegaConf.merge(cfg.method, unless_explicit("method", budget.method_overrides.get(name, {})))
        cfg.curriculum = OmegaConf.merge(cfg.curriculum, unless_explicit("curriculum", budget.curriculum_overrides))
