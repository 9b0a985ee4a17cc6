"""Tests of model.losses against hand-derived values and analytic properties.

Reconstruction L_R (per channel: mean of the top-k of d^2 exp(5 d); channels weighted by
exp(5 * share of the top-k abs errors)), derived by hand for 2x2 and 4x4 images where
k = 1 (2x2: 4 * 0.25 = 1 pixel; the channel share uses max(1, int(4 / 32)) = 1 pixel).

Keypoint NLL per axis: 28 xi + exp(-xi) ||e||^2, e = (pred - gt) / scale. Its derivative in
xi is 28 - exp(-xi) ||e||^2, zero at xi* = log(||e||^2 / 28).
"""

from __future__ import annotations

import math

import pytest
import torch

from model import losses

E = math.exp


def _zeros(b: int = 1, h: int = 2, w: int = 2) -> torch.Tensor:
    return torch.zeros(b, 3, 3, h, w, dtype=torch.float64)


# ----------------------------------------------------------------------------- L_R


def test_reconstruction_zero_for_identical_inputs():
    x = torch.rand(2, 3, 3, 16, 16)
    total, per_axis = losses.reconstruction_loss(x, x.clone())
    assert float(total) == 0.0 and per_axis.tolist() == [0.0, 0.0, 0.0]
    z = torch.zeros(2, 3, 3, 8, 8)  # all black: no 0/0 in the channel shares
    total, per_axis = losses.reconstruction_loss(z, z)
    assert float(total) == 0.0 and torch.isfinite(per_axis).all()


def test_reconstruction_single_pixel_hand_value():
    pred, gt = _zeros(), _zeros()
    gt[0, 0, 0, 1, 1] = 0.5  # axis x, red channel, one pixel off by 0.5
    total, per_axis = losses.reconstruction_loss(pred, gt)
    # l_R = 0.25 e^2.5 (top-1 of 4 px); S = (0.5, 0, 0) -> weights (e^5, 1, 1)
    expected = E(5) * 0.25 * E(2.5)
    assert math.isclose(float(per_axis[0]), expected, rel_tol=1e-12)
    assert per_axis[1:].tolist() == [0.0, 0.0]
    assert math.isclose(float(total), expected, rel_tol=1e-12)


def test_reconstruction_two_channels_hand_value_and_topk():
    pred, gt = _zeros(), _zeros()
    gt[0, 1, 0, 0, 0] = 0.5   # axis y, R: d = 0.5 ...
    gt[0, 1, 0, 0, 1] = 0.1   # ... and a smaller one, outside the top-1
    pred[0, 1, 1, 1, 0] = 0.2  # axis y, G: d = 0.2
    _, per_axis = losses.reconstruction_loss(pred, gt)
    # shares 0.5 / 0.7 and 0.2 / 0.7 of the top-1 abs errors
    expected = E(5 * 5 / 7) * 0.25 * E(2.5) + E(5 * 2 / 7) * 0.04 * E(1.0) + 0.0
    assert math.isclose(float(per_axis[1]), expected, rel_tol=1e-12)
    assert per_axis[0] == 0 and per_axis[2] == 0


def test_reconstruction_topk_mean_on_4x4():
    pred, gt = _zeros(h=4, w=4), _zeros(h=4, w=4)
    # axis z, blue: 16 px, top-4 mean; five errors, the smallest one is not in the top 4
    vals = [0.4, 0.3, 0.3, 0.2, 0.1]
    gt[0, 2, 2].view(-1)[torch.tensor([0, 5, 6, 11, 15])] = torch.tensor(vals, dtype=gt.dtype)
    _, per_axis = losses.reconstruction_loss(pred, gt)
    l_b = sum(v * v * E(5 * v) for v in vals[:4]) / 4
    # channel share: top max(1, int(16/32)) = 1 abs error; only B nonzero -> weight e^5
    assert math.isclose(float(per_axis[2]), E(5) * l_b, rel_tol=1e-12)


def test_reconstruction_channel_share_on_8x8():
    pred, gt = _zeros(h=8, w=8), _zeros(h=8, w=8)
    gt[0, 0, 0, 0, 0], gt[0, 0, 0, 3, 3] = 0.5, 0.3  # axis x, R
    pred[0, 0, 1, 7, 7] = 0.2                         # axis x, G
    _, per_axis = losses.reconstruction_loss(pred, gt)
    # 64 px: top-16 pixel mean; channel share over the top int(64 / 32) = 2 abs errors:
    # S = (0.8, 0.2, 0) of sum 1.0
    l_r = (0.25 * E(2.5) + 0.09 * E(1.5)) / 16
    l_g = 0.04 * E(1.0) / 16
    assert math.isclose(float(per_axis[0]), E(4.0) * l_r + E(1.0) * l_g, rel_tol=1e-12)


def test_reconstruction_per_axis_sums_to_total_and_batch_mean():
    pred, gt = torch.rand(3, 3, 3, 8, 8), torch.rand(3, 3, 3, 8, 8)
    total, per_axis = losses.reconstruction_loss(pred, gt)
    torch.testing.assert_close(total, per_axis.sum())
    singles = torch.stack([losses.reconstruction_loss(pred[i:i + 1], gt[i:i + 1])[1]
                           for i in range(3)])
    torch.testing.assert_close(per_axis, singles.mean(0))
    # weight 0 for sample 2: the mean over samples 0 and 1 only
    _, w_axis = losses.reconstruction_loss(pred, gt, weight=torch.tensor([1.0, 1.0, 0.0]))
    torch.testing.assert_close(w_axis, singles[:2].mean(0))


def test_reconstruction_grows_with_error():
    gt = torch.zeros(1, 3, 3, 8, 8)
    gt[..., 2:6, 3:5] = 1.0
    errs = [float(losses.reconstruction_loss(gt * (1 - a), gt)[0]) for a in (0.1, 0.3, 0.6)]
    assert errs[0] < errs[1] < errs[2]


def test_reconstruction_detached_weights_same_value_other_gradient():
    pred = torch.rand(1, 3, 3, 4, 4, dtype=torch.float64, requires_grad=True)
    gt = torch.rand(1, 3, 3, 4, 4, dtype=torch.float64)
    a = losses.reconstruction_loss(pred, gt, detach_weights=True)[0]
    b = losses.reconstruction_loss(pred, gt, detach_weights=False)[0]
    torch.testing.assert_close(a, b)
    ga, = torch.autograd.grad(a, pred)
    gb, = torch.autograd.grad(b, pred)
    assert not torch.allclose(ga, gb)


def test_reconstruction_shape_checks():
    with pytest.raises(ValueError):
        losses.reconstruction_loss(torch.zeros(1, 3, 3, 4, 4), torch.zeros(1, 3, 3, 4, 5))
    with pytest.raises(ValueError):
        losses.reconstruction_loss(torch.zeros(1, 9, 4, 4), torch.zeros(1, 9, 4, 4))


# ----------------------------------------------------------------------------- adversarial


def test_generator_loss_values():
    assert math.isclose(float(losses.generator_loss(torch.zeros(4))), math.log(2), rel_tol=1e-6)
    # mean of log(1 + e^-x) over x = 1, -1
    expected = 0.5 * (math.log(1 + E(-1)) + math.log(1 + E(1)))
    assert math.isclose(float(losses.generator_loss(torch.tensor([1.0, -1.0]))), expected,
                        rel_tol=1e-6)
    assert float(losses.generator_loss(torch.full((3,), 30.0))) < 1e-12


def test_discriminator_loss_values():
    z = torch.zeros(5)
    assert math.isclose(float(losses.discriminator_loss(z, z)), math.log(2), rel_tol=1e-6)
    # real logit 1, fake logit -1: 0.5 * (log(1 + e^-1) + log(1 + e^-1))
    d = losses.discriminator_loss(torch.tensor([1.0]), torch.tensor([-1.0]))
    assert math.isclose(float(d), math.log(1 + E(-1)), rel_tol=1e-6)
    # perfectly separated -> 0; reversed -> large
    sep = losses.discriminator_loss(torch.full((4, 3), 25.0), torch.full((4, 3), -25.0))
    assert float(sep) < 1e-10
    assert float(losses.discriminator_loss(torch.full((4,), -10.0), torch.full((4,), 10.0))) > 9


# ----------------------------------------------------------------------------- keypoints


def _kp_case() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gt = torch.rand(1, 3, 14, 2, dtype=torch.float64) * 64
    pred = gt.clone()
    pred[0, 0, 3, 0] += 16.0          # axis x: e = 0.5 -> ||e||^2 = 0.25
    pred[0, 2, 0, 0] += 32.0          # axis z: two errors of one unit -> ||e||^2 = 2
    pred[0, 2, 13, 1] -= 32.0
    xi = torch.tensor([[0.0, math.log(2.0), -1.0]], dtype=torch.float64)
    return pred, xi, gt


def test_keypoint_nll_hand_value():
    pred, xi, gt = _kp_case()
    total, per_axis = losses.keypoint_nll(pred, xi, gt, scale=32.0)
    expected = [0.25, 28 * math.log(2.0), -28 + E(1) * 2]
    torch.testing.assert_close(per_axis, torch.tensor(expected, dtype=torch.float64))
    assert math.isclose(float(total), sum(expected), rel_tol=1e-12)
    # scale 64: the squared errors are a quarter
    _, p64 = losses.keypoint_nll(pred, xi, gt, scale=64.0)
    assert math.isclose(float(p64[2]), -28 + E(1) * 0.5, rel_tol=1e-12)


def test_keypoint_nll_batch_mean():
    pred, xi, gt = _kp_case()
    pred2, gt2 = gt.clone(), gt.clone()  # a perfect second sample: nll = 28 xi
    xi2 = torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64)
    _, per_axis = losses.keypoint_nll(torch.cat([pred, pred2]), torch.cat([xi, xi2]),
                                      torch.cat([gt, gt2]), scale=32.0)
    expected = [(0.25 + 28) / 2, (28 * math.log(2) + 56) / 2, (-28 + 2 * E(1) + 84) / 2]
    torch.testing.assert_close(per_axis, torch.tensor(expected, dtype=torch.float64))


def test_keypoint_nll_minimizer_is_log_mean_squared_error():
    g = torch.Generator().manual_seed(1)
    gt = torch.rand(4, 3, 14, 2, generator=g, dtype=torch.float64) * 64
    pred = gt + torch.randn(4, 3, 14, 2, generator=g, dtype=torch.float64) * torch.tensor(
        [2.0, 5.0, 12.0], dtype=torch.float64).view(1, 3, 1, 1)
    msq = (((pred - gt) / 32.0) ** 2).mean(dim=(2, 3))  # mean over the 28 coordinates
    xi_star = torch.log(msq).requires_grad_(True)
    total, _ = losses.keypoint_nll(pred, xi_star, gt, scale=32.0)
    grad, = torch.autograd.grad(total, xi_star)
    assert grad.abs().max() < 1e-9
    with torch.no_grad():
        for delta in (-0.3, 0.3):
            assert losses.keypoint_nll(pred, xi_star + delta, gt, scale=32.0)[0] > total
    # beta-NLL keeps the minimizer
    total_b, _ = losses.keypoint_nll(pred, xi_star, gt, beta=1.0, scale=32.0)
    grad_b, = torch.autograd.grad(total_b, xi_star)
    assert grad_b.abs().max() < 1e-9


def test_keypoint_nll_gradient_signs():
    gt = torch.zeros(1, 3, 14, 2, dtype=torch.float64)
    pred = gt + 32.0  # large error: ||e||^2 = 28 per axis
    small = torch.full((1, 3), -3.0, dtype=torch.float64, requires_grad=True)
    g, = torch.autograd.grad(losses.keypoint_nll(pred, small, gt, scale=32.0)[0], small)
    # 28 - e^3 * 28 < 0: the loss asks for a larger sigma
    torch.testing.assert_close(g, torch.full((1, 3), 28 - E(3) * 28, dtype=torch.float64))
    big = torch.full((1, 3), 2.0, dtype=torch.float64, requires_grad=True)
    g, = torch.autograd.grad(losses.keypoint_nll(gt + 0.1, big, gt, scale=32.0)[0], big)
    assert (g > 0).all()  # small error, large sigma: asks for a smaller sigma


def test_keypoint_nll_keypoint_gradient():
    pred, xi, gt = _kp_case()
    pred.requires_grad_(True)
    g, = torch.autograd.grad(losses.keypoint_nll(pred, xi, gt, scale=32.0)[0], pred)
    # d/dpred exp(-xi) ||(pred - gt) / s||^2 = 2 exp(-xi) (pred - gt) / s^2
    expected = 2 * torch.exp(-xi)[:, :, None, None] * (pred - gt).detach() / 32.0 ** 2
    torch.testing.assert_close(g, expected)
    # beta = 1: the gradient of the plain squared error
    g1, = torch.autograd.grad(losses.keypoint_nll(pred, xi, gt, beta=1.0, scale=32.0)[0], pred)
    torch.testing.assert_close(g1, 2 * (pred - gt).detach() / 32.0 ** 2)


def test_keypoint_nll_weights_and_nan_ground_truth():
    pred, xi, gt = _kp_case()
    pred2 = pred.clone()
    gt2 = gt.clone()
    gt2[0, 1] = float("nan")  # axis y of the second sample has no ground truth
    xi2 = torch.tensor([[0.5, 0.5, 0.5]], dtype=torch.float64)
    p = torch.cat([pred, pred2]).requires_grad_(True)
    x = torch.cat([xi, xi2]).requires_grad_(True)
    w = torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0]], dtype=torch.float64)
    total, per_axis = losses.keypoint_nll(p, x, torch.cat([gt, gt2]), weight=w, scale=32.0)
    _, one = losses.keypoint_nll(pred, xi, gt, scale=32.0)
    _, two = losses.keypoint_nll(pred2, xi2, gt, scale=32.0)
    # axis y: sample 1 only; axes x, z: both samples
    expected = torch.stack([(one[0] + two[0]) / 2, one[1], (one[2] + two[2]) / 2])
    torch.testing.assert_close(per_axis, expected)
    total.backward()
    assert torch.isfinite(p.grad).all() and torch.isfinite(x.grad).all()
    assert p.grad[1, 1].abs().sum() == 0 and x.grad[1, 1] == 0
    # (B,) weight: the whole second sample out
    _, s = losses.keypoint_nll(torch.cat([pred, pred2]), torch.cat([xi, xi2]),
                               torch.cat([gt, gt2]), weight=torch.tensor([1.0, 0.0]), scale=32.0)
    torch.testing.assert_close(s, one)


def test_keypoint_nll_shape_checks():
    kp = torch.zeros(2, 3, 14, 2)
    with pytest.raises(ValueError):
        losses.keypoint_nll(kp, torch.zeros(2, 3), torch.zeros(2, 3, 13, 2))
    with pytest.raises(ValueError):
        losses.keypoint_nll(kp, torch.zeros(2), kp)
    with pytest.raises(ValueError):
        losses.keypoint_nll(kp, torch.zeros(2, 3), kp, weight=torch.ones(3))


def test_keypoint_error_px():
    gt = torch.rand(2, 3, 14, 2) * 64
    pred = gt + torch.tensor([3.0, 4.0])  # every keypoint 5 px off
    torch.testing.assert_close(losses.keypoint_error_px(pred, gt), torch.full((2, 3), 5.0))
    pred = gt.clone()
    pred[:, :, :7] += torch.tensor([0.0, 6.0])  # half the keypoints 6 px off
    torch.testing.assert_close(losses.keypoint_error_px(pred, gt), torch.full((2, 3), 3.0))


# ----------------------------------------------------------------------------- total


def test_total_loss_combines_the_parts():
    g = torch.Generator().manual_seed(0)
    out = {"primitives": torch.rand(2, 3, 3, 8, 8, generator=g),
           "keypoints": torch.rand(2, 3, 14, 2, generator=g) * 64,
           "log_sigma": torch.randn(2, 3, generator=g)}
    prim_gt = torch.rand(2, 3, 3, 8, 8, generator=g)
    kp_gt = torch.rand(2, 3, 14, 2, generator=g) * 64
    d_fake = torch.randn(2, 3, generator=g)
    lam = {"lambda_rec": 2.0, "lambda_adv": 0.5, "lambda_kp": 0.1}
    total, parts = losses.total_loss(out, prim_gt, kp_gt, d_fake, weights=lam)
    rec = losses.reconstruction_loss(out["primitives"], prim_gt)[0]
    adv = losses.generator_loss(d_fake)
    kp = losses.keypoint_nll(out["keypoints"], out["log_sigma"], kp_gt)[0]
    torch.testing.assert_close(total, 2.0 * rec + 0.5 * adv + 0.1 * kp)
    torch.testing.assert_close(parts["rec_axis"].sum(), parts["rec"])
    torch.testing.assert_close(parts["kp_axis"].sum(), parts["kp"])
    total0, parts0 = losses.total_loss(out, prim_gt, kp_gt)  # no logits, unit weights
    assert float(parts0["adv"]) == 0.0
    torch.testing.assert_close(total0, rec + kp)
    with pytest.raises(KeyError, match="lambda_gan"):
        losses.total_loss(out, prim_gt, kp_gt, weights={"lambda_gan": 1.0})


def test_bce_reconstruction_hand_values():
    """2 x 2 one-channel image, the primitive on one pixel (target 1, predicted 0.5), the
    background predicted 0.25: BCE ln 2 there and -ln 0.75 on the 3 others, weighted w : 1."""
    pred = torch.tensor([[[[0.5, 0.25], [0.25, 0.25]]]])
    target = torch.tensor([[[[1.0, 0.0], [0.0, 0.0]]]])
    for w in (1.0, 10.0):
        expected = (w * math.log(2) - 3 * math.log(0.75)) / (w + 3)
        assert losses.axis_bce_loss(pred, target, w).item() == pytest.approx(expected, rel=1e-6)
    # through reconstruction_loss: three axes of the same image sum
    p5, t5 = pred.expand(1, 3, 1, 2, 2), target.expand(1, 3, 1, 2, 2)
    total, _ = losses.reconstruction_loss(p5, t5, kind="bce", fg_weight=10.0)
    assert total.item() == pytest.approx(3 * (10 * math.log(2) - 3 * math.log(0.75)) / 13, rel=1e-6)
    with pytest.raises(ValueError, match="paper or bce"):
        losses.reconstruction_loss(p5, t5, kind="l2")
