"""PegInsertionSide-v1 whose initial perturbations can be drawn from a chosen interval: the
curriculum's second axis. Without the ``perturbation`` reset option it is the original task.

``finger_coupling``: ``tendon`` builds the Panda as ManiSkill ships it, where SAPIEN turns the URDF's
finger mimic into a PhysX fixed tendon; ``drives`` leaves that tendon out, and the fingers stay
together through their drives alone (the mimic controller gives both one target). PhysX's reported
joint forces, which every haptic source reads, leave out what the tendon carries: with it, 5 N
along a finger's joint axis reads 0-1.3 N on the wrist F/T sensor and 5.8-6.0 N on the observer;
without it 5.0-5.2 N on both (python -m platform.bench.haptics --accuracy).

``reset(options={"perturbation": [lo, hi]})`` draws every coordinate of the peg's and the box's
planar offset and heading from the original's nominal pose as ±U(lo, hi) times the original's
half-range, so [0, 1] is the original's distribution and [2/3, 1] its outer third.
"""
from __future__ import annotations

import contextlib

import numpy as np
import torch
from mani_skill.envs.tasks.tabletop.peg_insertion_side import PegInsertionSideEnv
from mani_skill.utils.building.articulation_builder import ArticulationBuilder
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Pose

# PegInsertionSide-v1's randomization: centre and half-range of x, y (m) and heading (rad).
PEG_RANGE = {"centre": (0.0, -0.15, np.pi / 2), "half_range": (0.1, 0.15, np.pi / 3)}
BOX_RANGE = {"centre": (0.0, 0.3, np.pi / 2), "half_range": (0.05, 0.1, np.pi / 8)}


FINGER_COUPLINGS = ("tendon", "drives")


@contextlib.contextmanager
def finger_coupling(coupling: str):
    """Robots built inside it get their mimic joints as PhysX tendons (``tendon``) or not (``drives``)."""
    build = ArticulationBuilder.build
    if coupling == "drives":
        ArticulationBuilder.build = lambda self, name=None, fix_root_link=None, build_mimic_joints=True: build(
            self, name, fix_root_link, build_mimic_joints=False)
    try:
        yield
    finally:
        ArticulationBuilder.build = build


def interval_offsets(n: int, low: float, high: float) -> torch.Tensor:
    """(n, 3) offsets in units of the half-range, |offset| in [low, high], random signs."""
    magnitude = low + (high - low) * torch.rand(n, 3)
    return magnitude * torch.where(torch.rand(n, 3) < 0.5, -1.0, 1.0)


def _planar_pose(ranges: dict, offsets: torch.Tensor, height: torch.Tensor) -> Pose:
    xyyaw = torch.tensor(ranges["centre"]) + offsets * torch.tensor(ranges["half_range"])
    p = torch.stack([xyyaw[:, 0], xyyaw[:, 1], height], dim=1)
    half = xyyaw[:, 2] / 2  # a rotation about z
    q = torch.stack([torch.cos(half), torch.zeros_like(half), torch.zeros_like(half), torch.sin(half)], dim=1)
    return Pose.create_from_pq(p, q)


@register_env("PegInsertionSidePerturbed-v1", max_episode_steps=100)
class PerturbedPegInsertionSideEnv(PegInsertionSideEnv):
    def __init__(self, *args, finger_coupling: str = "tendon", **kwargs):
        if finger_coupling not in FINGER_COUPLINGS:
            raise ValueError(f"unknown finger_coupling {finger_coupling!r}; choose one of {', '.join(FINGER_COUPLINGS)}")
        self.finger_coupling = finger_coupling
        super().__init__(*args, **kwargs)

    def _load_agent(self, options: dict):
        with finger_coupling(self.finger_coupling):  # a one-env scene rebuilds its robot on resets
            super()._load_agent(options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        interval = options.get("perturbation")
        if interval is None:
            return
        low, high = interval
        with torch.device(self.device):
            n = len(env_idx)
            self.peg.set_pose(_planar_pose(PEG_RANGE, interval_offsets(n, low, high), self.peg.pose.p[env_idx, 2]))
            self.box.set_pose(_planar_pose(BOX_RANGE, interval_offsets(n, low, high), self.box.pose.p[env_idx, 2]))
