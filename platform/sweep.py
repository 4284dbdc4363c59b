"""Optuna search spaces (sweeps/<method>.yaml): loading and checking, before any trial runs.

A search space maps ``method.<parameter>`` to an Optuna sweep of Hydra's override grammar
(``interval(a, b)``, ``tag(log, interval(a, b))``, ``choice(...)``, ``range(...)``), one line per
parameter with the reason for its range. ``distributions`` turns a space into Optuna
distributions; every bad space raises SweepError with one line naming the fix.

Work in progress (issue 19): the sweeper that prunes, resumes a study to its trial count and
logs nested MLflow runs is not written yet.
"""
from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

SWEEPS_DIR = Path(__file__).resolve().parents[1] / "sweeps"


class SweepError(ValueError):
    """A search space that cannot run; the message is one line."""


def space_path(method: str) -> Path:
    return SWEEPS_DIR / f"{method}.yaml"


def load_space(method: str) -> dict[str, str]:
    """sweeps/<method>.yaml as {override key: sweep expression}, its keys checked against the method's
    parameters (agents/params.py)."""
    from agents.params import PARAMS

    path = space_path(method)
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SWEEPS_DIR.glob("*.yaml")))
        raise SweepError(f"no search space {path}; write one or pick a method that has one ({known})")
    space = OmegaConf.to_container(OmegaConf.load(path))
    if not isinstance(space, dict) or not space:
        raise SweepError(f"{path} holds no parameter; write `method.<name>: <sweep>` lines")
    fields = PARAMS[method].model_fields
    for key in space:
        group, _, name = key.partition(".")
        if group != "method" or name not in fields:
            raise SweepError(f"{path}: {key} is not a parameter of {method}; "
                             f"search method.<name> with a name from conf/method/{method}.yaml")
    return {key: str(value) for key, value in space.items()}


def distributions(space: dict[str, str], where: str = "search space") -> dict:
    """Optuna distributions of a space; an unparsable or empty range raises SweepError."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra_plugins.hydra_optuna_sweeper._impl import create_optuna_distribution_from_override
    from optuna.distributions import BaseDistribution, CategoricalDistribution, FloatDistribution, IntDistribution

    parser = OverridesParser.create()
    result = {}
    for key, expression in space.items():
        try:
            override = parser.parse_override(f"{key}={expression}")
            distribution = create_optuna_distribution_from_override(override)
        except Exception as exc:  # the grammar's and Optuna's messages, folded to one line
            raise SweepError(f"{where}: {key}={expression}: {' '.join(str(exc).split())}") from None
        if not isinstance(distribution, BaseDistribution):
            raise SweepError(f"{where}: {key}={expression} is a fixed value, not a sweep; "
                             "use interval(a, b), choice(...) or range(a, b)")
        empty = (isinstance(distribution, (FloatDistribution, IntDistribution))
                 and distribution.low >= distribution.high) or (
                     isinstance(distribution, CategoricalDistribution) and len(distribution.choices) < 2)
        if empty:
            raise SweepError(f"{where}: {key}={expression} is an empty range; give low < high or two choices")
        result[key] = distribution
    return result
