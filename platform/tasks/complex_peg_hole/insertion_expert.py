"""The insertion tier's scripted expert and the hovering policy, in the tier's own action units.

Both read privileged state (the peg's and the hole's poses, the clearance) and command the
pd_ee_target_delta_pose target directly: each step's action moves the target ``GAIN`` of the way to
where the peg sits on the hole axis, turned to the nearest aligned roll. The expert then advances
along the axis, ``PUSH_STEP`` a step before the opening once the head is within half the clearance of
the axis (until it is off by all of it), ``ENTERED_PUSH_STEP`` once the hole guides it, backs off the
face while it lines up, and holds at the depth success asks for.
``Hover`` does the same without advancing: it lines the peg up before the opening and stays there,
the reward's best case short of inserting (``python -m platform.bench.floor`` compares them).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from platform.tasks.complex_peg_hole.env import INSERTED_DEPTH
from platform.tasks.complex_peg_hole.insertion import MANISKILL_SCALE, aligned_rotation

PUSH_STEP = 0.003  # m along the axis per step before the head is in the hole
ENTERED_PUSH_STEP = 0.006  # m per step once it is: the hole guides the head
ENTERED = 0.005  # m past the face at which the head counts as in the hole
AIM_PAST_SUCCESS = 0.01  # m the head is aimed past the success depth, so that it comes to rest inside it
CLEAR_OF_FACE = 0.001  # m the target backs off behind the head while lining up before the opening
GAIN = 0.6  # share of the measured lateral and angular error corrected per step (the arm overshoots a whole one)
HOLD_LEAD = 0.002  # m the target stays ahead of the head once inserted
ALIGN_TILT = 0.02  # rad of tilt (and of roll) below which the peg may advance towards the opening


class InsertionExpert:
    """``act()`` -> the tier's 7-number action; ``advance=False`` is the hovering policy."""

    advance = True

    def __init__(self, env):
        self.base = env.unwrapped
        self.reset()

    def reset(self) -> None:
        self.lined_up, self.inserted = False, False

    def act(self) -> np.ndarray:
        base = self.base
        peg = base.px_peg.entity_pose.to_transformation_matrix()
        grip = np.linalg.inv(peg) @ base.px_tcp.entity_pose.to_transformation_matrix()  # as it is now: slip too
        to_root = base.root_inv @ base.hole
        measured = base.hole_inv @ peg                                     # the peg in the hole frame
        commanded = np.linalg.inv(to_root) @ base.tcp_target @ np.linalg.inv(grip)  # where the target puts it
        head = (measured @ base.head_local)[:3]
        roll, aligned = aligned_rotation(measured[:3, :3], base.period)
        tilt = float(np.arccos(np.clip(measured[0, 0], -1.0, 1.0)))
        entered = head[0] > -base.half_depth + ENTERED
        # Lined up to start pushing within half the clearance, and still lined up until off by all of it.
        share = 0.5 if not self.lined_up else 1.0
        self.lined_up = (np.linalg.norm(head[1:]) < share * float(base.hole_clearances()[0])
                         and max(tilt, abs(roll)) < 2 * share * ALIGN_TILT)
        # The target goes where the peg is lined up (its lateral and angular errors as measured now) and,
        # once lined up, along the axis from where the target already is, at the push speed: measured
        # depth would lag the arm, the target's does not.
        depth = (commanded @ base.head_local)[0]
        self.inserted = self.inserted or head[0] >= -INSERTED_DEPTH  # from then on it holds there
        if self.advance and (entered or self.lined_up):
            depth = min(depth + (ENTERED_PUSH_STEP if entered else PUSH_STEP), -INSERTED_DEPTH + AIM_PAST_SUCCESS)
        elif not entered:
            # off the axis before the opening: back off the face, at the push speed, to line up
            depth = max(min(depth, head[0] - CLEAR_OF_FACE), depth - PUSH_STEP)
        if self.inserted:
            depth = min(depth, head[0] + HOLD_LEAD)  # inserted: a light push keeps it there, a hard one jams it
        wanted = np.eye(4)  # GAIN of the way from the measured pose to the lined-up one: no overshoot
        wanted[:3, :3] = Rotation.from_rotvec(GAIN * Rotation.from_matrix(aligned @ measured[:3, :3].T).as_rotvec()
                                              ).as_matrix() @ measured[:3, :3]
        wanted[:3, 3] = np.r_[depth, (1 - GAIN) * head[1:]] - wanted[:3, :3] @ base.head_local[:3]
        return self._action_to(to_root @ wanted @ grip)

    def _action_to(self, tcp_wanted: np.ndarray) -> np.ndarray:
        """The action that moves the controller's target to ``tcp_wanted`` (the TCP, root frame), clipped;
        the action moves the controlled (tool) frame."""
        base = self.base
        target = base.tcp_target
        scale = base.action_scale * MANISKILL_SCALE  # m and rad per unit of action
        action = np.zeros(7, dtype=np.float32)
        action[:3] = ((tcp_wanted @ base.tool)[:3, 3] - (target @ base.tool)[:3, 3]) / scale[:3]
        # The controller turns the target by Rx(a) Ry(b) Rz(c), (a, b, c) = -rot_scale x the action.
        turn = Rotation.from_matrix(tcp_wanted[:3, :3] @ target[:3, :3].T).as_euler("XYZ")
        action[3:6] = -turn / scale[3:]
        action[6] = -1.0
        return np.clip(action, -1.0, 1.0)


class Hover(InsertionExpert):
    advance = False
