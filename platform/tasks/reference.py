"""Reference policies that a learner is measured against, in the agents' interface (reset, act).

``FixedPolicy``: holding still (zero actions; on pd_ee_target_delta_pose the peg stays where it
starts) or uniform random actions. ``ScriptedPolicy``: a scripted controller with privileged state
(an expert of platform/demos.py's EXPERTS, or the insertion tier's hovering servo). The training
loop evaluates holding still once per run and prints it beside every evaluation's return;
``python -m platform.bench.floor`` compares them all.
"""
from __future__ import annotations

import numpy as np


class FixedPolicy:
    """Zero actions (``still``) or uniform random ones in [-1, 1] (``random``, seeded)."""

    def __init__(self, kind: str, action_dim: int, seed: int = 0):
        if kind not in ("still", "random"):
            raise ValueError(f"unknown fixed policy {kind!r}; choose still or random")
        self.kind, self.action_dim, self.rng = kind, action_dim, np.random.default_rng(seed)

    def reset(self, explore: bool) -> None:
        pass

    def act(self, obs, explore: bool) -> np.ndarray:
        if self.kind == "still":
            return np.zeros(self.action_dim, dtype=np.float32)
        return self.rng.uniform(-1, 1, self.action_dim).astype(np.float32)


class ScriptedPolicy:
    """A scripted controller (``reset()``, ``act()`` from the env's privileged state) as a policy."""

    def __init__(self, scripted):
        self.scripted = scripted

    def reset(self, explore: bool) -> None:
        self.scripted.reset()

    def act(self, obs, explore: bool) -> np.ndarray:
        return np.asarray(self.scripted.act(), dtype=np.float32)
