"""Data association: which landmark each measurement belongs to.

Runs over the frames in order, before and independently of the solver, so iSAM2 and
batch LM solve the same graph. A measurement is mapped to the world with its frame's
measured camera pose; its centre (the form's model centre) is compared with the
centre of every landmark of the same object id, the distance along the measurement's
line of sight divided by ``range_ratio`` (``objects.range_ratio``: a depth error that
large is as likely as a lateral one of 1 mm). A landmark's centre is the point closest to
its measured centres in the same metric (least squares; the mean when ``range_ratio`` is
1): with depth down-weighted it is where the lines of sight of its views meet, which is
where the graph will put it, while a mean of centres that all err in depth lies beside
every line of sight. Within one frame the
measurements and landmarks of an object id are matched by the Hungarian method on these
distances, gated at ``gate * diameter`` mm; a measurement left unmatched starts a new
landmark unless it lies within the gate of a landmark already matched in this frame
(a duplicate measurement, dropped). Symmetric estimates are canonicalized here: ``snap``
forms are replaced by the symmetric equivalent closest to the landmark's first pose,
and for ``axis`` forms with ``flip`` the side of the axis point is chosen to agree
with the landmark's mean axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .forms import ObjectForm, snap_rotation
from .types import PoseMeasurement

_BIG = 1e18


@dataclass
class Landmark:
    """A landmark (one object instance) as the front end sees it: world frame, mm.

    Attributes:
        index: landmark index in the sequence.
        obj_id: object id.
        form: the object's factor form.
        centre_info: (3, 3) sum of the weights W_i = I - (1 - 1 / k^2) l_i l_i^T of its
            measurements (l_i the world line of sight, k the range ratio).
        centre_vec: (3,) sum of W_i c_i over its world centres c_i, mm.
        axis_sum: (3,) sum of the (sign-corrected) world axes of its measurements.
        R_ref: (3, 3) world rotation (model to world) of its first measurement.
        t_ref: (3,) world translation of its first measurement, mm.
        frames: frame indices of its observations.
    """

    index: int
    obj_id: int
    form: ObjectForm
    centre_info: np.ndarray
    centre_vec: np.ndarray
    axis_sum: np.ndarray
    R_ref: np.ndarray
    t_ref: np.ndarray
    frames: list[int] = field(default_factory=list)

    @property
    def n_obs(self) -> int:
        """Number of observations (one per frame in ``frames``)."""
        return len(self.frames)

    @property
    def centre(self) -> np.ndarray:
        """(3,) world centre, mm: argmin_x sum_i (x - c_i)^T W_i (x - c_i) (the mean of
        the c_i when every W_i = I)."""
        if not self.n_obs:
            return np.zeros(3)
        return np.linalg.solve(self.centre_info, self.centre_vec)

    @property
    def axis(self) -> np.ndarray:
        """(3,) unit mean world axis."""
        n = np.linalg.norm(self.axis_sum)
        return self.axis_sum / n if n > 0 else self.R_ref @ self.form.axis


@dataclass(frozen=True)
class Observation:
    """A measurement assigned to a landmark.

    Attributes:
        frame: index of the frame in the sequence.
        landmark: the landmark's index.
        R: (3, 3) the (canonicalized) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.
        sign: +1 or -1, the side of the axis point (axis form).
        sigma_norm: ||sigma_valid|| of the measurement (the factor covariance scale).
        score: measurement score.
        row: index in the results file (-1 if none).
        new: this observation created the landmark.
        range_ratio: its translation sigma along the line of sight / across it.
    """

    frame: int
    landmark: int
    R: np.ndarray
    t: np.ndarray
    sign: float
    sigma_norm: float
    score: float
    row: int
    new: bool
    range_ratio: float = 1.0


def world_pose(T_wc: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Model-to-world pose of a model-to-camera pose.

    Args:
        T_wc: (4, 4) camera-to-world pose, mm.
        R: (3, 3) model-to-camera rotation.
        t: (3,) model-to-camera translation, mm.

    Returns:
        R (3, 3) and t (3,) mm, model to world.
    """
    return T_wc[:3, :3] @ R, T_wc[:3, :3] @ t + T_wc[:3, 3]


def _new_landmark(index: int, det: PoseMeasurement, form: ObjectForm, R_w: np.ndarray, t_w: np.ndarray) -> Landmark:
    return Landmark(index=index, obj_id=det.obj_id, form=form, centre_info=np.zeros((3, 3)), centre_vec=np.zeros(3),
                    axis_sum=np.zeros(3), R_ref=R_w, t_ref=t_w)


def _add(lm: Landmark, frame: int, det: PoseMeasurement, T_wc: np.ndarray, new: bool, los: np.ndarray,
         range_ratio: float) -> Observation:
    """Canonicalize ``det`` against ``lm``, update its centre and mean axis, return the
    observation (``los``: the measurement's unit world line of sight to its centre)."""
    R, t = det.R, det.t
    R_w, t_w = world_pose(T_wc, R, t)
    if lm.form.kind == "snap" and not new:
        R_w, t_w = snap_rotation(lm.form, R_w, t_w, lm.R_ref, lm.t_ref)
        R = T_wc[:3, :3].T @ R_w
        t = T_wc[:3, :3].T @ (t_w - T_wc[:3, 3])
    a_w = R_w @ lm.form.axis
    sign = 1.0
    if lm.form.flip and lm.n_obs and float(np.dot(a_w, lm.axis)) < 0:
        sign = -1.0
    W = np.eye(3) - (1.0 - range_ratio ** -2) * np.outer(los, los)
    lm.centre_info = lm.centre_info + W
    lm.centre_vec = lm.centre_vec + W @ (R_w @ lm.form.centre + t_w)
    lm.axis_sum = lm.axis_sum + sign * a_w
    lm.frames.append(frame)
    return Observation(frame=frame, landmark=lm.index, R=R, t=t, sign=sign, sigma_norm=det.sigma_norm,
                       score=det.score, row=det.row, new=new, range_ratio=range_ratio)


def sight_distance(d: np.ndarray, los: np.ndarray, range_ratio: float) -> np.ndarray:
    """Length of offsets with their component along a line of sight scaled by 1 / range_ratio.

    Args:
        d: (..., 3) offsets, mm.
        los: (..., 3) unit lines of sight (broadcast against ``d``).
        range_ratio: >= 1 (scalar or broadcast against the distances); 1 is the Euclidean
            length.

    Returns:
        (...) distances, mm.
    """
    along = np.sum(d * los, axis=-1)
    across2 = np.maximum(np.sum(d * d, axis=-1) - along ** 2, 0.0)
    return np.sqrt(across2 + (along / range_ratio) ** 2)


def associate(landmarks: list[Landmark], frame: int, T_wc: np.ndarray, measurements: list[PoseMeasurement],
              forms: dict[int, ObjectForm], gate: float, range_ratio: float = 1.0) -> tuple[list[Observation], int]:
    """Assign one frame's measurements to landmarks (appending new ones to ``landmarks``).

    Args:
        landmarks: the landmarks so far (modified in place).
        frame: index of the frame in the sequence.
        T_wc: (4, 4) measured camera-to-world pose, mm.
        measurements: the frame's measurements (all object ids).
        forms: object id -> factor form.
        gate: gating distance as a fraction of the object's diameter.
        range_ratio: distances along a measurement's line of sight count 1 / range_ratio
            (1 for measurements refined on depth).

    Returns:
        (observations in measurement order, number of dropped duplicates).
    """
    out: list[tuple[int, Observation]] = []
    dropped = 0
    by_obj: dict[int, list[int]] = {}
    for i, d in enumerate(measurements):
        by_obj.setdefault(d.obj_id, []).append(i)
    for obj_id, idx in by_obj.items():
        form = forms[obj_id]
        g = gate * form.diameter
        cands = [lm for lm in landmarks if lm.obj_id == obj_id]
        cam = np.array([measurements[i].R @ form.centre + measurements[i].t for i in idx])
        centres = cam @ T_wc[:3, :3].T + T_wc[:3, 3]
        los = cam @ T_wc[:3, :3].T / np.linalg.norm(cam, axis=1, keepdims=True)  # world frame
        ratio = np.array([1.0 if measurements[i].depth_refined else range_ratio for i in idx])
        matched: dict[int, Landmark] = {}
        if cands:
            lm_c = np.array([lm.centre for lm in cands])
            cost = sight_distance(centres[:, None, :] - lm_c[None, :, :], los[:, None, :], ratio[:, None])
            rows, cols = linear_sum_assignment(np.where(cost <= g, cost, _BIG))
            for r, c in zip(rows, cols):
                if cost[r, c] <= g:
                    matched[r] = cands[c]
        used = list(matched.values())
        for r, i in enumerate(idx):
            det = measurements[i]
            if r in matched:
                out.append((i, _add(matched[r], frame, det, T_wc, False, los[r], float(ratio[r]))))
                continue
            if any(sight_distance(centres[r] - lm.centre, los[r], ratio[r]) <= g for lm in used):
                dropped += 1
                continue
            R_w, t_w = world_pose(T_wc, det.R, det.t)
            lm = _new_landmark(len(landmarks), det, form, R_w, t_w)
            landmarks.append(lm)
            used.append(lm)
            out.append((i, _add(lm, frame, det, T_wc, True, los[r], float(ratio[r]))))
    out.sort(key=lambda x: x[0])
    return [o for _, o in out], dropped
