"""The scripted PegExpert's success rate at the episode's end (per tier on complex_peg_hole) and its
seconds per episode, with the seeds it failed:

    python -m platform.bench.expert --env peg_insertion_side|complex_peg_hole [--episodes 20] [--seed 0]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from platform.config import compose
from platform.tasks import make_env
from platform.tasks.expert import PegExpert, run_episode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=["peg_insertion_side", "complex_peg_hole"], default="peg_insertion_side")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dataset-size", type=int, default=None, help="complex_peg_hole: objects in the table")
    args = parser.parse_args()
    torch.set_num_threads(1)
    overrides = [f"env={args.env}"]
    if args.dataset_size is not None:
        overrides.append(f"env.task_kwargs.dataset_size={args.dataset_size}")
    env = make_env(compose(overrides).env)
    expert = PegExpert(env)
    tiers = list(env.tiers) or [None]
    for tier in tiers:
        start, outcomes = time.perf_counter(), []
        for i in range(args.episodes):
            outcomes.append(run_episode(env, expert, args.seed + i, {"tier": tier} if tier else None)[0])
        seconds = (time.perf_counter() - start) / args.episodes
        label = f"{args.env}" + (f" {tier}" if tier else "")
        print(f"{label}: expert success at episode end {np.mean(outcomes):.2f} ({sum(outcomes)}/{len(outcomes)}), "
              f"{seconds:.2f} s/episode, failed seeds {[args.seed + i for i, ok in enumerate(outcomes) if not ok]}",
              flush=True)
    env.close()


if __name__ == "__main__":
    main()
