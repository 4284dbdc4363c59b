"""The proportional pose servo of the scripted experts (HoleServo, PegExpert, PushCube's): the
pd_ee_delta_pose action that moves the TCP towards a target pose, bounded per step."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

POS_SCALE, ROT_SCALE = 0.1, 0.1  # pd_ee_delta_pose: an action of 1 moves 0.1 m / turns 0.1 rad
GAIN = 3.0  # > 1: the arm sags under the peg each step, a plain delta would leave that error


def pose_matrix(pose) -> np.ndarray:
    return pose.to_transformation_matrix()


def rotvec(rot: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(rot).as_rotvec()


def action_towards(tcp: np.ndarray, target: np.ndarray, max_step: float) -> tuple[np.ndarray, float, float]:
    """The pd_ee_delta_pose action towards `target`, its distance and its turn (rad)."""
    offset = target[:3, 3] - tcp[:3, 3]
    distance = float(np.linalg.norm(offset))
    if distance > max_step:
        offset *= max_step / distance
    turn = rotvec(target[:3, :3] @ tcp[:3, :3].T)  # world-aligned, as the controller applies it
    action = np.zeros(7, dtype=np.float32)
    action[:3] = np.clip(GAIN * offset / POS_SCALE, -1, 1)
    action[3:6] = np.clip(-GAIN * turn / ROT_SCALE, -1, 1)  # measured: +a turns the TCP by -a about world axes
    action[6] = -1  # keep the gripper closed
    return action, distance, float(np.linalg.norm(turn))
