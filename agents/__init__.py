"""Learning algorithms. They know nothing of Hydra or MLflow: plain values in, actions out."""
from __future__ import annotations

from agents.base import Agent
from agents.params import PARAMS

AGENTS = tuple(PARAMS)  # the methods, each with its hyperparameter schema


def resolved_params(name: str, params: dict) -> dict:
    """The hyperparameters agent ``name`` will use: values it derives where ``params`` leave them
    null (TD-MPC2 and CG-THWM: model widths, discount, seed steps) filled in, so that they are logged."""
    if name in ("tdmpc2", "cgthwm"):
        from agents.tdmpc2 import resolved_params as tdmpc2_params

        return tdmpc2_params(params)
    return dict(params)


def make_agent(name: str, obs_space, action_space, params: dict, seed: int, device: str = "cpu") -> Agent:
    """Builds the agent ``name`` from its hyperparameters ``params`` (a plain dict)."""
    if name in ("sac", "ppo"):
        from agents.sb3 import SB3Agent

        return SB3Agent(name, obs_space, action_space, params, seed, device)
    if name == "cgthwm":
        from agents.cgthwm import CGTHWMAgent

        return CGTHWMAgent(obs_space, action_space, params, seed, device)
    if name == "tdmpc2":
        from agents.tdmpc2 import TDMPC2Agent

        return TDMPC2Agent(obs_space, action_space, params, seed, device)
    if name == "tdmpc":
        from agents.tdmpc import TDMPCAgent

        return TDMPCAgent(obs_space, action_space, params, seed, device)
    raise ValueError(f"unknown agent {name!r}; known: {', '.join(AGENTS)}")
