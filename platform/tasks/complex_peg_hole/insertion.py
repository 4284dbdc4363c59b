"""ComplexPegInsertion-v1: the insertion phase of ComplexPegHole-v1 alone, for CPU-scale runs.

Each episode starts with the peg already held (its tail half between the closed fingers, axis along
the TCP's x, as the scripted insertion grips it) and its head ``standoff`` before the opening, off the
hole axis by a lateral offset, a tilt and a roll. Their sizes are drawn, per coordinate with a random
sign, as U(low, high) times ``max_offset`` / ``max_tilt_deg`` / ``max_roll_deg``, where [low, high] is
the reset option ``perturbation`` (the curriculum's second axis; [0, 1] without it). The objects,
tiers (the ``tier`` reset option, the first axis) and success are ComplexPegHole-v1's.

Actions are pd_ee_delta_pose's 7 numbers in [-1, 1]; one unit moves the TCP ``pos_scale`` m and turns
it ``rot_scale`` rad per control step (ManiSkill's own scale is 0.1 and 0.1), and the gripper stays
closed whatever the last number says: the task is the insertion, not the grasp.

Dense reward in [0, 1] (``reward_mode`` dense and normalized_dense alike), from the head's position in
the hole frame: 1 on success, else the mean of three terms, each 1 when perfect: lateral alignment
1 - tanh(lateral / 5 mm), axis alignment 1 - tanh(tilt / 0.1 rad) (and the roll, modulo the section's
symmetry, for non-circular sections), and the depth reached from the start towards success.

On the CPU (one env) the step reads PhysX directly and computes observation, reward and success in
numpy; ManiSkill's per-step small-tensor code is the larger part of a PegInsertionSide-v1 step. The
observation is the same 43-number state vector, in the same order, as ComplexPegHole-v1's.
"""
from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Pose

from platform.tasks.complex_peg_hole.env import (INSERTED_DEPTH, PEG_TABLE_MARGIN, ComplexPegHoleEnv, rotation_3x3,
                                                 rotation_4x4, translation_4x4)
from platform.tasks.peg_insertion import ALIGN_ANGLE_TOLERANCE, stage_indicators

MANISKILL_SCALE = 0.1  # pd_ee_delta_pose: an action of 1 is 0.1 m / 0.1 rad
FINGER_ROOM = 0.003  # m between each finger and the peg before the grip closes
GRIP_STEPS = 10  # physics steps at reset in which the fingers close on the peg, held in place
CLOSED = -0.01  # the gripper's closed target (ManiSkill's Panda)
GRIP_POINT = 0.5  # the grip's distance behind the peg's centre, in half lengths: less pivoting under gravity
GRASP_RADIUS = 0.02  # m between the TCP and the grip point within which the peg counts as held
IK_ATTEMPTS = 5
MIN_TCP_HEIGHT = 0.05  # m above the table for the TCP at the start: the finger tips reach ~2 cm below it
REST_QPOS = np.array([0.0, np.pi / 8, 0, -np.pi * 5 / 8, 0, np.pi * 3 / 4, -np.pi / 4])  # IK's start


def _pose_matrix(p, q) -> np.ndarray:
    return sapien.Pose(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)).to_transformation_matrix()


@register_env("ComplexPegInsertion-v1", max_episode_steps=60)
class ComplexPegInsertionEnv(ComplexPegHoleEnv):
    def __init__(self, *args, standoff: float = 0.02, max_offset: float = 0.01, max_tilt_deg: float = 5.0,
                 max_roll_deg: float = 10.0, pos_scale: float = 0.02, rot_scale: float = 0.05, **kwargs):
        self.standoff, self.max_offset = standoff, max_offset
        self.max_tilt, self.max_roll = np.deg2rad(max_tilt_deg), np.deg2rad(max_roll_deg)
        self.action_scale = np.array([pos_scale / MANISKILL_SCALE] * 3 + [rot_scale / MANISKILL_SCALE] * 3,
                                     dtype=np.float32)
        super().__init__(*args, **kwargs)
        if self.gpu_sim_enabled:
            raise ValueError("ComplexPegInsertion-v1 places the arm by CPU inverse kinematics; use sim_backend=physx_cpu")

    # -- episode start: hole from ComplexPegHole-v1, peg in hand near the opening --------------------
    def _after_reconfigure(self, options):
        super()._after_reconfigure(options)
        self.px_robot = self.agent.robot._objs[0]
        self.ik_model = self.px_robot.create_pinocchio_model()
        self.px_tcp = self.agent.tcp._objs[0]
        self.px_peg = self.peg._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        self.px_box = self.box._objs[0]
        self.arm_mask = np.array([1] * 7 + [0, 0], dtype=np.int32)
        self.arm_limits = np.concatenate([joint.limit for joint in self.px_robot.active_joints[:7]])
        kinematics = self.agent.controller.controllers["arm"].kinematics
        self.ik_active = kinematics.pmodel_active_joint_indices.cpu().numpy()
        self.ik_controlled = kinematics.pmodel_controlled_joint_indices.cpu().numpy()
        self.ik_mask = kinematics.qmask.cpu().numpy().astype(np.int32)
        self.arm_joints = self.agent.controller.controllers["arm"].active_joint_indices.cpu().numpy()
        self.arm_px_joints = [self.px_robot.active_joints[i] for i in self.arm_joints]
        self.finger_px_joints = self.px_robot.active_joints[7:]

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)  # objects, hole tilt and block pose
        low, high = options.get("perturbation") or (0.0, 1.0)
        rng = self._batched_episode_rng[0]
        magnitude = low + (high - low) * rng.uniform(size=5)
        dy, dz, tilt_y, tilt_z, roll = magnitude * np.where(rng.uniform(size=5) < 0.5, -1.0, 1.0)
        shape = self.shapes[0]
        turn = (rotation_4x4("y", tilt_y * self.max_tilt) @ rotation_4x4("z", tilt_z * self.max_tilt)
                @ rotation_4x4("x", roll * self.max_roll * (float(self.symmetry[0]) > 0)))
        # The peg in the TCP frame: gripped GRIP_POINT of its half length behind its centre, its z
        # opposite the TCP's (the TCP's z points down, the hole frame's z up).
        in_hand = translation_4x4([GRIP_POINT * shape.peg_half_length, 0, 0]) @ rotation_4x4("x", np.pi)
        peg_start = self._peg_start(shape, dy, dz, turn)
        # A hole pointing down puts the start low: lift the (kinematic) block until hand and peg clear the table.
        lift = max(0.0, MIN_TCP_HEIGHT - (peg_start @ np.linalg.inv(in_hand))[2, 3],
                   PEG_TABLE_MARGIN - self._lowest_point(peg_start, shape))
        if lift > 0:
            pose = self.box.pose
            self.box.set_pose(Pose.create_from_pq(pose.p + torch.tensor([0.0, 0.0, lift]), pose.q))
            peg_start = self._peg_start(shape, dy, dz, turn)
        arm = self._arm_reaching(peg_start @ np.linalg.inv(in_hand), rng)
        # Where the arm can only come close (a steep hole's far side), the peg starts in the hand as
        # held there, a little further from the ideal start.
        peg_start = self._tcp_pose(arm) @ in_hand
        # The fingers open just clear of the section's sides (the peg's -y faces the left finger),
        # then close on the peg while it is held in place, as a grasp would leave it.
        _, min_y, _, max_y = shape.peg_section.bounds
        qpos = np.r_[arm[:7], min(-min_y + FINGER_ROOM, 0.04), min(max_y + FINGER_ROOM, 0.04)]
        self.agent.robot.set_qpos(torch.as_tensor(qpos[None], dtype=torch.float32))
        for joint, target in zip(self.px_robot.active_joints, np.r_[arm[:7], CLOSED, CLOSED]):
            joint.set_drive_target(target)
        start = sapien.Pose(peg_start)
        for _ in range(GRIP_STEPS):
            self.px_peg.set_pose(start)
            self.px_peg.set_linear_velocity(np.zeros(3))
            self.px_peg.set_angular_velocity(np.zeros(3))
            self.scene.step()
        self.px_peg.set_pose(start)
        self.agent.robot.set_qpos(torch.as_tensor(np.r_[arm[:7], self.px_robot.get_qpos()[7:]][None], dtype=torch.float32))
        self.agent.robot.set_qvel(torch.zeros(1, 9))
        self._cache_episode(peg_start)

    def _peg_start(self, shape, dy: float, dz: float, turn: np.ndarray) -> np.ndarray:
        """The head standoff before the face and off the axis by (dy, dz), the peg turned about its head."""
        goal = self.goal_pose.sp.to_transformation_matrix()  # the peg's pose with its head at the hole centre
        head = translation_4x4([shape.peg_half_length, 0, 0])
        head_start = goal @ head @ translation_4x4([-(shape.block_half_depth + self.standoff), dy * self.max_offset,
                                                 dz * self.max_offset])
        return head_start @ turn @ np.linalg.inv(head)

    def _lowest_point(self, peg: np.ndarray, shape) -> float:
        """Height of the peg's bounding box' lowest corner at pose ``peg``."""
        min_y, min_z, max_y, max_z = shape.peg_section.bounds
        corners = np.array([[x, y, z, 1.0] for x in (-shape.peg_half_length, shape.peg_half_length)
                            for y in (min_y, max_y) for z in (min_z, max_z)])
        return float((corners @ peg.T)[:, 2].min())

    def _tcp_pose(self, arm: np.ndarray) -> np.ndarray:
        self.ik_model.compute_forward_kinematics(np.r_[arm[:7], 0.04, 0.04])
        root = self.px_robot.get_root_pose().to_transformation_matrix()
        return root @ self.ik_model.get_link_pose(self.px_tcp.index).to_transformation_matrix()

    def _arm_reaching(self, tcp_target: np.ndarray, rng) -> np.ndarray:
        """Arm joints that put the TCP at ``tcp_target`` (world): damped least squares from the usual
        rest pose, then from perturbed ones; the closest if none converges."""
        root = self.px_robot.get_root_pose().to_transformation_matrix()
        target = sapien.Pose(np.linalg.inv(root) @ tcp_target)
        best, best_error = None, np.inf
        for attempt in range(IK_ATTEMPTS):
            start = REST_QPOS + (rng.normal(0, 0.3, 7) if attempt else 0.0)
            arm, reached, error = self.ik_model.compute_inverse_kinematics(
                self.px_tcp.index, target, np.r_[start, 0.04, 0.04], self.arm_mask, max_iterations=300)
            arm = arm[:7]
            within = np.all((arm >= self.arm_limits[:, 0]) & (arm <= self.arm_limits[:, 1]))
            if reached and within:
                return arm
            if np.linalg.norm(error) < best_error:  # PhysX would clamp it to the limits: so do we
                best, best_error = np.clip(arm, self.arm_limits[:, 0], self.arm_limits[:, 1]), np.linalg.norm(error)
        return best

    def _cache_episode(self, peg_start: np.ndarray) -> None:
        """What stays fixed in an episode, for the numpy step."""
        box = self.px_box.pose.to_transformation_matrix()
        hole_offset = _pose_matrix(self.box_hole_offsets.p[0].cpu().numpy(), self.box_hole_offsets.q[0].cpu().numpy())
        self.hole = box @ hole_offset
        self.hole_inv = np.linalg.inv(self.hole)
        self.hole_raw = np.r_[self.hole[:3, 3], sapien.Pose(self.hole).q].astype(np.float32)
        self.constants = np.r_[self.peg_half_sizes[0].cpu().numpy(), self.hole_raw,
                               self.box_hole_radii[0].cpu().numpy()].astype(np.float32)
        self.head_local = np.r_[self.peg_head_offsets.p[0].cpu().numpy(), 1.0]
        self.inner_local = np.r_[self.peg_head_inner_offsets.p[0].cpu().numpy(), 1.0]
        self.start_depth = float((self.hole_inv @ peg_start @ self.head_local)[0])
        self.period = float(self.symmetry[0])
        self.grip_local = np.array([-GRIP_POINT * self.shapes[0].peg_half_length, 0.0, 0.0, 1.0])

    # -- the numpy step ----------------------------------------------------------------------------
    def _arm_targets(self, action: np.ndarray) -> np.ndarray:
        """The arm's joint targets pd_ee_delta_pose sets for ``action`` (7 numbers in its own units,
        already scaled), as ManiSkill's CPU controller computes them (tests/test_insertion.py checks):
        TCP target = current TCP in the robot's root frame, moved by the clipped position delta and
        turned by the XYZ Euler rotation delta in the root frame; pinocchio IK from the current joints."""
        arm = self.agent.controller.controllers["arm"]
        kinematics = arm.kinematics
        position = np.clip(action[:3], -1, 1) * MANISKILL_SCALE
        rotation = np.asarray(action[3:6], dtype=np.float64)
        norm = np.linalg.norm(rotation)
        rotation = (rotation / norm if norm > 1 else rotation) * -MANISKILL_SCALE  # the Panda's rot_lower is -0.1
        root = self.px_robot.get_root_pose().to_transformation_matrix()
        tcp = np.linalg.inv(root) @ self.px_tcp.entity_pose.to_transformation_matrix()
        target = np.eye(4)
        turn = rotation_3x3("x", rotation[0]) @ rotation_3x3("y", rotation[1]) @ rotation_3x3("z", rotation[2])
        target[:3, :3] = turn @ tcp[:3, :3]
        target[:3, 3] = tcp[:3, 3] + position
        qpos = self.px_robot.get_qpos()
        result, reached, _ = kinematics.pmodel.compute_inverse_kinematics(
            kinematics.end_link_idx, sapien.Pose(target), initial_qpos=qpos[self.ik_active],
            active_qmask=self.ik_mask, max_iterations=100)
        return result[self.ik_controlled] if reached else qpos[self.arm_joints]  # ManiSkill keeps still on failure

    def _step_action(self, action):
        """ManiSkill's control step with the arm's targets from ``_arm_targets`` and the gripper closed."""
        targets = self._arm_targets(np.asarray(action, dtype=np.float64).reshape(-1)[:7])
        for joint, target in zip(self.arm_px_joints, targets):
            joint.set_drive_target(target)
        for joint in self.finger_px_joints:
            joint.set_drive_target(CLOSED)
        self._before_control_step()
        for _ in range(self._sim_steps_per_control):
            self.agent.before_simulation_step()
            self._before_simulation_step()
            self.scene.step()
            self._after_simulation_step()
        self._after_control_step()
        return action

    def _scaled(self, action) -> np.ndarray:
        action = np.clip(np.asarray(action, dtype=np.float32).reshape(-1, 7), -1, 1).copy()
        action[:, :6] *= self.action_scale
        action[:, 6] = -1.0  # the gripper holds the peg
        return action

    def _numpy_state(self):
        """(state vector as ComplexPegHole-v1 flattens it, peg pose matrix)."""
        tcp, peg = self.px_tcp.entity_pose, self.px_peg.entity_pose
        state = np.concatenate([self.px_robot.get_qpos(), self.px_robot.get_qvel(), tcp.p, tcp.q, peg.p, peg.q,
                                self.constants]).astype(np.float32)
        return state, peg.to_transformation_matrix()

    def _outcome(self, peg: np.ndarray):
        """(success, dense reward, stage indicators) from the peg's pose, in the hole frame."""
        in_hole = self.hole_inv @ peg
        head = in_hole @ self.head_local
        inner = in_hole @ self.inner_local
        success = bool(head[0] >= -INSERTED_DEPTH and self.hole_paths[0].contains_point(inner[1:3]))
        roll = 0.0
        if self.period > 0:
            roll = np.arctan2(in_hole[2, 1], in_hole[1, 1])
            roll = abs(np.remainder(roll + self.period / 2, self.period) - self.period / 2)
        # Held: the grip point (where the fingers closed at the start) still near the TCP.
        grasped = np.array([np.linalg.norm((peg @ self.grip_local)[:3] - self.px_tcp.entity_pose.p) < GRASP_RADIUS])
        grasped, aligned, stage = stage_indicators(grasped, head[None, :3], np.array([in_hole[0, 0]]),
                                                   self.shapes[0].block_half_depth, np.array([success]),
                                                   np.array([roll < ALIGN_ANGLE_TOLERANCE]))
        stages = {"grasped": grasped, "aligned": aligned, "stage": stage}
        if success:
            return True, 1.0, stages
        lateral = float(np.linalg.norm(head[1:3]))
        tilt = float(np.arccos(np.clip(in_hole[0, 0], -1.0, 1.0)))  # peg axis vs hole axis
        alignment = 1 - np.tanh(tilt / 0.1)
        if self.period > 0:
            alignment = 0.5 * alignment + 0.5 * (1 - np.tanh(roll / 0.1))
        depth = np.clip((head[0] - self.start_depth) / (-INSERTED_DEPTH - self.start_depth), 0.0, 1.0)
        return False, float((1 - np.tanh(lateral / 0.005) + alignment + depth) / 3), stages

    def step(self, action):
        self._step_action(self._scaled(action))
        self._elapsed_steps += 1
        state, peg = self._numpy_state()
        success, reward, stages = self._outcome(peg)
        if self.reward_mode == "sparse":
            reward = float(success)
        info = {"success": np.array([success]), "elapsed_steps": self._elapsed_steps.clone(),
                "object_id": self.object_ids, "annotations": self.annotations, **stages}
        return (state[None], np.array([reward], dtype=np.float32), np.array([success]), np.array([False]), info)

    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self.object_ids = torch.tensor([int(r["object_id"]) for r in self.rows])
        info.update(self._outcome(self.px_peg.entity_pose.to_transformation_matrix())[2])  # as step defines them
        return obs, info
