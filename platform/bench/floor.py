"""The floor a learner must beat: fixed policies on a budget's own evaluation episodes.

    python -m platform.bench.floor [--env insertion] [--budget cpu_tier]

Runs the platform's evaluation (the same seeds, tiers and episode count as a run's `eval/...`)
with zero actions (holding still) and with uniform random actions, and prints their returns and
successes per tier. A learned policy whose `eval/return` stays below holding still has not
learned the task yet (README "CPU tier").
"""
from __future__ import annotations

import argparse

import numpy as np

from platform.cli import compose
from platform.loop import evaluate
from platform.tasks import make_env


class FixedPolicy:
    """Zero actions (``still``) or uniform random ones in [-1, 1] (``random``, seeded)."""

    def __init__(self, kind: str, action_dim: int):
        self.kind, self.action_dim, self.rng = kind, action_dim, np.random.default_rng(0)

    def reset(self, explore: bool) -> None:
        pass

    def act(self, obs, explore: bool) -> np.ndarray:
        if self.kind == "still":
            return np.zeros(self.action_dim, dtype=np.float32)
        return self.rng.uniform(-1, 1, self.action_dim).astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="insertion")
    parser.add_argument("--budget", default="cpu_tier")
    args = parser.parse_args()
    cfg = compose([f"env={args.env}", f"budget={args.budget}"])
    env = make_env(cfg.env)
    action_dim = int(np.prod(env.action_space.shape))
    print(f"{cfg.env.id}, budget={args.budget}: {cfg.budget.eval_episodes} evaluation episodes"
          f"{' per tier' if env.tiers else ''}, seeds from {cfg.env.eval_seed}")
    for kind in ("still", "random"):
        metrics = evaluate(FixedPolicy(kind, action_dim), env, cfg.budget.eval_episodes, cfg.env.eval_seed)
        shown = {key: round(float(value), 2) for key, value in metrics.items()
                 if key.endswith("/return") or key.endswith("/success_once")}
        print(f"{kind:>6}: " + ", ".join(f"{key} {value}" for key, value in shown.items()))


if __name__ == "__main__":
    main()
