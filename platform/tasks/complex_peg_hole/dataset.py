"""The ComplexPeg-Hole table: one row per object, eight annotated axes, three difficulty tiers.

Rows are drawn per tier with a scrambled Sobol sequence (near-uniform coverage of the tier's
box), deterministically for a seed. Meshes are not stored: ``geometry_of(row)`` rebuilds an
object exactly, and ``mesh_files(row)`` caches its convex pieces as OBJ files for PhysX.

Tiers (ranges per axis; angles in degrees, signs drawn at random where marked +-):

| axis                         | easy            | medium                 | hard                    |
| ---------------------------- | --------------- | ---------------------- | ----------------------- |
| hole pitch (inclination)     | +-[0, 5]        | +-[5, 15]              | +-[15, 30]              |
| hole roll (relative rotation)| +-[0, 10]       | +-[10, 30]             | +-[30, 60]              |
| hole yaw (heading)           | +-[0, 10]       | +-[10, 20]             | +-[20, 30]              |
| clearance tau (mm)           | [2, 3]          | [1, 2]                 | [0.5, 1]                |
| peg shape                    | circle, square, hexagon, octagon | + rectangle, pentagon, triangle | + cross, L |
| hole shape                   | = peg (eq. 1)   | = peg, 10% a containing circle/square/hexagon/octagon | = peg, 20% likewise |
| opening location u, v        | [-0.3, 0.3]     | [-0.6, 0.6]            | [-1, 1]                 |
| peg half length (mm)         | [85, 125] in every tier                                              |
| peg half size (mm)           | [15, 25] in every tier (circumradius; half width for cross, L, rectangle) |
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import qmc

from platform.tasks.complex_peg_hole import geometry
from platform.tiers import TIERS

SHAPES = {
    "easy": ("circle", "square", "hexagon", "octagon"),
    "medium": ("circle", "square", "hexagon", "octagon", "rectangle", "pentagon", "triangle"),
    "hard": ("circle", "square", "hexagon", "octagon", "rectangle", "pentagon", "triangle", "cross", "L"),
}
CONTAINING_HOLES = ("circle", "square", "hexagon", "octagon")  # other-family holes: convex, always fit
RANGES = {  # (low, high) per tier
    "pitch_deg": {"easy": (0, 5), "medium": (5, 15), "hard": (15, 30)},
    "roll_deg": {"easy": (0, 10), "medium": (10, 30), "hard": (30, 60)},
    "yaw_deg": {"easy": (0, 10), "medium": (10, 20), "hard": (20, 30)},
    "clearance_mm": {"easy": (2, 3), "medium": (1, 2), "hard": (0.5, 1)},
    "opening": {"easy": (-0.3, 0.3), "medium": (-0.6, 0.6), "hard": (-1, 1)},
}
MISMATCH_RATE = {"easy": 0.0, "medium": 0.1, "hard": 0.2}
PEG_HALF_LENGTH_MM = (85, 125)
PEG_HALF_SIZE_MM = (15, 25)
COLUMNS = ["object_id", "tier", "seed", "hole_roll_deg", "hole_pitch_deg", "hole_yaw_deg", "clearance_mm",
           "hole_shape", "opening_u", "opening_v", "peg_half_length_mm", "peg_shape", "peg_half_size_mm"]
CACHE_DIR = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cgthwm" / "complex_peg_hole"


def _scale(u: np.ndarray, low: float, high: float) -> np.ndarray:
    return low + (high - low) * u


def _signed(u_mag: np.ndarray, u_sign: np.ndarray, low: float, high: float) -> np.ndarray:
    return np.where(u_sign < 0.5, -1.0, 1.0) * _scale(u_mag, low, high)


def sample_tier(tier: str, n: int, seed: int) -> pd.DataFrame:
    """n rows of one tier: the first n points of a scrambled Sobol sequence in 14 dimensions."""
    sobol = qmc.Sobol(d=14, scramble=True, seed=np.random.default_rng([seed, TIERS.index(tier)]))
    u = sobol.random_base2(max(0, int(np.ceil(np.log2(max(n, 1))))))[:n]
    shapes = np.array(SHAPES[tier])
    peg_shape = shapes[np.minimum((u[:, 0] * len(shapes)).astype(int), len(shapes) - 1)]
    containing = np.array(CONTAINING_HOLES)
    other = containing[np.minimum((u[:, 2] * len(containing)).astype(int), len(containing) - 1)]
    hole_shape = np.where(u[:, 1] < MISMATCH_RATE[tier], other, peg_shape)
    r = {k: v[tier] for k, v in RANGES.items()}
    return pd.DataFrame({
        "tier": tier,
        "hole_roll_deg": _signed(u[:, 3], u[:, 4], *r["roll_deg"]),
        "hole_pitch_deg": _signed(u[:, 5], u[:, 6], *r["pitch_deg"]),
        "hole_yaw_deg": _signed(u[:, 7], u[:, 8], *r["yaw_deg"]),
        "clearance_mm": _scale(u[:, 9], *r["clearance_mm"]),
        "hole_shape": hole_shape,
        "opening_u": _scale(u[:, 10], *r["opening"]),
        "opening_v": _scale(u[:, 11], *r["opening"]),
        "peg_half_length_mm": _scale(u[:, 12], *PEG_HALF_LENGTH_MM),
        "peg_shape": peg_shape,
        "peg_half_size_mm": _scale(u[:, 13], *PEG_HALF_SIZE_MM),
    })


def build_table(n: int, seed: int = 0) -> pd.DataFrame:
    """n objects (split evenly over the tiers, the remainder to the first), deterministic for `seed`."""
    counts = [n // 3 + (1 if i < n % 3 else 0) for i in range(3)]
    table = pd.concat([sample_tier(t, c, seed) for t, c in zip(TIERS, counts) if c], ignore_index=True)
    table.insert(0, "object_id", np.arange(len(table)))
    table.insert(2, "seed", seed)
    return table[COLUMNS]


ANNOTATION_AXES = ["hole_roll_deg", "hole_pitch_deg", "hole_yaw_deg", "clearance_mm", "opening_u", "opening_v",
                   "peg_half_length_mm", "peg_half_size_mm"]


def annotation_vector(row) -> np.ndarray:
    """A row's annotations as numbers: the numeric axes, one-hot peg and hole families, the tier index."""
    families = geometry.FAMILIES
    peg, hole = np.zeros(len(families)), np.zeros(len(families))
    peg[families.index(row["peg_shape"])] = 1
    hole[families.index(row["hole_shape"])] = 1
    return np.concatenate([[float(row[a]) for a in ANNOTATION_AXES], peg, hole,
                           [TIERS.index(row["tier"])]]).astype(np.float32)


def geometry_of(row) -> geometry.PegHoleGeometry:
    same = row["hole_shape"] == row["peg_shape"]
    return geometry.build(row["peg_shape"], "same" if same else row["hole_shape"],
                          size=row["peg_half_size_mm"] / 1000, clearance=row["clearance_mm"] / 1000,
                          peg_half_length=row["peg_half_length_mm"] / 1000, roll=np.deg2rad(row["hole_roll_deg"]),
                          opening_u=row["opening_u"], opening_v=row["opening_v"])


def _row_key(row) -> str:
    text = ",".join(f"{row[c]:.9g}" if isinstance(row[c], float) else str(row[c]) for c in COLUMNS[3:])
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _write_obj(path: Path, vertices: np.ndarray) -> None:
    import trimesh

    trimesh.convex.convex_hull(vertices).export(path)


def mesh_files(row, cache_dir: Path = CACHE_DIR) -> dict[str, list[Path]]:
    """OBJ files of the peg's and the block's convex pieces, built once per object and cached."""
    folder = Path(cache_dir) / _row_key(row)
    if not (folder / "done").exists():
        # Built aside and renamed into place: parallel jobs drawing the same object never read a
        # half-written file; the first rename wins and the others drop their copy.
        folder.parent.mkdir(parents=True, exist_ok=True)
        building = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f"{folder.name}.building-"))
        shape = geometry_of(row)
        for kind, prisms in (("peg", shape.peg_prisms()), ("block", shape.block_prisms())):
            for i, vertices in enumerate(prisms):
                _write_obj(building / f"{kind}_{i:03d}.obj", vertices)
        (building / "done").write_text("ok\n")
        if folder.exists() and not (folder / "done").exists():
            shutil.rmtree(folder, ignore_errors=True)  # a partial folder left by a crash
        try:
            os.rename(building, folder)
        except OSError:
            shutil.rmtree(building, ignore_errors=True)
    return {kind: sorted(folder.glob(f"{kind}_*.obj")) for kind in ("peg", "block")}


def export_meshes(row, out_dir: Path, fmt: str = "obj") -> list[Path]:
    """One mesh per part (peg, block) for other simulators, the convex pieces concatenated."""
    import trimesh

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind, files in mesh_files(row).items():
        mesh = trimesh.util.concatenate([trimesh.load(f, force="mesh") for f in files])
        path = out_dir / f"{int(row['object_id']):06d}_{kind}.{fmt}"
        mesh.export(path)
        paths.append(path)
    return paths
