"""BOP discretization of symmetries, checked against hand-derived cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evaluation.bop import ContinuousSymmetry, ModelInfo
from evaluation.geometry.symmetry import canonical_rotations, symmetry_class, symmetry_transforms
from evaluation.geometry.transforms import axis_angle_to_matrix


def _info(disc=(), cont=()) -> ModelInfo:
    return ModelInfo(diameter=100.0, min=-np.ones(3) * 50, size=np.ones(3) * 100,
                     symmetries_discrete=np.array(disc, float).reshape(-1, 4, 4), symmetries_continuous=tuple(cont))


def test_asymmetric_is_identity_only():
    R, t = symmetry_transforms(_info())
    assert R.shape == (1, 3, 3) and np.array_equal(R[0], np.eye(3)) and np.array_equal(t, np.zeros((1, 3)))


def test_axis_angle_quarter_turn_about_z():
    R = axis_angle_to_matrix(np.array([0, 0, 2.0]), np.array([np.pi / 2]))[0]  # axis normalized
    assert R == pytest.approx(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), abs=1e-15)


def test_continuous_discretization_count_and_step():
    cont = ContinuousSymmetry(axis=np.array([0.0, 0.0, 1.0]), offset=np.zeros(3))
    R, t = symmetry_transforms(_info(cont=[cont]))
    n = math.ceil(math.pi / 0.01)  # 315 rotations of 2 pi / 315
    assert n == 315 and R.shape == (n, 3, 3)
    k = 7
    a = k * 2 * math.pi / n
    assert R[k] == pytest.approx(np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]))
    # BOP's guarantee: a point at radius diameter/2 travels <= 0.01 x diameter per step
    p = np.array([50.0, 0.0, 0.0])
    assert np.linalg.norm(R[1] @ p - p) <= 0.01 * 100.0
    assert np.array_equal(t, np.zeros((n, 3)))


def test_continuous_offset_keeps_axis_points_fixed():
    off = np.array([10.0, -5.0, 3.0])
    cont = ContinuousSymmetry(axis=np.array([1.0, 1.0, 0.0]), offset=off)
    R, t = symmetry_transforms(_info(cont=[cont]), max_sym_disc_step=0.1)
    assert len(R) == math.ceil(math.pi / 0.1)
    # every point offset + s * axis lies on the axis: R p + t = p
    for s in (-20.0, 0.0, 35.0):
        p = off + s * np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
        assert np.allclose(np.einsum("nij,j->ni", R, p) + t, p)


def test_discrete_and_continuous_are_combined_in_bop_order():
    flip = np.eye(4)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])  # half-turn about x
    flip[:3, 3] = [0.0, 0.0, 4.0]
    cont = ContinuousSymmetry(axis=np.array([0.0, 0.0, 1.0]), offset=np.zeros(3))
    R, t = symmetry_transforms(_info(disc=[flip], cont=[cont]), max_sym_disc_step=0.5)
    n = math.ceil(math.pi / 0.5)  # 7
    assert R.shape == (2 * n, 3, 3)
    Rc = axis_angle_to_matrix(np.array([0, 0, 1.0]), np.arange(n) * 2 * math.pi / n)
    # discrete transform d (outer), continuous c (inner): index d * n + c, R = Rc Rd, t = Rc td + tc
    for d, (Rd, td) in enumerate([(np.eye(3), np.zeros(3)), (flip[:3, :3], flip[:3, 3])]):
        for c in range(n):
            assert np.allclose(R[d * n + c], Rc[c] @ Rd) and np.allclose(t[d * n + c], Rc[c] @ td)


def test_symmetry_class_names():
    half_z = np.diag([-1.0, -1.0, 1.0, 1.0])
    assert symmetry_class(_info()) == "none"
    assert symmetry_class(_info(disc=[half_z])) == "discrete 2-fold (2 poses)"
    cont = ContinuousSymmetry(axis=np.array([0.0, 0.0, 1.0]), offset=np.zeros(3))
    assert symmetry_class(_info(cont=[cont])) == "continuous"



def _rz(a: float) -> np.ndarray:
    return axis_angle_to_matrix(np.array([0.0, 0, 1]), np.array([a]))[0]


def _c6() -> np.ndarray:
    return np.stack([_rz(k * math.pi / 3) for k in range(6)])


def test_canonical_rotation_of_a_six_fold_yaw_is_within_30_degrees_of_the_camera():
    # R = Rz(a): the representatives are Rz(a + k 60 deg), the closest to I has |angle| <= 30 deg
    for a_deg, want in ((10.0, 10.0), (50.0, -10.0), (-80.0, -20.0), (175.0, -5.0)):
        got = canonical_rotations(_rz(math.radians(a_deg))[None], _c6())[0]
        assert got == pytest.approx(_rz(math.radians(want)), abs=1e-12)


def test_canonical_rotation_is_a_class_function_and_an_equivalent():
    rng = np.random.default_rng(0)
    S = _c6()
    R = np.stack([axis_angle_to_matrix(v, np.array([a]))[0]
                  for v, a in zip(rng.normal(size=(20, 3)), rng.uniform(0, math.pi, 20), strict=True)])
    t = np.c_[rng.uniform(-200, 200, (20, 2)), rng.uniform(300, 700, 20)]
    for tt in (None, t):
        c = canonical_rotations(R, S, tt)
        for j in range(6):  # the same class gives the same representative
            assert canonical_rotations(np.einsum("nij,jk->nik", R, S[j]), S, tt) == pytest.approx(c, abs=1e-9)
        # ... which is R S_k for some k
        rel = np.einsum("nji,njk->nik", R, c)
        assert all(np.abs(S - r).max(axis=(1, 2)).min() < 1e-9 for r in rel)


def test_canonical_rotation_in_the_ray_frame():
    # an object straight ahead: the ray frame is the camera's
    S = _c6()
    R = _rz(math.radians(50.0))[None]
    assert canonical_rotations(R, S, np.array([[0.0, 0, 500]])) == pytest.approx(canonical_rotations(R, S))
    # an object off to the side seen with the rotation of its ray (Q Rz(50 deg)) gets Q Rz(-10 deg)
    d = np.array([0.6, 0.0, 0.8])
    Q = axis_angle_to_matrix(np.array([0.0, 1, 0]), np.array([math.atan2(0.6, 0.8)]))[0]  # takes z to d
    got = canonical_rotations((Q @ _rz(math.radians(50.0)))[None], S, d[None] * 500)[0]
    assert got == pytest.approx(Q @ _rz(math.radians(-10.0)), abs=1e-12)
