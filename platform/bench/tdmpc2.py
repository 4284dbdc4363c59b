"""Speed of our TD-MPC2 against the official code, side by side in one run.

    python -m platform.bench.tdmpc2 [--model-size 1 5] [--threads N] [--repeats 8] [--device cuda] [--compile] \
        [--official-src CHECKOUT/tdmpc2 --official-python VENV/bin/python]

plan: one ``act`` on one 43-dim observation (MPPI, the paper's 512 x 6 search, horizon 3);
update: one gradient step of model and policy on a batch of 256 sub-trajectories.
``--official-src``: the ``tdmpc2/`` folder of a checkout of github.com/nicklashansen/tdmpc2, run
unmodified by ``official_tdmpc2_harness.py`` under ``--official-python`` (a venv with torch
2.13.0 and tensordict 0.12.4, which this project does not install; newer tensordict breaks the
official code). The official code runs ``--official-rounds`` times, each run between two
measurements of ours and compared with their mean: this machine's speed drifts by 1.4x in minutes.
``--compile`` adds rows for the GPU path (``compile=true``: torch.compile, the plan as a CUDA graph
on CUDA): compiled first, then timed beside ours in each of ours' slots, so each official run is
compared with the compiled measurements around it as with ours. On the CPU every size also gets a
``floor`` row: the matrix products that our plan and update perform (recorded from one call each,
forward and backward), timed alone on random operands of the same shapes (``matmul_floor.py``);
each row then reads as ours / official / floor. Every timed call of ours is followed by its floor,
and each ``/ floor`` line is the median of those pairs' ratios, so the machine's drift over minutes
cancels out. The official harness does the same with the official code's own products, so each run
also prints the official code's time over them and what it implies: the ratio to our floor that 2x
over official asks.
The last lines split ours where it runs: its products (``matmul_floor.product_seconds``), then its
products and C kernels (``kernel_floor.py``) over the floor, which is how close to the floor ours
could come if every other operator and all of Python cost nothing; then the same with the floor's
products and the kernels each timed hot.
"""
from __future__ import annotations

import argparse
import functools
import os
import statistics
import subprocess
import time

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf

from agents.common.allocator import MMAP_THRESHOLD, TRIM_THRESHOLD, keep_freed_memory
from agents.tdmpc2 import TDMPC2Agent
from platform.bench.kernel_floor import kernel_seconds
from platform.bench.matmul_floor import flops, product_seconds, record, replayer

OBS_DIM, ACTION_DIM, EPISODE = 43, 7, 100
# the bench's timers of ours where it runs (``shares``): each one call of a piece of work -> seconds
TIMERS = {"products": product_seconds, "kernels": functools.partial(kernel_seconds, hot=False),
          "kernels_hot": kernel_seconds}


def _agent(model_size: int, device: str, compile_: bool):
    params = OmegaConf.to_container(OmegaConf.load("conf/method/tdmpc2.yaml"))
    params.update(model_size=model_size, episode_length=EPISODE, buffer_size=10_000, compile=compile_)
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)})
    return TDMPC2Agent(obs_space, gym.spaces.Box(-1, 1, (ACTION_DIM,), np.float32), params, seed=0, device=device)


def _seconds(fn, device: str) -> float:
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    sync()
    start = time.perf_counter()
    fn()
    sync()
    return time.perf_counter() - start


def _work(model_size: int, device: str, compile_: bool = False):
    """The agent, and one plan and one update of it as callables."""
    agent = _agent(model_size, device, compile_)
    rng = np.random.default_rng(0)
    obs = {"state": rng.standard_normal(OBS_DIM).astype(np.float32)}
    agent.steps = agent.seed_steps  # past the random seed phase: plan with MPPI
    batch = {"obs": {"state": torch.randn(4, 256, OBS_DIM, device=device)},
             "action": torch.rand(3, 256, ACTION_DIM, device=device) * 2 - 1,
             "reward": torch.randn(3, 256, 1, device=device)}
    return agent, {"plan": lambda: agent.act(obs, explore=True), "update": lambda: agent.learn(batch)}


def floors(work: dict) -> dict:
    """Per piece of work (CPU): (a callable running only its matrix products, their GFLOP)."""
    out = {}
    for name, fn in work.items():
        fn()  # as timed: warm
        products = record(fn)
        out[name] = (replayer(products), flops(products) / 1e9)
    return out


def shares(work: dict, floor: dict, repeats: int) -> dict[str, dict[str, float]]:
    """Per piece of work (CPU), over its floor's time: its products timed where they run
    (``products``), its C kernels timed where they run (``kernels``) and each repeated hot
    (``kernels_hot``, ``kernel_floor``). Each the median of ``repeats`` pairs of a call and the floor
    replayed just after it (drift cancels as in ``measure``); ``in_place``: the median of the sums."""
    out = {}
    for name, fn in work.items():
        ratios = {key: [] for key in TIMERS}
        for _ in range(repeats):
            for key, timer in TIMERS.items():
                ratios[key].append(timer(fn) / _seconds(floor[name][0], "cpu"))
        out[name] = {key: statistics.median(values) for key, values in ratios.items()}
        out[name]["in_place"] = statistics.median(p + k for p, k in zip(ratios["products"], ratios["kernels"]))
    return out


def measure(agent, work: dict, repeats: int, device: str, floor: dict | None, warmup: int = 2) -> dict[str, float]:
    """Median ms of each piece of work after ``warmup`` calls (compiled: they compile). With a
    ``floor``, each call is followed by its floor's, and ``<name>_ratio`` is the median of these
    pairs' ratios: immune to this machine's drift, which reaches 1.4x within minutes."""
    row = {"params": agent.parameter_count}
    for name, fn in work.items():
        row[f"{name}_warmup_s"] = sum(_seconds(fn, device) for _ in range(warmup))
    samples = {name: [] for name in work}
    for _ in range(repeats):
        for name, fn in work.items():
            samples[name].append((_seconds(fn, device), _seconds(floor[name][0], device) if floor else None))
    for name, pairs in samples.items():
        row[f"{name}_ms"] = 1000 * statistics.median(ours for ours, _ in pairs)
        if floor:
            row[f"{name}_floor_ms"] = 1000 * statistics.median(f for _, f in pairs)
            row[f"{name}_ratio"] = statistics.median(ours / f for ours, f in pairs)
    return row


def measure_official(source: str, python: str, model_size: int, threads: int) -> dict[str, float]:
    harness = os.path.join(os.path.dirname(__file__), "official_tdmpc2_harness.py")
    # the allocator settings of ours (allocator.py), through glibc's environment variables
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_=str(MMAP_THRESHOLD), MALLOC_TRIM_THRESHOLD_=str(TRIM_THRESHOLD))
    out = subprocess.run([python, harness, source, str(model_size), str(threads)], capture_output=True, text=True,
                         check=True, env=env).stdout
    values = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "official":
            values[parts[1]] = float(parts[2])
    return values


def table(model_size: int, args) -> None:
    agent, work = _work(model_size, args.device)
    floor = floors(work) if args.device == "cpu" else None
    split = shares(work, floor, args.repeats) if floor else None
    compiled = _work(model_size, args.device, compile_=True) if args.compile else None
    compile_s = measure(*compiled, 1, args.device, None, warmup=4) if compiled else None  # compiles

    def ours(i: int) -> list:
        """Ours, and compiled beside it, in the same slot between two official runs."""
        slot = [(f"ours ({i})", measure(agent, work, args.repeats, args.device, floor))]
        if compiled:
            slot.append((f"compiled ({i})", measure(*compiled, args.repeats, args.device, floor)))
        return slot

    rows = ours(1)
    for i in range(1, args.official_rounds + 1 if args.official_src else 1):  # ours, official, ours, official, ...
        measured = measure_official(args.official_src, args.official_python, model_size, args.threads)
        rows.append((f"official ({i})", measured))
        rows.extend(ours(i + 1))
    if floor:
        rows.append(("floor (matmuls)", {"params": agent.parameter_count, "plan_ms": rows[0][1]["plan_floor_ms"],
                                         "update_ms": rows[0][1]["update_floor_ms"]}))
    print(f"\nmodel size {model_size}, obs {OBS_DIM}, action {ACTION_DIM}, median of {args.repeats}")
    print(f"{'':16s}{'params':>10s}{'plan ms':>10s}{'update ms':>11s}")
    for name, row in rows:
        print(f"{name:16s}{int(row['params']):>10d}{row['plan_ms']:>10.1f}{row['update_ms']:>11.1f}")
    named = dict(rows)
    if compiled:
        print(f"compiled: its first 4 calls (compilation) took {compile_s['plan_warmup_s']:.0f} s (plan) "
              f"and {compile_s['update_warmup_s']:.0f} s (update)")
    if args.official_src:  # each official run against the mean of ours just before and just after it
        for k in ("plan", "update"):
            for label, who in [("", "ours")] + ([(", compiled", "compiled")] if compiled else []):
                ratios = [named[f"official ({i})"][f"{k}_ms"] * 2 / (named[f"{who} ({i})"][f"{k}_ms"]
                                                                   + named[f"{who} ({i + 1})"][f"{k}_ms"])
                          for i in range(1, args.official_rounds + 1)]
                print(f"speed-up over official, {k}{label}: median {statistics.median(ratios):.2f}x of "
                      f"{', '.join(f'{r:.2f}x' for r in ratios)} (each official run against {who} before and after it)")
            own = [named[f"official ({i})"][f"{k}_over_own"] for i in range(1, args.official_rounds + 1)]
            gflop = named["official (1)"][f"{k}_own_gflop"]
            print(f"official / its own products ({gflop:.2f} GFLOP), {k}: median {statistics.median(own):.2f}x of "
                  f"{', '.join(f'{r:.2f}x' for r in own)} (each call against its products replayed just after it)")
            if floor:  # ours <= official / 2 = own ratio x its products' time / 2, at one GFLOP/s for both
                print(f"  so 2x over official asks ours / floor <= "
                      f"{statistics.median(own) * gflop / floor[k][1] / 2:.2f}x ({floor[k][1]:.2f} GFLOP ours)")
    if floor:
        print(f"floor: {floor['plan'][1]:.2f} and {floor['update'][1]:.2f} GFLOP, at "
              f"{floor['plan'][1] / named['floor (matmuls)']['plan_ms'] * 1000:.0f} and "
              f"{floor['update'][1] / named['floor (matmuls)']['update_ms'] * 1000:.0f} GFLOP/s")
        for name, row in rows:
            if "plan_ratio" in row:  # medians of the paired ratios
                print(f"{name} / floor: plan {row['plan_ratio']:.2f}x, update {row['update_ratio']:.2f}x")
        print(f"our products where they run / floor: plan {split['plan']['products']:.2f}x, "
              f"update {split['update']['products']:.2f}x")
        print(f"(our products + our C kernels, where they run) / floor: plan {split['plan']['in_place']:.2f}x, "
              f"update {split['update']['in_place']:.2f}x (ours / floor if every other operator and all of Python "
              f"cost nothing; the kernels' Python wrappers included)")
        print(f"(floor + our C kernels) / floor: plan {1 + split['plan']['kernels_hot']:.2f}x, "
              f"update {1 + split['update']['kernels_hot']:.2f}x (the same, the kernels each timed hot)")


def count(text: str) -> int:
    """An argparse type: an integer of at least 1 (argparse names the flag in its one-line error)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model-size", type=int, nargs="+", default=[5])
    parser.add_argument("--official-src", help="the tdmpc2/ folder of the official code")
    parser.add_argument("--official-python", help="a Python with torch 2.13.0 and tensordict 0.12.4")
    parser.add_argument("--threads", type=count, default=torch.get_num_threads(),
                        help="torch threads for ours and the official code (default: torch's, the physical cores)")
    parser.add_argument("--repeats", type=count, default=8)
    parser.add_argument("--device", default="cpu", help="our agent's device (the official harness runs on the CPU)")
    parser.add_argument("--compile", action="store_true", help="also time the compiled path (compile=true)")
    parser.add_argument("--official-rounds", type=count, default=3,
                        help="official runs, each between two measurements of ours (the machine drifts)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()  # as a training job does (platform/run.py)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load {os.getloadavg()[0]:.2f}, "
          f"device {args.device}")
    for model_size in args.model_size:
        table(model_size, args)


if __name__ == "__main__":
    main()
