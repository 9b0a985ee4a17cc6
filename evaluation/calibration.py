"""Uncertainty-vs-error calibration of PrimA6D++ (paper Fig. 7 and 8).

Inputs: a BOP dataset with ground truth, a results file and its uncertainty sidecar
(per estimate: sigma (3,) per axis, valid axes, ||sigma_valid||, keypoints (3, 14, 2) px).

Per estimate (``estimate_errors``):

- its GT instance: the GT of the same scene, image and object with the smallest MSSD
  (over the object's symmetries, eval model, no diameter shortcut);
- the keypoint error per axis (px): mean distance between the 14 predicted keypoints of
  the axis and the GT keypoints (``primitive.keypoints_3d`` projected with the GT pose
  composed with a symmetry transform and the image's K), minimised over the symmetry
  transforms independently per axis (``joint=True``: one transform for all three axes);
- the ADD(-S) error (mm) on the eval model: ADD-S when models_info gives the object any
  symmetry, else ADD.

Analyses over all matched estimates: Spearman rank correlations (sigma vs keypoint
error per axis; finite ||sigma_valid|| vs ADD(-S)), sparsification curves and AUSE
(Ilg et al., ECCV 2018), and the sigma_o sweep: Algorithm 1 + PnP re-run on the sidecar
for each sigma_o, scored with the BOP19 protocol. ``analyze`` does it all and writes
``calibration.json`` and PNG plots.

Primitive keypoints use the diameter of the plain models (``models/models_info.json``,
what primitives are rendered from); errors and GT matching use the eval models.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from . import bop, bop19
from . import errors as E
from .bop.validate import FormatError, load_json
from .geometry import primitive
from .geometry.symmetry import symmetry_transforms

#: sigma_o values of the sweep: 0, 0.05, ..., 0.6.
SIGMA_O_VALUES = np.round(np.arange(0, 0.6001, 0.05), 2)
#: Fractions removed in the sparsification curves: 0, 0.02, ..., 0.98.
FRACTIONS = np.round(np.arange(0, 0.9801, 0.02), 2)
AXES = "xyz"
AR_KEYS = tuple(f"bop19_average_recall_{m}" for m in ("vsd", "mssd", "mspd"))


# --- result records (plain numbers only) -----------------------------------------------------


@dataclass(frozen=True)
class Correlation:
    """Spearman rank correlation rho in [-1, 1], its two-sided p-value and the n pairs used."""

    rho: float
    p_value: float
    n: int


@dataclass(frozen=True)
class Sparsification:
    """Sparsification and oracle curves: mean error of the kept estimates after removing
    the fraction ``fractions[i]`` with the highest uncertainty (resp. error), divided by
    the mean error of all n; AUSE = trapezoid area of curve - oracle over the fractions."""

    fractions: list[float]
    curve: list[float]
    oracle: list[float]
    ause: float
    n: int


@dataclass(frozen=True)
class SweepPoint:
    """Algorithm 1 + PnP at one sigma_o. ar: mean of the BOP19 AR_* computed (None when
    the metrics include none); scores: all scores of bop19.evaluate; n_kept: estimates with
    a pose; n_no_valid_axis / n_pnp_failed: estimates dropped for either reason."""

    sigma_o: float
    ar: float | None
    n_kept: int
    n_no_valid_axis: int
    n_pnp_failed: int
    scores: dict[str, float]


@dataclass(frozen=True)
class EstimateError:
    """Errors of one estimate (``row`` in the results file) against its GT instance
    ``gt_id`` (index in scene_gt). keypoint_error_px (3,) per axis; add_error_mm is
    ADD-S when ``add_s`` else ADD; sigma (3,); sigma_valid_norm None when no axis is valid."""

    row: int
    scene_id: int
    im_id: int
    obj_id: int
    gt_id: int
    keypoint_error_px: list[float]
    add_error_mm: float
    add_s: bool
    sigma: list[float]
    sigma_valid_norm: float | None


@dataclass
class CalibrationReport:
    """Everything ``analyze`` computed; per-axis lists are in x, y, z order."""

    dataset: str
    split: str
    metrics: list[str]
    n_estimates: int
    n_matched: int
    mean_keypoint_error_px: list[float | None]
    mean_add_error_mm: float | None
    spearman_keypoint: list[Correlation | None]
    spearman_add: Correlation | None
    sparsification_keypoint: list[Sparsification | None]
    sparsification_add: Sparsification | None
    sweep: list[SweepPoint]
    estimates: list[EstimateError]
    plots: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """Plain-JSON content of ``calibration.json`` (non-finite numbers become null)."""
        return _plain(asdict(self))


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_plain(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


# --- per-estimate errors ---------------------------------------------------------------------


def gt_keypoints(R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, diameter: float,
                 sym_R: np.ndarray | None = None, sym_t: np.ndarray | None = None) -> np.ndarray:
    """GT keypoints: ``keypoints_3d(diameter)`` projected with the GT pose composed with
    each symmetry, x -> R_g (S_R x + S_t) + t_g.

    Args:
        R_g: (3, 3) GT rotation.
        t_g: (3,) GT translation, mm.
        K: (3, 3) intrinsic matrix.
        diameter: object diameter, mm.
        sym_R: (S, 3, 3) symmetry rotations, identity first; None for the identity only.
        sym_t: (S, 3) symmetry translations, mm.

    Returns:
        (S, 3, 14, 2) keypoints per symmetry and axis, px.
    """
    if sym_R is None:
        sym_R, sym_t = np.eye(3)[None], np.zeros((1, 3))
    R_g, t_g = np.asarray(R_g, float), np.asarray(t_g, float)
    Rs = R_g @ sym_R
    ts = np.asarray(sym_t) @ R_g.T + t_g
    kp = primitive.keypoints_3d(diameter).reshape(-1, 3)
    return E.project(E.transform(Rs, ts, kp), K).reshape(len(Rs), 3, primitive.N_KEYPOINTS, 2)


def keypoint_errors(kp_pred: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, K: np.ndarray, diameter: float,
                    sym_R: np.ndarray | None = None, sym_t: np.ndarray | None = None,
                    joint: bool = False) -> np.ndarray:
    """Keypoint error per axis: the mean distance of its 14 keypoints to the GT keypoints.

    Args:
        kp_pred: (3, 14, 2) predicted keypoints, px.
        R_g, t_g, K, diameter, sym_R, sym_t: as for :func:`gt_keypoints`.
        joint: minimise over one symmetry transform chosen for all three axes (the one
            with the smallest summed error) instead of over the transforms per axis.

    Returns:
        (3,) errors per axis (x, y, z), px.
    """
    gt = gt_keypoints(R_g, t_g, K, diameter, sym_R, sym_t)
    d = np.linalg.norm(np.asarray(kp_pred, float)[None] - gt, axis=-1).mean(-1)  # (S, 3)
    return d[np.argmin(d.sum(1))] if joint else d.min(0)


def match_gt(R_e: np.ndarray, t_e: np.ndarray, gts: Sequence[tuple[np.ndarray, np.ndarray]],
             pts: np.ndarray, sym_R: np.ndarray, sym_t: np.ndarray) -> int:
    """The GT pose with the smallest MSSD to the estimate.

    Args:
        R_e: (3, 3) estimated rotation.
        t_e: (3,) estimated translation, mm.
        gts: GT poses (R (3, 3), t (3,) mm).
        pts: (n, 3) model points or their hull, mm.
        sym_R: (S, 3, 3) symmetry rotations.
        sym_t: (S, 3) symmetry translations, mm.

    Returns:
        The index into ``gts`` (the first one on ties).
    """
    errs = [E.mssd(R_e, t_e, R, t, pts, sym_R, sym_t, convex_hull=False) for R, t in gts]
    return int(np.argmin(errs))


@dataclass
class _Data:
    """Ground truth, cameras and models of a dataset, read once."""

    dataset: Path
    split: str
    infos: dict[int, bop.ModelInfo]
    eval_infos: dict[int, bop.ModelInfo]
    eval_dir: Path
    gt: dict[int, dict[int, list[bop.GtPose]]] = field(default_factory=dict)
    cams: dict[int, dict[int, bop.CameraInfo]] = field(default_factory=dict)
    pts: dict[int, np.ndarray] = field(default_factory=dict)
    hull: dict[int, np.ndarray] = field(default_factory=dict)
    syms: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @classmethod
    def open(cls, dataset: str | Path, split: str) -> _Data:
        dataset = Path(dataset)
        mdir, edir = bop.models_dir(dataset), bop.models_dir(dataset, eval_models=True)
        return cls(dataset, split, bop.read_models_info(mdir / "models_info.json"),
                   bop.read_models_info(edir / "models_info.json"), edir)

    def _scene(self, i: int, e: bop.Estimate) -> Path:
        sdir = bop.scene_dir(self.dataset, self.split, e.scene_id)
        if e.scene_id not in self.gt:
            for name in ("scene_gt.json", "scene_camera.json"):
                if not (sdir / name).is_file():
                    raise FormatError(sdir / name, None, f"missing: estimate {i} (scene {e.scene_id} image "
                                      f"{e.im_id} object {e.obj_id}) is for a scene without ground truth")
            self.gt[e.scene_id] = bop.read_scene_gt(sdir / "scene_gt.json")
            self.cams[e.scene_id] = bop.read_scene_camera(sdir / "scene_camera.json")
        return sdir

    def camera(self, i: int, e: bop.Estimate) -> np.ndarray:
        """K (3, 3) of the image of estimate i; FormatError when the image has no GT or camera."""
        sdir = self._scene(i, e)
        for name, table in (("scene_gt.json", self.gt), ("scene_camera.json", self.cams)):
            if e.im_id not in table[e.scene_id]:
                raise FormatError(sdir / name, str(e.im_id), f"estimate {i} (scene {e.scene_id} image "
                                  f"{e.im_id} object {e.obj_id}): the image has no ground truth in {name}")
        if e.obj_id not in self.infos or e.obj_id not in self.eval_infos:
            raise FormatError(self.eval_dir / "models_info.json", str(e.obj_id),
                              f"estimate {i}: unknown object id {e.obj_id} (models: {sorted(self.infos)})")
        return self.cams[e.scene_id][e.im_id].K

    def model(self, obj_id: int) -> None:
        if obj_id not in self.pts:
            mesh = bop.load_model(bop.model_path(self.eval_dir, obj_id))
            self.pts[obj_id] = np.asarray(mesh.vertices, np.float64)
            self.hull[obj_id] = E.hull_points(self.pts[obj_id])
            self.syms[obj_id] = symmetry_transforms(self.eval_infos[obj_id])


def estimate_errors(dataset: str | Path, estimates: Sequence[bop.Estimate], uncertainties: Sequence[bop.Uncertainty],
                    split: str = "test", joint: bool = False, _data: _Data | None = None
                    ) -> tuple[list[EstimateError], list[str]]:
    """Errors of every estimate against its GT instance (see the module docstring).

    Args:
        dataset: dataset folder.
        estimates: the estimates.
        uncertainties: their sidecar records, in the same order.
        split: the split.
        joint: keypoint errors with one symmetry for all axes (see
            :func:`keypoint_errors`).

    Returns:
        The records of the estimates whose object is in their image's GT, and warnings
        about the others.

    Raises:
        FormatError: an estimate's scene or image has no GT or camera.
    """
    data = _data or _Data.open(dataset, split)
    out, unmatched = [], []
    for i, (e, u) in enumerate(zip(estimates, uncertainties, strict=True)):
        K = data.camera(i, e)
        gts = [(k, g) for k, g in enumerate(data.gt[e.scene_id][e.im_id]) if g.obj_id == e.obj_id]
        if not gts:
            unmatched.append(i)
            continue
        data.model(e.obj_id)
        sym_R, sym_t = data.syms[e.obj_id]
        k = match_gt(e.R, e.t, [(g.R, g.t) for _, g in gts], data.hull[e.obj_id], sym_R, sym_t)
        gt_id, g = gts[k]
        kp_err = keypoint_errors(u.keypoints, g.R, g.t, K, data.infos[e.obj_id].diameter, sym_R, sym_t, joint)
        add_s = data.eval_infos[e.obj_id].is_symmetric
        add_err = float(E.add_or_adds(e.R, e.t, g.R, g.t, data.pts[e.obj_id], add_s))
        out.append(EstimateError(i, e.scene_id, e.im_id, e.obj_id, gt_id, kp_err.tolist(), add_err, add_s,
                                 np.asarray(u.sigma, float).tolist(),
                                 float(u.sigma_valid_norm) if math.isfinite(u.sigma_valid_norm) else None))
    msgs = []
    if unmatched:
        msgs.append(f"{len(unmatched)} estimates (first: row {unmatched[0]}) have no GT instance of their object "
                    "in their image: left out of the correlations and sparsification curves")
    return out, msgs


# --- statistics ------------------------------------------------------------------------------


def spearman(x: np.ndarray, y: np.ndarray) -> Correlation | None:
    """Spearman rank correlation over the pairs where both values are finite.

    Args:
        x: (n,) values.
        y: (n,) values.

    Returns:
        rho, its p-value and the pairs used; None when fewer than 3 such pairs remain or
        rho is undefined (constant input).
    """
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConstantInputWarning: handled by the NaN check
        res = stats.spearmanr(x[ok], y[ok])
    rho, p = float(res.statistic), float(res.pvalue)
    if not math.isfinite(rho):
        return None
    return Correlation(rho, p, int(ok.sum()))


def removal_curve(order: np.ndarray, error: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Mean error of the rest after removing the first floor(f n) entries of ``order``,
    divided by the mean error of all.

    Args:
        order: (n,) indices into ``error``, the first to be removed first.
        error: (n,) errors.
        fractions: (F,) removed fractions f, each < 1.

    Returns:
        (F,) the curve (zeros when the mean error is 0).
    """
    n = len(error)
    e = np.asarray(error, float)[order]
    tail = np.cumsum(e[::-1])[::-1] / np.arange(n, 0, -1)  # tail[k] = mean(e[k:])
    k = np.minimum(np.floor(np.asarray(fractions) * n + 1e-9).astype(int), n - 1)
    total = e.mean()
    return tail[k] / total if total > 0 else np.zeros(len(k))


def sparsification(uncertainty: np.ndarray, error: np.ndarray, fractions: np.ndarray | None = None
                   ) -> Sparsification | None:
    """Sparsification curve, oracle curve and AUSE.

    Args:
        uncertainty: (n,) uncertainties; removed highest first, ties in input order,
            inf = most uncertain.
        error: (n,) errors (the oracle curve removes them largest first).
        fractions: (F,) removed fractions, each < 1; default 0, 0.02, ..., 0.98.

    Returns:
        The curves and AUSE over the pairs left after dropping those with a NaN
        uncertainty or a non-finite error; None when none remains.
    """
    f = FRACTIONS if fractions is None else np.asarray(fractions, float)
    u, e = np.asarray(uncertainty, float).ravel(), np.asarray(error, float).ravel()
    ok = ~np.isnan(u) & np.isfinite(e)
    u, e = u[ok], e[ok]
    if len(e) == 0:
        return None
    curve = removal_curve(np.argsort(-u, kind="stable"), e, f)
    oracle = removal_curve(np.argsort(-e, kind="stable"), e, f)
    ause = float(np.trapezoid(curve - oracle, f)) if len(f) > 1 else 0.0
    return Sparsification(f.tolist(), curve.tolist(), oracle.tolist(), ause, len(e))


# --- the sigma_o sweep -----------------------------------------------------------------------


def repose(estimates: Sequence[bop.Estimate], uncertainties: Sequence[bop.Uncertainty], Ks: Sequence[np.ndarray],
           diameters: Sequence[float], sigma_o: float) -> tuple[list[bop.Estimate], int, int]:
    """Algorithm 1 at ``sigma_o`` on the sidecar keypoints and sigmas, then PnP.

    Args:
        estimates: the estimates.
        uncertainties: their sidecar records (keypoints, sigmas), same order.
        Ks: (3, 3) intrinsic matrix of each estimate's image.
        diameters: each estimate's object diameter, mm.
        sigma_o: validity threshold of an axis (valid when sigma < sigma_o).

    Returns:
        The new estimates (same ids, score and time), the count without a valid axis and
        the count where PnP failed.
    """
    out, n_axis, n_pnp = [], 0, 0
    for e, u, K, d in zip(estimates, uncertainties, Ks, diameters, strict=True):
        sel = primitive.select_keypoints(u.keypoints, u.sigma, sigma_o, d)
        if sel is None:
            n_axis += 1
            continue
        pose = primitive.solve_pnp(*sel, K)
        if pose is None:
            n_pnp += 1
            continue
        out.append(bop.Estimate(e.scene_id, e.im_id, e.obj_id, e.score, pose[0], pose[1], e.time))
    return out, n_axis, n_pnp


def sigma_o_sweep(dataset: str | Path, estimates: Sequence[bop.Estimate], uncertainties: Sequence[bop.Uncertainty],
                  split: str = "test", metrics: Iterable[str] = ("mssd", "mspd"),
                  sigma_o_values: Iterable[float] | None = None, targets_file: str | Path | None = None,
                  _data: _Data | None = None) -> list[SweepPoint]:
    """For each sigma_o: :func:`repose` the estimates and score them with ``bop19.evaluate``.

    Args:
        dataset: dataset folder.
        estimates: the estimates.
        uncertainties: their sidecar records, same order.
        split: the split.
        metrics: as for ``bop19.evaluate`` (VSD needs depth images).
        sigma_o_values: the thresholds; default SIGMA_O_VALUES.
        targets_file: as for ``bop19.evaluate``.

    Returns:
        One point per sigma_o, in the given order.
    """
    data = _data or _Data.open(dataset, split)
    Ks = [data.camera(i, e) for i, e in enumerate(estimates)]
    diams = [data.infos[e.obj_id].diameter for e in estimates]
    metrics = tuple(metrics)
    out = []
    for s in SIGMA_O_VALUES if sigma_o_values is None else sigma_o_values:
        new, n_axis, n_pnp = repose(estimates, uncertainties, Ks, diams, float(s))
        sc = bop19.evaluate(data.dataset, new, split=split, metrics=metrics, targets_file=targets_file).scores
        parts = [sc[k] for k in AR_KEYS if k in sc]
        out.append(SweepPoint(float(s), float(np.mean(parts)) if parts else None, len(new), n_axis, n_pnp,
                              {k: float(v) for k, v in sc.items()}))
    return out


# --- plots -----------------------------------------------------------------------------------


def _figure(n: int, width: float = 4.2, height: float = 3.6):
    from matplotlib.figure import Figure  # no pyplot: no global backend state (Agg canvas)

    fig = Figure(figsize=(width * n, height), layout="constrained")
    return fig, [fig.add_subplot(1, n, i + 1) for i in range(n)]


def _save(fig, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with bop.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


def _rho_text(c: Correlation | None) -> str:
    return "Spearman rho n/a" if c is None else f"Spearman rho = {c.rho:.2f} (p = {c.p_value:.1e}, n = {c.n})"


def plot_keypoint_scatter(path: str | Path, sigma: np.ndarray, kp_err: np.ndarray,
                          corr: Sequence[Correlation | None]) -> None:
    """Three panels: sigma (N, 3) vs keypoint error (N, 3) px per axis."""
    fig, axs = _figure(3)
    for a, ax in enumerate(axs):
        ax.scatter(sigma[:, a], kp_err[:, a], s=10, alpha=0.6, color="rgb"[a])
        ax.set(title=f"{AXES[a]} axis\n{_rho_text(corr[a])}", xlabel=f"sigma_{AXES[a]} (unitless)",
               ylabel="keypoint error (px)")
        ax.title.set_fontsize(9)
    _save(fig, Path(path))


def plot_add_scatter(path: str | Path, norm: np.ndarray, add_err: np.ndarray, corr: Correlation | None) -> None:
    """||sigma_valid|| (N,) (finite ones) vs ADD(-S) error (N,) mm."""
    fig, (ax,) = _figure(1, 5.0, 4.0)
    ok = np.isfinite(norm)
    ax.scatter(norm[ok], add_err[ok], s=10, alpha=0.6)
    ax.set(title=f"||sigma_valid|| vs ADD(-S)\n{_rho_text(corr)}", xlabel="||sigma_valid|| (unitless)",
           ylabel="ADD(-S) error (mm)")
    ax.title.set_fontsize(9)
    _save(fig, Path(path))


def plot_sweep(path: str | Path, sweep: Sequence[SweepPoint]) -> None:
    """AR vs sigma_o, with the count of estimates kept on a second axis."""
    fig, (ax,) = _figure(1, 5.0, 4.0)
    s = [p.sigma_o for p in sweep]
    ax.plot(s, [np.nan if p.ar is None else p.ar for p in sweep], "o-", label="AR")
    for k in AR_KEYS:
        if sweep and k in sweep[0].scores:
            ax.plot(s, [p.scores.get(k, np.nan) for p in sweep], ".--", label=k.rsplit("_", 1)[1].upper())
    ax.set(title="Algorithm 1 threshold sweep", xlabel="sigma_o (unitless)", ylabel="average recall (0-1)",
           ylim=(-0.02, 1.02))
    ax.legend(loc="upper left", fontsize=8)
    ax2 = ax.twinx()
    ax2.plot(s, [p.n_kept for p in sweep], "s:", color="gray", label="kept")
    ax2.set_ylabel("estimates kept (count)", color="gray")
    _save(fig, Path(path))


def plot_sparsification(path: str | Path, curves: Sequence[tuple[str, Sparsification | None]]) -> None:
    """One panel per (name, curves): sparsification and oracle curves."""
    fig, axs = _figure(len(curves), 3.8, 3.6)
    for ax, (name, sp) in zip(axs, curves):
        if sp is not None:
            ax.plot(sp.fractions, sp.curve, "-", label="by uncertainty")
            ax.plot(sp.fractions, sp.oracle, "--", label="oracle (by error)")
            ax.legend(fontsize=8)
        ax.set(title=f"{name}\nAUSE = {'n/a' if sp is None else f'{sp.ause:.3f}'}",
               xlabel="fraction removed (0-1)", ylabel="mean error / mean error of all")
        ax.title.set_fontsize(9)
    _save(fig, Path(path))


# --- the driver ------------------------------------------------------------------------------

PLOTS = ("keypoint_error_vs_sigma.png", "add_error_vs_sigma_norm.png", "sigma_o_sweep.png", "sparsification.png")


def _mean(x: np.ndarray) -> float | None:
    return float(x.mean()) if len(x) else None


def analyze(dataset: str | Path, results: str | Path | list[bop.Estimate],
            uncertainty: str | Path | list[bop.Uncertainty] | None = None, *, out_dir: str | Path,
            split: str = "test", metrics: Iterable[str] = ("mssd", "mspd"),
            sigma_o_values: Iterable[float] | None = None, targets_file: str | Path | None = None,
            joint: bool = False, plots: bool = True) -> CalibrationReport:
    """The whole calibration analysis; writes OUT/calibration.json and the PNGs of PLOTS.

    Args:
        dataset: dataset folder.
        results: a BOP19 results file or a list of Estimates.
        uncertainty: its sidecar, a path or records in results order; default
            ``bop.uncertainty_path(results)``.
        out_dir: the output folder OUT.
        split: the split.
        metrics: the metrics of the sigma_o sweep (as for ``bop19.evaluate``).
        sigma_o_values: the sweep's thresholds; default SIGMA_O_VALUES.
        targets_file: as for ``bop19.evaluate``.
        joint: keypoint errors with one symmetry for all axes.
        plots: write the PNGs.

    Returns:
        The report (also written as calibration.json).

    Raises:
        FormatError: (one line, naming file and field) a sidecar that does not match the
            results, an estimate whose image has no GT or camera, or an unknown object.
    """
    out_dir = Path(out_dir)
    ests = results if isinstance(results, list) else bop.read_results(results)
    msgs: list[str] = []
    if uncertainty is None:
        if isinstance(results, list):
            raise ValueError("uncertainty is required when results is a list of estimates")
        uncertainty = bop.uncertainty_path(results)
    if isinstance(uncertainty, list):
        unc = uncertainty
        if len(unc) != len(ests):
            raise FormatError("uncertainty", None, f"{len(unc)} records for {len(ests)} estimates")
        for i, (e, u) in enumerate(zip(ests, unc)):
            if (e.scene_id, e.im_id, e.obj_id) != (u.scene_id, u.im_id, u.obj_id):
                raise FormatError("uncertainty", f"[{i}]", f"ids ({u.scene_id}, {u.im_id}, {u.obj_id}) differ from "
                                  f"estimate {i} ({e.scene_id}, {e.im_id}, {e.obj_id})")
    else:
        unc = bop.read_uncertainty(uncertainty, ests)
        named = load_json(uncertainty).get("results")
        if not isinstance(results, list) and named and Path(str(named)).name != Path(results).name:
            msgs.append(f"{uncertainty}: names results file {named!r}, not {Path(results).name!r}")
    data = _Data.open(dataset, split)
    recs, w = estimate_errors(dataset, ests, unc, split, joint, _data=data)
    msgs += w
    metrics = tuple(metrics)
    sweep = sigma_o_sweep(dataset, ests, unc, split, metrics, sigma_o_values, targets_file, _data=data)

    sigma = np.array([r.sigma for r in recs], float).reshape(-1, 3)
    kp = np.array([r.keypoint_error_px for r in recs], float).reshape(-1, 3)
    add = np.array([r.add_error_mm for r in recs], float)
    norm = np.array([np.inf if r.sigma_valid_norm is None else r.sigma_valid_norm for r in recs], float)
    fin = np.isfinite(norm)
    rep = CalibrationReport(
        dataset=str(dataset), split=split, metrics=list(metrics), n_estimates=len(ests), n_matched=len(recs),
        mean_keypoint_error_px=[_mean(kp[:, a]) for a in range(3)], mean_add_error_mm=_mean(add),
        spearman_keypoint=[spearman(sigma[:, a], kp[:, a]) for a in range(3)],
        spearman_add=spearman(norm[fin], add[fin]),
        sparsification_keypoint=[sparsification(sigma[:, a], kp[:, a]) for a in range(3)],
        sparsification_add=sparsification(norm, add), sweep=sweep, estimates=recs, warnings=msgs)
    if plots:
        plot_keypoint_scatter(out_dir / PLOTS[0], sigma, kp, rep.spearman_keypoint)
        plot_add_scatter(out_dir / PLOTS[1], norm, add, rep.spearman_add)
        plot_sweep(out_dir / PLOTS[2], sweep)
        plot_sparsification(out_dir / PLOTS[3], [("ADD(-S) (mm) by ||sigma_valid||", rep.sparsification_add)] + [
            (f"keypoint error {AXES[a]} (px) by sigma_{AXES[a]}", rep.sparsification_keypoint[a]) for a in range(3)])
        rep.plots = list(PLOTS)
    bop.write_json(out_dir / "calibration.json", rep.to_json())
    return rep
