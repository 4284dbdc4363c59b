"""Evaluation: deterministic episodes from fixed reset seeds, identical in every evaluation of every
run, per tier on a task whose objects come in tiers."""
from __future__ import annotations

import numpy as np

TRACED_EPISODES = 2  # evaluation episodes whose haptic attention is drawn at the end of training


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
