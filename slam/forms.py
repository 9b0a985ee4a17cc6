"""Which object pose factor an object gets, from its symmetries (models_info.json).

Forms (``ObjectForm.kind``):

- ``pose``: no symmetry; one SE(3) landmark O_k and one SE(3) factor per estimate.
- ``axis``: the paper's two-point form for objects symmetric about one axis: point
  landmarks O_kc (the centre, a model point on the axis) and O_ka (``unit`` mm along
  the axis); the rotation about the axis stays unconstrained. Used for a continuous
  symmetry (its axis) and for a discrete symmetry group whose rotations all share one
  axis (cyclic C_n, e.g. a hex nut) when ``discrete="axis"`` (default). ``flip`` is set
  when another symmetry turns the axis over (a cylinder with equal ends): the axis
  point of an estimate is then taken on the side closest to the landmark's axis.
- ``snap``: discrete symmetry groups with several axes (dihedral, e.g. a square washer),
  and cyclic groups when ``discrete="snap"``: an SE(3) landmark; each estimate is first
  replaced by its symmetric equivalent T S (S in the group, identity included) closest
  to the landmark, which resolves the ambiguity without freeing any rotation.
- ``point``: several continuous axes (a sphere): the centre only.

All vectors are in the model frame, lengths in mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from evaluation.bop import ModelInfo
from evaluation.geometry.symmetry import symmetry_transforms
from evaluation.geometry.transforms import rotation_angle

_PAR = 1e-6  # |cross| below which two unit axes are parallel


@dataclass(frozen=True)
class ObjectForm:
    """Factor form of one object (see the module docstring).

    kind: pose | axis | snap | point. diameter: mm. axis: (3,) unit symmetry axis
    (axis/point kinds; z for the others). centre: (3,) mm, model point used as the
    object's centre (on the axis for axis/point kinds; the bbox centre otherwise).
    unit: mm from O_kc to O_ka. flip: axis sign ambiguous. sym_R (n, 3, 3), sym_t (n, 3):
    the discrete symmetries, identity first. order: n of a cyclic C_n axis form (0 for a
    continuous axis). source: why this form was chosen.
    """

    kind: str
    diameter: float
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    unit: float = 0.0
    flip: bool = False
    sym_R: np.ndarray = field(default_factory=lambda: np.eye(3)[None])
    sym_t: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    order: int = 0
    source: str = "no symmetry"

    @property
    def points(self) -> np.ndarray:
        """(2, 3) mm: model points of O_kc and O_ka."""
        return np.stack([self.centre, self.centre + self.unit * self.axis])


def _rot_axis(R: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit rotation axis and angle (rad) of a rotation matrix."""
    rv = Rotation.from_matrix(R).as_rotvec()
    ang = float(np.linalg.norm(rv))
    if ang < 1e-9:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return rv / ang, ang


def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    return float(np.linalg.norm(np.cross(a, b))) < _PAR


def _axis_point(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A fixed point of x -> R x + t (a point on the rotation axis), least squares."""
    return np.linalg.lstsq(np.eye(3) - R, t, rcond=None)[0]


def _project_on_line(p: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return origin + float(np.dot(p - origin, axis)) * axis


def object_form(info: ModelInfo, discrete: str = "axis", axis_point: float = 0.5) -> ObjectForm:
    """The factor form of an object from its symmetries.

    Args:
        info: the object's models_info entry.
        discrete: ``axis`` or ``snap``, the form of cyclic discrete symmetries.
        axis_point: O_ka lies ``axis_point * diameter`` mm from O_kc.
    """
    bbox_c = info.min + 0.5 * info.size
    sym_R, sym_t = symmetry_transforms(replace(info, symmetries_continuous=()))  # identity + discrete
    unit = axis_point * info.diameter
    common = {"diameter": info.diameter, "sym_R": sym_R, "sym_t": sym_t}
    if info.symmetries_continuous:
        axes = [s.axis / np.linalg.norm(s.axis) for s in info.symmetries_continuous]
        a, origin = axes[0], info.symmetries_continuous[0].offset
        centre = _project_on_line(bbox_c, origin, a)
        if any(not _parallel(a, b) for b in axes[1:]):
            return ObjectForm("point", axis=a, centre=centre, source="several continuous axes", **common)
        flip = False
        for R in sym_R[1:]:
            d = R @ a
            if np.dot(d, a) < -1 + _PAR:
                flip = True
            elif not _parallel(d, a):  # a discrete symmetry moves the axis elsewhere: only the centre is fixed
                return ObjectForm("point", axis=a, centre=centre,
                                  source="continuous + discrete about another axis", **common)
        return ObjectForm("axis", axis=a, centre=centre, unit=unit, flip=flip,
                          source="continuous" + (" + flip" if flip else ""), **common)
    if len(sym_R) == 1:
        return ObjectForm("pose", centre=bbox_c, **common)
    rots = [_rot_axis(R) for R in sym_R[1:]]
    a = rots[0][0]
    if all(_parallel(a, b) for b, _ in rots) and discrete == "axis":
        a = a if a[np.argmax(np.abs(a))] > 0 else -a  # a deterministic sign
        centre = _project_on_line(bbox_c, _axis_point(sym_R[1], sym_t[1]), a)
        order = round(2 * np.pi / min(ang for _, ang in rots))
        return ObjectForm("axis", axis=a, centre=centre, unit=unit, order=order, source=f"discrete {order}-fold",
                          **common)
    return ObjectForm("snap", centre=bbox_c, source=f"discrete ({len(sym_R)} poses)", **common)


def form_from_uncertainty(info: ModelInfo, valid_axes: np.ndarray, fraction: float = 0.5,
                          axis_point: float = 0.5) -> ObjectForm | None:
    """The axis form about model axis e_i when at least ``fraction`` of an object's
    estimates have exactly one valid primitive axis, most often i.

    Args:
        valid_axes: (n, 3) bool, the valid axes of the object's estimates.

    Returns:
        The form (centre = bbox centre), or None when the pattern does not apply.
    """
    v = np.asarray(valid_axes, bool).reshape(-1, 3)
    single = v[v.sum(axis=1) == 1]
    if len(v) == 0 or len(single) < fraction * len(v):
        return None
    i = int(np.bincount(np.argmax(single, axis=1), minlength=3).argmax())
    a = np.eye(3)[i]
    return ObjectForm("axis", diameter=info.diameter, axis=a, centre=info.min + 0.5 * info.size,
                      unit=axis_point * info.diameter, source=f"uncertainty (only {'xyz'[i]} valid)")


def snap_rotation(form: ObjectForm, R: np.ndarray, t: np.ndarray, R_ref: np.ndarray, t_ref: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The symmetric equivalent (R S_R, R S_t + t) of a pose closest to a reference.

    Distance: rotation angle (rad) + centre distance / (diameter / 2).

    Args:
        form: a ``snap`` form (its symmetries S_R, S_t, centre and diameter).
        R, t: the pose, (3, 3) and (3,) mm, model to any common frame.
        R_ref, t_ref: the reference pose in the same frame.

    Returns:
        The snapped (R (3, 3), t (3,) mm).
    """
    Rs = R @ form.sym_R  # (n, 3, 3)
    ts = form.sym_t @ R.T + t  # (n, 3)
    ang = rotation_angle(R_ref.T @ Rs)
    dc = np.linalg.norm((Rs @ form.centre + ts) - (R_ref @ form.centre + t_ref), axis=1)
    i = int(np.argmin(ang + dc / (0.5 * form.diameter)))
    return Rs[i], ts[i]
