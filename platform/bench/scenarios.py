"""Scripted, privileged-state scenes on PegInsertionSide-v1 and ComplexPegHole-v1, for the haptics
tests and the accuracy benchmark (python -m platform.bench.haptics --accuracy)."""
from __future__ import annotations

import numpy as np
import sapien

from platform.cli import compose
from platform.tasks import make_env


def haptic_env(*overrides: str):
    return make_env(compose(list(overrides)).env)


def link(base_env, name: str):
    return next(l for l in base_env.agent.robot._objs[0].links if l.name.endswith("_" + name))


def apply_force_at_tcp(env, force_world) -> None:
    """Pushes on the hand at the TCP with a constant world-frame force, every physics step."""
    base = env.unwrapped
    previous = base._before_simulation_step
    force = np.asarray(force_world, dtype=np.float32)

    def push():
        previous()
        link(base, "panda_hand").add_force_at_point(force, link(base, "panda_hand_tcp").entity_pose.p)

    base._before_simulation_step = push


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
    peg = base.peg._objs[0]
    body = _body(peg)
    for _ in range(3):
        obs, *_ = env.step(np.array([0, 0, 1, 0, 0, 0, 1], dtype=np.float32))
    half_length = float(base.peg_half_sizes[0, 0])
    in_hand = (sapien.Pose([0, 0, half_length - 0.015], [np.sqrt(0.5), 0, -np.sqrt(0.5), 0]) if hanging
               else sapien.Pose())  # hanging: peg x along the TCP's z (down), gripped near its top
    previous = base._before_simulation_step
    holding = {"on": True}

    def hold():
        previous()
        if holding["on"]:
            peg.set_pose(link(base, "panda_hand_tcp").entity_pose * in_hand)
            body.set_linear_velocity(np.zeros(3))
            body.set_angular_velocity(np.zeros(3))

    base._before_simulation_step = hold
    close = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)
    for _ in range(8):
        obs, *_ = env.step(close)
    holding["on"] = False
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
    robot = base.agent.robot._objs[0]
    targets = [joint.get_drive_target() for joint in robot.active_joints]
    qpos = robot.get_qpos()
    for i in (-2, -1):
        targets[i] = np.array([qpos[i] - finger_squeeze], dtype=np.float32)
    previous = base._before_simulation_step

    def hold():
        previous()
        for joint, target in zip(robot.active_joints, targets):
            joint.set_drive_target(target)

    base._before_simulation_step = hold


def _body(entity):
    from sapien.physx import PhysxRigidDynamicComponent

    return entity.find_component_by_type(PhysxRigidDynamicComponent)


def peg_mass(env) -> float:
    return _body(env.unwrapped.peg._objs[0]).mass


def place_wall_ahead(env, gap: float = 0.03) -> np.ndarray:
    """Moves the (kinematic) box so its face, solid where the peg head points, is `gap` ahead of the head.

    Returns the world direction the peg points in (its +x axis).
    """
    base = env.unwrapped
    peg_pose = base.peg._objs[0].pose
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
    base.box._objs[0].set_pose(sapien.Pose(box_origin, peg_pose.q))
    return axis


def contact_force(env) -> float:
    base = env.unwrapped
    forces = base.scene.get_pairwise_contact_forces(base.peg, base.box)
    return float(np.linalg.norm(forces.numpy()))
