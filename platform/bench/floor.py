"""The floor a learner must beat and the ceiling it aims at, on a budget's own evaluation episodes.

    python -m platform.bench.floor [--env insertion] [--budget cpu_tier] [--bc-episodes 50] [key=value ...]

Runs the platform's evaluation (the same seeds, tiers and episode count as a run's ``eval/...``) with
holding still, uniform random actions, the env's hovering servo (the insertion tier: lined up before
the opening, never inserting) and scripted expert where it has them, and behaviour cloning of
``--bc-episodes`` expert episodes (an MLP regressing the expert's actions from the observation every
agent gets, seeds 0, 1, ... of the training distribution, the executed actions perturbed as DART does). Prints each one's return and success per
tier, and its normalised return (R - R_still) / (R_expert - R_still): 0 is holding still, 1 the expert.
A learner whose ``eval/return`` stays below holding still has not learned the task yet.
"""
from __future__ import annotations

import argparse
import copy
import importlib
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from agents import make_agent
from agents.common.checkpoint import load_checkpoint
from agents.common.nets import mlp
from platform.config import apply_budget, compose
from platform.demos import EXPERTS, make_expert
from platform.evaluation import episodes, evaluate
from platform.tasks import make_env
from platform.tasks.reference import FixedPolicy, ScriptedPolicy

HOVERING = {"ComplexPegInsertion-v1": "platform.tasks.complex_peg_hole.insertion_expert:Hover"}
BC_HIDDEN, BC_ITERATIONS, BC_BATCH, BC_LR, BC_CHECK_EVERY = [256, 256], 3000, 256, 1e-3, 100
VALIDATION = 10  # every 10th expert episode is held out to pick the iteration
CLIP = 5.0  # standard deviations
DART_NOISE = 0.05  # std of the noise on the demonstrations' executed actions (without: 0.42 normalised, not 0.6)


def _flat(obs: dict) -> np.ndarray:
    """Stacked observations (T, ...) per key -> (T, flat), keys sorted as the agents flatten them."""
    return np.concatenate([np.asarray(obs[k], np.float32).reshape(len(obs[k]), -1) for k in sorted(obs)], axis=1)


class BehaviourClone:
    """An MLP from the normalised flat observation to the expert's action (tanh-squashed), trained on
    all but every VALIDATION-th episode and kept at the iteration where those held-out episodes'
    error was lowest (early stopping: 50 episodes are few, and the net overfits them in ~1,000 steps)."""

    def __init__(self, episodes: list[dict], seed: int):
        def arrays(subset):
            x = np.concatenate([_flat({k: v[:-1] for k, v in e["obs"].items()}) for e in subset])
            return x, np.concatenate([e["actions"] for e in subset]).clip(-1, 1)

        train = [e for i, e in enumerate(episodes) if i % VALIDATION]
        x, y = arrays(train)
        torch.manual_seed(seed)
        self.mean, self.std = x.mean(0), x.std(0) + 1e-2
        self.net = mlp(x.shape[1], BC_HIDDEN, y.shape[1])
        optimizer = torch.optim.Adam(self.net.parameters(), lr=BC_LR)
        inputs, targets = torch.as_tensor(self._normalised(x)), torch.as_tensor(y)
        held_x, held_y = arrays(episodes[::VALIDATION])
        held_x, held_y = torch.as_tensor(self._normalised(held_x)), torch.as_tensor(held_y)
        generator = torch.Generator().manual_seed(seed)
        best, self.validation_loss, self.iterations = None, np.inf, 0
        for iteration in range(1, BC_ITERATIONS + 1):
            batch = torch.randint(len(inputs), (BC_BATCH,), generator=generator)
            loss = F.mse_loss(torch.tanh(self.net(inputs[batch])), targets[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if iteration % BC_CHECK_EVERY == 0:
                with torch.no_grad():
                    held = float(F.mse_loss(torch.tanh(self.net(held_x)), held_y))
                if held < self.validation_loss:
                    best, self.validation_loss, self.iterations = copy.deepcopy(self.net.state_dict()), held, iteration
        self.net.load_state_dict(best)
        self.samples = len(inputs)

    def reset(self, explore: bool) -> None:
        pass

    @torch.no_grad()
    def act(self, obs: dict, explore: bool) -> np.ndarray:
        x = self._normalised(_flat({k: np.asarray(v)[None] for k, v in obs.items()}))
        return torch.tanh(self.net(torch.as_tensor(x)))[0].numpy()

    def _normalised(self, x: np.ndarray) -> np.ndarray:
        """Standardised by the demonstrations' statistics and clipped: a value the demonstrations never
        showed (a finger joint that barely moved in them) must not throw the output to its limits."""
        return np.clip((x - self.mean) / self.std, -CLIP, CLIP).astype(np.float32)


def perturbed_episode(env, expert, seed: int, rng) -> dict:
    """One expert episode from reset seed ``seed`` whose executed actions carry N(0, DART_NOISE^2) noise,
    labelled with the expert's own actions (DART, Laskey et al. 2017): the clone then sees how the
    expert recovers from the small errors it will make itself. Observations (T+1) and actions (T)."""
    obs, _ = env.reset(seed=seed)
    expert.reset()
    observations, actions, done = [obs], [], False
    while not done:
        action = np.asarray(expert.act(), dtype=np.float32)
        executed = np.clip(action + DART_NOISE * rng.normal(size=action.shape), -1, 1).astype(np.float32)
        obs, _, terminated, truncated, info = env.step(executed)
        observations.append(obs)
        actions.append(action)
        done = terminated or truncated
    return {"obs": {k: np.stack([o[k] for o in observations]) for k in observations[0]},
            "actions": np.stack(actions), "success": np.array([bool(info["success"])])}


def paired_gap(policy, env, n_episodes: int, first_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(the policy's return, its return minus holding still's) on each evaluation episode, every tier's
    episodes together: the same seeds, so each difference is paired."""
    still = FixedPolicy("still", int(np.prod(env.action_space.shape)))
    returns, gaps = [], []
    for options in [{"tier": tier} for tier in env.tiers] or [None]:
        ours = episodes(policy, env, n_episodes, first_seed, options)["return"]
        returns.append(ours)
        gaps.append(ours - episodes(still, env, n_episodes, first_seed, options)["return"])
    return np.concatenate(returns), np.concatenate(gaps)


def trained_agent(run_dir: Path, env):
    """The agent a job trained, from its output folder (the effective .hydra/config.yaml, checkpoint.pt)."""
    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    agent = make_agent(cfg.method.name, env.observation_space, env.action_space,
                       OmegaConf.to_container(cfg.method, resolve=True), seed=cfg.seed)
    load_checkpoint(agent, run_dir / "checkpoint.pt")
    return cfg, agent


def scripted(path: str, env):
    module, cls = path.split(":")
    return ScriptedPolicy(getattr(importlib.import_module(module), cls)(env))


def row(name: str, metrics: dict, tiers) -> dict:
    keys = [f"eval/{t}/" for t in tiers] or ["eval/"]
    return {"policy": name, "return": metrics["eval/return"], "success": metrics["eval/success_once"],
            "tiers": {k.split("/")[1] or "all": (metrics[k + "return"], metrics[k + "success_once"]) for k in keys}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="insertion")
    parser.add_argument("--budget", default="cpu_tier")
    parser.add_argument("--bc-episodes", type=int, default=50, help="expert episodes behaviour cloning learns from (0: none)")
    parser.add_argument("--run", type=Path, action="append", default=[], metavar="OUTPUT_DIR",
                        help="a job's output folder: its trained agent's return against holding still, paired per "
                             "evaluation episode (the env and budget are the job's own; repeatable)")
    parser.add_argument("--episodes", type=int, help="with --run: evaluation episodes (per tier) instead of the "
                        "budget's, from the same first seed: more of them, a smaller standard error")
    parser.add_argument("overrides", nargs="*", help="config overrides, e.g. env.task_kwargs.standoff=0.02")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.run:
        return compare_runs(args.run, args.episodes)
    cfg = compose([f"env={args.env}", f"budget={args.budget}", *args.overrides])
    apply_budget(cfg)
    env = make_env(cfg.env)
    action_dim = int(np.prod(env.action_space.shape))
    episodes, first = cfg.budget.eval_episodes, cfg.env.eval_seed
    print(f"{cfg.env.id}, budget={args.budget}: {episodes} evaluation episodes{' per tier' if env.tiers else ''} "
          f"of {cfg.env.max_episode_steps} steps, seeds from {first}", flush=True)
    policies = {"still": FixedPolicy("still", action_dim), "random": FixedPolicy("random", action_dim)}
    if cfg.env.id in HOVERING:
        policies["hover"] = scripted(HOVERING[cfg.env.id], env)
    if cfg.env.id in EXPERTS:
        policies["expert"] = ScriptedPolicy(make_expert(cfg.env, env))
        if args.bc_episodes:
            started = time.perf_counter()
            expert = make_expert(cfg.env, env)
            rng = np.random.default_rng(0)
            demos = [perturbed_episode(env, expert, seed, rng) for seed in range(args.bc_episodes)]
            clone = BehaviourClone(demos, seed=0)
            print(f"behaviour cloning: {args.bc_episodes} expert episodes ({clone.samples} steps trained on, "
                  f"{np.mean([d['success'][-1] for d in demos]):.2f} of the episodes successful), held-out MSE "
                  f"{clone.validation_loss:.4f} at iteration {clone.iterations}, {time.perf_counter() - started:.0f} s",
                  flush=True)
            policies[f"bc_{args.bc_episodes}"] = clone
    rows = [row(name, evaluate(policy, env, episodes, first), env.tiers) for name, policy in policies.items()]
    env.close()
    still = rows[0]["return"]
    expert = next((r["return"] for r in rows if r["policy"] == "expert"), None)
    tiers = list(rows[0]["tiers"])
    print("| policy | return | normalised | " + " | ".join(f"{t} return | {t} success" for t in tiers) + " |")
    print("|---|---|---|" + "---|---|" * len(tiers))
    for r in rows:
        normalised = f"{(r['return'] - still) / (expert - still):.2f}" if expert is not None else "-"
        cells = " | ".join(f"{ret:.1f} | {succ:.2f}" for ret, succ in r["tiers"].values())
        print(f"| {r['policy']} | {r['return']:.1f} | {normalised} | {cells} |", flush=True)


def compare_runs(run_dirs: list[Path], n_episodes: int | None) -> None:
    """Each trained agent on its job's evaluation episodes: mean return, and the gap to holding still as
    mean ± standard error over the paired episodes, with the gap in standard errors."""
    print("| run | method | step | episodes | return | gap to holding still (± SE) | gap / SE |")
    print("|---|---|---|---|---|---|---|")
    for run_dir in run_dirs:
        env = make_env(OmegaConf.load(run_dir / ".hydra" / "config.yaml").env)
        cfg, agent = trained_agent(run_dir, env)
        returns, gaps = paired_gap(agent, env, n_episodes or cfg.budget.eval_episodes, cfg.env.eval_seed)
        se = gaps.std(ddof=1) / np.sqrt(len(gaps))
        print(f"| {run_dir} | {cfg.method.name} | {agent.steps} | {len(gaps)} | "
              f"{returns.mean():.1f} | {gaps.mean():+.1f} ± {se:.1f} | {gaps.mean() / se:+.1f} |", flush=True)
        env.close()


if __name__ == "__main__":
    main()
