"""Scripted, privileged-state scenes on PegInsertionSide-v1 and ComplexPegHole-v1, for the haptics
tests and the accuracy benchmark (python -m platform.bench.haptics --accuracy)."""
from __future__ import annotations

import numpy as np
import sapien

from platform.config import compose
from platform.tasks import make_env
from platform.tasks.maniskill_internals import physx_object


def haptic_env(*overrides: str):
    return make_env(compose(list(overrides)).env)


def link(base_env, name: str):
    """The robot's SAPIEN link ``name`` (for add_force_at_point, which ManiSkill's Link lacks)."""
    return next(l for l in physx_object(base_env.agent.robot).links if l.name.endswith("_" + name))


def apply_force_at_tcp(env, force_world) -> None:
    """Pushes on the hand at the TCP with a constant world-frame force, every physics step."""
    base = env.unwrapped
    force = np.asarray(force_world, dtype=np.float32)

    def push():
        link(base, "panda_hand").add_force_at_point(force, link(base, "panda_hand_tcp").entity_pose.p)

    base.add_physics_step_hooks(before=push)


def sine_motion(t: int, scale: float = 0.3) -> np.ndarray:
    """A smooth TCP translation (pd_ee_delta_pose units, 1 = 0.1 m per step), gripper held."""
    return np.array([scale * np.sin(t / 6), scale * np.cos(t / 6), 0.5 * scale * np.sin(t / 4), 0, 0, 0, 0],
                     dtype=np.float32)


def tcp_rotation(env) -> np.ndarray:
    return link(env.unwrapped, "panda_hand_tcp").entity_pose.to_transformation_matrix()[:3, :3]


def grasp_peg(env, seed: int = 0, settle_steps: int = 15, hanging: bool = False):
    """Puts the peg between the open fingers, closes them on it and lets it settle.

    Horizontal (default): the peg's axis along the TCP's x, its centre at the TCP, ready for
    insertion. ``hanging``: the peg hangs straight down from its top end, at rest under gravity
    (a horizontal peg slowly pivots about the finger axis). The arm first rises ~15 cm for room.
    """
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    for _ in range(3):
        obs, *_ = env.step(np.array([0, 0, 1, 0, 0, 0, 1], dtype=np.float32))
    half_length = float(base.peg_half_sizes[0, 0])
    in_hand = (sapien.Pose([0, 0, half_length - 0.015], [np.sqrt(0.5), 0, -np.sqrt(0.5), 0]) if hanging
               else sapien.Pose())  # hanging: peg x along the TCP's z (down), gripped near its top

    def hold():
        base.peg.set_pose(link(base, "panda_hand_tcp").entity_pose * in_hand)
        base.peg.set_linear_velocity(np.zeros(3))
        base.peg.set_angular_velocity(np.zeros(3))

    stop_holding = base.add_physics_step_hooks(before=hold)
    close = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)
    for _ in range(8):
        obs, *_ = env.step(close)
    stop_holding()
    if hanging:
        hold_joint_targets(env, finger_squeeze=0.006)
    for _ in range(settle_steps):
        obs, *_ = env.step(close)
    return obs


def hold_joint_targets(env, finger_squeeze: float) -> None:
    """Freezes the arm's drive targets where they are and closes the fingers `finger_squeeze` m
    past their position.

    pd_ee_delta_pose re-targets from the measured pose each step, so under a load a zero action
    lets the arm sag steadily; fixed joint targets give a true static equilibrium instead. The
    gripper's own closed target squeezes with ~30 N, at which PhysX's contact solver leaves a
    spurious finger velocity that biases any wrench reading by up to ~1 N; a gentle squeeze
    (6 mm past contact, ~6 N) does not, and still holds the peg without stick-slip (3 mm does not).
    """
    base = env.unwrapped
    robot = physx_object(base.agent.robot)  # per-joint drive targets, as numpy
    targets = [joint.get_drive_target() for joint in robot.active_joints]
    qpos = robot.get_qpos()
    for i in (-2, -1):
        targets[i] = np.array([qpos[i] - finger_squeeze], dtype=np.float32)

    def hold():
        for joint, target in zip(robot.active_joints, targets):
            joint.set_drive_target(target)

    base.add_physics_step_hooks(before=hold)


def peg_mass(env) -> float:
    return float(env.unwrapped.peg.mass[0])


def place_wall_ahead(env, gap: float = 0.03) -> np.ndarray:
    """Moves the (kinematic) box so its face, solid where the peg head points, is `gap` ahead of the head.

    Returns the world direction the peg points in (its +x axis).
    """
    base = env.unwrapped
    peg_pose = base.peg.pose.sp
    rot = peg_pose.to_transformation_matrix()[:3, :3]
    axis = rot[:, 0]
    half_length, radius = (float(v) for v in base.peg_half_sizes[0, :2])
    hole = base.box_hole_offsets.p[0].numpy()  # hole centre in the box frame (x = 0)
    depth = half_length  # the box spans x in [-depth, depth]; its face is at x = -depth
    hole_radius = float(base.box_hole_radii[0])
    side = -1.0 if hole[1] > 0 else 1.0  # aim at the wall on the side with more material
    head_in_box = np.array([-depth - gap, hole[1] + side * (hole_radius + radius + 0.004), hole[2]])
    head_world = peg_pose.p + axis * half_length
    box_origin = head_world - rot @ head_in_box
    base.box.set_pose(sapien.Pose(box_origin, peg_pose.q))
    return axis


def contact_force(env) -> float:
    base = env.unwrapped
    forces = base.scene.get_pairwise_contact_forces(base.peg, base.box)
    return float(np.linalg.norm(forces.numpy()))
