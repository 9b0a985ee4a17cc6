"""The built-in object set: procedurally generated, textureless, T-LESS-like parts.

Each part is a constructive-solid-geometry recipe (manifold3d booleans, so the result
is watertight with consistent normals) and an exact symmetry annotation in the BOP
convention: every listed transform x -> R x + t maps the surface onto itself, and no
other rigid transform does (checked numerically in tests/datagen/test_builtin_objects.py).
All parts are centred on their bounding box, in mm, and deterministic.

Circles use a multiple of 24 segments with a vertex at angle 0, so their polygons
keep the 2-, 4- and 6-fold symmetries of the parts they belong to exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import manifold3d as m3
import numpy as np

from evaluation.geometry.transforms import axis_angle_to_matrix

Manifold = m3.Manifold
CrossSection = m3.CrossSection

SEG = 72  # circle segments (a multiple of 24)


@dataclass(frozen=True)
class Part:
    """A built-in part: id, name, kind, its solid (mm, bbox-centred) and symmetries.

    Attributes:
        obj_id: object id, from 1.
        name: short name (``hex_nut``).
        description: one-line description.
        solid: the solid, mm, centred on its bounding box.
        symmetries_discrete: (n, 4, 4) non-identity symmetry transforms (t in mm).
        continuous_axes: axes (3,) of continuous rotational symmetry through the origin.
    """

    obj_id: int
    name: str
    description: str
    solid: Manifold
    symmetries_discrete: np.ndarray
    continuous_axes: tuple[tuple[float, float, float], ...] = ()


def _rot(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.array(axis, float), np.array([np.deg2rad(deg)]))[0]
    return np.round(T, 15) + 0.0  # exact zeros/ones where the math gives them


def cyclic(n: int, axis: tuple[float, float, float] = (0, 0, 1)) -> np.ndarray:
    """The non-identity rotations of the cyclic group C_n.

    Args:
        n: the order of the group.
        axis: (3,) rotation axis (any length).

    Returns:
        (n - 1, 4, 4) homogeneous transforms (rotations by k * 360 / n deg, k = 1..n-1).
    """
    return np.array([_rot(axis, 360.0 * k / n) for k in range(1, n)]).reshape(-1, 4, 4)


def dihedral(n: int) -> np.ndarray:
    """The 2n-1 non-identity rotations of D_n, as (2n - 1, 4, 4) homogeneous transforms:
    C_n about z and n half-turns about horizontal axes at angles k*180/n from x."""
    flips = [_rot((np.cos(np.pi * k / n), np.sin(np.pi * k / n), 0.0), 180.0) for k in range(n)]
    return np.concatenate([cyclic(n), np.array(flips)]).reshape(-1, 4, 4)


def _box(sx: float, sy: float, sz: float, at: tuple[float, float, float] = (0, 0, 0)) -> Manifold:
    return Manifold.cube([sx, sy, sz], True).translate(list(at))


def _cyl(r: float, h: float, at: tuple[float, float, float] = (0, 0, 0), axis: str = "z",
         seg: int = SEG) -> Manifold:
    """Cylinder of radius r, height h, centred at ``at``, along ``axis``."""
    c = Manifold.cylinder(h, r, r, seg, True)
    if axis == "x":
        c = c.rotate([0, 90, 0])
    elif axis == "y":
        c = c.rotate([90, 0, 0])
    return c.translate(list(at))


def _revolve(profile: list[tuple[float, float]], seg: int = SEG) -> Manifold:
    """Solid of revolution about z of a closed (r, z) profile."""
    return Manifold.revolve(CrossSection([profile]), seg)


# --- continuous rotational symmetry about z (none is symmetric top to bottom) -------

def _cap() -> Manifold:
    return _revolve([(0, 0), (30, 0), (30, 36), (33, 36), (33, 42), (26, 42), (26, 5), (0, 5)])


def _stepped_plug() -> Manifold:
    return _revolve([(0, 0), (22, 0), (22, 25), (15, 25), (15, 58), (12, 58), (12, 63),
                     (15, 63), (15, 84), (11, 88), (0, 88)])


def _knob() -> Manifold:
    return _revolve([(0, 0), (36, 0), (36, 14), (20, 38), (10, 38), (10, 56), (0, 56)])


def _flanged_bushing() -> Manifold:
    return _revolve([(12, 0), (46, 0), (46, 9), (23, 9), (23, 52), (12, 52)])


# --- discrete symmetries only ---------------------------------------------------------

def _hex_nut() -> Manifold:  # C6 about z: the washer face on top rules out flips
    hexagon = CrossSection.circle(32, 6).extrude(22).translate([0, 0, -11])
    washer = _cyl(28, 3, (0, 0, 12.5))
    return (hexagon + washer) - _cyl(14, 40)


def _square_socket() -> Manifold:  # C4 about z: boss on top only
    base = _box(72, 72, 18)
    boss = _cyl(20, 16, (0, 0, 17))
    holes = [_cyl(4.5, 30, (sx * 26, sy * 26, 0)) for sx in (-1, 1) for sy in (-1, 1)]
    body = base + boss - _cyl(9, 60)
    for h in holes:
        body = body - h
    return body


def _connector_housing() -> Manifold:  # C2 about z: pockets open on top only
    body = _box(84, 40, 30)
    for x in (-21, 21):
        body = body - _box(22, 14, 20, (x, 0, 6))
    return body - _box(8, 44, 6, (0, 0, -12.5))  # a cross groove under the bottom, through y


def _spacer_block() -> Manifold:  # D2: half-turns about x, y and z
    body = _box(96, 52, 30)
    body = body - _box(34, 10, 40)  # slot through z
    body = body - _cyl(7, 60, axis="y")  # hole through y
    for x in (-38, 38):
        body = body - _cyl(5, 40, (x, 0, 0))
    return body


def _square_washer() -> Manifold:  # D4: 4-fold about z and 4 half-turns in the plate
    plate = _box(66, 66, 12)
    return plate - _cyl(16, 30)


# --- asymmetric -------------------------------------------------------------------------

def _l_bracket() -> Manifold:
    base = _box(86, 42, 9, (0, 0, -22))
    wall = _box(9, 42, 54, (-38.5, 0, 0.5))
    body = base + wall
    body = body - _cyl(5, 30, (12, 8, -22))
    body = body - _box(20, 9, 20, (-38.5, -6, 12))  # slot in the wall
    body = body + _box(30, 6, 12, (-19, 18, -11.5))  # a gusset on one side
    return body


def _keyed_shaft() -> Manifold:
    shaft = _cyl(16, 96, axis="z")
    shaft = shaft - _box(40, 40, 30, (0, 30, 30))  # a flat on +y near the top
    shaft = shaft - _box(6, 8, 36, (14, 0, -22))  # key slot on +x near the bottom
    shaft = shaft - _cyl(4, 40, (0, 0, -38), axis="y")  # cross hole
    return shaft


def _sensor_housing() -> Manifold:
    body = _box(64, 46, 34)
    body = body + _cyl(11, 14, (14, -6, 24))  # offset boss on top
    body = body - _cyl(5, 30, (-32, 8, -4), axis="x")  # cable hole in one side
    body = body - _box(20, 20, 50, (32, 23, 0))  # corner cut
    return body - _cyl(3, 40, (-20, -14, 0))


def _pin_connector() -> Manifold:
    body = _box(52, 32, 26)
    for x in (-14, -2, 12):  # uneven pin pitch
        body = body + _cyl(2.5, 24, (x, -26, 0), axis="y")
    body = body + _box(14, 20, 6, (-8, 4, 16))  # latch on top, off centre
    return body - _box(10, 36, 8, (18, 0, -11))  # keying groove under one end


_RECIPES: list[tuple[str, str, Callable[[], Manifold], np.ndarray, tuple]] = [
    ("cap", "cup-shaped cap with a rim (continuous, z)", _cap, np.zeros((0, 4, 4)), ((0, 0, 1),)),
    ("stepped_plug", "stepped plug with a groove (continuous, z)", _stepped_plug, np.zeros((0, 4, 4)),
     ((0, 0, 1),)),
    ("knob", "conical knob on a stem (continuous, z)", _knob, np.zeros((0, 4, 4)), ((0, 0, 1),)),
    ("flanged_bushing", "flanged bushing (continuous, z)", _flanged_bushing, np.zeros((0, 4, 4)),
     ((0, 0, 1),)),
    ("hex_nut", "hex nut with a washer face (6-fold, z)", _hex_nut, cyclic(6), ()),
    ("square_socket", "square socket with a boss and four holes (4-fold, z)", _square_socket,
     cyclic(4), ()),
    ("connector_housing", "two-pocket connector housing (2-fold, z)", _connector_housing, cyclic(2), ()),
    ("spacer_block", "slotted spacer block (2-fold about x, y, z)", _spacer_block, dihedral(2), ()),
    ("square_washer", "square washer (4-fold about z, 2-fold about 4 in-plane axes)", _square_washer,
     dihedral(4), ()),
    ("l_bracket", "L-bracket with hole, slot and gusset (asymmetric)", _l_bracket, np.zeros((0, 4, 4)), ()),
    ("keyed_shaft", "shaft with a flat, a key slot and a cross hole (asymmetric)", _keyed_shaft,
     np.zeros((0, 4, 4)), ()),
    ("sensor_housing", "sensor housing with boss, cable hole and cut corner (asymmetric)", _sensor_housing,
     np.zeros((0, 4, 4)), ()),
    ("pin_connector", "three-pin connector with a latch and a keying groove (asymmetric)", _pin_connector,
     np.zeros((0, 4, 4)), ()),
]


def builtin_parts() -> list[Part]:
    """The built-in parts, ids 1..N, each centred on its bounding box.

    Raises:
        RuntimeError: a recipe gives an invalid or empty solid, or its bounding-box centre
            is off its symmetry axes.
    """
    parts = []
    for i, (name, desc, make, disc, axes) in enumerate(_RECIPES, start=1):
        solid = make()
        if solid.status() != m3.Error.NoError or solid.is_empty():
            raise RuntimeError(f"built-in part {name}: invalid solid ({solid.status()})")
        bb = np.array(solid.bounding_box()).reshape(2, 3)
        centre = bb.mean(axis=0)
        if len(disc) or axes:
            # symmetry elements pass through the origin by construction; only a shift
            # along a single symmetry axis z keeps them valid
            allowed = np.array([0.0, 0.0, 1.0]) if (axes or _only_z(disc)) else np.zeros(3)
            if np.abs(centre * (1 - allowed)).max() > 1e-9:
                raise RuntimeError(f"built-in part {name}: bbox centre {centre} is off its symmetry axes")
        solid = solid.translate([-c for c in centre])
        parts.append(Part(obj_id=i, name=name, description=desc, solid=solid,
                          symmetries_discrete=disc, continuous_axes=axes))
    return parts


def _only_z(disc: np.ndarray) -> bool:
    """True when every transform is a rotation about z (so a z shift commutes)."""
    return bool(np.all(np.abs(disc[:, 2, :3] - [0, 0, 1]) < 1e-12))


def mesh_arrays(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (n, 3) float64 mm, faces (m, 3) int64) of a part's solid."""
    m = part.solid.to_mesh64()
    return np.asarray(m.vert_properties, np.float64)[:, :3].copy(), np.asarray(m.tri_verts, np.int64).copy()


@dataclass(frozen=True)
class PartMeta:
    """Id, name and description of a part, without building its solid."""

    obj_id: int
    name: str
    description: str


def builtin_parts_meta() -> list[PartMeta]:
    """Ids, names and descriptions of the built-in parts (cheap)."""
    return [PartMeta(i, name, desc) for i, (name, desc, *_rest) in enumerate(_RECIPES, start=1)]
