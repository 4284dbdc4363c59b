"""ComplexPegHole-v1: PegInsertionSide-v1's robot, table and scene with ComplexPeg-Hole objects.

Each (re)configuration draws one dataset object per env (from a tier, from explicit ids, or from
the whole table), builds the peg and the hole block from its exact convex pieces, and tilts the
block by the object's pitch and yaw on top of the original's pose randomization; the object's
roll turns the hole's section about the hole axis. Success, for any object: the peg head is past
the opening (as in the original, within 15 mm of the block's mid-plane or deeper) and inside the
hole's cross-section. The dense reward keeps the original's stages in the hole's frame and adds,
for non-circular sections, the rotation about the hole axis (modulo the section's symmetry).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import sapien
import torch
from matplotlib.path import Path as PolygonPath
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Actor, Pose
from shapely import affinity

from platform.tasks.complex_peg_hole.dataset import TIERS, annotation_vector, build_table, geometry_of, mesh_files
from platform.tasks.maniskill_internals import episode_rngs
from platform.tasks.peg_insertion import PerturbedPegInsertionSideEnv

# Rotations about the hole axis that map a section onto itself (0: any, no alignment needed).
SYMMETRY = {"circle": 0.0, "triangle": 2 * np.pi / 3, "square": np.pi / 2, "rectangle": np.pi,
            "pentagon": 2 * np.pi / 5, "hexagon": np.pi / 3, "octagon": np.pi / 4, "cross": np.pi / 2,
            "L": 2 * np.pi}
INSERTED_DEPTH = 0.015  # m before the block's mid-plane, as PegInsertionSide-v1
PEG_TABLE_MARGIN = 0.03  # m between the table and the peg at the goal: room for the fingers below it


def quat_from_matrix(rot: np.ndarray) -> np.ndarray:
    from transforms3d.quaternions import mat2quat

    return np.asarray(mat2quat(rot), dtype=np.float32)


def rotation_3x3(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rotation_4x4(axis: str, angle: float) -> np.ndarray:
    """The homogeneous rotation by ``angle`` about "x", "y" or "z"."""
    m = np.eye(4)
    m[:3, :3] = rotation_3x3(axis, angle)
    return m


def translation_4x4(offset) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = offset
    return m


def tilted(base_rot: np.ndarray, row) -> np.ndarray:
    """The block's rotation: `base_rot` (a heading), then the object's yaw, then its pitch."""
    return (base_rot @ rotation_3x3("z", np.deg2rad(row["hole_yaw_deg"]))
            @ rotation_3x3("y", np.deg2rad(row["hole_pitch_deg"])))


def resting_height(rot: np.ndarray, half_width: float) -> float:
    """Height of a cube's centre (half size `half_width`, rotated by `rot`) whose lowest corner is
    just above the table."""
    corners = np.array([[x, y, z] for x in (-half_width, half_width) for y in (-half_width, half_width)
                        for z in (-half_width, half_width)])
    return float(-(corners @ rot.T)[:, 2].min() + 1e-3)


def goal_clearance_lift(rot: np.ndarray, centre_height: float, shape, size: float) -> float:
    """How far to raise a block (rotation `rot`, centre at `centre_height`) so that the peg at the
    goal, and the fingers that hold its tail, stay PEG_TABLE_MARGIN above the table: a steep hole
    would otherwise point its peg into the table."""
    roll = rotation_3x3("x", shape.roll)
    head = np.array([0.0, *shape.opening])
    corners = np.array([[x, y, z] for x in (-2 * shape.peg_half_length, 0.0) for y in (-size, size)
                        for z in (-size, size)])  # the peg's box, head at the hole centre
    lowest = centre_height + ((head + corners @ roll.T) @ rot.T)[:, 2].min()
    return max(0.0, PEG_TABLE_MARGIN - lowest)


@register_env("ComplexPegHole-v1", max_episode_steps=100)
class ComplexPegHoleEnv(PerturbedPegInsertionSideEnv):
    def __init__(self, *args, dataset: str | pd.DataFrame | None = None, dataset_size: int = 100_000,
                 dataset_seed: int = 0, tier: str | None = None, object_ids=None, **kwargs):
        table = dataset if isinstance(dataset, pd.DataFrame) else (
            pd.read_parquet(dataset) if dataset else build_table(dataset_size, dataset_seed))
        if object_ids is not None:
            table = table[table.object_id.isin(list(object_ids))]
        elif tier is not None:
            if tier not in TIERS:
                raise ValueError(f"unknown tier {tier!r}; choose one of {', '.join(TIERS)}")
            table = table[table.tier == tier]
        if table.empty:
            raise ValueError("no ComplexPeg-Hole object matches the chosen tier/object_ids")
        self.table = table.reset_index(drop=True)
        self.tier_rows = {t: np.flatnonzero(self.table.tier.to_numpy() == t) for t in TIERS}
        self.tier_shares = {t: len(rows) / len(self.table) for t, rows in self.tier_rows.items() if len(rows)}
        super().__init__(*args, **kwargs)

    def _load_scene(self, options: dict):
        from mani_skill.utils.scene_builder.table import TableSceneBuilder

        self.table_scene = TableSceneBuilder(self)
        self.table_scene.build()
        rows = np.arange(len(self.table))
        if options.get("tier") is not None:  # the curriculum's geometry bucket
            rows = self.tier_rows[options["tier"]]
            if len(rows) == 0:
                raise ValueError(f"this env's objects hold no {options['tier']!r} object; widen tier/object_ids")
        picks = [int(rows[rng.randint(len(rows))]) for rng in episode_rngs(self)]
        self.rows = [self.table.iloc[i] for i in picks]
        self.shapes = [geometry_of(row) for row in self.rows]
        pegs, boxes = [], []
        for i, (row, shape) in enumerate(zip(self.rows, self.shapes)):
            files = mesh_files(row)
            pegs.append(self._build_part(files["peg"], f"peg_{i}", i, "#EC7357", kinematic=False))
            boxes.append(self._build_part(files["block"], f"box_with_hole_{i}", i, "#FFD289", kinematic=True))
        self.peg = Actor.merge(pegs, "peg")
        self.box = Actor.merge(boxes, "box_with_hole")
        self.add_to_state_dict_registry(self.peg)
        self.add_to_state_dict_registry(self.box)

        half_lengths = torch.tensor([s.peg_half_length for s in self.shapes], dtype=torch.float32)
        sizes = torch.tensor([r["peg_half_size_mm"] / 1000 for r in self.rows], dtype=torch.float32)
        self.peg_half_sizes = torch.stack([half_lengths, sizes, sizes], dim=1).to(self.device)
        self.peg_head_offsets = Pose.create_from_pq(p=torch.nn.functional.pad(half_lengths[:, None], (0, 2)))
        # The axis can miss the section (an L's corner): success tests a point inside the peg's head.
        inner = torch.tensor([s.peg_section.representative_point().coords[0] for s in self.shapes],
                             dtype=torch.float32)
        self.peg_head_inner_offsets = Pose.create_from_pq(p=torch.cat([half_lengths[:, None], inner], dim=1))
        # The hole frame: at the opening's centre, turned by the roll so that an aligned peg enters.
        openings = torch.tensor([[0.0, *s.opening] for s in self.shapes], dtype=torch.float32)
        rolls = torch.tensor(np.array([quat_from_matrix(rotation_3x3("x", s.roll)) for s in self.shapes]))
        self.box_hole_offsets = Pose.create_from_pq(p=openings, q=rolls)
        self.box_hole_radii = torch.tensor(
            [s.hole.exterior.distance(s.hole.centroid) for s in self.shapes], dtype=torch.float32).to(self.device)
        # The hole section in the hole frame, for the success test.
        self.hole_paths = [PolygonPath(np.asarray(affinity.rotate(
            affinity.translate(s.hole, -s.opening[0], -s.opening[1]), -s.roll, origin=(0, 0),
            use_radians=True).exterior.coords)) for s in self.shapes]
        # For the curriculum (info) and, when configured, for the agent (observation).
        self.annotations = torch.tensor(np.stack([annotation_vector(r) for r in self.rows]), device=self.device)
        self.symmetry = torch.tensor([0.0 if r["hole_shape"] == "circle" else SYMMETRY[r["peg_shape"]]
                                      for r in self.rows], dtype=torch.float32)

    def _build_part(self, files, name: str, scene_idx: int, color: str, kinematic: bool):
        builder = self.scene.create_actor_builder()
        material = sapien.render.RenderMaterial(base_color=sapien_utils.hex2rgba(color), roughness=0.5, specular=0.5)
        # An env that never draws (state observations, no render mode) skips the visual meshes: on a
        # one-env scene they are rebuilt at every reset, and cost a third of it.
        draws = self.render_mode is not None or self.obs_mode not in ("state", "state_dict", "none")
        for path in files:
            builder.add_convex_collision_from_file(str(path))
            if draws:
                builder.add_visual_from_file(str(path), material=material)
        builder.initial_pose = sapien.Pose(p=[0, 1 if kinematic else 0, 0.1])
        builder.set_scene_idxs([scene_idx])
        actor = builder.build_kinematic(name) if kinematic else builder.build(name)
        self.remove_from_state_dict_registry(actor)
        return actor

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)  # the original's randomization of peg, box, robot
        with torch.device(self.device):
            pose = self.box.pose
            positions, quats = pose.p.clone(), pose.q.clone()
            for i in env_idx.tolist():
                row = self.rows[i]
                base = Pose.create_from_pq(q=quats[i:i + 1]).to_transformation_matrix()[0, :3, :3].cpu().numpy()
                rot = tilted(base, row)
                height = resting_height(rot, self.shapes[i].block_half_width)
                size = row["peg_half_size_mm"] / 1000
                positions[i, 2] = height + goal_clearance_lift(rot, height, self.shapes[i], size)
                quats[i] = torch.as_tensor(quat_from_matrix(rot), dtype=torch.float32)
            self.box.set_pose(Pose.create_from_pq(positions, quats))

    def has_peg_inserted(self):
        peg_in_hole = self._box_frames().hole_inv * self.peg.pose
        head_in_hole = (peg_in_hole * self.peg_head_offsets).p
        inner = (peg_in_hole * self.peg_head_inner_offsets).p.cpu().numpy()
        inside = torch.tensor([path.contains_point(p[1:]) for path, p in zip(self.hole_paths, inner)],
                              device=head_in_hole.device)
        return (head_in_hole[:, 0] >= -INSERTED_DEPTH) & inside, head_in_hole

    def evaluate(self):
        info = super().evaluate()
        info["object_id"] = torch.tensor([int(r["object_id"]) for r in self.rows], device=self.device)
        info["annotations"] = self.annotations
        return info

    def hole_half_depths(self) -> torch.Tensor:
        return torch.tensor([s.block_half_depth for s in self.shapes], dtype=torch.float32, device=self.device)

    def hole_clearances(self) -> np.ndarray:
        return np.array([float(r["clearance_mm"]) / 1000 for r in self.rows])

    def symmetry_periods(self) -> np.ndarray:
        return self.symmetry.cpu().numpy()

    def roll_error(self) -> torch.Tensor:
        """The peg's rotation about the hole axis away from the nearest aligned one (rad); 0 where the
        section has no symmetry period."""
        relative = (self._box_frames().goal_inv * self.peg.pose).to_transformation_matrix()[:, :3, :3]
        angle = torch.atan2(relative[:, 2, 1], relative[:, 1, 1])
        period = self.symmetry.to(angle.device)
        wrapped = torch.remainder(angle + period / 2, torch.where(period > 0, period, 1.0)) - period / 2
        return torch.where(period > 0, wrapped.abs(), torch.zeros_like(angle))

    def compute_dense_reward(self, obs, action: torch.Tensor, info: dict):
        # The original's stages (reach, grasp, align, insert) are already in the hole's frame;
        # alignment also asks for the right rotation about the axis, insertion requires it.
        reward = super().compute_dense_reward(obs, action, info)
        reward = reward + 1.0 * (1 - torch.tanh(4.0 * info["roll_error"])) * info["grasped"]  # from evaluate()
        reward[info["success"]] = 11
        return reward

    def compute_normalized_dense_reward(self, obs, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / 11
