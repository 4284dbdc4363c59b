"""PushCube-v1 with task stages in ``info``, and its scripted expert: the CPU learning benchmark's
task for the demonstration methods.

``PushCubeStaged-v1`` is PushCube-v1 unchanged (scene, observations, rewards, success) whose
``evaluate()`` adds ``reached`` (the TCP within REACH_TOLERANCE across of ManiSkill's own push
pose, just behind the cube on the side away from the goal, and low enough for the fingers to meet
the cube) and ``stage`` (0, 1 reached, 2 success), so DEMO³ has stages here as on the peg tasks.
The height is a bound, not ManiSkill's point: with the fingers pointing down the TCP stops ~3 cm
above the cube's centre, where its fingertips touch the table. The env config keeps ``id: PushCube-v1``;
``maniskill_kwargs`` builds this subclass for it.

``PushCubeExpert``: privileged state, pd_ee_delta_pose, gripper closed as a flat pusher: rise
above the push pose, descend behind the cube, push along the cube-to-goal line keeping the
cube's centre on it, then hold once it is in the goal.
"""
from __future__ import annotations

import numpy as np
import torch
from mani_skill.envs.tasks.tabletop.push_cube import PushCubeEnv
from mani_skill.utils.registration import register_env

from platform.tasks.maniskill_internals import PhysicsStepHooks
from platform.tasks.servo import action_towards, pose_matrix

NUM_STAGES = 2  # info["stage"]: 0, 1 reached the push pose, 2 success
PUSH_OFFSET = 0.005  # m behind the cube's face: ManiSkill's push pose (its dense reward's)
REACH_TOLERANCE = 0.015  # m across (x, y) from the push pose: what the TCP holds while it pushes
REACH_HEIGHT = 0.015  # m above the cube's top face at most: the fingertips are below the TCP
APPROACH_HEIGHT = 0.06  # m above the push pose before descending behind the cube
PUSH_STEP = 0.015  # m the push target leads the cube, per control step


@register_env("PushCubeStaged-v1", max_episode_steps=50)
class StagedPushCubeEnv(PhysicsStepHooks, PushCubeEnv):
    def push_position(self) -> torch.Tensor:
        """(N, 3) ManiSkill's push pose: behind the cube, on the side away from the goal (-x)."""
        return self.obj.pose.p + torch.tensor([-self.cube_half_size - PUSH_OFFSET, 0, 0], device=self.device)

    def evaluate(self):
        info = super().evaluate()
        tcp = self.agent.tcp.pose.p
        reached = (torch.linalg.norm(self.push_position()[:, :2] - tcp[:, :2], axis=1) < REACH_TOLERANCE) \
            & (tcp[:, 2] < 2 * self.cube_half_size + REACH_HEIGHT)
        info["reached"] = reached
        info["stage"] = torch.where(info["success"], NUM_STAGES, reached.long())
        return info


class PushCubeExpert:
    def __init__(self, env):
        self.env, self.base = env, env.unwrapped
        self.reset()

    def reset(self) -> None:
        self.phase, self.phase_steps, self.orientation = "approach", 0, None

    def _tcp(self) -> np.ndarray:
        return pose_matrix(self.base.agent.tcp.pose.sp)

    def _target(self, position: np.ndarray) -> np.ndarray:
        target = np.eye(4)
        target[:3, :3], target[:3, 3] = self.orientation, position
        return target

    def act(self) -> np.ndarray:
        tcp = self._tcp()
        if self.orientation is None:  # keep the wrist as the episode starts it (pointing down)
            self.orientation = tcp[:3, :3].copy()
        self.phase_steps += 1
        cube = self.base.obj.pose.p[0].cpu().numpy()
        goal = self.base.goal_region.pose.p[0].cpu().numpy()
        behind = cube - np.array([float(self.base.cube_half_size) + PUSH_OFFSET, 0.0, 0.0])
        if self.phase == "approach":
            action, distance, _ = action_towards(tcp, self._target(behind + [0, 0, APPROACH_HEIGHT]), 0.03)
            if distance < 0.01 or self.phase_steps >= 20:
                self.phase, self.phase_steps = "descend", 0
        elif self.phase == "descend":
            action, distance, _ = action_towards(tcp, self._target(behind), 0.02)
            if distance < 0.006 or self.phase_steps >= 10:
                self.phase, self.phase_steps = "push", 0
        else:
            # Aim at the push pose that puts the cube on the goal, never more than PUSH_STEP past
            # the cube's own push pose; y follows the cube so that the push stays centred.
            done = bool(self.base.evaluate()["success"][0])
            final = goal[0] - float(self.base.cube_half_size) - PUSH_OFFSET
            x = behind[0] if done else min(final, behind[0] + PUSH_STEP)
            action, _, _ = action_towards(tcp, self._target(np.array([x, cube[1], behind[2]])), 0.02)
        action[6] = -1  # closed: a flat pusher
        return action
