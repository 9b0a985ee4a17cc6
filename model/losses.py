"""Losses of PrimA6D++: primitive reconstruction, adversarial pair, keypoint Gaussian NLL.

Shapes follow :mod:`model.nets`: primitives ``(B, 3 axes, 3 RGB, H, W)`` in [0, 1],
keypoints ``(B, 3 axes, 14, 2)`` in crop px, log-sigma ``(B, 3)``. Every loss returns a
scalar averaged over the batch; the per-axis ones also return the ``(3,)`` axis terms, whose
sum is the total.

Reconstruction L_R (per axis image, as the public PrimA6D code ``rotation_primitive_loss``
of github.com/MyungHwanJeon/PrimA6D, Pose-Estimation/model/loss.py; re-implemented):

- per RGB channel c and pixel p: ``d = |pred - gt|``, ``l = d^2 * exp(alpha * d)`` (an L2
  that grows faster for large errors), averaged over the ``topk_frac`` (1/4) largest ``l``
  of the channel: a hard-pixel mining that keeps the mostly black background from
  swamping the thin coloured bars (it replaces an explicit foreground weighting);
- channels are weighted by ``exp(beta * S_c / sum_c' S_c')``, ``S_c`` the sum of the
  ``channel_topk_frac`` (1/32, i.e. 128 of 64x64) largest ``d`` of channel c, so the
  worst-aligned channel counts up to e^beta times more; ``alpha = beta = 5``;
- ``L_R = sum_c w_c * l_c`` per sample, then the batch mean.

Deviations from that code: the channel weights are detached by default (through them
the gradient can reward *raising* the error of an already good channel, since that lowers
the weights of the others), and the sum of ``S`` is clamped to an epsilon so that
identical images give exactly 0 instead of 0/0.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "DEFAULT_WEIGHTS",
    "axis_bce_loss",
    "axis_reconstruction_loss",
    "discriminator_loss",
    "generator_loss",
    "keypoint_error_px",
    "keypoint_nll",
    "reconstruction_loss",
    "total_loss",
]

DEFAULT_WEIGHTS = {"lambda_rec": 1.0, "lambda_adv": 1.0, "lambda_kp": 1.0}


def _topk_count(n: int, frac: float) -> int:
    return min(n, max(1, int(n * frac)))


def axis_reconstruction_loss(pred: Tensor, target: Tensor, alpha: float = 5.0,
                             topk_frac: float = 0.25, beta: float = 5.0,
                             channel_topk_frac: float = 1.0 / 32.0,
                             detach_weights: bool = True, eps: float = 1e-8) -> Tensor:
    """PrimA6D's L_R of one primitive image per sample (see the module docstring).

    Args:
        pred, target: ``(B, C, H, W)`` in [0, 1].
        alpha: exponent of the per-pixel weight ``exp(alpha * d)``.
        topk_frac: fraction of pixels (per channel) averaged, the largest losses.
        beta: exponent of the channel weight ``exp(beta * share)``.
        channel_topk_frac: fraction of pixels whose abs errors make a channel's share.
        detach_weights: stop the gradient through the channel weights.

    Returns:
        ``(B,)`` loss per sample.
    """
    if pred.shape != target.shape or pred.ndim != 4:
        raise ValueError(f"pred and target must be equal (B, C, H, W), got "
                         f"{tuple(pred.shape)} and {tuple(target.shape)}")
    d = (pred - target).abs().flatten(2)  # (B, C, HW)
    n = d.shape[-1]
    per_px = d * d * torch.exp(alpha * d)
    loss_c = per_px.topk(_topk_count(n, topk_frac), dim=-1).values.mean(-1)  # (B, C)
    s = d.topk(_topk_count(n, channel_topk_frac), dim=-1).values.sum(-1)  # (B, C)
    w = torch.exp(beta * s / s.sum(-1, keepdim=True).clamp_min(eps))
    if detach_weights:
        w = w.detach()
    return (w * loss_c).sum(-1)


def axis_bce_loss(pred: Tensor, target: Tensor, fg_weight: float = 1.0) -> Tensor:
    """Binary cross-entropy of one primitive image per sample.

    The weighted mean over channels and pixels, the pixels of the primitive (any channel of
    the target above 0) weighted ``fg_weight`` and the black background 1. Unlike L_R it
    counts every pixel, so the background is learnt exactly rather than as a haze; the
    weight keeps the few primitive pixels from being given up for it (see docs/model.md).

    Args:
        pred: (B, C, H, W) predicted image in [0, 1].
        target: (B, C, H, W) target image in [0, 1].
        fg_weight: weight of the primitive's pixels.

    Returns:
        (B,) loss per sample.
    """
    if pred.shape != target.shape or pred.ndim != 4:
        raise ValueError(f"pred and target must be equal (B, C, H, W), got "
                         f"{tuple(pred.shape)} and {tuple(target.shape)}")
    bce = F.binary_cross_entropy(pred, target, reduction="none")
    w = 1.0 + (fg_weight - 1.0) * (target.amax(1, keepdim=True) > 0).to(pred.dtype)
    w = w.expand_as(bce)
    return (w * bce).flatten(1).sum(-1) / w.flatten(1).sum(-1)


def reconstruction_loss(pred: Tensor, target: Tensor, weight: Tensor | None = None, kind: str = "paper",
                        fg_weight: float = 1.0, **kwargs: float) -> tuple[Tensor, Tensor]:
    """L_P = L_R(P_x) + L_R(P_y) + L_R(P_z) (``kind="paper"``), or the same sum of
    :func:`axis_bce_loss` (``kind="bce"``).

    Args:
        pred, target: ``(B, 3, 3, H, W)`` primitives in [0, 1] (axes x, y, z).
        weight: optional ``(B,)`` or ``(B, 3)`` non-negative weights of samples / axes
            (0 = ignore); each axis term is the weighted batch mean.
        kind: ``paper`` or ``bce``.
        fg_weight: :func:`axis_bce_loss`'s weight of the primitive's pixels (``bce`` only).
        **kwargs: forwarded to :func:`axis_reconstruction_loss`.

    Returns:
        ``(total, per_axis)``: scalar and ``(3,)``, ``total == per_axis.sum()``.
    """
    if pred.shape != target.shape or pred.ndim != 5 or pred.shape[1] != 3:
        raise ValueError(f"pred and target must be equal (B, 3, C, H, W), got "
                         f"{tuple(pred.shape)} and {tuple(target.shape)}")
    if kind not in ("paper", "bce"):
        raise ValueError(f"reconstruction loss kind must be paper or bce, got {kind!r}")
    b = pred.shape[0]
    if kind == "bce":
        per = axis_bce_loss(pred.flatten(0, 1), target.flatten(0, 1), fg_weight)
    else:
        per = axis_reconstruction_loss(pred.flatten(0, 1), target.flatten(0, 1), **kwargs)
    per_axis = _weighted_batch_mean(per.view(b, 3), weight)
    return per_axis.sum(), per_axis


def _expand_weight(weight: Tensor | None, b: int, ref: Tensor) -> Tensor | None:
    if weight is None:
        return None
    w = weight.to(ref.dtype)
    if w.ndim == 1:
        w = w[:, None]
    if w.shape not in ((b, 1), (b, 3)):
        raise ValueError(f"weight must be (B,) or (B, 3) with B={b}, got {tuple(weight.shape)}")
    return w.expand(b, 3)


def _weighted_batch_mean(x: Tensor, weight: Tensor | None) -> Tensor:
    """``(B, 3)`` -> ``(3,)`` batch mean, weighted (0 where an axis has no weight at all)."""
    w = _expand_weight(weight, x.shape[0], x)
    if w is None:
        return x.mean(0)
    x = torch.where(w > 0, x, torch.zeros_like(x))  # masked NaN/inf do not leak
    return (w * x).sum(0) / w.sum(0).clamp_min(1e-12)


def generator_loss(d_fake_logits: Tensor) -> Tensor:
    """Non-saturating generator loss L_G = BCE(D(fake), real) = mean softplus(-logit).

    Args:
        d_fake_logits: discriminator logits of reconstructed primitives, any shape
            (``(B,)`` or ``(B, 3)`` per axis).
    """
    return F.softplus(-d_fake_logits).mean()


def discriminator_loss(d_real_logits: Tensor, d_fake_logits: Tensor) -> Tensor:
    """L_D = (BCE(D(real), 1) + BCE(D(fake), 0)) / 2, BCE with logits.

    Args:
        d_real_logits: discriminator logits of real images, any shape.
        d_fake_logits: discriminator logits of generated images; pass
            ``D(fake.detach())`` so that L_D does not reach the generator.

    Returns:
        () scalar loss.
    """
    return 0.5 * (F.softplus(-d_real_logits).mean() + F.softplus(d_fake_logits).mean())


def keypoint_nll(kp_pred: Tensor, log_sigma: Tensor, kp_gt: Tensor, scale: float = 1.0,
                 weight: Tensor | None = None, beta: float = 0.0) -> tuple[Tensor, Tensor]:
    """Keypoint Gaussian negative log-likelihood per axis (PrimA6D++ eq. 3).

    With ``e = (kp_pred - kp_gt) / scale`` (28 numbers per axis: 14 keypoints x 2, in units
    of ``scale`` px; default 1 = crop px, the project's convention) and
    ``Sigma = diag(exp(xi))``, xi the
    predicted log-sigma of the axis shared by its 28 coordinates:

        nll = log|Sigma| + e^T Sigma^-1 e = 28 * xi + exp(-xi) * ||e||^2

    (twice the Gaussian NLL without its constant 28 log 2 pi). Its minimizer over xi is
    ``exp(xi*) = ||e||^2 / 28``: "sigma" = exp(log_sigma) estimates the *mean squared
    normalized error per coordinate* (a variance in (px / scale)^2). At scale 1 (crop px, as
    the authors' code) the paper's sigma_o = 0.4 means an RMS error of ~0.63 px per
    coordinate; at scale 32 it would mean ~20 px.

    Args:
        kp_pred, kp_gt: ``(B, 3, 14, 2)`` px.
        log_sigma: ``(B, 3)`` xi.
        scale: px per normalized unit.
        weight: optional ``(B,)`` or ``(B, 3)`` non-negative weights (0 = the keypoints of
            that sample / axis do not count; their ground truth may then be NaN).
        beta: beta-NLL (Seitzer et al., ICLR 2022): each term is multiplied by the
            detached variance to the power beta, ``exp(beta * xi).detach()``. 0 (default)
            is eq. 3 exactly; the minimizer over xi is the same for any beta, while beta = 1
            gives the keypoints the gradient of a plain squared error. With beta = 0 the
            keypoint gradient scales with exp(-xi) and grows as the fit improves; overfitting
            a few crops with Adam at lr 1e-3 then oscillates by several px (measured), which
            beta = 1 (or a lower learning rate) avoids.

    Returns:
        ``(total, per_axis)``: per_axis ``(3,)`` is the (weighted) batch mean of nll per
        axis, total its sum.
    """
    if kp_pred.shape != kp_gt.shape or kp_pred.ndim != 4 or kp_pred.shape[1] != 3:
        raise ValueError(f"kp_pred and kp_gt must be equal (B, 3, K, 2), got "
                         f"{tuple(kp_pred.shape)} and {tuple(kp_gt.shape)}")
    b = kp_pred.shape[0]
    if log_sigma.shape != (b, 3):
        raise ValueError(f"log_sigma must be (B, 3) = ({b}, 3), got {tuple(log_sigma.shape)}")
    w = _expand_weight(weight, b, kp_pred)
    if w is not None:  # masked ground truth (maybe NaN) replaced: no NaN in the gradient
        keep = (w > 0)[:, :, None, None]
        kp_gt = torch.where(keep, kp_gt, kp_pred.detach())
    k = kp_pred.shape[2] * kp_pred.shape[3]
    sq = ((kp_pred - kp_gt) / scale).pow(2).sum(dim=(2, 3))  # (B, 3)
    nll = k * log_sigma + torch.exp(-log_sigma) * sq
    if beta:
        nll = nll * torch.exp(beta * log_sigma.detach())
    per_axis = _weighted_batch_mean(nll, weight)
    return per_axis.sum(), per_axis


def keypoint_error_px(kp_pred: Tensor, kp_gt: Tensor) -> Tensor:
    """Mean Euclidean keypoint error per axis.

    Args:
        kp_pred: (B, 3, K, 2) predicted keypoints, px.
        kp_gt: (B, 3, K, 2) GT keypoints, px.

    Returns:
        (B, 3) mean error per axis, px.
    """
    return (kp_pred - kp_gt).norm(dim=-1).mean(-1)


def total_loss(out: Mapping[str, Tensor], primitives_gt: Tensor, kp_gt: Tensor,
               d_fake_logits: Tensor | None = None,
               weights: Mapping[str, float] | None = None,
               kp_weight: Tensor | None = None, scale: float = 1.0, kp_beta: float = 0.0,
               ) -> tuple[Tensor, dict[str, Tensor]]:
    """Generator-side loss of PrimA6D++: lambda_rec L_P + lambda_adv L_G + lambda_kp L_kp.

    Args:
        out: :class:`model.nets.PrimA6D` output (``primitives``, ``keypoints``, ``log_sigma``).
        primitives_gt: ``(B, 3, 3, H, W)`` targets in [0, 1].
        kp_gt: ``(B, 3, 14, 2)`` px.
        d_fake_logits: discriminator logits of ``out["primitives"]`` (discriminator frozen
            or its grads discarded); None leaves L_G out.
        weights: ``lambda_rec``, ``lambda_adv``, ``lambda_kp`` (default 1 each, as the public
            code's plain sum); unknown keys raise.
        kp_weight: ``(B,)`` or ``(B, 3)`` keypoint weights for :func:`keypoint_nll`.
        scale, kp_beta: :func:`keypoint_nll` ``scale`` and ``beta``.

    Returns:
        ``(total, parts)`` with parts ``rec``, ``rec_axis`` (3,), ``adv`` (0 without
        logits), ``kp``, ``kp_axis`` (3,), all not weighted.
    """
    lam = dict(DEFAULT_WEIGHTS)
    if weights:
        unknown = set(weights) - set(lam)
        if unknown:
            raise KeyError(f"unknown loss weights {sorted(unknown)}; known: {sorted(lam)}")
        lam.update(weights)
    rec, rec_axis = reconstruction_loss(out["primitives"], primitives_gt)
    kp, kp_axis = keypoint_nll(out["keypoints"], out["log_sigma"], kp_gt, scale, kp_weight,
                               beta=kp_beta)
    adv = generator_loss(d_fake_logits) if d_fake_logits is not None else rec.new_zeros(())
    total = lam["lambda_rec"] * rec + lam["lambda_adv"] * adv + lam["lambda_kp"] * kp
    return total, {"rec": rec, "rec_axis": rec_axis, "adv": adv, "kp": kp, "kp_axis": kp_axis}
