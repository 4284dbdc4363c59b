"""The scripted expert solves PegInsertionSide from the env's own start, through the agents' actions."""
import numpy as np
import torch

from platform.config import compose
from platform.tasks import make_env
from platform.tasks.expert import PegExpert, run_episode


def test_expert_grasps_lines_up_and_inserts_within_the_episode():
    torch.set_num_threads(1)
    env = make_env(compose(["env=peg_insertion_side"]).env)  # the agents' wrapper: 100 steps, success does not end it
    expert = PegExpert(env)
    for seed in (0, 11):  # measured to succeed (python -m platform.bench.expert: 20/20 on seeds 0-19)
        success, stages = run_episode(env, expert, seed)
        assert success and len(stages) == 100, (seed, stages)
        firsts = [stages.index(s) for s in (1, 2, 3)]  # each stage is reached, in order
        assert firsts == sorted(firsts) and stages[-1] == 3, (seed, stages)
        assert np.all(np.diff(stages[firsts[2]:]) == 0)  # once inserted it stays inserted
    env.close()
