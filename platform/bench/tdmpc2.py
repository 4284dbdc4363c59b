"""Speed of our TD-MPC2 against the official code, side by side in one run.

    python -m platform.bench.tdmpc2 [--model-size 1 5] [--repeats 8] [--device cuda] [--compile] \
        [--official-src CHECKOUT/tdmpc2 --official-python VENV/bin/python]

plan: one ``act`` on one 43-dim observation (MPPI, the paper's 512 x 6 search, horizon 3);
update: one gradient step of model and policy on a batch of 256 sub-trajectories.
``--official-src``: the ``tdmpc2/`` folder of a checkout of github.com/nicklashansen/tdmpc2, run
unmodified by ``official_tdmpc2_harness.py`` under ``--official-python`` (a venv with torch
2.13.0 and tensordict 0.12.4, which this project does not install; newer tensordict breaks the
official code). Ours is measured before and after it, so a machine busy with something else shows.
``--compile`` adds a row for the GPU path (``compile=true``: torch.compile, the plan as a CUDA graph
on CUDA), timed after its compilation. On the CPU every size also gets a ``floor`` row: the matrix
products that our plan and update perform (recorded from one call each, forward and backward),
timed alone on random operands of the same shapes (``matmul_floor.py``); each row then reads as
ours / official / floor.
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


def _agent(model_size: int, device: str, compile_: bool):
    from agents.tdmpc2 import TDMPC2Agent

    params = OmegaConf.to_container(OmegaConf.load("conf/method/tdmpc2.yaml"))
    params.update(model_size=model_size, episode_length=EPISODE, buffer_size=10_000, compile=compile_)
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)})
    return TDMPC2Agent(obs_space, gym.spaces.Box(-1, 1, (ACTION_DIM,), np.float32), params, seed=0, device=device)


def _timed(fn, repeats: int, device: str, warmup: int = 2) -> tuple[float, float]:
    """(the median ms of `repeats` calls, the seconds the `warmup` calls before them took)."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    start = time.perf_counter()
    for _ in range(warmup):  # compiled: the first calls compile (and record the CUDA graph)
        fn()
    sync()
    warmup_s = time.perf_counter() - start
    samples = []
    for _ in range(repeats):
        sync()
        start = time.perf_counter()
        fn()
        sync()
        samples.append(time.perf_counter() - start)
    return 1000 * statistics.median(samples), warmup_s


def _work(model_size: int, device: str, compile_: bool = False):
    """The agent, and one plan and one update of it as callables."""
    agent = _agent(model_size, device, compile_)
    rng = np.random.default_rng(0)
    obs = {"state": rng.standard_normal(OBS_DIM).astype(np.float32)}
    agent.steps = agent.seed_steps  # past the random seed phase: plan with MPPI
    batch = {"obs": {"state": torch.randn(4, 256, OBS_DIM, device=device)},
             "action": torch.rand(3, 256, ACTION_DIM, device=device) * 2 - 1,
             "reward": torch.randn(3, 256, 1, device=device)}
    return agent, lambda: agent.act(obs, explore=True), lambda: agent.learn(batch)


def measure_ours(model_size: int, repeats: int, device: str = "cpu", compile_: bool = False) -> dict[str, float]:
    agent, plan, update = _work(model_size, device, compile_)
    warmup = 4 if compile_ else 2
    (plan_ms, plan_warmup_s), (update_ms, update_warmup_s) = (_timed(plan, repeats, device, warmup),
                                                              _timed(update, repeats, device, warmup))
    return {"plan_ms": plan_ms, "update_ms": update_ms, "params": agent.parameter_count,
            "plan_warmup_s": plan_warmup_s, "update_warmup_s": update_warmup_s}


def measure_floor(model_size: int, repeats: int) -> dict[str, float]:
    """Our plan's and update's matrix products alone (CPU), and their GFLOP."""
    from platform.bench.matmul_floor import flops, record, replay_ms

    agent, plan, update = _work(model_size, "cpu")
    plan(), update()  # as timed: warm
    products = {"plan": record(plan), "update": record(update)}
    return {"plan_ms": replay_ms(products["plan"], repeats), "update_ms": replay_ms(products["update"], repeats),
            "params": agent.parameter_count, "plan_gflop": flops(products["plan"]) / 1e9,
            "update_gflop": flops(products["update"]) / 1e9}


def measure_official(source: str, python: str, model_size: int) -> dict[str, float]:
    harness = os.path.join(os.path.dirname(__file__), "official_tdmpc2_harness.py")
    out = subprocess.run([python, harness, source, str(model_size)], capture_output=True, text=True,
                         check=True).stdout
    values = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "official":
            values[parts[1]] = float(parts[2])
    return values


def table(model_size: int, args) -> None:
    rows = [("ours (before)", measure_ours(model_size, args.repeats, args.device))]
    if args.official_src:
        rows.append(("official", measure_official(args.official_src, args.official_python, model_size)))
        rows.append(("ours (after)", measure_ours(model_size, args.repeats, args.device)))
    if args.compile:
        rows.append(("ours compiled", measure_ours(model_size, args.repeats, args.device, compile_=True)))
    floor = measure_floor(model_size, args.repeats) if args.device == "cpu" else None
    if floor:
        rows.append(("floor (matmuls)", floor))
    print(f"\nmodel size {model_size}, obs {OBS_DIM}, action {ACTION_DIM}, median of {args.repeats}")
    print(f"{'':16s}{'params':>10s}{'plan ms':>10s}{'update ms':>11s}")
    for name, row in rows:
        print(f"{name:16s}{int(row['params']):>10d}{row['plan_ms']:>10.1f}{row['update_ms']:>11.1f}")
    ours = rows[0][1]
    if args.compile:
        compiled = dict(rows)["ours compiled"]
        print(f"compiled: its first 4 calls (compilation) took {compiled['plan_warmup_s']:.0f} s (plan) and "
              f"{compiled['update_warmup_s']:.0f} s (update)")
    if args.official_src:
        print(f"speed-up over official: plan {rows[1][1]['plan_ms'] / ours['plan_ms']:.2f}x, "
              f"update {rows[1][1]['update_ms'] / ours['update_ms']:.2f}x")
    if floor and args.compile:
        print(f"compiled / floor: plan {compiled['plan_ms'] / floor['plan_ms']:.2f}x, "
              f"update {compiled['update_ms'] / floor['update_ms']:.2f}x")
    if floor:
        print(f"ours / floor: plan {ours['plan_ms'] / floor['plan_ms']:.2f}x, update "
              f"{ours['update_ms'] / floor['update_ms']:.2f}x (the floor: {floor['plan_gflop']:.2f} and "
              f"{floor['update_gflop']:.2f} GFLOP, {1000 * floor['plan_gflop'] / floor['plan_ms']:.0f} and "
              f"{1000 * floor['update_gflop'] / floor['update_ms']:.0f} GFLOP/s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model-size", type=int, nargs="+", default=[5])
    parser.add_argument("--official-src", help="the tdmpc2/ folder of the official code")
    parser.add_argument("--official-python", help="a Python with torch 2.13.0 and tensordict 0.12.4")
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument("--device", default="cpu", help="our agent's device (the official harness runs on the CPU)")
    parser.add_argument("--compile", action="store_true", help="also time the compiled path (compile=true)")
    args = parser.parse_args()
    torch.set_num_threads(2)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load {os.getloadavg()[0]:.2f}, "
          f"device {args.device}")
    for model_size in args.model_size:
        table(model_size, args)


if __name__ == "__main__":
    main()
