"""Throughput of the haptic stack and of the insertion tier against raw ManiSkill, and the reset cost
before/after the gc fix.

    python -m platform.bench.haptics [--steps 600] [--rounds 3] [--resets 20]
    python -m platform.bench.haptics --accuracy [--per-tier 2]   (platform/bench/haptics_accuracy.py)

Every configuration steps the same random actions; rounds interleave the configurations so that
machine noise hits them alike. Prints env steps/s (median over rounds) and the ratio to raw.
"""
from __future__ import annotations

import argparse
import gc
import statistics
import time

import gymnasium as gym
import numpy as np

from platform.bench import haptics_accuracy
from platform.config import compose
from platform.tasks import make_env
from platform.tasks.maniskill import _freeze_imported_objects


def _raw_env(env_cfg):
    import mani_skill.envs  # noqa: F401
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    return CPUGymWrapper(gym.make(env_cfg.id, obs_mode=env_cfg.obs_mode, control_mode=env_cfg.control_mode,
                                  reward_mode=env_cfg.reward_mode, sim_backend="physx_cpu", render_backend="cpu"),
                         ignore_terminations=True)


def _steps_per_second(env, actions) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def _reset_seconds(env, n: int) -> float:
    times = []
    for i in range(n):
        start = time.perf_counter()
        env.reset(seed=i)  # one-env PegInsertionSide-v1 rebuilds its scene on every reset
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--resets", type=int, default=20)
    parser.add_argument("--accuracy", action="store_true", help="each source against PhysX and the F/T reading")
    parser.add_argument("--per-tier", type=int, default=2, help="--accuracy: objects per ComplexPeg-Hole tier")
    args = parser.parse_args()
    if args.accuracy:
        return haptics_accuracy.main(args.per_tier)

    env_cfg = compose([]).env
    # Reset cost first, before anything freezes the collector.
    raw = _raw_env(env_cfg)
    before = _reset_seconds(raw, args.resets)
    gc.collect()
    gc_before = _time(gc.collect)
    _freeze_imported_objects()
    raw.close()
    raw = _raw_env(env_cfg)  # an env built after the freeze, as make_env builds them
    after = _reset_seconds(raw, args.resets)
    gc_after = _time(gc.collect)

    configs = {
        "raw PegInsertionSide-v1": raw,
        "stack, haptics off": make_env(compose(["ablation=haptic"]).env),
        "stack, observer momentum k=6": make_env(compose(["env.haptics.source=observer", "env.haptics.window=6",
                                                          "env.haptics.observer_method=momentum"]).env),
        "stack, observer direct k=6": make_env(compose(["env.haptics.source=observer", "env.haptics.window=6",
                                                        "env.haptics.observer_method=direct"]).env),
        "stack, ft_sensor k=6": make_env(compose(["env.haptics.source=ft_sensor", "env.haptics.window=6"]).env),
        # The CPU tier: numpy reward, observation and success; 50-step episodes, resets included.
        "insertion tier, observer k=6": make_env(compose(["env=insertion", "env.haptics.source=observer",
                                                          "env.haptics.window=6"]).env),
    }
    actions = np.random.default_rng(0).uniform(-1, 1, (args.steps, 7)).astype(np.float32)
    rates = {name: [] for name in configs}
    for _ in range(args.rounds):
        for name, env in configs.items():
            rates[name].append(_steps_per_second(env, actions))
    raw_rate = statistics.median(rates["raw PegInsertionSide-v1"])
    print(f"env steps/s, median of {args.rounds} rounds x {args.steps} steps (random actions, CPU sim):")
    for name, values in rates.items():
        rate = statistics.median(values)
        print(f"  {name:28s} {rate:7.1f} steps/s  {rate / raw_rate:5.2f}x raw")
    print(f"reconfiguring reset, median of {args.resets}: {1000 * before:.0f} ms before the gc fix, "
          f"{1000 * after:.0f} ms after; a full gc.collect(): {1000 * gc_before:.0f} ms -> {1000 * gc_after:.1f} ms")


def _time(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
