"""SAC and PPO resume exactly: a fresh agent loaded from a checkpoint takes the actions and makes
the updates the original would have, on the same env trajectory."""
import copy

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from agents import make_agent
from agents.common.checkpoint import load_checkpoint, save_checkpoint

SMALL = {"sac": dict(learning_starts=50, batch_size=32, net_arch=[32, 32]),
         "ppo": dict(n_steps=64, batch_size=32, n_epochs=2, net_arch=[32, 32])}
MIX = [[1, 0, 0], [0.8, 0.2, 0], [0.7, 0.2, 0.1]]


def build(name: str, seed: int, staged: bool = False, **overrides):
    """A fresh env and agent; the agent gets the fresh env's spaces (SB3 draws SAC's random actions
    from the action space object itself, so two agents must not share one)."""
    from platform.tasks import make_env

    env = make_env(OmegaConf.create({"id": "PointMass-v0", "max_episode_steps": 50}))
    params = OmegaConf.to_container(OmegaConf.load(f"conf/method/{name}.yaml"), resolve=True) | SMALL[name] | overrides
    agent = make_agent(name, env.observation_space, env.action_space, params, seed, "cpu")
    if staged:
        agent.stage_replay(MIX)
    return env, agent


def drive(agent, env, obs, first: int, last: int, stages: dict):
    """Steps first..last as the platform loop does; ``stages``: step -> curriculum stage set then."""
    actions = []
    for step in range(first, last + 1):
        if step in stages:
            agent.set_replay_stage(stages[step])
        action = agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, info = env.step(action)
        agent.observe(obs, action, float(reward), next_obs, terminated, truncated, info)
        agent.update()
        actions.append(np.array(action))
        if terminated or truncated:
            agent.reset(explore=True)
            obs = env.reset()[0]  # the env's own generator, carried by the env's state
        else:
            obs = next_obs
    return obs, np.array(actions)


def fingerprint(agent) -> np.ndarray:
    model = agent.model
    tensors = [p.detach().flatten() for p in model.policy.state_dict().values()]
    if getattr(model, "log_ent_coef", None) is not None:
        tensors.append(model.log_ent_coef.detach().flatten())
    return torch.cat(tensors).numpy().copy()


# (method, checkpoint step, steps after it, curriculum stage changes)
CASES = {
    "sac_before_learning_starts": ("sac", 30, 50, None),  # random actions, then the first updates
    "sac_after_learning_starts": ("sac", 80, 30, None),   # Adam moments and the entropy temperature moved
    "ppo_mid_rollout": ("ppo", 110, 40, None),  # updated once; rollout at 46/64 holds an episode start; next at 128
    "sac_staged_replay": ("sac", 70, 40, {40: 1, 95: 2}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_resumed_agent_continues_exactly(case, tmp_path):
    name, at, more, stages = CASES[case]
    staged, stages = stages is not None, stages or {}
    env, agent = build(name, seed=0, staged=staged)
    obs, _ = env.reset(seed=7)
    obs, _ = drive(agent, env, obs, 1, at, stages)
    updates_then = agent.model._n_updates
    if name == "ppo":
        assert 0 < agent.model.rollout_buffer.pos < agent.model.rollout_buffer.buffer_size and updates_then > 0
    if staged:
        assert agent.model.replay_buffer.stage == 1
        assert [b.size() > 0 for b in agent.model.replay_buffer.buffers] == [True, True, False]
    save_checkpoint(agent, tmp_path / "agent.pt", {"step": at})
    env_then, obs_then = copy.deepcopy(env), copy.deepcopy(obs)  # PointMass is plain numpy state

    _, expected_actions = drive(agent, env, obs, at + 1, at + more, stages)
    expected = fingerprint(agent)

    _, resumed = build(name, seed=123, staged=staged)  # another seed: all state must come from the file
    assert not np.array_equal(fingerprint(resumed), expected)
    assert load_checkpoint(resumed, tmp_path / "agent.pt") == {"step": at}
    _, actions = drive(resumed, env_then, obs_then, at + 1, at + more, stages)

    np.testing.assert_array_equal(actions, expected_actions)
    np.testing.assert_array_equal(fingerprint(resumed), expected)
    assert resumed.steps == agent.steps and resumed.model._n_updates == agent.model._n_updates > updates_then
    if staged:
        assert resumed.model.replay_buffer.stage == 2


def test_sac_checkpoint_stores_only_the_filled_replay(tmp_path):
    env, agent = build("sac", seed=0, buffer_size=1_000_000)
    obs, _ = env.reset(seed=7)
    drive(agent, env, obs, 1, 200, {})
    path = tmp_path / "sac.pt"
    save_checkpoint(agent, path)
    # 1M preallocated rows of 17 float32 would be 68 MB; 200 of them are 13.6 kB
    assert path.stat().st_size < 1_000_000, path.stat().st_size
    rows = torch.load(path, weights_only=False)["state"]["replay"]["rows"]
    assert all(len(v) == 200 for v in rows.values())

    _, resumed = build("sac", seed=1, buffer_size=1_000_000)
    load_checkpoint(resumed, path)
    buffer, original = resumed.model.replay_buffer, agent.model.replay_buffer
    assert buffer.pos == 200 and not buffer.full
    np.testing.assert_array_equal(buffer.observations[:200], original.observations[:200])
    np.testing.assert_array_equal(buffer.timeouts[:200], original.timeouts[:200])

