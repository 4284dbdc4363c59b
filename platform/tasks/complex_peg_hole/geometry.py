"""Parametric peg-hole pairs: B = C \\ (P (+) tau), eq. (1) of the paper, in exact convex pieces.

Coordinates: the hole axis is x (the peg is inserted along +x); a cross-section lives in the
(y, z) face plane. A peg is the prism of its cross-section P over x in [-L, L]; a hole block is
the cuboid C = [-D, D] x [-W, W]^2 minus the prism of the hole section H over the full depth
(a through hole, as in PegInsertionSide-v1). By default H = P (+) tau, the Minkowski sum of P
with a disk of radius tau (round joins); another family's polygon may be the hole if it
contains P (+) tau (then the clearance is tau where it is tightest and larger elsewhere).

Every piece handed to PhysX is convex and exact: pegs split into convex polygons (non-convex
families into rectangles), the block's face region C \\ H into vertical slabs, each slab's part
a trapezoid, merged greedily while the union stays convex.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

CIRCLE_SIDES = 24           # a circle is this regular N-gon (flat faces for PhysX)
ARC_SEGMENTS = 8            # segments per quarter turn of a rounded (dilated) corner
FAMILIES = ("circle", "triangle", "square", "rectangle", "pentagon", "hexagon", "octagon", "cross", "L")
REGULAR_SIDES = {"circle": CIRCLE_SIDES, "triangle": 3, "square": 4, "pentagon": 5, "hexagon": 6, "octagon": 8}
RECTANGLE_ASPECT = 0.6      # short side / long side
ARM_FRACTION = 0.4          # cross and L: arm width / overall width


def _regular(sides: int, radius: float) -> Polygon:
    angles = np.pi / 2 + 2 * np.pi * np.arange(sides) / sides  # a vertex points up (+z)
    return Polygon(np.c_[radius * np.cos(angles), radius * np.sin(angles)])


def convex_parts(family: str, size: float) -> list[Polygon]:
    """The peg cross-section of `family` with characteristic half-size `size`, as disjoint convex parts.

    Regular families: circumradius `size`. Rectangle: half-sides size x 0.6 size. Cross and L:
    overall half-width `size`, arms 0.4 of the width.
    """
    if family in REGULAR_SIDES:
        return [_regular(REGULAR_SIDES[family], size)]
    if family == "rectangle":
        return [box(-size, -RECTANGLE_ASPECT * size, size, RECTANGLE_ASPECT * size)]
    arm = ARM_FRACTION * size  # half arm width for the cross
    if family == "cross":
        return [box(-size, -arm, size, arm), box(-arm, arm, arm, size), box(-arm, -size, arm, -arm)]
    if family == "L":
        width = 2 * ARM_FRACTION * size
        return [box(-size, -size, size, -size + width), box(-size, -size + width, -size + width, size)]
    raise ValueError(f"unknown shape family {family!r}; choose one of {', '.join(FAMILIES)}")


def cross_section(family: str, size: float) -> Polygon:
    return unary_union(convex_parts(family, size))


def dilate(section: Polygon, tau: float) -> Polygon:
    """P (+) disk(tau), never smaller than the true sum, at most 1.1 % of tau larger.

    shapely approximates round joins by chords, which cut inside the true arc by
    tau * (1 - cos(half step)); buffering by tau / cos(half step) puts the chords outside it.
    GEOS rounds a corner's segment count, so a step can reach 1.5 quarter-turn quanta.
    """
    half_step = 1.5 * (math.pi / 2 / ARC_SEGMENTS) / 2
    return section.buffer(tau / math.cos(half_step), quad_segs=ARC_SEGMENTS, join_style="round")


def fitted_hole(hole_family: str, peg_section: Polygon, tau: float) -> Polygon:
    """The hole of `hole_family`: P (+) tau itself, or the smallest scaled polygon of that family
    (centred, unrotated) that contains P (+) tau."""
    needed = dilate(peg_section, tau)
    if hole_family == "same":
        return needed
    shape = cross_section(hole_family, 1.0)
    low, high = 0.0, 1.0
    while not affinity.scale(shape, high, high, origin=(0, 0)).contains(needed):
        high *= 2
    for _ in range(50):  # bisection to ~1e-15 relative
        mid = 0.5 * (low + high)
        low, high = (low, mid) if affinity.scale(shape, mid, mid, origin=(0, 0)).contains(needed) else (mid, high)
    return affinity.scale(shape, high, high, origin=(0, 0))


MIN_PIECE_AREA = 1e-10      # m^2: slivers below this (from vertices meeting at slab edges) are dropped


def _polygons(geometry) -> list[Polygon]:
    if isinstance(geometry, Polygon):
        parts = [geometry]
    else:
        parts = [g for g in getattr(geometry, "geoms", []) if isinstance(g, Polygon)]
    return [g for g in parts if g.area > MIN_PIECE_AREA]


def is_convex(polygon: Polygon, rel_tol: float = 1e-8) -> bool:
    return polygon.convex_hull.area - polygon.area <= rel_tol * polygon.area + 1e-15  # m^2: float noise


def face_pieces(half_width: float, hole: Polygon, merge: bool = True) -> list[Polygon]:
    """Exact convex decomposition of the square face [-W, W]^2 minus the hole polygon.

    Vertical lines through every hole vertex cut the face into slabs with no vertex inside, so
    each slab's part of the face is bounded by two verticals and two straight segments: convex.
    """
    face = box(-half_width, -half_width, half_width, half_width)
    xs = sorted({-half_width, half_width, *(round(x, 12) for x, _ in hole.exterior.coords)})
    slabs = []
    for left, right in zip(xs[:-1], xs[1:]):
        if right - left < 1e-12:
            continue
        parts = []
        for part in _polygons(box(left, -half_width, right, half_width).intersection(face).difference(hole)):
            parts += [part] if is_convex(part) else _split_pinched(part, left, right)
        slabs.append(parts)
    pieces = _merge_convex(slabs) if merge else [p for parts in slabs for p in parts]
    # Drop the near-duplicate vertices that slab cuts leave (they upset convex-hull cooking).
    return [p.simplify(1e-10) for p in pieces]


def _split_pinched(part: Polygon, left: float, right: float) -> list[Polygon]:
    """A slab part that wraps around a hole vertex lying on the slab's edge (the regions above and
    below the hole then touch there). Horizontal cuts through its vertices leave convex bands."""
    zs = sorted({round(z, 12) for _, z in part.exterior.coords})
    bands = []
    for low, high in zip(zs[:-1], zs[1:]):
        bands += _polygons(part.intersection(box(left, low, right, high)))
    return bands


def _merge_convex(slabs: list[list[Polygon]]) -> list[Polygon]:
    """Sweeps left to right, growing each piece into the next slab while the union stays convex
    (fewer PhysX shapes); a piece that cannot grow is closed."""
    closed, growing = [], []
    for parts in slabs:
        grown = []
        for part in parts:
            for k, piece in enumerate(growing):
                if piece is None or piece.intersection(part).length < 1e-9:
                    continue  # not sharing an edge on the slab line
                union = piece.union(part)
                if isinstance(union, Polygon) and is_convex(union):
                    growing[k] = None
                    part = Polygon(union.convex_hull.exterior.coords)  # drop collinear vertices
                break
            grown.append(part)
        closed += [p for p in growing if p is not None]
        growing = grown
    return closed + growing


def prism(section: Polygon, half_depth: float) -> np.ndarray:
    """Vertices (2n, 3) of a convex 2-D piece extruded over x in [-half_depth, half_depth]."""
    yz = np.asarray(section.exterior.coords[:-1])
    return np.concatenate([np.c_[np.full(len(yz), -half_depth), yz], np.c_[np.full(len(yz), half_depth), yz]])


@dataclass
class PegHoleGeometry:
    """One dataset object, in its own frames (peg: centre at 0; block: hole centre at (0, u, v))."""

    peg_parts: list[Polygon]     # convex parts of P, in the peg's (y, z)
    hole: Polygon                # H, in the face's (y, z), at the opening offset and roll
    block_parts: list[Polygon]   # convex parts of the face minus H
    peg_half_length: float
    block_half_depth: float
    block_half_width: float
    opening: tuple[float, float]
    roll: float                  # rad: the hole section's rotation about the hole axis

    @property
    def peg_section(self) -> Polygon:
        return unary_union(self.peg_parts)

    def peg_prisms(self) -> list[np.ndarray]:
        return [prism(p, self.peg_half_length) for p in self.peg_parts]

    def block_prisms(self) -> list[np.ndarray]:
        return [prism(p, self.block_half_depth) for p in self.block_parts]


def build(peg_family: str, hole_family: str, size: float, clearance: float, peg_half_length: float,
          roll: float, opening_u: float, opening_v: float) -> PegHoleGeometry:
    """A peg-hole pair. `opening_u/v` in [-1, 1] place the hole on the face within the room left
    by a wall margin; `roll` (rad) rotates the hole's section about the hole axis, so the peg must
    turn by `roll` to enter. Raises ValueError if the hole does not fit the face."""
    peg_parts = convex_parts(peg_family, size)
    hole = fitted_hole(hole_family, unary_union(peg_parts), clearance)
    hole = affinity.rotate(hole, roll, origin=(0, 0), use_radians=True)
    half_width = peg_half_length  # as PegInsertionSide-v1: the face's half-size is the peg's half length
    margin = 0.2 * size + 0.004   # wall left on the thinnest side
    minx, miny, maxx, maxy = hole.bounds
    room_u, room_v = half_width - margin - max(-minx, maxx), half_width - margin - max(-miny, maxy)
    if room_u < 0 or room_v < 0:
        raise ValueError("the hole does not fit the block's face")
    opening = (opening_u * room_u, opening_v * room_v)
    hole = affinity.translate(hole, *opening)
    return PegHoleGeometry(peg_parts=peg_parts, hole=hole, block_parts=face_pieces(half_width, hole),
                           peg_half_length=peg_half_length, block_half_depth=peg_half_length,
                           block_half_width=half_width, opening=opening, roll=roll)
