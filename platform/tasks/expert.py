"""A scripted expert with privileged state for the whole PegInsertionSide task, grasp included.

From the env's own initial state, through pd_ee_delta_pose: reach above the peg's tail half (TCP
pointing down, its x along the peg's, so the head leads towards the hole), descend, close, lift,
then the hole servo of complex_peg_hole/scripted.py (line up before the face, P+I onto the axis,
push). Once inserted it holds the peg there, gripper closed: episodes do not end on success.
Its success rate: ``python -m platform.bench.expert``.
"""
from __future__ import annotations

import numpy as np

from platform.tasks.complex_peg_hole.scripted import HoleServo
from platform.tasks.servo import action_towards, pose_matrix

OPEN, CLOSED = 1.0, -1.0
APPROACH_HEIGHT = 0.05  # m above the grasp before descending onto the peg
MIN_GRIP_OFFSET = 0.05  # m behind the peg's centre (at least): the head stays free to enter
GRASP_DEPTH = 0.0  # m of the TCP relative to the peg's axis height at the grasp
CLOSE_STEPS, MIN_CLOSE_STEPS = 5, 3  # control steps for the fingers to close (fewer once grasping)
DESCEND_TURN, CLOSE_TURN = 0.3, 0.1  # rad of wrist turn left when descending / closing
LIFT = 0.05  # m lifted before moving to the hole: clear of the table
REACH_TIMEOUT, DESCEND_TIMEOUT = 25, 12  # control steps before moving on anyway
# Faster than the solvability script's pushes: the whole task fits 100 steps; the servo still
# advances only while the head is within half the clearance of the axis.
PUSH_STEP, ENTERED_PUSH_STEP = 0.005, 0.008


class PegExpert:
    def __init__(self, env):
        self.env, self.base = env, env.unwrapped
        self.reset()

    def reset(self) -> None:
        self.phase, self.phase_steps, self.servo, self.lift_target = "reach", 0, None, None

    # -- privileged state ------------------------------------------------------------------------
    def _tcp(self) -> np.ndarray:
        return pose_matrix(self.base.agent.tcp.pose.sp)

    def _grasp_pose(self) -> np.ndarray:
        """TCP pose that grips the peg's tail half from above, TCP x along the peg's axis on the table."""
        peg = pose_matrix(self.base.peg.pose.sp)
        axis = peg[:3, 0].copy()
        axis[2] = 0.0  # a settled polygonal peg may lean: grip along its horizontal heading
        axis /= np.linalg.norm(axis)
        down = np.array([0.0, 0.0, -1.0])
        pose = np.eye(4)
        pose[:3, :3] = np.stack([axis, np.cross(down, axis), down], axis=1)
        offset = max(MIN_GRIP_OFFSET, float(self.base.peg_half_sizes[0, 0]) / 2 + 0.01)
        pose[:3, 3] = peg[:3, 3] - offset * axis + np.array([0.0, 0.0, GRASP_DEPTH])
        return pose

    def _success(self) -> bool:
        return bool(self.base.has_peg_inserted()[0][0])

    def _next(self, phase: str) -> None:
        self.phase, self.phase_steps = phase, 0

    # -- the policy ------------------------------------------------------------------------------
    def act(self) -> np.ndarray:
        self.phase_steps += 1
        tcp = self._tcp()
        if self.phase == "reach":
            above = self._grasp_pose()
            above[2, 3] += APPROACH_HEIGHT
            action, distance, turn = action_towards(tcp, above, max_step=0.03)
            # The wrist turns at most ~0.05 rad per step: it finishes turning on the way down.
            if (distance < 0.01 and turn < DESCEND_TURN) or self.phase_steps >= REACH_TIMEOUT:
                self._next("descend")
            action[6] = OPEN
            return action
        if self.phase == "descend":
            action, distance, turn = action_towards(tcp, self._grasp_pose(), max_step=0.02)
            if (distance < 0.004 and turn < CLOSE_TURN) or self.phase_steps >= DESCEND_TIMEOUT:
                self._next("close")
            action[6] = OPEN
            return action
        if self.phase == "close":
            action, _, _ = action_towards(tcp, self._grasp_pose(), max_step=0.01)
            grasped = bool(self.base.agent.is_grasping(self.base.peg, max_angle=20)[0])
            if self.phase_steps >= CLOSE_STEPS or (grasped and self.phase_steps >= MIN_CLOSE_STEPS):
                self._next("lift")
                self.lift_target = tcp.copy()
                self.lift_target[2, 3] += LIFT
            action[6] = CLOSED
            return action
        if self.phase == "lift":
            action, distance, _ = action_towards(tcp, self.lift_target, max_step=0.03)
            if distance < 0.02 or self.phase_steps >= 6:
                self._next("insert")
                self.servo = HoleServo(self.base, push_step=PUSH_STEP, entered_push_step=ENTERED_PUSH_STEP)
            return action
        if self.phase == "insert" and self._success():
            self._next("hold")
        # Hold: the servo's target stops 1 cm past the hole centre, so the peg comes to rest there;
        # zero actions would let the arm sag (each step's target is the sagged pose) and drag it out.
        return self.servo.act()


def run_episode(env, expert: PegExpert, seed: int, options: dict | None = None) -> tuple[bool, list[int]]:
    """One episode; (success at its end, the stage at each step)."""
    env.reset(seed=seed, options=options)
    expert.reset()
    stages, truncated, info = [], False, {}
    while not truncated:
        _, _, _, truncated, info = env.step(expert.act())
        stages.append(int(np.asarray(info["stage"]).reshape(-1)[0]))
    return bool(np.asarray(info["success"]).reshape(-1)[0]), stages
