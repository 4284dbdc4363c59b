"""The collect-learn-evaluate loop, the same for every agent. Read it top to bottom."""
from __future__ import annotations

import logging
import random
import tempfile
import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)
TRACED_EPISODES = 2  # evaluation episodes whose haptic attention is drawn at the end of training


def seed_everything(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def episodes(agent, env, n_episodes: int, first_seed: int, options: dict | None = None, trace: list | None = None,
             stop=None, video=None) -> dict[str, np.ndarray] | None:
    """Each of ``n_episodes`` evaluation episodes reset with seeds first_seed + i and ``options``: its
    success_once, success_at_end, return and episode_len; ``video`` (an EpisodeVideo) gets the first
    episode's frames."""
    returns, lengths, success_once, success_at_end = [], [], [], []
    for i in range(n_episodes):
        if stop is not None and stop.signum is not None:
            return None
        obs, _ = env.reset(seed=first_seed + i, options=options)
        agent.reset(explore=False)
        done, episode_return, length, ever = False, 0.0, 0, False
        filming = video is not None and i == 0
        if filming:
            video.add(env, obs)
        while not done:
            if trace is not None and i < TRACED_EPISODES and "haptics" in obs:
                attention = agent.attention(obs)
                if attention is not None:
                    trace.append((i, attention, np.linalg.norm(obs["haptics"][:, :3], axis=1)))
            obs, reward, terminated, truncated, info = env.step(agent.act(obs, explore=False))
            if filming:
                video.add(env, obs)
            episode_return += float(reward)
            length += 1
            ever = ever or bool(info["success"])
            done = terminated or truncated
        returns.append(episode_return)
        lengths.append(length)
        success_once.append(float(ever))
        success_at_end.append(float(info["success"]))
    return {"success_once": np.array(success_once), "success_at_end": np.array(success_at_end),
            "return": np.array(returns), "episode_len": np.array(lengths)}


def evaluate(agent, env, n_episodes: int, first_seed: int, trace: list | None = None,
             stop=None, video=None) -> dict[str, float] | None:
    """Deterministic episodes from fixed reset seeds, identical in every evaluation of every run.

    On a task whose objects come in tiers (``env.tiers``, ComplexPegHole-v1) each tier gets
    ``n_episodes`` (``eval/<tier>/...``, the same objects and poses in every run), and ``eval/...``
    is their mean weighted by each tier's share of the objects: the full distribution's value,
    estimated stratified. ``trace``: gets (episode, attention over the window, |force| of each
    frame) per step of the first TRACED_EPISODES episodes (of the first tier), for agents with
    haptic attention. ``stop``: a StopRequest; when it is signalled the evaluation is abandoned and
    None returned (it is redone on resume). ``video``: an EpisodeVideo for the first episode (of the
    first tier) to be filmed in; the env must render rgb_array frames."""
    if not env.tiers:
        metrics = episodes(agent, env, n_episodes, first_seed, None, trace, stop, video)
        return None if metrics is None else {f"eval/{k}": float(v.mean()) for k, v in metrics.items()}
    results, overall = {}, {}
    for tier, share in env.tiers.items():
        first = not results
        metrics = episodes(agent, env, n_episodes, first_seed, {"tier": tier}, trace if first else None, stop,
                           video if first else None)
        if metrics is None:
            return None
        for key, values in metrics.items():
            mean = float(values.mean())
            results[f"eval/{tier}/{key}"] = mean
            overall[key] = overall.get(key, 0.0) + share * mean
    return results | {f"eval/{key}": value for key, value in overall.items()}


def _eta(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"


def train(cfg: DictConfig, run, stop, prune=None) -> float:
    """Trains ``cfg.method`` on ``cfg.env`` for ``cfg.budget.total_steps``, logging to ``run``.

    Checkpoints every ``cfg.checkpoint.every`` steps and at the end; when ``stop`` (a StopRequest)
    is signalled, checkpoints at the end of the current step and raises ``Stopped``. A reopened
    ``run`` continues from the checkpoint it points at. ``prune(step, metrics)``, a study's trial
    (platform/sweep.py), hears every evaluation; when it answers True training ends there. Returns the
    last evaluation's ``cfg.trial.objective`` (the success rate by default: the objective for sweeps).
    """
    from agents import make_agent
    from agents.common.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from platform.curriculum import Curriculum, curriculum_enabled, reset_options
    from platform.launch import Stopped
    from platform.tasks import make_env
    from platform.tasks.reference import FixedPolicy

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
    # The contact-geometry curriculum picks each training episode's task; without it episodes
    # sample the env's full distribution into one replay buffer.
    curriculum = Curriculum(cfg.curriculum, cfg.seed) if curriculum_enabled(cfg) else None
    run.set_tag("curriculum", curriculum is not None)
    if env.tiers and not run.reopened:  # a ComplexPeg-Hole task: its dataset card goes with the run
        from platform.dataset import CARD_FILES

        for path in CARD_FILES:
            run.log_file(path, "dataset_card")
    if curriculum is not None:
        agent.stage_replay(cfg.curriculum.replay_mix)
    # A reopened run continues from its own checkpoint and keeps writing there; checkpoint.resume
    # starts a new run from another run's checkpoint.
    resume_from = run.checkpoint or cfg.checkpoint.resume
    checkpoint_path = run.checkpoint or cfg.checkpoint.path
    first_step, eval_due = 1, False
    if resume_from:
        def same_curriculum(extra: dict) -> None:
            written_with = extra.get("curriculum") is not None
            if written_with != (curriculum is not None):
                raise CheckpointError(f"{resume_from} was written {'with' if written_with else 'without'} "
                                      f"the curriculum; resume with curriculum.enabled={str(written_with).lower()}")

        extra = load_checkpoint(agent, resume_from, same_curriculum)
        first_step, eval_due = extra["step"] + 1, extra.get("eval_due", False)
        if curriculum is not None:
            curriculum.load_state_dict(extra["curriculum"])
        log.info("%s resumed from %s at step %d", tag, resume_from, first_step - 1)

    def checkpoint(step: int, eval_due: bool = False) -> None:
        """``eval_due``: the evaluation of ``step`` was interrupted; the resumed job runs it first."""
        save_checkpoint(agent, checkpoint_path, {
            "step": step, "eval_due": eval_due,
            "curriculum": None if curriculum is None else curriculum.state_dict()})
        run.set_tags({"checkpoint": checkpoint_path, "checkpoint_step": step})
        if cfg.tracking.log_checkpoints:  # large: only when asked; the artifact is the latest one
            run.log_file(checkpoint_path, "checkpoint")

    def stop_here(step: int, eval_due: bool = False) -> Stopped:
        checkpoint(step, eval_due)
        run.flush()
        return Stopped(stop.signum, step)

    def start_episode(step: int, seed: int | None = None):
        """Resets the training env: to the curriculum's next task, or from the full distribution."""
        agent.reset(explore=True)
        if curriculum is None:
            return env.reset(seed=seed)[0], None
        task = curriculum.next_task(step)
        agent.set_replay_stage(curriculum.stage)
        options = reset_options(task, cfg.env.id, cfg.curriculum.perturbation_intervals)
        return env.reset(seed=task.seed, options=options)[0], task

    def filmed(step: int) -> bool:
        """Every ``video_every``-th evaluation is filmed, and the last."""
        evaluation = -(-step // budget.eval_every)  # 1, 2, ... (the last may come early)
        return budget.video_every > 0 and (evaluation % budget.video_every == 0 or step == budget.total_steps)

    def evaluate_at(step: int) -> dict | None:
        """Logs the evaluation of ``step`` (and, at the end, the diagnostics); None if it was stopped."""
        from platform.report.video import EpisodeVideo

        haptics = cfg.env.get("haptics")
        felt = haptics is not None and haptics.enabled and not haptics.get("zeroed")  # an attention worth drawing
        trace = [] if step == budget.total_steps and felt else None
        video = EpisodeVideo(cfg.env.max_episode_steps) if filmed(step) else None
        metrics = evaluate(agent, eval_env, budget.eval_episodes, cfg.env.eval_seed, trace, stop, video)
        if metrics is None:
            return None
        if video is not None:
            with tempfile.TemporaryDirectory() as tmp:
                run.log_file(video.write(Path(tmp) / f"eval_{step:08d}.mp4"), "videos")
            metrics["perf/video_s"] = video.seconds  # rendering, drawing and encoding
        if trace:
            from platform.report.attention import plot_attention

            run.log_figure(plot_attention(trace), "diagnostics/haptic_attention.png")
        if curriculum is not None and step == budget.total_steps and curriculum.history:
            from platform.report.curriculum import plot_timeline

            run.log_figure(plot_timeline(curriculum), "diagnostics/curriculum_timeline.png")
        run.log_metrics(metrics, step)
        return metrics

    try:
        eval_metrics = {}
        if eval_due and evaluate_at(first_step - 1) is None:
            raise stop_here(first_step - 1, eval_due=True)
        # A resumed job's first episode gets its own seed, not the run's first one again.
        obs, task = start_episode(first_step, seed=cfg.seed if first_step == 1 else cfg.seed + first_step)
        episode_return, episode_len, episode_success = 0.0, 0, False
        update_sums, update_count = {}, 0          # per episode, for the loss metrics
        update_seconds, timed_updates = 0.0, 0     # per evaluation interval, for perf/update_ms
        started = interval_start = time.perf_counter()
        interval_steps = 0
        for step in range(first_step, budget.total_steps + 1):
            # Collect one transition.
            action = agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(obs, action, float(reward), next_obs, terminated, truncated, info)
            episode_return += float(reward)
            episode_len += 1
            episode_success = episode_success or bool(info["success"])
            interval_steps += 1

            # Learn from it.
            tick = time.perf_counter()
            update_metrics = agent.update()
            if update_metrics:
                update_seconds += time.perf_counter() - tick
                timed_updates += 1
                update_count += 1
                for key, value in update_metrics.items():
                    update_sums[key] = update_sums.get(key, 0.0) + value

            if terminated or truncated:
                episode = {"train/episode_return": episode_return, "train/episode_len": episode_len,
                           "train/success_once": float(episode_success),
                           "train/success_at_end": float(info["success"])}
                if update_count:
                    episode |= {f"update/{k.split('/')[-1]}": v / update_count for k, v in update_sums.items()}
                if curriculum is not None:
                    episode |= curriculum.record(task, episode_success, step)
                    if "curriculum/promotion" in episode:
                        log.info("%s step %d: curriculum promoted to stage %d", tag, step, curriculum.stage + 1)
                run.log_metrics(episode, step)
                obs, task = start_episode(step + 1)
                episode_return, episode_len, episode_success = 0.0, 0, False
                update_sums, update_count = {}, 0
            else:
                obs = next_obs

            # Evaluate on schedule and at the end.
            if step % budget.eval_every == 0 or step == budget.total_steps:
                train_seconds = time.perf_counter() - interval_start
                eval_metrics = evaluate_at(step)
                if eval_metrics is None:
                    raise stop_here(step, eval_due=True)
                perf = {"perf/env_steps_per_s": interval_steps / train_seconds,
                        "perf/eval_s": time.perf_counter() - interval_start - train_seconds}
                if timed_updates:
                    perf["perf/update_ms"] = 1000 * update_seconds / timed_updates
                run.log_metrics(perf, step)
                elapsed = time.perf_counter() - started
                eta = elapsed / (step - first_step + 1) * (budget.total_steps - step)
                run.set_tags({"last_step": step, "eta_s": int(eta), "heartbeat": int(time.time())})
                run.flush()
                log.info("%s step %d/%d | %.1f steps/s | eval success %.2f return %.1f (holding still: %.1f) | ETA %s",
                         tag, step, budget.total_steps, perf["perf/env_steps_per_s"], eval_metrics["eval/success_once"],
                         eval_metrics["eval/return"], still["eval/return"], _eta(eta))
                interval_start, interval_steps = time.perf_counter(), 0
                update_seconds, timed_updates = 0.0, 0
                if prune is not None and step < budget.total_steps and prune(step, eval_metrics):
                    log.info("%s step %d: pruned by the study", tag, step)
                    checkpoint(step)
                    break

            if stop.signum is not None:  # stop_here writes the checkpoint: once, not twice on a due step
                raise stop_here(step)
            if step == budget.total_steps or (cfg.checkpoint.every and step % cfg.checkpoint.every == 0):
                checkpoint(step)
        return float(eval_metrics.get(cfg.trial.objective, float("nan")))
    finally:
        env.close()
        eval_env.close()
