"""Tests of model.nets: shapes, published ResNet sizes, gradient flow, weights I/O.

Parameter counts are derived independently of the code: torchvision's resnet18 / resnet34
have 11,689,512 / 21,797,672 parameters with their 1000-class fc (512 * 1000 + 1000 =
513,000 of them), and the generic formula in ``_resnet_params`` counts a ResNet by hand:
7x7 stem conv (49 * cin * w) + BN (2w), per basic block cin -> c two 3x3 convs
(9 cin c + 9 c^2), two BNs (4c) and, where the shape changes, a 1x1 projection + BN
(cin c + 2c).

All nets here are tiny (width 4-8) so that the file runs in seconds on 2 CPU cores.
"""

from __future__ import annotations

import math

import pytest
import torch

from model import losses, nets


def _resnet_params(blocks: tuple[int, ...], cin: int, w: int) -> int:
    n = 49 * cin * w + 2 * w
    c_prev = w
    for i, nb in enumerate(blocks):
        c = w * 2 ** i
        for j in range(nb):
            ci = c_prev if j == 0 else c
            n += 9 * ci * c + 9 * c * c + 4 * c
            if j == 0 and (i > 0 or ci != c):
                n += ci * c + 2 * c
        c_prev = c
    return n


def _n_params(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


# ----------------------------------------------------------------------------- ResNet


@pytest.mark.parametrize("depth, blocks", [(18, (2, 2, 2, 2)), (34, (3, 4, 6, 3))])
def test_resnet_block_counts(depth, blocks):
    enc = nets.ResNetEncoder(depth, 3, width=4)
    assert tuple(len(getattr(enc, f"layer{i}")) for i in range(1, 5)) == blocks
    assert sum(isinstance(m, nets.BasicBlock) for m in enc.modules()) == sum(blocks)


@pytest.mark.parametrize("depth, torchvision_total", [(18, 11_689_512), (34, 21_797_672)])
def test_resnet_parameter_count_matches_torchvision(depth, torchvision_total):
    enc = nets.ResNetEncoder(depth, 3, width=64)
    assert _n_params(enc) == torchvision_total - (512 * 1000 + 1000)


@pytest.mark.parametrize("depth, blocks", [(18, (2, 2, 2, 2)), (34, (3, 4, 6, 3))])
@pytest.mark.parametrize("cin, w", [(9, 8), (3, 16)])
def test_resnet_parameter_count_formula(depth, blocks, cin, w):
    assert _n_params(nets.ResNetEncoder(depth, cin, width=w)) == _resnet_params(blocks, cin, w)


def test_resnet_standard_names_for_torchvision_weights():
    keys = set(nets.ResNetEncoder(18, 3, 4).state_dict())
    for k in ("conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight",
              "layer2.0.downsample.0.weight", "layer2.0.downsample.1.weight", "layer4.1.bn2.bias"):
        assert k in keys
    assert not any("layer1.0.downsample" in k for k in keys)  # identity skip at stride 1


@pytest.mark.parametrize("maxpool, strides", [(True, (2, 4, 8, 16, 32)), (False, (2, 2, 4, 8, 16))])
@pytest.mark.parametrize("hw", [(64, 64), (96, 128)])
def test_encoder_feature_shapes(maxpool, strides, hw):
    enc = nets.ResNetEncoder(18, 5, width=4, maxpool=maxpool)
    feats = enc(torch.randn(2, 5, *hw))
    assert enc.channels == [4, 4, 8, 16, 32]
    assert list(enc.strides) == list(strides)
    assert len(feats) == 5
    for f, c, s in zip(feats, enc.channels, strides, strict=True):
        assert f.shape == (2, c, hw[0] // s, hw[1] // s)


def test_bad_depth_raises():
    with pytest.raises(ValueError, match="depth"):
        nets.ResNetEncoder(50, 3)


# ----------------------------------------------------------------------------- nets


@pytest.mark.parametrize("hw", [(64, 64), (64, 96)])
def test_segnet_shapes(hw):
    net = nets.SegNet(n_classes=4, width=4)
    assert net(torch.randn(2, 3, *hw)).shape == (2, 4, *hw)


def test_segnet_rejects_sizes_not_multiple_of_32():
    with pytest.raises(ValueError, match="multiples of 32"):
        nets.SegNet(3, width=4)(torch.randn(2, 3, 48, 64))


@pytest.mark.parametrize("hw", [(64, 64), (96, 80)])
def test_primitive_net_shapes_and_range(hw):
    net = nets.PrimitiveNet(code_dim=16, width=4)
    prim, code = net(torch.randn(2, 3, *hw))
    assert prim.shape == (2, 3, 3, 64, 64)
    assert code.shape == (2, 16)
    assert prim.min() >= 0 and prim.max() <= 1


def test_primitive_net_skips_use_the_encoder_maps():
    """With skips the primitives depend on the encoder's spatial maps, not only on the code:
    the same code with other maps decodes differently; decoding without maps is refused."""
    torch.manual_seed(0)
    net = nets.PrimitiveNet(code_dim=16, width=4, skips=True).eval()
    x = torch.randn(2, 3, 64, 64)
    prim, code = net(x)
    assert prim.shape == (2, 3, 3, 64, 64) and code.shape == (2, 16)
    feats = net.encoder(torch.randn(2, 3, 64, 64))
    assert not torch.allclose(net.decode(code, feats), prim)
    with pytest.raises(ValueError, match="encoder maps"):
        net.decode(code)
    # a PrimA6D built from a config dict has them too
    pa = nets.PrimA6D.from_config({"width": 4, "code_dim": 16, "skips": True})
    assert pa.primitive_net.skips and not nets.PrimA6D.from_config({"width": 4, "code_dim": 16}).primitive_net.skips


def test_discriminator_shapes():
    d = nets.Discriminator(3, width=4)
    assert d(torch.rand(2, 3, 64, 64)).shape == (2,)
    assert d(torch.rand(2, 3, 3, 64, 64)).shape == (2, 3)
    assert d(torch.rand(2, 3, 96, 96)).shape == (2,)
    assert nets.Discriminator(9, width=4)(torch.rand(2, 9, 64, 64)).shape == (2,)


def test_discriminator_per_axis_is_the_same_as_separate_calls():
    d = nets.Discriminator(3, width=4).eval()
    x = torch.rand(2, 3, 3, 64, 64)
    per_axis = d(x)
    for a in range(3):
        torch.testing.assert_close(per_axis[:, a], d(x[:, a]))


@pytest.mark.parametrize("head", ["fc", "voting"])
def test_keypoint_net_shapes_and_start_at_crop_centre(head):
    net = nets.KeypointNet(width=4, head=head)
    prim = torch.rand(2, 3, 3, 64, 64)
    kp, ls = net(prim)
    assert kp.shape == (2, 3, 14, 2) and ls.shape == (2, 3)
    # small initial weights of the coordinate layer: every keypoint within 1 px of (32, 32)
    assert (kp - 32.0).abs().max() < 1.0
    net.eval()
    torch.testing.assert_close(net(prim)[0], net(prim.flatten(1, 2))[0])


def test_keypoint_net_scales_with_crop_size():
    net = nets.KeypointNet(width=4)
    with torch.no_grad():
        net.kp.weight.zero_()
        net.kp.bias.fill_(0.5)  # u = 0.5 -> (W/2, H/2) * 1.5
    kp, _ = net(torch.rand(1, 9, 64, 96))
    torch.testing.assert_close(kp, torch.tensor([72.0, 48.0]).expand(1, 3, 14, 2))


def test_voting_head_by_hand():
    """Equal weights: the mean of the cell centres (the crop centre) plus the offset, in
    units of half the crop: offset (0.5, 0.5) on a 96 x 64 crop -> (48 + 24, 32 + 16)."""
    net = nets.KeypointNet(width=4, head="voting")
    with torch.no_grad():
        net.kp.weight.zero_()
        bias = net.kp.bias.view(42, 3)
        bias[:, :2] = 0.5
        bias[:, 2] = 3.0  # the same logit in every cell: still equal weights
    kp, _ = net(torch.rand(1, 9, 64, 96))
    torch.testing.assert_close(kp, torch.tensor([72.0, 48.0]).expand(1, 3, 14, 2))


def test_voting_head_follows_the_heaviest_cell():
    """All weight on one cell with no offset: that cell's centre. Features are the fused
    map (16 x 24 cells of 4 px for 64 x 96); a logit that grows with the map's last
    coordinate channel picks the cell whose features the test sets largest."""
    net = nets.KeypointNet(width=4, head="voting").eval()
    feat = torch.zeros(1, net.vote_channels, 16, 24)
    feat[0, 0, 5, 7] = 1.0  # cell (row 5, col 7): centre (7.5 * 4, 5.5 * 4) = (30, 22) px
    with torch.no_grad():
        net.kp.weight.zero_()
        net.kp.bias.zero_()
        net.kp.weight.view(42, 3, -1)[:, 2, 0] = 1e4
    kp, _ = net.heads(feat, (64, 96))
    torch.testing.assert_close(kp, torch.tensor([30.0, 22.0]).expand(1, 3, 14, 2))


def test_keypoint_net_rejects_an_unknown_head():
    with pytest.raises(ValueError, match="'mlp'"):
        nets.KeypointNet(width=4, head="mlp")


def test_prima6d_voting_head_with_the_feature_sigma_head():
    model = nets.PrimA6D(width=4, code_dim=16, keypoint_head="voting").eval()
    out = model(torch.randn(2, 3, 64, 64))
    assert out["keypoints"].shape == (2, 3, 14, 2)
    assert out["sigma_in"].shape == (2, nets.KeypointNet.vote_channels, 16, 16)
    torch.testing.assert_close(model.sigma_head(out["sigma_in"]), out["log_sigma"])
    again = nets.PrimA6D.from_config({"width": 4, "code_dim": 16, "keypoint_head": "voting"})
    assert again.keypoint_net.head == "voting"
    assert nets.PrimA6D.from_config({"width": 4, "code_dim": 16}).keypoint_net.head == "fc"


def test_prima6d_outputs():
    model = nets.PrimA6D(width=4, code_dim=16)
    out = model(torch.randn(2, 3, 64, 64))
    assert set(out) == {"primitives", "code", "keypoints", "log_sigma", "sigma_in"}
    assert out["primitives"].shape == (2, 3, 3, 64, 64)
    assert out["code"].shape == (2, 16)
    assert out["keypoints"].shape == (2, 3, 14, 2)
    assert out["log_sigma"].shape == (2, 3)
    assert out["sigma_in"].shape == (2, nets.KeypointNet.hidden)


def test_binary_entropy_by_hand():
    h = nets.binary_entropy(torch.tensor([0.0, 0.5, 1.0, 0.25]))
    # 0 and 1 are clamped to 1e-4: -(1e-4 ln 1e-4 + (1 - 1e-4) ln(1 - 1e-4)) ~ 1.02e-3
    torch.testing.assert_close(h, torch.tensor([1.0210e-3, math.log(2), 1.0210e-3,
                                                -(0.25 * math.log(0.25) + 0.75 * math.log(0.75))]), rtol=1e-3, atol=0)


@pytest.mark.parametrize("sigma_input", ["features", "primitives"])
def test_the_sigma_head_maps_sigma_in_to_log_sigma_and_learns_from_nothing_else(sigma_input):
    model = nets.PrimA6D(width=4, code_dim=16, sigma_input=sigma_input).eval()
    out = model(torch.randn(2, 3, 64, 64))
    assert not out["sigma_in"].requires_grad or out["sigma_in"].grad_fn is None
    torch.testing.assert_close(model.sigma_head(out["sigma_in"]), out["log_sigma"])
    if sigma_input == "primitives":  # the predicted primitives, and the keypoint net has no sigma head
        torch.testing.assert_close(out["sigma_in"], out["primitives"])
        assert model.keypoint_net.log_sigma is None and isinstance(model.sigma_head, nets.SigmaNet)
    out["log_sigma"].sum().backward()  # sigma's gradient reaches its head only
    head = {id(p) for p in model.sigma_head.parameters()}
    for name, p in model.named_parameters():
        assert (p.grad is not None and p.grad.abs().sum() > 0) == (id(p) in head), name


def test_an_unknown_sigma_input_is_refused():
    with pytest.raises(ValueError, match="sigma_input"):
        nets.PrimA6D(width=4, code_dim=16, sigma_input="keypoints")


def _targets(b: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    prim = torch.zeros(b, 3, 3, 64, 64)
    prim[:, :, :, 24:40, 28:36] = 1.0
    return prim, torch.rand(b, 3, 14, 2) * 64


def test_gradients_reach_every_parameter():
    model = nets.PrimA6D(width=4, code_dim=16)
    disc = nets.Discriminator(3, width=4)
    for p in disc.parameters():
        p.requires_grad_(False)
    out = model(torch.randn(2, 3, 64, 64))
    prim_gt, kp_gt = _targets()
    total, _ = losses.total_loss(out, prim_gt, kp_gt, d_fake_logits=disc(out["primitives"]))
    total.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    assert all(p.grad is None for p in disc.parameters())


def test_segnet_gradients_reach_every_parameter():
    net = nets.SegNet(3, width=4)
    logits = net(torch.randn(2, 3, 64, 64))
    torch.nn.functional.cross_entropy(logits, torch.randint(0, 3, (2, 64, 64))).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_detached_primitives_keep_keypoint_loss_out_of_primitive_net():
    _, kp_gt = _targets()
    for detach in (True, False):
        model = nets.PrimA6D(width=4, code_dim=16, detach_primitives=detach)
        out = model(torch.randn(2, 3, 64, 64))
        kp, _ = losses.keypoint_nll(out["keypoints"], out["log_sigma"], kp_gt)
        kp.backward()
        prim_grads = [p.grad for p in model.primitive_net.parameters()]
        assert all(p.grad is not None for p in model.keypoint_net.parameters())
        if detach:
            assert all(g is None for g in prim_grads)
        else:
            assert all(g is not None for g in prim_grads)


def test_generator_and_discriminator_losses_reach_only_their_net():
    gen = nets.PrimitiveNet(code_dim=16, width=4)
    disc = nets.Discriminator(3, width=4)
    x = torch.randn(2, 3, 64, 64)
    real = torch.rand(2, 3, 3, 64, 64)

    # discriminator step: fake detached -> grads in D only
    fake, _ = gen(x)
    losses.discriminator_loss(disc(real), disc(fake.detach())).backward()
    assert all(p.grad is not None for p in disc.parameters())
    assert all(p.grad is None for p in gen.parameters())

    # generator step: D frozen -> grads in G only
    disc.zero_grad(set_to_none=True)
    for p in disc.parameters():
        p.requires_grad_(False)
    fake, _ = gen(x)
    losses.generator_loss(disc(fake)).backward()
    assert all(p.grad is None for p in disc.parameters())
    for name, p in gen.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


@pytest.mark.parametrize("head", ["fc", "voting"])
def test_keypoint_net_overfits_a_few_samples(head):
    """A handful of crops must be fitted quickly on CPU (24 px -> about 1 px)."""
    net = nets.KeypointNet(width=8, head=head)
    prim = torch.rand(4, 3, 3, 64, 64)
    kp_gt = torch.rand(4, 3, 14, 2) * 64
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(80):
        kp, ls = net(prim)
        loss, _ = losses.keypoint_nll(kp, ls, kp_gt, beta=1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    err = losses.keypoint_error_px(net(prim)[0], kp_gt).mean()
    assert err < 2.0, float(err)


# ----------------------------------------------------------------------------- normalize


def test_normalize_uint8_and_float():
    mean = torch.tensor(nets.IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(nets.IMAGENET_STD).view(3, 1, 1)
    white = torch.full((2, 3, 4, 5), 255, dtype=torch.uint8)
    black = torch.zeros(3, 4, 5, dtype=torch.uint8)
    torch.testing.assert_close(nets.normalize(white), ((1 - mean) / std).expand(2, 3, 4, 5))
    torch.testing.assert_close(nets.normalize(black), (-mean / std).expand(3, 4, 5))
    torch.testing.assert_close(nets.normalize(torch.ones(2, 3, 4, 5)), nets.normalize(white))
    # hand values for the red channel: (128/255 - 0.485) / 0.229
    mid = nets.normalize(torch.full((1, 3, 1, 1), 128, dtype=torch.uint8))
    assert math.isclose(float(mid[0, 0, 0, 0]), (128 / 255 - 0.485) / 0.229, rel_tol=1e-6)
    x = torch.rand(2, 3, 8, 8)
    torch.testing.assert_close(nets.denormalize(nets.normalize(x)), x)


def test_normalize_rejects_bad_input():
    with pytest.raises(ValueError, match="0, 1"):
        nets.normalize(torch.full((1, 3, 2, 2), 200.0))
    with pytest.raises(ValueError, match="3, H, W"):
        nets.normalize(torch.zeros(1, 4, 2, 2))
    with pytest.raises(TypeError):
        nets.normalize(torch.zeros(1, 3, 2, 2, dtype=torch.int32))


# ----------------------------------------------------------------------------- weights


def _states_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_load_weights_round_trip(tmp_path):
    src = nets.KeypointNet(width=4)
    src(torch.rand(2, 9, 64, 64))  # move the BN running statistics away from their init
    dst = nets.KeypointNet(width=4)
    assert not _states_equal(src, dst)
    f = tmp_path / "kp.pth"
    torch.save(src.state_dict(), f)
    assert nets.load_weights(dst, f) is dst
    assert _states_equal(src, dst)

    # checkpoint dict with a DistributedDataParallel prefix
    dst2 = nets.KeypointNet(width=4)
    g = tmp_path / "ckpt.pth"
    ddp = {"module." + k: v for k, v in src.state_dict().items()}
    torch.save({"epoch": 3, "state_dict": ddp}, g)
    nets.load_weights(dst2, g)
    assert _states_equal(src, dst2)


def test_load_weights_ignores_classifier_keys_when_told(tmp_path):
    enc = nets.ResNetEncoder(18, 3, width=4)
    state = dict(enc.state_dict())
    state["fc.weight"] = torch.zeros(10, 32)
    state["fc.bias"] = torch.zeros(10)
    f = tmp_path / "resnet18_cls.pth"
    torch.save(state, f)
    with pytest.raises(ValueError, match="unexpected keys fc.bias, fc.weight"):
        nets.load_weights(nets.ResNetEncoder(18, 3, width=4), f)
    nets.load_weights(nets.ResNetEncoder(18, 3, width=4), f, ignore_prefixes=("fc.",))


def test_load_weights_errors_name_the_file(tmp_path):
    net = nets.Discriminator(3, width=4)
    missing = tmp_path / "nothere.pth"
    with pytest.raises(FileNotFoundError, match="nothere.pth"):
        nets.load_weights(net, missing)

    other = tmp_path / "wide.pth"
    torch.save(nets.Discriminator(3, width=8).state_dict(), other)
    with pytest.raises(ValueError, match=r"wide\.pth.*shape mismatch"):
        nets.load_weights(net, other)

    partial = tmp_path / "partial.pth"
    sd = net.state_dict()
    sd.pop("net.0.weight")
    torch.save(sd, partial)
    with pytest.raises(ValueError, match=r"partial\.pth.*missing keys net\.0\.weight"):
        nets.load_weights(net, partial)
    nets.load_weights(net, partial, strict=False)  # allowed when not strict

    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="junk.pth"):
        nets.load_weights(net, junk)

    notdict = tmp_path / "list.pth"
    torch.save([torch.zeros(1)], notdict)
    with pytest.raises(ValueError, match=r"list\.pth.*state dict"):
        nets.load_weights(net, notdict)
