"""ComplexPegInsertion-v1, the CPU-scale insertion tier, on real ManiSkill3 physics."""
import numpy as np
import pytest

from platform.cli import compose
from platform.tasks import make_env
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent

SMALL = "env.task_kwargs.dataset_size=300"


def tier_env(*overrides):
    return make_env(compose(["env=insertion", SMALL, *overrides]).env)


@pytest.fixture(scope="module")
def env():
    return tier_env()


def test_observations_are_complex_peg_holes_interface_and_its_state_vector(env):
    reference = make_env(compose(["env=complex_peg_hole", SMALL]).env)
    assert env.observation_space == reference.observation_space
    assert env.action_space == reference.action_space
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        # The numpy step's state is what ManiSkill's own observation code gives for the same scene.
        np.testing.assert_allclose(obs["state"], env.unwrapped.get_obs().numpy()[0], atol=1e-6)
    assert obs["haptics"].shape == (6, 6) and np.abs(obs["haptics"]).max() > 0  # the held peg's weight at least


def test_the_peg_starts_in_the_closed_hand_before_the_opening_and_stays_there(env):
    env.reset(seed=0)
    base = env.unwrapped
    start = base.px_peg.entity_pose.p - base.px_tcp.entity_pose.p
    head_depth = base.start_depth
    face = -base.shapes[0].block_half_depth
    assert face - 0.05 < head_depth < face  # the head before the face, within the standoff and the tilts
    for _ in range(env.spec.max_episode_steps or 60):
        _, reward, _, truncated, info = env.step(np.zeros(7, dtype=np.float32))
        assert not info["success"] and reward < 1.0  # held still, away from the hole: never inserted
        if truncated:
            break
    assert truncated
    held = base.px_peg.entity_pose.p - base.px_tcp.entity_pose.p
    assert np.linalg.norm(held - start) < 0.01  # still in the fingers after a whole episode


def test_same_seed_same_episode():
    actions = np.random.default_rng(1).uniform(-1, 1, (15, 7)).astype(np.float32)

    def rollout(env, seed):
        obs, _ = env.reset(seed=seed, options={"tier": "medium", "perturbation": [0.333, 0.667]})
        states, rewards = [obs["state"]], []
        for action in actions:
            obs, reward, *_ = env.step(action)
            states.append(obs["state"])
            rewards.append(reward)
        return np.array(states), np.array(rewards)

    first, second = tier_env(), tier_env()
    a, b = rollout(first, 5), rollout(second, 5)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(rollout(first, 6)[0][0], a[0][0])


def test_curriculum_options_pick_the_tier_and_scale_the_start_offsets(env):
    def start_error(interval, seed):
        env.reset(seed=seed, options={"tier": "hard", "perturbation": interval})
        base = env.unwrapped
        assert base.rows[0]["tier"] == "hard"
        head = base.hole_inv @ base.px_peg.entity_pose.to_transformation_matrix() @ base.head_local
        return np.linalg.norm(head[1:3])

    small = [start_error([0.0, 0.1], seed) for seed in range(4)]
    large = [start_error([0.9, 1.0], seed) for seed in range(4)]
    assert max(small) < 0.003 < min(large)  # lateral offsets: 10 mm per axis at 1, where the arm reaches


def test_scripted_insertion_succeeds_on_most_easy_objects():
    import gymnasium as gym

    import platform.tasks.complex_peg_hole.insertion  # noqa: F401  registers ComplexPegInsertion-v1
    from platform.tasks.complex_peg_hole.scripted import insert_held

    cfg = compose(["env=insertion"])  # the configured table: the measured 7 of 10 are these objects
    raw = gym.make("ComplexPegInsertion-v1", obs_mode="state", control_mode="pd_ee_delta_pose",
                   sim_backend="physx_cpu", render_backend="cpu",
                   **dict(cfg.env.task_kwargs, tier="easy", finger_coupling=cfg.env.finger_coupling))
    outcomes = [insert_held(raw, seed, cfg.env.max_episode_steps, {"perturbation": [0.0, 1.0]}) for seed in range(10)]
    assert sum(outcomes) >= 6, outcomes
    # Success is the reward's top, and only success reaches it.
    _, reward, _, _, info = raw.step(np.zeros(7, dtype=np.float32))
    assert (float(reward[0]) == 1.0) == bool(info["success"][0])


def test_the_numpy_control_step_sets_the_targets_maniskills_controller_sets(env):
    import torch

    env.reset(seed=2)
    base = env.unwrapped
    arm = base.agent.controller.controllers["arm"]
    rng = np.random.default_rng(0)
    for scale in (0.2, 1.0, 3.0):  # small, full and over-long rotations (ManiSkill renormalizes those)
        action = (scale * rng.uniform(-1, 1, 7)).astype(np.float32)
        ours = base._arm_targets(action.astype(np.float64))
        base.agent.set_action(torch.as_tensor(action[None]))
        np.testing.assert_allclose(ours, arm._target_qpos.cpu().numpy()[0], atol=2e-4)
        env.step(rng.uniform(-1, 1, 7).astype(np.float32))


@pytest.mark.integration
def test_the_world_model_and_sac_train_on_the_tier_with_the_curriculum_and_per_tier_evaluation(tmp_path):
    from mlflow.tracking import MlflowClient

    from tests.helpers import run_platform, sqlite_uri

    uri = sqlite_uri(tmp_path / "mlflow.db")
    result = run_platform("-m", "env=insertion", "method=cgthwm,sac", "seed=0", "budget=smoke", f"tracking.uri={uri}",
                          f"hydra.sweep.dir={tmp_path / 'multirun'}", timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("insertion").experiment_id], JOB_RUNS)
    assert sorted(r.data.tags["method"] for r in runs) == ["cgthwm", "sac"]
    assert all(r.info.status == "FINISHED" for r in runs)
    for run in runs:
        assert {"eval/easy/success_once", "eval/hard/success_once", "eval/success_once"} <= set(run.data.metrics)
    cgthwm = next(r for r in runs if r.data.tags["method"] == "cgthwm")
    assert client.get_metric_history(cgthwm.info.run_id, "curriculum/stage")  # the curriculum drove its episodes
