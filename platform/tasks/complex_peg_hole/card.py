"""The dataset card: coverage histograms per axis and tier, and a contact sheet of rendered objects.

    python -m platform.dataset card [--n 100000] [--per-tier 4]

Writes reports/dataset/coverage.png and contact_sheet.png (README.md there is written by hand).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from platform.tasks.complex_peg_hole.dataset import TIERS, build_table

AXES = [("hole_roll_deg", "hole roll (deg)"), ("hole_pitch_deg", "hole pitch (deg)"),
        ("hole_yaw_deg", "hole yaw (deg)"), ("clearance_mm", "clearance (mm)"), ("hole_shape", "hole shape"),
        ("opening_u", "opening u"), ("opening_v", "opening v"), ("peg_half_length_mm", "peg half length (mm)"),
        ("peg_shape", "peg shape")]
COLORS = {"easy": "#4C9F70", "medium": "#E0A000", "hard": "#C0392B"}
RENDER_AT = np.array([0.05, 0.25, 0.0])  # where each object is shown, in front of the camera
CAMERA_OFFSET = np.array([-0.42, -0.36, 0.30])
VIEW_YAW = float(np.arctan2(-CAMERA_OFFSET[1], -CAMERA_OFFSET[0]))  # the hole axis points away from the camera


def plot_coverage(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(13, 10))
    for ax, (column, label) in zip(axes.flat, AXES):
        if table[column].dtype == object:
            counts = table.groupby(["tier", column]).size().unstack(fill_value=0).reindex(TIERS)
            bottom = np.zeros(counts.shape[1])
            for tier in TIERS:
                ax.bar(counts.columns, counts.loc[tier], bottom=bottom, color=COLORS[tier], label=tier)
                bottom += counts.loc[tier].to_numpy()
            ax.tick_params(axis="x", rotation=45)
        else:
            bins = np.linspace(table[column].min(), table[column].max(), 61)
            for tier in TIERS:
                ax.hist(table.loc[table.tier == tier, column], bins=bins, color=COLORS[tier], alpha=0.7, label=tier)
        ax.set_title(label)
        ax.set_ylabel("objects")
    axes.flat[0].legend()
    fig.suptitle(f"ComplexPeg-Hole coverage: {len(table)} objects, {len(table) // 3} per tier (Sobol per tier)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_contact_sheet(table: pd.DataFrame, path: Path, per_tier: int) -> None:
    """Each object rendered by SAPIEN in the real task: the block at its tilt, the peg lined up
    with the hole just in front of its face, seen along the hole axis from above and behind."""
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mani_skill.utils import sapien_utils
    from mani_skill.utils.structs import Pose

    from platform.tasks.complex_peg_hole.env import quat_from_matrix, rotation_3x3, resting_height, tilted

    picks = pd.concat([table[table.tier == t].sample(per_tier, random_state=0) for t in TIERS])
    camera = sapien_utils.look_at(eye=RENDER_AT + CAMERA_OFFSET, target=RENDER_AT + [0, 0, 0.08])
    fig, axes = plt.subplots(len(TIERS), per_tier, figsize=(3.2 * per_tier, 3.4 * len(TIERS)))
    for ax, (_, row) in zip(axes.flat, picks.iterrows()):
        env = gym.make("ComplexPegHole-v1", dataset=pd.DataFrame([row]), obs_mode="state", render_mode="rgb_array",
                       sim_backend="physx_cpu", render_backend="cpu",
                       human_render_camera_configs=dict(pose=camera, width=320, height=320, fov=0.9))
        env.reset(seed=0)
        base = env.unwrapped
        # Turn the block so that its hole faces the camera, keeping the object's own pitch and yaw.
        rot = tilted(rotation_3x3("z", VIEW_YAW), row)
        position = RENDER_AT + [0, 0, resting_height(rot, base.shapes[0].block_half_width)]
        base.box.set_pose(Pose.create_from_pq(p=torch_tensor(position), q=torch_tensor(quat_from_matrix(rot))))
        depth = base.shapes[0].block_half_depth
        base.peg.set_pose(base.goal_pose * Pose.create_from_pq(p=torch_tensor([-(depth + 0.04), 0, 0])))
        image = env.render()[0].cpu().numpy()  # ManiSkill renders a batch of one, as a tensor
        ax.imshow(image)
        ax.set_title(f"#{row.object_id} {row.tier}: {row.peg_shape}"
                     + ("" if row.hole_shape == row.peg_shape else f" in {row.hole_shape}")
                     + f"\npitch {row.hole_pitch_deg:.0f}°, roll {row.hole_roll_deg:.0f}°, τ {row.clearance_mm:.1f} mm",
                     fontsize=8)
        ax.axis("off")
        env.close()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def torch_tensor(values):
    import torch

    return torch.tensor(np.asarray(values, dtype=np.float32))[None]


def write_card(out_dir: Path, n: int, per_tier: int, seed: int = 0) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    table = build_table(n, seed)
    paths = [out_dir / "coverage.png", out_dir / "contact_sheet.png"]
    plot_coverage(table, paths[0])
    render_contact_sheet(table, paths[1], per_tier)
    return paths
