"""A scripted insertion with privileged state: evidence that ComplexPegHole-v1 objects are solvable.

    python -m platform.tasks.complex_peg_hole.scripted [--per-tier 10]

The peg is placed in the open gripper (held at its tail half, axis along the TCP's x), the
fingers close, then a proportional controller on pd_ee_delta_pose brings the TCP to where the
peg lines up with the hole 3 cm before its face, turns it to the hole's roll, and pushes it in
along the hole axis. Prints the success rate per tier.
"""
from __future__ import annotations

import argparse

import numpy as np
import sapien

from platform.tasks.complex_peg_hole.dataset import TIERS
from platform.tasks.complex_peg_hole.env import rotation_4x4, translation_4x4
from platform.tasks.servo import action_towards, pose_matrix, rotvec

KI = 0.3  # integral gain of the axis servo (per step), for the sag that the P part leaves
INTEGRAL_LIMIT = 0.01  # m of summed lateral error: anti-windup
PUSH_STEP = 0.003  # m advanced along the hole axis per control step once aligned


def insert(env, seed: int, max_steps: int = 200) -> bool:
    """One scripted episode on a raw ComplexPegHole-v1 env (one CPU env); True on success.

    `max_steps` exceeds the RL episode length (100): this is a solvability check, not a baseline.
    """
    env.reset(seed=seed)
    base = env.unwrapped
    half_length = float(base.peg_half_sizes[0, 0])
    # Grip the tail half, the peg's z up while the TCP's z points down (the hole frame's z is up).
    in_hand = sapien.Pose([half_length / 2, 0, 0], [0, 1, 0, 0])

    def hold():
        base.peg.set_pose(base.agent.tcp.pose.sp * in_hand)

    stop_holding = base.add_physics_step_hooks(before=hold)
    close = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)
    for _ in range(6):
        env.step(close)
    stop_holding()
    return align_and_push(env, 6, max_steps)


def align_and_push(env, steps: int, max_steps: int) -> bool:
    """From a held peg: line it up with the hole 3 cm before the face, then push it in (see the module
    docstring); ``steps`` already taken count against ``max_steps``."""
    servo = HoleServo(env.unwrapped)
    while steps < max_steps:
        _, _, _, _, info = env.step(servo.act())
        steps += 1
        if servo.pushing_before_step and bool(info["success"][0]):
            return True
    return False


class HoleServo:
    """``align_and_push``'s controller, one pd_ee_delta_pose action per call, for a held peg."""

    def __init__(self, base, line_up: bool = True, entered_push_step: float = PUSH_STEP, standoff: float = 0.03,
                 push_step: float = PUSH_STEP):
        self.base, self.entered_push_step, self.push_step = base, entered_push_step, push_step
        self.half_length = float(base.peg_half_sizes[0, 0])
        goal = pose_matrix(base.goal_pose.sp)
        self.depth = float(base.hole_half_depths()[0])
        # A section with rotational symmetry enters at any of its equivalent rolls: aim at the nearest.
        period = float(base.symmetry_periods()[0])
        if period > 0:
            tcp_now = pose_matrix(base.agent.tcp.pose.sp)
            grip = np.linalg.inv(pose_matrix(base.peg.pose.sp)) @ tcp_now
            turns = range(-int(np.ceil(np.pi / period)), int(np.ceil(np.pi / period)) + 1)
            candidates = [goal @ rotation_4x4("x", k * period) for k in turns]
            goal = min(candidates, key=lambda g: np.linalg.norm(rotvec((g @ grip)[:3, :3] @ tcp_now[:3, :3].T)))
        self.goal = goal
        self.tau = float(base.hole_clearances()[0])
        self.standoff = goal @ translation_4x4([-(self.depth + standoff), 0, 0])
        self.lining_up = line_up
        self.pushing_before_step = not line_up
        self.integral = np.zeros(2)

    def act(self) -> np.ndarray:
        tcp_now = pose_matrix(self.base.agent.tcp.pose.sp)
        peg_now = pose_matrix(self.base.peg.pose.sp)
        grip = np.linalg.inv(peg_now) @ tcp_now  # re-measured: corrects slip in the fingers
        self.pushing_before_step = not self.lining_up
        if self.lining_up:
            # Phase 1: bring the peg onto the hole axis before the face, turned to the hole.
            action, distance, turn = action_towards(tcp_now, self.standoff @ grip, max_step=0.03)
            if distance < 0.002 and turn < 0.003:
                self.lining_up = False
            return action
        # Phase 2: servo the head onto the axis (P plus integral, which removes the arm's sag under
        # load) and advance along the axis only while the head is within half the clearance of it.
        goal_head_x = self.half_length  # the goal puts the head at the hole centre, the face at -depth from it
        head = (np.linalg.inv(self.goal) @ peg_now @ translation_4x4([self.half_length, 0, 0]))[:3, 3]
        lateral = head[1:]
        self.integral = np.clip(self.integral + lateral, -INTEGRAL_LIMIT, INTEGRAL_LIMIT)
        entered = head[0] > goal_head_x - self.depth + 0.005  # past the face: the hole guides the head
        aligned = entered or np.linalg.norm(lateral) < 0.5 * self.tau
        advance = (min(self.entered_push_step if entered else self.push_step, goal_head_x + 0.01 - head[0])
                   if aligned else 0.0)
        correction = np.array([advance, *(-KI * self.integral)])  # the P part is in _action_towards
        peg_target = self.goal @ translation_4x4([head[0] - goal_head_x, 0, 0]) @ translation_4x4(correction)
        action, _, _ = action_towards(tcp_now, peg_target @ grip, max_step=0.01)
        return action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-tier", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    import gymnasium as gym

    for tier in TIERS:
        env = gym.make("ComplexPegHole-v1", tier=tier, dataset_size=30_000, obs_mode="state",
                       control_mode="pd_ee_delta_pose", sim_backend="physx_cpu", render_backend="cpu")
        outcomes = [insert(env, seed=args.seed + i) for i in range(args.per_tier)]
        print(f"{tier:7s} scripted insertion success {np.mean(outcomes):.2f} ({sum(outcomes)}/{len(outcomes)})")
        env.close()


if __name__ == "__main__":
    main()
