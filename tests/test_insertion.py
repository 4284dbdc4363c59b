"""ComplexPegInsertion-v1, the CPU-scale insertion tier, on real ManiSkill3 physics."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from platform.config import compose
from platform.tasks import make_env
from platform.tasks.complex_peg_hole.insertion import FEATURES
from platform.tasks.complex_peg_hole.insertion_expert import Hover, InsertionExpert
from platform.tasks.reference import FixedPolicy, ScriptedPolicy
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent

SMALL = "env.task_kwargs.dataset_size=300"
COMPLEX_PEG_HOLE_STATE = 43  # ComplexPegHole-v1's state vector
CONTROLLER_STATE = 7  # pd_ee_target_delta_pose's target pose in ManiSkill's proprioception


EPISODE_STEPS = compose(["env=insertion"]).env.max_episode_steps


def tier_env(*overrides):
    return make_env(compose(["env=insertion", SMALL, *overrides]).env)


@pytest.fixture(scope="module")
def env():
    return tier_env()


def test_the_state_is_maniskills_own_observation_with_the_insertion_features(env):
    reference = make_env(compose(["env=complex_peg_hole", SMALL]).env)
    assert env.observation_space["state"].shape == (COMPLEX_PEG_HOLE_STATE + CONTROLLER_STATE + FEATURES,)
    assert env.observation_space["haptics"] == reference.observation_space["haptics"]
    assert env.action_space == reference.action_space
    obs, _ = env.reset(seed=3)
    np.testing.assert_allclose(obs["state"], env.unwrapped.get_obs().numpy()[0], atol=1e-6)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        # The numpy step's state is what ManiSkill's own observation code gives for the same scene.
        np.testing.assert_allclose(obs["state"], env.unwrapped.get_obs().numpy()[0], atol=1e-6)
    assert obs["haptics"].shape == (6, 6) and np.abs(obs["haptics"]).max() > 0  # the held peg's weight at least


@pytest.mark.parametrize("tier", ["easy", "hard"])
def test_a_zero_action_holds_the_tcp_and_the_peg_where_they_start(env, tier):
    """pd_ee_target_delta_pose keeps its target, and the arm carries the peg's weight: nothing sags."""
    for seed in range(3):
        env.reset(seed=seed, options={"tier": tier})
        base = env.unwrapped
        tcp_start, peg_start = base.px_tcp.entity_pose.p.copy(), base.px_peg.entity_pose.p.copy()
        for _ in range(EPISODE_STEPS):
            _, reward, _, truncated, info = env.step(np.zeros(7, dtype=np.float32))
            assert not info["success"]
        assert truncated
        assert np.linalg.norm(base.px_tcp.entity_pose.p - tcp_start) < 0.002, (tier, seed)
        assert np.linalg.norm(base.px_peg.entity_pose.p - peg_start) < 0.002, (tier, seed)


def test_the_legacy_controller_retargets_from_the_measured_tcp():
    """pd_ee_delta_pose, ManiSkill's default, stays selectable; its zero action does not accumulate."""
    env = tier_env("env.control_mode=pd_ee_delta_pose")
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (COMPLEX_PEG_HOLE_STATE + FEATURES,)  # no controller target to observe
    env.step(np.r_[np.full(3, 0.5), np.zeros(4)].astype(np.float32))
    target = env.unwrapped.tcp_target.copy()
    env.step(np.zeros(7, dtype=np.float32))
    assert not np.allclose(env.unwrapped.tcp_target, target, atol=1e-4)  # re-targeted at the measured TCP


def _independent_features(base) -> np.ndarray:
    """The insertion features from ManiSkill's own poses (torch Pose algebra, scipy rotations)."""
    hole = base.box_hole_pose  # ManiSkill's composition of the box pose and the hole offset
    peg_in_hole = (hole.inv() * base.peg.pose).to_transformation_matrix()[0].numpy().astype(np.float64)
    head = (hole.inv() * base.peg.pose * base.peg_head_offsets).p[0].numpy()
    rot = peg_in_hole[:3, :3]
    period = float(base.symmetry[0])
    if period > 0:
        angle = np.arctan2(rot[2, 1], rot[1, 1])
        roll = angle - period * np.round(angle / period)
        aligned = Rotation.from_euler("x", period * np.round(angle / period)).as_matrix()
    else:
        roll = 0.0
        aligned = Rotation.align_vectors([[1.0, 0.0, 0.0]], [rot[:, 0]])[0].as_matrix() @ rot
    root = base.agent.robot.pose.inv()
    hole_to_root = (root * hole).to_transformation_matrix()[0].numpy()[:3, :3]
    tcp = (root * base.agent.tcp.pose).to_transformation_matrix()[0].numpy()
    target = base.tcp_target
    tool = base.tool[:3, 3]  # the controlled frame (the peg head at the start) in the TCP's frame
    head_root = (root * base.peg.pose * base.peg_head_offsets).p[0].numpy()
    cm = 100.0
    return np.concatenate([
        cm * head, rot[:, 0], [roll],
        [cm * (head[0] + base.shapes[0].block_half_depth), cm * (-0.015 - head[0]),
         cm * float(base.rows[0]["clearance_mm"]) / 1000],
        cm * hole_to_root @ np.r_[0.0, head[1:]], hole_to_root[:, 0],
        hole_to_root @ Rotation.from_matrix(aligned @ rot.T).as_rotvec(), cm * (head_root - tcp[:3, 3]),
        cm * (target[:3, :3] @ tool + target[:3, 3] - tcp[:3, :3] @ tool - tcp[:3, 3]), Rotation.from_matrix(target[:3, :3] @ tcp[:3, :3].T).as_rotvec()])


@pytest.mark.parametrize("tier", ["easy", "medium", "hard"])
def test_the_insertion_features_match_an_independent_computation(env, tier):
    rng = np.random.default_rng(0)
    for seed in range(2):
        obs, _ = env.reset(seed=seed, options={"tier": tier})
        for step in range(12):
            features = obs["state"][-FEATURES:]
            np.testing.assert_allclose(features, _independent_features(env.unwrapped), atol=2e-3,
                                       err_msg=f"{tier} seed {seed} step {step}")
            obs, *_ = env.step(rng.uniform(-0.5, 0.5, 7).astype(np.float32))


def _returns(env, policy, tier: str, seeds) -> np.ndarray:
    out = []
    for seed in seeds:
        env.reset(seed=seed, options={"tier": tier})
        policy.reset(explore=False)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy.act(None, explore=False))
            total += float(reward)
            done = terminated or truncated
        out.append(total)
    return np.array(out)


def test_the_reward_orders_the_expert_above_hovering_above_holding_still(env):
    """On fixed easy seeds: inserting must pay clearly more than lining up, and lining up more than
    doing nothing (gate 1's ratios: docs/cpu_tier.md "Gates")."""
    seeds = range(100, 104)
    expert = _returns(env, ScriptedPolicy(InsertionExpert(env)), "easy", seeds)
    hover = _returns(env, ScriptedPolicy(Hover(env)), "easy", seeds)
    still = _returns(env, FixedPolicy("still", 7), "easy", seeds)
    assert (expert > hover).all() and (hover > still).all(), (expert, hover, still)
    assert expert.mean() >= 1.5 * hover.mean() and expert.mean() >= 2 * still.mean(), (expert, hover, still)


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


def test_the_expert_inserts_most_easy_objects_and_success_is_the_top_reward(env):
    expert = InsertionExpert(env)
    outcomes = []
    for seed in range(10):
        env.reset(seed=seed, options={"tier": "easy"})
        expert.reset()
        for _ in range(EPISODE_STEPS):
            _, reward, _, _, info = env.step(expert.act())
            assert (float(reward) > 1.0) == bool(info["success"])  # only success pays beyond the shaped terms' 1
        outcomes.append(bool(info["success"]))
    assert sum(outcomes) >= 8, outcomes


@pytest.mark.parametrize("mode", ["pd_ee_target_delta_pose", "pd_ee_delta_pose"])
def test_the_numpy_control_step_sets_the_targets_maniskills_controller_sets(mode):
    import torch

    # ManiSkill's controller moves the TCP: the tier's controlled frame set to it, and no lead bound.
    env = tier_env(f"env.control_mode={mode}", "env.task_kwargs.tool_frame=tcp", "env.task_kwargs.max_lead=1.0",
                   "env.task_kwargs.max_lead_rad=3.0")
    env.reset(seed=2)
    base = env.unwrapped
    arm = base.agent.controller.controllers["arm"]
    rng = np.random.default_rng(0)
    for scale in (0.2, 1.0, 3.0):  # small, full and over-long rotations (ManiSkill renormalizes those)
        action = (scale * rng.uniform(-1, 1, 7)).astype(np.float32)
        before = base.tcp_target.copy()
        ours = base._arm_targets(action.astype(np.float64))
        base._set_target(before)  # ManiSkill's controller then moves its own copy from the same target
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
        assert "floor/still/return" in run.data.metrics  # the floor the progress lines print
    cgthwm = next(r for r in runs if r.data.tags["method"] == "cgthwm")
    assert client.get_metric_history(cgthwm.info.run_id, "curriculum/stage")  # the curriculum drove its episodes
    # The floor bench evaluates a trained agent against holding still on its own evaluation episodes.
    job = next(p for p in (tmp_path / "multirun").iterdir() if p.name.endswith("_sac_s0"))
    table = _floor("--run", str(job), "--episodes", "2")
    row = next(line for line in table.splitlines() if line.startswith(f"| {job} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:4] == ["sac", "300", "6"]  # method, its steps, 2 episodes a tier


def _floor(*args: str) -> str:
    import subprocess
    import sys

    from tests.helpers import ROOT

    result = subprocess.run([sys.executable, "-m", "platform.bench.floor", *args], cwd=ROOT, capture_output=True,
                            text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


@pytest.mark.integration
def test_the_floor_bench_prints_every_reference_policy_with_its_normalised_return():
    table = _floor("--bc-episodes", "4", SMALL, "budget.eval_episodes=1")
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")]
            for line in table.splitlines() if line.startswith("| ") and not line.startswith("| policy")}
    assert set(rows) == {"still", "random", "hover", "expert", "bc_4"}
    assert rows["still"][2] == "0.00" and rows["expert"][2] == "1.00"  # normalised: still 0, expert 1
    assert float(rows["expert"][1]) > float(rows["hover"][1]) > float(rows["still"][1])
