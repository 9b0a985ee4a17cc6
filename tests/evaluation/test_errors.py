"""Pose error functions against hand-derived cases and properties that must hold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evaluation import errors as E
from evaluation.geometry.transforms import axis_angle_to_matrix

A, B, C = 30.0, 20.0, 10.0  # box half-extents (mm)
BOX = np.array([[x, y, z] for x in (-A, A) for y in (-B, B) for z in (-C, C)])
K = np.array([[600.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
I3, Z3 = np.eye(3), np.zeros(3)
T0 = np.array([0.0, 0.0, 1000.0])


def rz(a: float) -> np.ndarray:
    return axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.array([a]))[0]


def test_box_rotated_about_z():
    th = 0.3
    # every corner is sqrt(A^2 + B^2) from the z axis and moves by the chord 2 r sin(th / 2)
    chord = 2 * math.sqrt(A * A + B * B) * math.sin(th / 2)
    assert E.add(rz(th), T0, I3, T0, BOX) == pytest.approx(chord)
    assert E.rotation_error(rz(th), I3) == pytest.approx(math.degrees(th))
    assert E.translation_error(T0, T0) == 0.0
    assert E.mssd(rz(th), T0, I3, T0, BOX, I3[None], Z3[None]) == pytest.approx(chord)


def test_pure_translation():
    d = np.array([3.0, -4.0, 12.0])  # |d| = 13
    assert E.add(I3, T0 + d, I3, T0, BOX) == pytest.approx(13.0)
    assert E.translation_error(T0 + d, T0) == pytest.approx(13.0)
    assert E.rotation_error(I3, I3) == 0.0
    assert E.mssd(I3, T0 + d, I3, T0, BOX, I3[None], Z3[None]) == pytest.approx(13.0)


def test_mspd_of_a_sideways_shift():
    # a shift dx at depth z moves a point's projection by fx * dx / z; the nearest
    # corners (z = 1000 - C) move most
    dx = 5.0
    e = E.mspd(I3, T0 + [dx, 0, 0], I3, T0, K, BOX, I3[None], Z3[None])
    assert e == pytest.approx(600.0 * dx / (1000.0 - C))
    assert E.projection_error(I3, T0 + [dx, 0, 0], I3, T0, K, BOX) == pytest.approx(
        np.mean([600.0 * dx / (1000.0 + z) for z in BOX[:, 2]]))


def test_pose_equal_to_a_symmetry():
    # half-turn about z maps the box onto itself: MSSD = MSPD = ADD-S = 0, ADD = 2 r
    S = rz(math.pi)
    syms_R, syms_t = np.stack([I3, S]), np.zeros((2, 3))
    Rg = axis_angle_to_matrix(np.array([1.0, 2.0, 0.5]), np.array([0.7]))[0]
    Re = Rg @ S
    assert E.mssd(Re, T0, Rg, T0, BOX, syms_R, syms_t) == pytest.approx(0.0, abs=1e-9)
    assert E.mspd(Re, T0, Rg, T0, K, BOX, syms_R, syms_t) == pytest.approx(0.0, abs=1e-9)
    assert E.adds(Re, T0, Rg, T0, BOX) == pytest.approx(0.0, abs=1e-9)
    assert E.add(Re, T0, Rg, T0, BOX) == pytest.approx(2 * math.sqrt(A * A + B * B))
    assert E.add_or_adds(Re, T0, Rg, T0, BOX, symmetric=True) == pytest.approx(0.0, abs=1e-9)


def test_mssd_shortcut_at_one_diameter():
    diam = 2 * math.sqrt(A * A + B * B + C * C)
    assert E.mssd(I3, T0 + [diam, 0, 0], I3, T0, BOX, I3[None], Z3[None], diameter=diam) == math.inf
    assert E.mssd(I3, T0 + [diam - 1, 0, 0], I3, T0, BOX, I3[None], Z3[None], diameter=diam) == pytest.approx(diam - 1)


def test_batched_add_matches_single():
    Rs = np.stack([rz(a) for a in (0.1, 0.2, 0.3)])
    out = E.add(Rs, np.tile(T0, (3, 1)), I3, T0, BOX)
    assert out.shape == (3,) and out[1] == pytest.approx(E.add(rz(0.2), T0, I3, T0, BOX))
    assert E.adds(Rs, np.tile(T0, (3, 1)), I3, T0, BOX).shape == (3,)


def test_sphere_projection_overlap():
    # centres at z = 1000, normalized projections 0.1 apart; radius 40: 40 * 2 / 1000 = 0.08 < 0.1
    assert not E.sphere_projections_overlap(40.0, np.array([0, 0, 1000.0]), np.array([100.0, 0, 1000.0]))
    assert E.sphere_projections_overlap(60.0, np.array([0, 0, 1000.0]), np.array([100.0, 0, 1000.0]))
    assert not E.sphere_projections_overlap(60.0, np.array([0, 0, 0.0]), np.array([0, 0, 1000.0]))


# --- VSD ------------------------------------------------------------------------------------

H, W = 40, 60


def _rect(z: float, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    d = np.zeros((H, W), np.float32)
    d[y0:y1, x0:x1] = z
    return d


def _ray_factor(x0, y0, x1, y1):
    """|ray| / z at integer pixel coordinates (bop_toolkit's distance-image convention)."""
    u, v = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    return np.sqrt(1 + ((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2)


def test_vsd_of_a_depth_shift():
    gt = _rect(500.0, 10, 5, 50, 35)
    est = _rect(510.0, 10, 5, 50, 35)  # same silhouette, 10 mm farther
    f = _ray_factor(10, 5, 50, 35)  # distance differences are 10 * f
    taus = np.array([5.0, 10.0 * f.max() + 0.01, 10.0 * np.median(f)])
    e = E.vsd(gt, est, gt, K, delta=15.0, taus=taus)
    assert e[0] == 1.0 and e[1] == 0.0
    assert e[2] == pytest.approx(np.mean(10.0 * f >= taus[2]))
    tl = E.vsd(gt, est, gt, K, delta=15.0, taus=[20.0], cost="tlinear")
    assert tl[0] == pytest.approx(np.mean(np.minimum(10.0 * f / 20.0, 1.0)))


def test_vsd_disjoint_empty_and_occluded():
    gt = _rect(500.0, 0, 0, 20, 20)
    est = _rect(500.0, 30, 0, 50, 20)
    assert E.vsd(gt, est, gt, K, 15.0, [0.1]).tolist() == [1.0]  # no overlap: all complement
    empty = np.zeros((H, W), np.float32)
    assert E.vsd(empty, empty, empty, K, 15.0, [0.1, 0.2]).tolist() == [1.0, 1.0]
    # the right half of the GT is occluded by a surface 100 mm in front: those pixels are
    # invisible for GT and estimate alike and do not count; est = GT gives 0
    test = gt.copy()
    test[:, 10:20] = 400.0
    assert E.vsd(test, gt, gt, K, 15.0, [0.1]).tolist() == [0.0]
    # missing test depth (0) counts as visible (bop19 mode): est covering a hole
    hole = gt.copy()
    hole[:, :] = 0
    est2 = _rect(500.0, 0, 0, 30, 20)  # 200 extra pixels, visible through the hole
    assert E.vsd(hole, est2, gt, K, 15.0, [0.1])[0] == pytest.approx(200 / 600)


def test_vsd_crop_equals_full_frame():
    rng = np.random.default_rng(0)
    test = rng.uniform(400, 600, (H, W)).astype(np.float32)
    gt = _rect(500.0, 12, 8, 40, 30)
    est = _rect(505.0, 15, 10, 44, 33)
    full = E.vsd(test, est, gt, K, 15.0, np.arange(0.05, 0.51, 0.05), diameter=80.0)
    sl = np.s_[8:33, 12:44]
    crop = E.vsd(test[sl], est[sl], gt[sl], K, 15.0, np.arange(0.05, 0.51, 0.05), diameter=80.0, offset=(12, 8))
    assert np.array_equal(full, crop)


# --- AUC ------------------------------------------------------------------------------------


def test_auc_hand_cases():
    # PoseCNN's VOCap credits each interval (d_{k-1}, d_k] of the sorted errors with
    # the accuracy k / n reached at its right end, then integrates to 0.1 m
    assert E.auc_adds(np.zeros(5)) == pytest.approx(1.0)
    assert E.auc_adds(np.full(3, np.inf)) == 0.0
    assert E.auc_adds(np.array([0.0, np.inf])) == pytest.approx(0.5)  # a missing estimate halves it
    assert E.auc_adds(np.array([0.0, 150.0])) == pytest.approx(0.5)  # errors beyond 0.1 m are misses
    # errors 0.02 and 0.06 m: 0.02 * 0.5 + 0.04 * 1 + 0.04 * 1 = 0.09, over 0.1 m
    assert E.auc_adds(np.array([20.0, 60.0])) == pytest.approx(0.9)
    # four equal errors at 0.05 m: the first interval gets 1/4, the rest 1: 0.05 * 0.25 + 0.05 * 1
    assert E.auc_adds(np.full(4, 50.0)) == pytest.approx(0.625)


# --- properties -------------------------------------------------------------------------------

unit = st.floats(-1, 1, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def _rot(ax, ay, az, a):
    axis = np.array([ax, ay, az])
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    return axis_angle_to_matrix(axis, np.array([a]))[0]


pose = st.tuples(unit, unit, unit, angle, st.floats(-100, 100), st.floats(-100, 100), st.floats(500, 1500))


def _pose(p):
    return _rot(*p[:4]), np.array(p[4:])


@settings(max_examples=40, deadline=None)
@given(pose)
def test_zero_error_at_the_gt_pose(p):
    R, t = _pose(p)
    syms = (I3[None], Z3[None])
    assert E.add(R, t, R, t, BOX) == pytest.approx(0.0, abs=1e-9)
    assert E.adds(R, t, R, t, BOX) == pytest.approx(0.0, abs=1e-9)
    assert E.rotation_error(R, R) == pytest.approx(0.0, abs=1e-4)
    assert E.mssd(R, t, R, t, BOX, *syms) == pytest.approx(0.0, abs=1e-9)
    assert E.mspd(R, t, R, t, K, BOX, *syms) == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(pose, pose, st.integers(0, 3))
def test_invariance_to_the_symmetries(pe, pg, k):
    # the box's D2 group: identity and half-turns about x, y, z
    Rs = np.stack([I3, np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    ts = np.zeros((4, 3))
    (Re, te), (Rg, tg) = _pose(pe), _pose(pg)
    Rg2 = Rg @ Rs[k]  # the same GT, written with another symmetric representative
    assert E.mssd(Re, te, Rg2, tg, BOX, Rs, ts) == pytest.approx(E.mssd(Re, te, Rg, tg, BOX, Rs, ts), abs=1e-6)
    assert E.mspd(Re, te, Rg2, tg, K, BOX, Rs, ts) == pytest.approx(E.mspd(Re, te, Rg, tg, K, BOX, Rs, ts), abs=1e-6)
    assert E.adds(Re, te, Rg2, tg, BOX) == pytest.approx(E.adds(Re, te, Rg, tg, BOX), abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(pose, pose, pose)
def test_triangle_inequalities(pa, pb, pc):
    (Ra, ta), (Rb, tb), (Rc, tc) = _pose(pa), _pose(pb), _pose(pc)
    assert E.rotation_error(Ra, Rc) <= E.rotation_error(Ra, Rb) + E.rotation_error(Rb, Rc) + 1e-6
    assert E.add(Ra, ta, Rc, tc, BOX) <= E.add(Ra, ta, Rb, tb, BOX) + E.add(Rb, tb, Rc, tc, BOX) + 1e-9
    s = (I3[None], Z3[None])  # without symmetries MSSD is a max-norm distance
    assert E.mssd(Ra, ta, Rc, tc, BOX, *s) <= E.mssd(Ra, ta, Rb, tb, BOX, *s) + E.mssd(Rb, tb, Rc, tc, BOX, *s) + 1e-9


@settings(max_examples=25, deadline=None)
@given(pose, pose)
def test_mssd_hull_shortcut_equals_brute_force(pe, pg):
    pts = np.random.default_rng(5).normal(size=(400, 3)) * [30, 20, 10]
    Rs = np.stack([I3, rz(math.pi)])
    ts = np.zeros((2, 3))
    (Re, te), (Rg, tg) = _pose(pe), _pose(pg)
    brute = min(np.linalg.norm(E.transform(Re, te, pts) - E.transform(Rg @ S, tg, pts), axis=1).max() for S in Rs)
    assert E.mssd(Re, te, Rg, tg, pts, Rs, ts) == pytest.approx(brute, rel=1e-12)
