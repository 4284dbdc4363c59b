"""The collect-learn-evaluate loop, the same for every agent. Read it top to bottom."""
from __future__ import annotations

import logging
import random
import time

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from agents import make_agent
from platform.checkpoints import Checkpoints
from platform.curriculum import Curriculum, curriculum_enabled, reset_options
from platform.dataset import CARD_FILES
from platform.diagnostics import Diagnostics
from platform.evaluation import episodes, evaluate
from platform.tasks import make_env
from platform.tasks.reference import FixedPolicy
from platform.training_stats import TrainingStats, clock

log = logging.getLogger(__name__)
CLONE_CHECK_SEED = 900_000  # reset seeds of the episodes that score a clone start here (per run seed: +1000 x seed)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def pretrain(agent, env, run, cfg, tag: str) -> int:
    """The agent's learning before interaction; the env steps its checks spent (DEMO³ scores its
    clones by their return in the training env), which the run's step count starts from."""
    def rollout(policy, n_episodes: int) -> tuple[float, int]:
        # the same episodes for every check, apart from evaluation's (env.eval_seed onwards)
        metrics = episodes(policy, env, n_episodes, CLONE_CHECK_SEED + 1000 * cfg.seed)
        return float(metrics["return"].mean()), int(metrics["episode_len"].sum())

    started = time.perf_counter()
    spent = agent.pretrain(rollout)
    if spent:
        log.info("%s pretraining spent %d env steps (of the budget's %d) in %.0f s", tag, spent,
                 cfg.budget.total_steps, time.perf_counter() - started)
        run.log_metrics({"pretrain/env_steps": spent}, spent)
    return spent


def train(cfg: DictConfig, run, stop, prune=None) -> float:
    """Trains ``cfg.method`` on ``cfg.env`` for ``cfg.budget.total_steps``, logging to ``run``.

    Checkpoints every ``cfg.checkpoint.every`` steps and at the end; when ``stop`` (a StopRequest)
    is signalled, checkpoints at the end of the current step and raises ``Stopped``. A reopened
    ``run`` continues from the checkpoint it points at. ``prune(step, metrics)``, a study's trial
    (platform/sweep.py), hears every evaluation; when it answers True training ends there. Returns the
    last evaluation's ``cfg.trial.objective`` (the success rate by default: the objective for sweeps).
    """
    seed_everything(cfg.seed)
    budget = cfg.budget
    env, eval_env = make_env(cfg.env), make_env(cfg.env, render=budget.video_every > 0)
    agent = make_agent(cfg.method.name, env.observation_space, env.action_space,
                       OmegaConf.to_container(cfg.method, resolve=True), seed=cfg.seed, device=cfg.device)
    tag = f"[{cfg.method.name} seed={cfg.seed}]"
    run.set_tag("parameters", agent.parameter_count)
    # The floor a learner must beat: holding still on the very evaluation episodes (cheap, deterministic).
    still = evaluate(FixedPolicy("still", int(np.prod(env.action_space.shape))), eval_env, budget.eval_episodes,
                     cfg.env.eval_seed)
    if not run.reopened:
        run.log_metrics({f"floor/still/{key.removeprefix('eval/')}": value for key, value in still.items()}, 0)
        if env.tiers:  # a ComplexPeg-Hole task: its dataset card goes with the run
            for path in CARD_FILES:
                run.log_file(path, "dataset_card")
    # The contact-geometry curriculum picks each training episode's task; without it episodes
    # sample the env's full distribution into one replay buffer.
    curriculum = Curriculum(cfg.curriculum, cfg.seed) if curriculum_enabled(cfg) else None
    run.set_tag("curriculum", curriculum is not None)
    if curriculum is not None:
        agent.stage_replay(cfg.curriculum.replay_mix)
    checkpoints = Checkpoints(cfg, run, agent, curriculum)
    first_step, eval_due = checkpoints.restore()
    if first_step > 1:
        log.info("%s resumed from %s at step %d", tag, checkpoints.resume_from, first_step - 1)
    else:  # a fresh run: agents that learn from demos clone them first
        first_step += pretrain(agent, env, run, cfg, tag)
    diagnostics = Diagnostics(cfg, curriculum)

    def start_episode(step: int, seed: int | None = None):
        """Resets the training env: to the curriculum's next task, or from the full distribution."""
        agent.reset(explore=True)
        if curriculum is None:
            return env.reset(seed=seed)[0], None
        task = curriculum.next_task(step)
        agent.set_replay_stage(curriculum.stage)
        options = reset_options(task, cfg.env.id, cfg.curriculum.perturbation_intervals)
        return env.reset(seed=task.seed, options=options)[0], task

    def evaluate_at(step: int) -> dict | None:
        """Logs the evaluation of ``step`` and its diagnostics; None if it was stopped."""
        trace, video = diagnostics.recorders(step)
        metrics = evaluate(agent, eval_env, budget.eval_episodes, cfg.env.eval_seed, trace, stop, video)
        if metrics is not None:
            metrics |= diagnostics.log(run, step, trace, video)
            run.log_metrics(metrics, step)
        return metrics

    try:
        eval_metrics = {}
        if eval_due and evaluate_at(first_step - 1) is None:
            raise checkpoints.stop_here(stop.signum, first_step - 1, eval_due=True)
        # A resumed job's first episode gets its own seed, not the run's first one again.
        obs, task = start_episode(first_step, seed=cfg.seed if first_step == 1 else cfg.seed + first_step)
        stats = TrainingStats(first_step, budget.total_steps)
        for step in range(first_step, budget.total_steps + 1):
            # Collect one transition, and learn from it.
            action = agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(obs, action, float(reward), next_obs, terminated, truncated, info)
            stats.transition(float(reward), info)
            stats.update(agent)

            if terminated or truncated:
                success = stats.success
                episode = stats.end_episode(info)
                if curriculum is not None:
                    episode |= curriculum.record(task, success, step)
                    if "curriculum/promotion" in episode:
                        log.info("%s step %d: curriculum promoted to stage %d", tag, step, curriculum.stage + 1)
                run.log_metrics(episode, step)
                obs, task = start_episode(step + 1)
            else:
                obs = next_obs

            # Evaluate on schedule and at the end.
            if step % budget.eval_every == 0 or step == budget.total_steps:
                stats.end_training_interval()
                eval_metrics = evaluate_at(step)
                if eval_metrics is None:
                    raise checkpoints.stop_here(stop.signum, step, eval_due=True)
                perf = stats.end_interval()
                run.log_metrics(perf, step)
                progress = stats.progress(step)
                run.set_tags(progress)
                run.flush()
                log.info("%s step %d/%d | %.1f steps/s | eval success %.2f return %.1f (holding still: %.1f) | ETA %s",
                         tag, step, budget.total_steps, perf["perf/env_steps_per_s"], eval_metrics["eval/success_once"],
                         eval_metrics["eval/return"], still["eval/return"], clock(progress["eta_s"]))
                stats.start_interval()
                if prune is not None and step < budget.total_steps and prune(step, eval_metrics):
                    log.info("%s step %d: pruned by the study", tag, step)
                    checkpoints.save(step)
                    break
            elif stats.progress_due(cfg.tracking.progress_every_s):  # for status and the sweep's live table
                run.set_tags(stats.progress(step))

            if stop.signum is not None:  # stop_here writes the checkpoint: once, not twice on a due step
                raise checkpoints.stop_here(stop.signum, step)
            if checkpoints.due(step):
                checkpoints.save(step)
        return float(eval_metrics.get(cfg.trial.objective, float("nan")))
    finally:
        env.close()
        eval_env.close()
