"""Speed of our TD-MPC2 against the official code, side by side in one run (eager, CPU).

    python -m platform.bench.tdmpc2 [--model-size 5] [--repeats 8] \
        [--official-src CHECKOUT/tdmpc2 --official-python VENV/bin/python]

plan: one ``act`` on one 43-dim observation (MPPI, the paper's 512 x 6 search, horizon 3);
update: one gradient step of model and policy on a batch of 256 sub-trajectories.
``--official-src``: the ``tdmpc2/`` folder of a checkout of github.com/nicklashansen/tdmpc2, run
unmodified by ``official_tdmpc2_harness.py`` under ``--official-python`` (a venv with torch
2.13.0 and tensordict 0.12.4, which this project does not install; newer tensordict breaks the
official code). Ours is measured before and after it, so a machine busy with something else shows.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import time

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf

OBS_DIM, ACTION_DIM, EPISODE = 43, 7, 100


def _agent(model_size: int):
    from agents.tdmpc2 import TDMPC2Agent

    params = OmegaConf.to_container(OmegaConf.load("conf/method/tdmpc2.yaml"))
    params.update(model_size=model_size, episode_length=EPISODE, buffer_size=10_000)
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)})
    return TDMPC2Agent(obs_space, gym.spaces.Box(-1, 1, (ACTION_DIM,), np.float32), params, seed=0)


def _timed(fn, repeats: int) -> float:
    for _ in range(2):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return 1000 * statistics.median(samples)


def measure_ours(model_size: int, repeats: int) -> dict[str, float]:
    agent = _agent(model_size)
    rng = np.random.default_rng(0)
    obs = {"state": rng.standard_normal(OBS_DIM).astype(np.float32)}
    agent.steps = agent.seed_steps  # past the random seed phase: plan with MPPI
    batch = {"obs": {"state": torch.randn(4, 256, OBS_DIM)}, "action": torch.rand(3, 256, ACTION_DIM) * 2 - 1,
             "reward": torch.randn(3, 256, 1)}
    return {"plan_ms": _timed(lambda: agent.act(obs, explore=True), repeats),
            "update_ms": _timed(lambda: agent.learn(batch), repeats), "params": agent.parameter_count}


def measure_official(source: str, python: str) -> dict[str, float]:
    harness = os.path.join(os.path.dirname(__file__), "official_tdmpc2_harness.py")
    out = subprocess.run([python, harness, source], capture_output=True, text=True, check=True).stdout
    values = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "official":
            values[parts[1]] = float(parts[2])
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model-size", type=int, default=5)
    parser.add_argument("--official-src", help="the tdmpc2/ folder of the official code")
    parser.add_argument("--official-python", help="a Python with torch 2.13.0 and tensordict 0.12.4")
    parser.add_argument("--repeats", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(2)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load {os.getloadavg()[0]:.2f}")
    rows = [("ours (before)", measure_ours(args.model_size, args.repeats))]
    if args.official_src:
        rows.append(("official", measure_official(args.official_src, args.official_python)))
        rows.append(("ours (after)", measure_ours(args.model_size, args.repeats)))
    print(f"\nmodel size {args.model_size}, obs {OBS_DIM}, action {ACTION_DIM}, median of {args.repeats}")
    print(f"{'':16s}{'params':>10s}{'plan ms':>10s}{'update ms':>11s}")
    for name, row in rows:
        print(f"{name:16s}{int(row['params']):>10d}{row['plan_ms']:>10.0f}{row['update_ms']:>11.0f}")
    if args.official_src:
        ours = rows[0][1]
        print(f"speed-up over official: plan {rows[1][1]['plan_ms'] / ours['plan_ms']:.2f}x, "
              f"update {rows[1][1]['update_ms'] / ours['update_ms']:.2f}x")


if __name__ == "__main__":
    main()
