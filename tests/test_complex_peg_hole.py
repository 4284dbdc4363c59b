"""ComplexPeg-Hole: exact convex geometry, the stratified table, and the task on real physics."""
import numpy as np
import pandas as pd
import pytest
import torch
import trimesh
from mani_skill.utils.structs import Pose

from platform.tasks.complex_peg_hole import geometry
from platform.tasks.complex_peg_hole.dataset import RANGES, SHAPES, TIERS, build_table, geometry_of


@pytest.fixture(scope="module")
def objects():
    """240 random rows (every tier and family, mismatched holes included) with their geometry."""
    rows = build_table(3000, seed=0).sample(240, random_state=1)
    return [(row, geometry_of(row)) for _, row in rows.iterrows()]


def test_table_is_deterministic_stratified_and_annotated():
    a, b = build_table(3000, seed=4), build_table(3000, seed=4)
    pd.testing.assert_frame_equal(a, b)
    assert not build_table(3000, seed=5).equals(a)
    assert (a.groupby("tier").size() == 1000).all()
    for tier in TIERS:
        rows = a[a.tier == tier]
        assert set(rows.peg_shape) == set(SHAPES[tier])
        counts = rows.peg_shape.value_counts()
        assert counts.max() - counts.min() <= 2  # near-uniform over the tier's families
        for axis, column in (("pitch_deg", "hole_pitch_deg"), ("roll_deg", "hole_roll_deg"), ("yaw_deg", "hole_yaw_deg")):
            low, high = RANGES[axis][tier]
            assert rows[column].abs().between(low, high).all()
            # quasi-random coverage: every tenth of the range holds about a tenth of the rows
            hist, _ = np.histogram(rows[column].abs(), bins=10, range=(low, high))
            assert hist.min() > 70 and hist.max() < 130
        low, high = RANGES["clearance_mm"][tier]
        assert rows.clearance_mm.between(low, high).all()
    assert (a[a.tier == "easy"].hole_shape == a[a.tier == "easy"].peg_shape).all()
    assert (a[a.tier == "hard"].hole_shape != a[a.tier == "hard"].peg_shape).mean() > 0.1


def test_every_piece_is_convex(objects):
    for row, shape in objects:
        assert all(geometry.is_convex(p) for p in shape.peg_parts + shape.block_parts)
        pieces = [(p, shape.peg_half_length) for p in shape.peg_parts] + [
            (p, shape.block_half_depth) for p in shape.block_parts]
        block_volume = (2 * shape.block_half_width) ** 2 * 2 * shape.block_half_depth
        for section, half_depth in pieces:
            # the 3-D piece PhysX gets is its own convex hull: hull volume = area x depth
            hull = trimesh.convex.convex_hull(geometry.prism(section, half_depth))
            assert abs(hull.volume - section.area * 2 * half_depth) <= 1e-9 * block_volume


def test_block_volume_is_cuboid_minus_dilated_prism(objects):
    for row, shape in objects:
        depth, width = 2 * shape.block_half_depth, 2 * shape.block_half_width
        volume = sum(trimesh.convex.convex_hull(v).volume for v in shape.block_prisms())
        expected = width * width * depth - shape.hole.area * depth
        assert abs(volume - expected) <= 1e-6 * expected, row.object_id
        peg_volume = sum(trimesh.convex.convex_hull(v).volume for v in shape.peg_prisms())
        assert abs(peg_volume - shape.peg_section.area * 2 * shape.peg_half_length) <= 1e-9


def _peg_in_hole_frame(shape):
    from shapely import affinity

    return affinity.translate(affinity.rotate(shape.peg_section, shape.roll, origin=(0, 0), use_radians=True),
                              *shape.opening)


def test_peg_fits_at_plus_tau_and_collides_at_minus_tau(objects):
    for row, shape in objects:
        tau = row.clearance_mm / 1000
        peg = _peg_in_hole_frame(shape)
        block = geometry.unary_union(shape.block_parts)
        assert peg.buffer(tau * (1 - 1e-6)).within(shape.hole)  # clearance >= tau all round
        assert peg.intersection(block).area < 1e-12
        if row.hole_shape == row.peg_shape:  # eq. (1): the clearance is tau (+ 2 %) where tightest
            assert not peg.buffer(tau * 1.02).within(shape.hole)
        tight = geometry_of(_with_clearance(row, -row.clearance_mm))
        assert _peg_in_hole_frame(tight).intersection(geometry.unary_union(tight.block_parts)).area > 0


def test_unknown_family_is_rejected():
    with pytest.raises(ValueError, match="unknown shape family"):
        geometry.convex_parts("star", 0.02)


def _with_clearance(row, clearance_mm):
    row = row.copy()
    row["clearance_mm"] = clearance_mm
    return row


def _task(table):
    import gymnasium as gym

    import platform.tasks.complex_peg_hole.env  # noqa: F401

    return gym.make("ComplexPegHole-v1", dataset=table, obs_mode="state", control_mode="pd_ee_delta_pose",
                    sim_backend="physx_cpu", render_backend="cpu")


def _peg_at_goal(env, steps: int = 3):
    """Puts the peg at the goal pose (head inside the hole), then lets physics run; returns
    success after the first step and the peg-block contact force after each."""
    base = env.unwrapped
    base.peg.set_pose(base.goal_pose)
    base.peg.set_linear_velocity(np.zeros((1, 3)))
    base.peg.set_angular_velocity(np.zeros((1, 3)))
    forces, success = [], []
    for _ in range(steps):
        _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
        forces.append(float(np.linalg.norm(base.scene.get_pairwise_contact_forces(base.peg, base.box).numpy())))
        success.append(bool(info["success"][0]))
    return success[0], forces  # later steps: a peg in a downhill hole slides out under gravity


def _weight(env) -> float:
    from sapien.physx import PhysxRigidDynamicComponent

    return env.unwrapped.peg._objs[0].find_component_by_type(PhysxRigidDynamicComponent).mass * 9.81


@pytest.fixture(scope="module")
def sample_rows():
    """One row of every peg family (the L's and the cross's axis lies outside or on the edge of
    their section) and one of every tier."""
    table = build_table(3000, seed=0)
    by_family = table.groupby("peg_shape").sample(1, random_state=2)
    by_tier = pd.concat([table[table.tier == t].sample(1, random_state=3) for t in TIERS])
    return pd.concat([by_tier, by_family]).drop_duplicates("object_id")


def test_peg_at_the_goal_succeeds_and_rests_on_the_hole_wall(sample_rows):
    for _, row in sample_rows.iterrows():
        env = _task(pd.DataFrame([row]))
        env.reset(seed=0)
        success, forces = _peg_at_goal(env)
        weight = _weight(env)
        assert success, row.object_id
        base = env.unwrapped
        base.peg.set_pose(base.goal_pose * Pose.create_from_pq(p=torch.tensor([[-0.3, 0.0, 0.0]])))
        _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
        assert not bool(info["success"][0]), "a peg before the opening has not succeeded"
        # normal forces only (PhysX reports no friction): the wall carries the weight's normal part
        incline = np.cos(np.deg2rad(abs(row.hole_pitch_deg)) + 0.1)
        assert incline * weight * 0.8 < forces[-1] < 1.3 * weight, (row.object_id, forces, weight)
        env.close()


def test_negative_clearance_jams_with_a_large_force(sample_rows):
    # eq. (1) holes: at -tau the peg overlaps the wall all round (a containing hole of another
    # family touches on fewer faces; the geometric test covers those)
    for _, row in sample_rows.query("hole_shape == peg_shape").head(4).iterrows():
        env = _task(pd.DataFrame([_with_clearance(row, -row.clearance_mm)]))
        env.reset(seed=0)
        _, forces = _peg_at_goal(env, steps=1)
        weight = _weight(env)
        assert forces[0] > 20 * weight, (row.object_id, forces, weight)
        env.close()


def test_unknown_tier_is_rejected():
    from platform.tasks.complex_peg_hole.env import ComplexPegHoleEnv

    with pytest.raises(ValueError, match="unknown tier"):
        ComplexPegHoleEnv(tier="extreme", dataset_size=10)


def test_task_through_the_platform_interface():
    from platform.config import compose
    from platform.tasks import make_env

    env = make_env(compose(["env=complex_peg_hole", "env.task_kwargs.tier=hard",
                            "env.task_kwargs.dataset_size=3000"]).env)
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (43,) and obs["haptics"].shape == (6, 6)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and env.unwrapped.rows[0].tier == "hard"
    assert int(info["object_id"]) == int(env.unwrapped.rows[0].object_id)
    env.reset(seed=1)  # every reset draws (and builds) a new object


def test_annotations_reach_info_always_and_the_observation_only_when_configured():
    from platform.config import compose
    from platform.tasks import make_env
    from platform.tasks.complex_peg_hole.dataset import annotation_vector

    overrides = ["env=complex_peg_hole", "env.task_kwargs.dataset_size=300", "env.haptics.enabled=false"]
    env = make_env(compose(overrides).env)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"state"}
    _, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    np.testing.assert_allclose(info["annotations"], annotation_vector(env.unwrapped.rows[0]))
    env = make_env(compose(overrides + ["env.annotations_in_obs=true"]).env)
    obs, _ = env.reset(seed=0)
    first = env.unwrapped.rows[0]
    np.testing.assert_allclose(obs["annotations"], annotation_vector(first))
    assert env.observation_space["annotations"].shape == obs["annotations"].shape
    obs, _ = env.reset(seed=1)  # a new object, new annotations
    np.testing.assert_allclose(obs["annotations"], annotation_vector(env.unwrapped.rows[0]))
    assert env.unwrapped.rows[0].object_id != first.object_id
    with pytest.raises(ValueError, match="needs a ComplexPeg-Hole task"):
        make_env(compose(["env.annotations_in_obs=true"]).env)


# Reset seeds (of a 30,000-object table, per tier) that the scripted insertion solved when written;
# hard seed 2 is an L, whose axis lies outside its section.
SCRIPTED_SOLVED = {"easy": [0, 2], "medium": [2, 4], "hard": [2, 3]}


@pytest.mark.integration
def test_scripted_insertion_solves_objects_of_every_tier():
    """Privileged scripted insertion (platform/tasks/complex_peg_hole/scripted.py) on fixed objects:
    evidence that the task is solvable, and that its success test fires only when inserted."""
    from platform.tasks.complex_peg_hole.scripted import insert

    for tier, seeds in SCRIPTED_SOLVED.items():
        env = _task(build_table(30_000, seed=0).query("tier == @tier"))
        for seed in seeds:
            assert insert(env, seed=seed), (tier, seed)
        env.close()


@pytest.mark.integration
def test_dataset_card_renders_every_tier(tmp_path):
    from PIL import Image

    from platform.tasks.complex_peg_hole.card import write_card

    coverage, sheet = write_card(tmp_path, n=300, per_tier=1)
    assert Image.open(coverage).size[0] > 800
    pixels = np.asarray(Image.open(sheet).convert("RGB")).reshape(-1, 3).astype(int)
    peg = np.abs(pixels - [0xEC, 0x73, 0x57]).sum(axis=1) < 60   # the peg's colour, shaded
    block = np.abs(pixels - [0xFF, 0xD2, 0x89]).sum(axis=1) < 60
    assert peg.mean() > 0.002 and block.mean() > 0.01, (peg.mean(), block.mean())


def test_evaluation_reports_each_tier_on_the_same_objects_and_poses_in_every_env():
    """Per-tier evaluation (platform/evaluation.py): each tier's episodes reset from fixed seeds to the same
    object and initial state in any env instance; the overall value is the share-weighted mean."""
    from platform.config import compose
    from platform.evaluation import evaluate
    from platform.tasks import make_env

    class StandStill:
        def reset(self, explore):
            pass

        def act(self, obs, explore):
            return np.zeros(7, dtype=np.float32)

        def attention(self, obs):
            return None

    cfg = compose(["env=complex_peg_hole", "env.task_kwargs.dataset_size=300", "env.haptics.enabled=false",
                   "env.max_episode_steps=3"]).env
    first, second = make_env(cfg), make_env(cfg)
    assert first.tiers == {"easy": 1 / 3, "medium": 1 / 3, "hard": 1 / 3}
    for tier in TIERS:
        for seed in (cfg.eval_seed, cfg.eval_seed + 1):
            a, _ = first.reset(seed=seed, options={"tier": tier})
            b, _ = second.reset(seed=seed, options={"tier": tier})
            assert first.unwrapped.rows[0].tier == tier
            assert first.unwrapped.rows[0].object_id == second.unwrapped.rows[0].object_id
            np.testing.assert_array_equal(a["state"], b["state"])
    metrics = evaluate(StandStill(), first, 2, cfg.eval_seed)
    assert {f"eval/{t}/return" for t in TIERS} <= set(metrics)
    assert metrics["eval/return"] == pytest.approx(np.mean([metrics[f"eval/{t}/return"] for t in TIERS]))
    assert metrics["eval/easy/episode_len"] == 3
    hard_only = make_env(compose(["env=complex_peg_hole", "env.task_kwargs.dataset_size=300",
                                  "env.task_kwargs.tier=hard", "env.haptics.enabled=false"]).env)
    assert hard_only.tiers == {"hard": 1.0}


def test_the_kept_hole_and_goal_frames_follow_the_box_and_the_reward_reads_this_steps_grasp_and_roll():
    """The env keeps the kinematic box's frames between its moves (_box_frames): they must equal the
    original's freshly composed ones after steps, after the box is moved, and after a reset that
    loads another object."""
    from mani_skill.envs.tasks.tabletop.peg_insertion_side import PegInsertionSideEnv

    env = _task(build_table(3000, seed=0).sample(4, random_state=5))
    base = env.unwrapped

    def assert_frames_are_the_originals():
        for name in ("box_hole_pose", "goal_pose"):
            fresh = getattr(PegInsertionSideEnv, name).fget(base).raw_pose
            torch.testing.assert_close(getattr(base, name).raw_pose, fresh, rtol=0, atol=0)

    rng = np.random.default_rng(0)
    for seed in (0, 1):  # a reset with another object: new offsets, new box pose
        env.reset(seed=seed)
        assert_frames_are_the_originals()
        for _ in range(3):
            info = env.step(rng.uniform(-1, 1, 7).astype(np.float32))[-1]
            assert_frames_are_the_originals()
            assert bool(info["grasped"][0]) == bool(base.agent.is_grasping(base.peg, max_angle=20)[0])
            torch.testing.assert_close(info["roll_error"], base.roll_error())
        pose = base.box.pose
        base.box.set_pose(Pose.create_from_pq(pose.p + torch.tensor([0.0, 0.05, 0.02]), pose.q))
        assert_frames_are_the_originals()
    env.close()
