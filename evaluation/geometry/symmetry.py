"""Symmetry transforms of an object model, discretized as bop_toolkit does.

BOP (``misc.get_symmetry_transformations``): the discrete set is the identity followed
by ``symmetries_discrete``; each continuous symmetry {axis, offset} becomes
n = ceil(pi / max_sym_disc_step) rotations R_i by i * 2 pi / n (i = 0..n-1) about the
normalized axis with t_i = -R_i offset + offset, so the vertex furthest from the axis
travels at most max_sym_disc_step x diameter between neighbours. The result combines
every discrete transform (outer loop) with every continuous one (inner loop):
R = R_c R_d, t = R_c t_d + t_c.
"""

from __future__ import annotations

import math

import numpy as np

from evaluation.bop.models import ModelInfo

from .transforms import axis_angle_to_matrix, rotation_angle

#: BOP's default for the BOP19 errors (MSSD, MSPD).
MAX_SYM_DISC_STEP = 0.01


def symmetry_transforms(info: ModelInfo, max_sym_disc_step: float = MAX_SYM_DISC_STEP
                        ) -> tuple[np.ndarray, np.ndarray]:
    """All symmetry transforms of a model, identity first.

    Args:
        info: the model's info (its discrete and continuous symmetries).
        max_sym_disc_step: the largest step (rad) with which continuous symmetries are
            discretized (BOP's default 0.01).

    Returns:
        R (n, 3, 3) and t (n, 3) in mm; x -> R x + t maps the model onto itself.
    """
    Rd = np.concatenate([np.eye(3)[None], info.symmetries_discrete[:, :3, :3]])
    td = np.concatenate([np.zeros((1, 3)), info.symmetries_discrete[:, :3, 3]])
    if not info.symmetries_continuous:
        return Rd, td
    steps = int(math.ceil(math.pi / max_sym_disc_step))
    angles = np.arange(steps) * (2.0 * math.pi / steps)
    Rc_all, tc_all = [], []
    for sym in info.symmetries_continuous:
        Rc = axis_angle_to_matrix(sym.axis, angles)
        Rc_all.append(Rc)
        tc_all.append(-Rc @ sym.offset + sym.offset)
    Rc = np.concatenate(Rc_all)
    tc = np.concatenate(tc_all)
    R = np.einsum("cij,djk->dcik", Rc, Rd).reshape(-1, 3, 3)
    t = (np.einsum("cij,dj->dci", Rc, td) + tc[None]).reshape(-1, 3)
    return R, t


def symmetry_class(info: ModelInfo) -> str:
    """A short description of a model's symmetries.

    Args:
        info: the model's info.

    Returns:
        ``none``, ``continuous``, ``continuous + discrete (M poses)``, or
        ``discrete N-fold (M poses)`` where N is the highest rotation order about any axis
        and M the number of symmetric poses (the group order, identity included).
    """
    n_disc = len(info.symmetries_discrete)
    if info.symmetries_continuous:
        return "continuous" + (f" + discrete ({n_disc + 1} poses)" if n_disc else "")
    if not n_disc:
        return "none"
    ang = rotation_angle(info.symmetries_discrete[:, :3, :3])
    ang = ang[ang > 1e-6]
    fold = int(round(2.0 * math.pi / ang.min())) if len(ang) else 1
    return f"discrete {fold}-fold ({n_disc + 1} poses)"


def canonical_rotations(R: np.ndarray, sym_R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """The representative of each pose's symmetry class that is closest to facing the camera.

    Of the equivalent rotations R S_k (S_k the rotations of :func:`symmetry_transforms`,
    identity included), the one with the largest trace(Q^T R S_k), i.e. the smallest angle
    to Q: Q is the identity, or with ``t`` the rotation turning the camera's z axis onto
    the ray to the model origin (the pose as the object's crop shows it: equal crops, equal
    choice). Ties go to the lowest k. The set of equivalent rotations is what the image
    determines, so targets built from the representative (primitives, keypoints) are a
    function of the image except on the boundaries between representatives.

    Args:
        R: (n, 3, 3) model-to-camera rotations.
        sym_R: (m, 3, 3) symmetry rotations (model frame).
        t: (n, 3) mm model origins in the camera frame, or None.

    Returns:
        (n, 3, 3) the representatives R S_k*.
    """
    R = np.asarray(R, np.float64)
    A = R
    if t is not None:
        d = np.asarray(t, np.float64) / np.linalg.norm(t, axis=1, keepdims=True)
        A = np.einsum("nji,njk->nik", _ray_rotations(d), R)
    score = np.einsum("nij,mji->nm", A, np.asarray(sym_R, np.float64))
    return np.einsum("nij,njk->nik", R, np.asarray(sym_R)[np.argmax(score, axis=1)])


def _ray_rotations(d: np.ndarray) -> np.ndarray:
    """(n, 3, 3): the smallest rotation taking (0, 0, 1) to each unit vector d (n, 3) (d_z > -1)."""
    v = np.stack([-d[:, 1], d[:, 0], np.zeros(len(d))], 1)  # z x d
    c = d[:, 2]
    vx = np.zeros((len(d), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 0] = -v[:, 2], v[:, 1], v[:, 2]
    vx[:, 1, 2], vx[:, 2, 0], vx[:, 2, 1] = -v[:, 0], -v[:, 1], v[:, 0]
    return np.eye(3) + vx + np.einsum("nij,njk->nik", vx, vx) / (1.0 + c)[:, None, None]
