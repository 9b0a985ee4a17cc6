"""Symmetry-aware pose errors and the jitter (spread over frames) of world-frame poses.

Rotations are compared only where the form constrains them: the full rotation for
``pose``, the closest symmetric equivalent for ``snap``, the axis direction for
``axis`` (either sign when ``flip``), nothing for ``point``. Translations are those of
the form's centre (a model point on the symmetry axis), mm; angles in degrees.
"""

from __future__ import annotations

import numpy as np

from evaluation.geometry.transforms import rotation_angle

from .forms import ObjectForm
from .types import orthonormalize


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Rotation angles (rad) between (..., 3, 3) rotations."""
    return rotation_angle(Ra @ np.swapaxes(Rb, -1, -2))


def _axis_angle(a: np.ndarray, b: np.ndarray, flip: bool) -> np.ndarray:
    d = np.einsum("...i,...i->...", a, b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.arccos(np.clip(np.abs(d) if flip else d, -1.0, 1.0))


def pose_errors(form: ObjectForm, R_e: np.ndarray, t_e: np.ndarray, R_g: np.ndarray, t_g: np.ndarray
                ) -> tuple[float, float | None]:
    """Errors of an estimate against ground truth under an object's factor form.

    Args:
        form: the object's factor form (which rotation axes are constrained).
        R_e, t_e: estimated pose, (3, 3) and (3,) mm, model to any common frame.
        R_g, t_g: GT pose, (3, 3) and (3,) mm, model to the same frame.

    Returns:
        (centre translation error mm, rotation error deg, or None for ``point``).
    """
    te = float(np.linalg.norm((R_e @ form.centre + t_e) - (R_g @ form.centre + t_g)))
    if form.kind == "point":
        return te, None
    if form.kind == "axis":
        return te, float(np.rad2deg(_axis_angle(R_e @ form.axis, R_g @ form.axis, form.flip)))
    if form.kind == "snap":
        return te, float(np.rad2deg(_angle(R_e[None], R_g @ form.sym_R).min()))
    return te, float(np.rad2deg(_angle(R_e, R_g)))


def spread(form: ObjectForm, R: np.ndarray, t: np.ndarray) -> tuple[float, float | None]:
    """Jitter of n world poses of one object.

    Args:
        form: the object's factor form.
        R: (n, 3, 3) world rotations.
        t: (n, 3) world translations, mm.

    Returns:
        (RMS distance of the centres from their mean mm, RMS rotation angle from the mean
        rotation over the constrained axes deg, or None for ``point``).
    """
    R = np.asarray(R, float).reshape(-1, 3, 3)
    c = np.einsum("nij,j->ni", R, form.centre) + np.asarray(t, float).reshape(-1, 3)
    dt = float(np.sqrt(np.mean(np.sum((c - c.mean(axis=0)) ** 2, axis=1))))
    if form.kind == "point":
        return dt, None
    if form.kind == "axis":
        a = R @ form.axis
        if form.flip:
            a = a * np.where(a @ a[0] < 0, -1.0, 1.0)[:, None]
        m = a.sum(axis=0)
        ang = _axis_angle(a, np.broadcast_to(m, a.shape), False)
    else:
        if form.kind == "snap":  # each rotation as its equivalent closest to the first
            Rs = R[:, None] @ form.sym_R[None]  # (n, m, 3, 3)
            k = np.argmin(_angle(Rs, R[0][None, None]), axis=1)
            R = Rs[np.arange(len(R)), k]
        ang = _angle(R, orthonormalize(R.sum(axis=0))[None])  # chordal L2 mean
    return dt, float(np.rad2deg(np.sqrt(np.mean(ang**2))))
