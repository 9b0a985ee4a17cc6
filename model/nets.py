"""Networks of PrimA6D++: ResNet encoders, segmentation, primitives, keypoints + uncertainty.

Tensor conventions (kornia-like): images are ``(B, C, H, W)`` float tensors; the three
primitive images of a crop are stacked as ``(B, 3 axes, 3 RGB, H, W)`` with the axes in the
order x, y, z (:mod:`evaluation.geometry.primitive`; ``docs/datagen.md``, "What a split
contains").

Keypoints are in crop pixel coordinates (px): x to the right, y down, the crop spanning
``[0, W] x [0, H]`` and the centre of pixel ``(row i, col j)`` lying at ``(j + 0.5, i + 0.5)``
(the BOP / bop_toolkit convention used across the project). For the 64 x 64 crops of
PrimA6D this is ``0..64`` with the crop centre at ``(32, 32)``.

Networks take *normalized* images, i.e. the output of :func:`normalize`; nothing here
downloads weights. Pre-trained weights, if any, come from a local state-dict file through
:func:`load_weights` (the ResNet parameter names are those of torchvision, so a torchvision
``resnet18/34`` state dict loads into :class:`ResNetEncoder` with ``ignore_prefixes=("fc.",)``).

The ``width`` knob scales every channel count (64 = the paper); ``width=16`` gives a model
that trains in minutes on a CPU.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from itertools import pairwise
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from evaluation.geometry.primitive import N_KEYPOINTS

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "N_AXES",
    "BasicBlock",
    "Discriminator",
    "KeypointNet",
    "PrimA6D",
    "PrimitiveNet",
    "ResNetEncoder",
    "SegNet",
    "SigmaNet",
    "binary_entropy",
    "denormalize",
    "load_weights",
    "normalize",
]

N_AXES = 3  # primitive images per crop: x, y, z
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
_BLOCKS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}


# ----------------------------------------------------------------------------- input


def normalize(rgb: Tensor) -> Tensor:
    """ImageNet normalization of RGB images, the input of :class:`SegNet` and :class:`PrimA6D`.

    Args:
        rgb: ``(..., 3, H, W)`` RGB, channels at dim -3 (e.g. ``(B, 3, H, W)`` or
            ``(3, H, W)``). Either ``uint8`` in ``0..255`` or floating point in ``[0, 1]``.
            Float input is *not* rescaled; values above 2 raise (they look like 0..255).

    Returns:
        float32 (or the input float dtype) ``(rgb01 - mean) / std`` per channel with the
        ImageNet mean (0.485, 0.456, 0.406) and std (0.229, 0.224, 0.225): roughly
        ``[-2.1, 2.6]``, black -> ``(-2.12, -2.04, -1.80)``.

    Raises:
        ValueError: the shape is not ``(..., 3, H, W)``, or float values exceed 2.
        TypeError: the dtype is neither ``uint8`` nor floating point.
    """
    if rgb.ndim < 3 or rgb.shape[-3] != 3:
        raise ValueError(f"normalize expects (..., 3, H, W) RGB, got shape {tuple(rgb.shape)}")
    if rgb.dtype == torch.uint8:
        x = rgb.to(torch.float32) / 255.0
    elif rgb.is_floating_point():
        if rgb.numel() and float(rgb.detach().amax()) > 2.0:
            raise ValueError("normalize: float input must be in [0, 1]; "
                             "pass uint8 for 0..255 images")
        x = rgb
    else:
        raise TypeError(f"normalize expects uint8 or float input, got {rgb.dtype}")
    mean = x.new_tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(3, 1, 1)
    return (x - mean) / std


def denormalize(x: Tensor) -> Tensor:
    """Inverse of :func:`normalize`: ``(..., 3, H, W)`` normalized -> float RGB in ``[0, 1]``."""
    mean = x.new_tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(3, 1, 1)
    return x * std + mean


# ----------------------------------------------------------------------------- weights


def load_weights(module: nn.Module, path: str | Path, strict: bool = True,
                 ignore_prefixes: Iterable[str] = ()) -> nn.Module:
    """Load a local state-dict file into ``module`` (never downloads).

    The file may hold a plain state dict or a checkpoint dict with the state dict under
    ``"state_dict"`` or ``"model"``; a DistributedDataParallel ``"module."`` prefix is
    stripped. Keys starting with any of ``ignore_prefixes`` (e.g. ``"fc."`` of a torchvision
    classifier) are dropped from the file before matching.

    Args:
        module: the network to fill (in place).
        path: the ``.pth`` / ``.pt`` file.
        strict: if True, missing or unexpected keys raise; shape mismatches always raise.
        ignore_prefixes: key prefixes of the file to ignore.

    Returns:
        ``module``.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is unreadable, holds no state dict, or does not match
            ``module`` (message names the file and the offending keys).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weights file not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # pickle, zip or torch errors: report them against the file
        raise ValueError(f"cannot read weights file {path}: {e}") from e
    if isinstance(obj, dict):
        for key in ("state_dict", "model"):
            if isinstance(obj.get(key), dict):
                obj = obj[key]
                break
    if not isinstance(obj, dict) or not all(isinstance(v, Tensor) for v in obj.values()):
        raise ValueError(f"weights file {path} does not hold a state dict of tensors")
    ignore = tuple(ignore_prefixes)
    state = {}
    for k, v in obj.items():
        k = k.removeprefix("module.")
        if not (ignore and k.startswith(ignore)):
            state[k] = v
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
              for k in own if k in state and state[k].shape != own[k].shape]

    def _few(keys: Sequence[str]) -> str:
        return ", ".join(keys[:8]) + (f", ... ({len(keys)} in all)" if len(keys) > 8 else "")

    problems = []
    if shapes:
        problems.append("shape mismatch " + _few(shapes))
    if strict and missing:
        problems.append("missing keys " + _few(missing))
    if strict and unexpected:
        problems.append("unexpected keys " + _few(unexpected))
    if problems:
        raise ValueError(f"weights file {path} does not match {type(module).__name__}: "
                         + "; ".join(problems))
    module.load_state_dict(state, strict=strict)
    return module


# ----------------------------------------------------------------------------- ResNet


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """ResNet basic block (He et al. 2016): two 3x3 conv-BN, identity or 1x1 projection skip.

    ``(B, cin, H, W) -> (B, cout, H / stride, W / stride)``. Parameter names follow
    torchvision (``conv1, bn1, conv2, bn2, downsample.0, downsample.1``).
    """

    expansion = 1

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = _conv3x3(cin, cout, stride)
        self.bn1 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(cout, cout)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample: nn.Module | None = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(cout))

    def forward(self, x: Tensor) -> Tensor:
        idt = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + idt)


class ResNetEncoder(nn.Module):
    """ResNet18 / ResNet34 feature extractor without the classifier (no avgpool, no fc).

    Stem: 7x7 conv stride 2 + BN + ReLU, then (``maxpool=True``, torchvision) a 3x3 max pool
    of stride 2; then ``layer1..layer4`` of 2-2-2-2 (18) or 3-4-6-3 (34) basic blocks with
    strides 1, 2, 2, 2.

    ``forward(x (B, in_channels, H, W))`` returns the list of 5 feature maps
    ``[stem, layer1, layer2, layer3, layer4]`` with channels ``.channels =
    [w, w, 2w, 4w, 8w]`` (w = ``width``; 64, 64, 128, 256, 512 for the standard nets) and
    strides 2, 4, 8, 16, 32 (``maxpool=True``) or 2, 2, 4, 8, 16 (``maxpool=False``; the
    ``stem`` entry is before the max pool). Sizes are ``ceil``-rounded for H, W not divisible.

    At width 64 with 3 input channels the parameter count equals torchvision's resnet18 /
    resnet34 minus the 1000-class fc: 11,176,512 and 21,284,672.
    """

    def __init__(self, depth: int = 34, in_channels: int = 3, width: int = 64,
                 maxpool: bool = True) -> None:
        super().__init__()
        if depth not in _BLOCKS:
            raise ValueError(f"depth must be one of {sorted(_BLOCKS)}, got {depth}")
        self.depth = depth
        self.blocks = _BLOCKS[depth]
        w = width
        self.conv1 = nn.Conv2d(in_channels, w, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(w)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1) if maxpool else nn.Identity()
        chans = (w, 2 * w, 4 * w, 8 * w)
        cin = w
        for i, (n, c) in enumerate(zip(self.blocks, chans, strict=True)):
            stride = 1 if i == 0 else 2
            layer = [BasicBlock(cin, c, stride)] + [BasicBlock(c, c) for _ in range(n - 1)]
            self.add_module(f"layer{i + 1}", nn.Sequential(*layer))
            cin = c
        self.channels = [w, *chans]
        self.strides = [2, 4, 8, 16, 32] if maxpool else [2, 2, 4, 8, 16]
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: Tensor) -> list[Tensor]:
        stem = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(self.maxpool(stem))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [stem, f1, f2, f3, f4]


def _conv_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(_conv3x3(cin, cout), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


# ----------------------------------------------------------------------------- SegNet


class SegNet(nn.Module):
    """Semantic segmentation: U-Net-like decoder on a ResNet34 encoder.

    ``forward(x (B, 3, H, W))`` with ``x = normalize(rgb)`` and H, W multiples of 32 (the
    encoder's total stride; other sizes raise) returns per-pixel class logits
    ``(B, n_classes, H, W)``, ``n_classes`` = N objects + 1 (class 0 = background by the
    caller's convention). Decoder: at each of strides 16, 8, 4, 2 a 2x bilinear upsample,
    concatenation with the encoder map of that stride and two 3x3 conv-BN-ReLU; then a last
    2x upsample to full resolution, a 3x3 conv-BN-ReLU and a 1x1 conv to the logits.
    """

    def __init__(self, n_classes: int, width: int = 64, depth: int = 34) -> None:
        super().__init__()
        if n_classes < 2:
            raise ValueError(f"n_classes must be >= 2 (objects + background), got {n_classes}")
        self.n_classes = n_classes
        self.encoder = ResNetEncoder(depth, 3, width, maxpool=True)
        c = self.encoder.channels  # [w, w, 2w, 4w, 8w] at strides 2, 4, 8, 16, 32
        dec = [c[3], c[2], c[1], c[0]]  # output channels at strides 16, 8, 4, 2
        self.up = nn.ModuleList()
        cin = c[4]
        for skip, cout in zip([c[3], c[2], c[1], c[0]], dec, strict=True):
            self.up.append(nn.Sequential(_conv_bn_relu(cin + skip, cout),
                                         _conv_bn_relu(cout, cout)))
            cin = cout
        half = max(width // 2, 8)
        self.final = nn.Sequential(_conv_bn_relu(cin, half), nn.Conv2d(half, n_classes, 1))

    def forward(self, x: Tensor) -> Tensor:
        h, w = x.shape[-2:]
        if h % 32 or w % 32:
            raise ValueError(f"SegNet input H, W must be multiples of 32, got {h}x{w}")
        feats = self.encoder(x)
        y = feats[4]
        for block, skip in zip(self.up, feats[3::-1], strict=True):
            y = F.interpolate(y, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            y = block(torch.cat([y, skip], dim=1))
        y = F.interpolate(y, size=(h, w), mode="bilinear", align_corners=False)
        return self.final(y)


# ----------------------------------------------------------------------------- primitives


class PrimitiveNet(nn.Module):
    """Crop -> 128-d code -> the x, y, z rotation-axis primitive images.

    Encoder: ResNet (34 by default) on the normalized ``(B, 3, 64, 64)`` crop, without the
    stem max pool (as the public PrimA6D code: the last map is 4x4 for a 64x64 crop),
    adaptive-average-pooled to 4x4, flattened and mapped linearly to the code (keeping the
    coarse layout, which says where the primitive lies in the crop).

    Decoder (shared): Linear(code -> 8w x 4 x 4), then four stages of 3x3 transposed conv
    stride 2 + BN + LeakyReLU(0.1) and 3x3 conv + BN + LeakyReLU(0.1), channels
    8w -> 4w -> 2w -> w -> w/2, to 64 x 64; then one 3x3 conv head per axis with a sigmoid.
    The head biases start at -3 (output ~0.05) since primitives are mostly black.

    ``forward(x)`` returns ``(primitives, code)``: primitives ``(B, 3 axes, 3 RGB, 64, 64)``
    in [0, 1], code ``(B, code_dim)``.
    The output is always 64 x 64 whatever the input size (the code has a fixed size).
    """

    out_size = 64

    def __init__(self, code_dim: int = 128, width: int = 64, depth: int = 34,
                 maxpool: bool = False, skips: bool = False) -> None:
        super().__init__()
        w = width
        self.code_dim, self.skips = code_dim, skips
        self.encoder = ResNetEncoder(depth, 3, w, maxpool=maxpool)
        self.pool = nn.AdaptiveAvgPool2d(4)
        self.to_code = nn.Linear(self.encoder.channels[-1] * 16, code_dim)
        self.c0 = 8 * w
        self.from_code = nn.Sequential(nn.Linear(code_dim, self.c0 * 16), nn.LeakyReLU(0.1, True))
        chans = [8 * w, 4 * w, 2 * w, w, max(w // 2, 4)]
        # skips: encoder maps of layer3, layer2, layer1 (4w, 2w, w channels) join the
        # decoder after its first three upsamplings (8x8, 16x16, 32x32 for a 64x64 crop)
        extra = [self.encoder.channels[3], self.encoder.channels[2], self.encoder.channels[1], 0] if skips else [0] * 4
        self.up = nn.ModuleList()
        self.fuse = nn.ModuleList()
        for (cin, cout), e in zip(pairwise(chans), extra, strict=True):
            self.up.append(nn.Sequential(
                nn.ConvTranspose2d(cin, cin, 3, stride=2, padding=1, output_padding=1, bias=False),
                nn.BatchNorm2d(cin), nn.LeakyReLU(0.1, True)))
            self.fuse.append(nn.Sequential(nn.Conv2d(cin + e, cout, 3, padding=1, bias=False),
                                           nn.BatchNorm2d(cout), nn.LeakyReLU(0.1, True)))
        self.heads = nn.ModuleList(nn.Conv2d(chans[-1], 3, 3, padding=1) for _ in range(N_AXES))
        for head in self.heads:
            nn.init.constant_(head.bias, -3.0)

    def _features(self, x: Tensor) -> tuple[Tensor, list[Tensor]]:
        feats = self.encoder(x)
        return self.to_code(self.pool(feats[-1]).flatten(1)), feats

    def encode(self, x: Tensor) -> Tensor:
        """``(B, 3, H, W)`` normalized crop -> code ``(B, code_dim)``."""
        return self._features(x)[0]

    def decode(self, code: Tensor, feats: list[Tensor] | None = None) -> Tensor:
        """Decode codes to primitive images.

        Args:
            code: ``(B, code_dim)`` codes.
            feats: the encoder maps (:class:`ResNetEncoder` output); required with
                ``skips``, ignored without.

        Returns:
            Primitives ``(B, 3 axes, 3 RGB, 64, 64)`` in [0, 1].

        Raises:
            ValueError: the net has skips and ``feats`` is None.
        """
        if self.skips and feats is None:
            raise ValueError("a PrimitiveNet with skips decodes from the encoder maps too")
        y = self.from_code(code).view(-1, self.c0, 4, 4)
        skip = [feats[3], feats[2], feats[1], None] if self.skips else [None] * 4
        for up, fuse, s in zip(self.up, self.fuse, skip, strict=True):
            y = up(y)
            if s is not None:
                if s.shape[-2:] != y.shape[-2:]:
                    s = F.interpolate(s, size=y.shape[-2:], mode="bilinear", align_corners=False)
                y = torch.cat([y, s], 1)
            y = fuse(y)
        return torch.stack([torch.sigmoid(h(y)) for h in self.heads], dim=1)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        code, feats = self._features(x)
        return self.decode(code, feats), code


class Discriminator(nn.Module):
    """DCGAN discriminator of a primitive image: real (rendered target) vs reconstructed.

    Four 4x4 stride-2 convs (w, 2w, 4w, 8w; BN after all but the first; LeakyReLU 0.2) and a
    4x4 valid conv to one logit map, averaged over space: ``(B, C, 64, 64) -> (B,)`` logits
    (no sigmoid; use :func:`model.losses.discriminator_loss`). Meant per axis with C = 3;
    a 5-D input ``(B, A, C, H, W)`` is judged per axis and gives ``(B, A)``. (The public
    PrimA6D++ code judges the 9-channel stack at once: ``in_channels=9`` on ``(B, 9, H, W)``.)
    Inputs must be at least 64 x 64 for the last conv; larger ones average the logit map.
    """

    def __init__(self, in_channels: int = 3, width: int = 64) -> None:
        super().__init__()
        w = width
        layers: list[nn.Module] = [nn.Conv2d(in_channels, w, 4, 2, 1, bias=False),
                                   nn.LeakyReLU(0.2, True)]
        for cin, cout in ((w, 2 * w), (2 * w, 4 * w), (4 * w, 8 * w)):
            layers += [nn.Conv2d(cin, cout, 4, 2, 1, bias=False), nn.BatchNorm2d(cout),
                       nn.LeakyReLU(0.2, True)]
        layers.append(nn.Conv2d(8 * w, 1, 4, 1, 0, bias=False))
        self.net = nn.Sequential(*layers)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.normal_(m.weight, 0.0, 0.02)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim == 5:
            b, a = x.shape[:2]
            return self.forward(x.flatten(0, 1)).view(b, a)
        return self.net(x).mean(dim=(1, 2, 3))


# ----------------------------------------------------------------------------- keypoints


class KeypointNet(nn.Module):
    """Primitives -> 14 keypoints per axis + one log-sigma per axis.

    Input: the three primitive images ``(B, 3, 3, H, W)`` (or already concatenated
    ``(B, 9, H, W)``), values in [0, 1], fed as they are into a ResNet (18 by default, 9
    input channels, no stem max pool: maps of 16x16, 8x8, 4x4 after layers 2-4 for 64x64).

    Two keypoint heads (``head``):

    - ``"fc"`` (the paper's regression): the last map is adaptive-average-pooled to 4x4,
      flattened, passed through Linear(-> 256) + ReLU, then ``u = Linear(256 -> 3*14*2)``:
      normalized coordinates, ``u = 0`` at the crop centre and ``u = +-1`` at the crop
      borders; ``kp_px = (W/2, H/2) * (1 + u)``. The layer starts with small weights (std
      1e-3) and zero bias, so all keypoints start at the crop centre with an O(1) gradient
      scale in u; points outside the crop remain expressible (|u| > 1).
    - ``"voting"`` (not the paper's; docs/model.md, "The keypoint head"): the maps of layers
      2-4, upsampled to layer 2's grid (16x16 for 64x64) and concatenated, go through a 3x3
      conv (64) + BN + ReLU and a 1x1 conv to 3 numbers per keypoint and cell: an offset
      ``o`` (2, in units of half the crop) and a weight logit ``a``. Each cell ``p`` (centre
      ``c_p`` px) votes ``c_p + (W/2, H/2) o_p``; the keypoint is the softmax(a)-weighted
      mean of the votes. The 1x1 conv starts with small weights (std 1e-3) and zero bias:
      every keypoint starts at the mean of the cell centres, the crop centre. Votes may
      point outside the crop.

    The sigma head (``sigma=True``) reads the head's input without gradient to it
    (``detach_sigma=True``), unconstrained, zero last bias (sigma = 1 at the start):
    ``log_sigma = MLP(256 -> 64 -> 3)`` of the fc features, or of the global mean of the
    voting map. The NLL's gradient w.r.t. xi, ``28 - exp(-xi) ||e||^2``, is orders larger
    than the keypoints' early in training; through a shared trunk it swamps Adam's step
    sizes and the keypoints stop learning (measured: benchmarks/README.md,
    "model/nets.py"). Detached, the trunk learns the keypoints and the head learns their
    uncertainty from the same features, still without labels.

    ``sigma=False`` builds no sigma head (:class:`PrimA6D` with ``sigma_input="primitives"``
    has its own, :class:`SigmaNet`).

    ``forward`` returns ``(keypoints (B, 3, 14, 2) px, log_sigma (B, 3) or None)``; keypoints
    in crop pixel coordinates (x, y), pixel centres at +0.5 (see the module docstring).
    """

    hidden = 256
    vote_channels = 64

    def __init__(self, width: int = 64, depth: int = 18, maxpool: bool = False, detach_sigma: bool = True,
                 sigma: bool = True, head: str = "fc") -> None:
        super().__init__()
        if head not in ("fc", "voting"):
            raise ValueError(f"head must be 'fc' or 'voting', got {head!r}")
        self.detach_sigma, self.head = detach_sigma, head
        self.encoder = ResNetEncoder(depth, 3 * N_AXES, width, maxpool=maxpool)
        n_out = N_AXES * N_KEYPOINTS
        if head == "fc":
            self.pool = nn.AdaptiveAvgPool2d(4)
            self.fc = nn.Sequential(nn.Linear(self.encoder.channels[-1] * 16, self.hidden),
                                    nn.ReLU(inplace=True))
            self.kp = nn.Linear(self.hidden, n_out * 2)
            sigma_in: nn.Module = nn.Identity()
            n_sigma = self.hidden
        else:
            cin = sum(self.encoder.channels[2:])
            self.fuse = nn.Sequential(nn.Conv2d(cin, self.vote_channels, 3, padding=1, bias=False),
                                      nn.BatchNorm2d(self.vote_channels), nn.ReLU(inplace=True))
            self.kp = nn.Conv2d(self.vote_channels, n_out * 3, 1)
            sigma_in = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten())
            n_sigma = self.vote_channels
        nn.init.normal_(self.kp.weight, 0.0, 1e-3)
        nn.init.zeros_(self.kp.bias)
        self.log_sigma = None
        if sigma:
            self.log_sigma = nn.Sequential(sigma_in, nn.Linear(n_sigma, 64), nn.ReLU(inplace=True),
                                           nn.Linear(64, N_AXES))
            nn.init.zeros_(self.log_sigma[-1].bias)

    def features(self, primitives: Tensor) -> Tensor:
        """The heads' input of primitives ``(B, 3, 3, H, W)`` or ``(B, 9, H, W)``: ``(B, 256)``
        (fc) or the fused map ``(B, 64, H/4, W/4)`` (voting)."""
        x = primitives.flatten(1, 2) if primitives.ndim == 5 else primitives
        feats = self.encoder(x)
        if self.head == "fc":
            return self.fc(self.pool(feats[-1]).flatten(1))
        size = feats[2].shape[-2:]
        up = [feats[2]] + [F.interpolate(f, size=size, mode="bilinear", align_corners=False) for f in feats[3:]]
        return self.fuse(torch.cat(up, 1))

    def heads(self, feat: Tensor, size: tuple[int, int]) -> tuple[Tensor, Tensor | None]:
        """Keypoints ``(B, 3, 14, 2)`` px of a crop of ``size = (H, W)`` px and log-sigma
        ``(B, 3)`` (None without a sigma head) from :meth:`features`."""
        h, w = size
        half = feat.new_tensor([w / 2.0, h / 2.0])
        if self.head == "fc":
            kp = half * (1.0 + self.kp(feat).view(-1, N_AXES, N_KEYPOINTS, 2))
        else:
            b, _, gh, gw = feat.shape
            v = self.kp(feat).view(b, N_AXES * N_KEYPOINTS, 3, gh * gw)
            ys = (torch.arange(gh, dtype=feat.dtype, device=feat.device) + 0.5) * (h / gh)
            xs = (torch.arange(gw, dtype=feat.dtype, device=feat.device) + 0.5) * (w / gw)
            cells = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), 0).reshape(2, gh * gw)
            votes = cells + half[:, None] * v[:, :, :2]  # (B, 42, 2, cells) px
            kp = (votes * torch.softmax(v[:, :, 2:], dim=-1)).sum(-1).view(b, N_AXES, N_KEYPOINTS, 2)
        if self.log_sigma is None:
            return kp, None
        return kp, self.log_sigma(feat.detach() if self.detach_sigma else feat)

    def forward(self, primitives: Tensor) -> tuple[Tensor, Tensor | None]:
        return self.heads(self.features(primitives), tuple(primitives.shape[-2:]))


def binary_entropy(p: Tensor, eps: float = 1e-4) -> Tensor:
    """Per-element binary entropy (nats) of values ``p`` in [0, 1] (any shape), clamped to
    ``[eps, 1 - eps]``: 0 for a certain 0 or 1, ln 2 at 0.5."""
    p = p.clamp(eps, 1.0 - eps)
    return -(p * p.log() + (1.0 - p) * (1.0 - p).log())


class SigmaNet(nn.Module):
    """Predicted primitives -> log-sigma per axis, from the primitive images themselves.

    Input ``(B, 3, 3, H, W)`` primitives in [0, 1]; the net reads the 9 primitive channels
    and their per-pixel :func:`binary_entropy` (18 channels): four stride-2 3x3 conv + BN +
    ReLU stages (16, 32, 64, 64 channels), global average pooling, then
    ``MLP(64 -> 64 -> 3)`` with a zero last bias (sigma = 1 at the start). Returns
    ``(B, 3)`` log-sigma, the same quantity as :class:`KeypointNet`'s head.

    Why (docs/model.md, "The CPU recipe"): a keypoint's error follows how wrong its axis's
    primitive image is, and a blurred, uncertain primitive shows it in its own pixels,
    which the keypoint net's pooled features keep only in part.
    """

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        chans = (2 * 3 * N_AXES, width, 2 * width, 4 * width, 4 * width)
        self.conv = nn.Sequential(*[nn.Sequential(nn.Conv2d(a, b, 3, 2, 1, bias=False), nn.BatchNorm2d(b),
                                                  nn.ReLU(inplace=True)) for a, b in pairwise(chans)])
        self.mlp = nn.Sequential(nn.Linear(chans[-1], 64), nn.ReLU(inplace=True), nn.Linear(64, N_AXES))
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, primitives: Tensor) -> Tensor:
        x = primitives.flatten(1, 2) if primitives.ndim == 5 else primitives
        h = self.conv(torch.cat([x, binary_entropy(x)], 1))
        return self.mlp(h.mean(dim=(2, 3)))


class PrimA6D(nn.Module):
    """PrimA6D++ pose network: :class:`PrimitiveNet` followed by :class:`KeypointNet`.

    ``forward(crops (B, 3, 64, 64))``, ``crops = normalize(rgb_crop)``, returns a dict:

    - ``primitives`` ``(B, 3, 3, 64, 64)`` in [0, 1] (axes x, y, z; RGB),
    - ``code`` ``(B, code_dim)``,
    - ``keypoints`` ``(B, 3, 14, 2)`` crop px (pixel centres at +0.5),
    - ``log_sigma`` ``(B, 3)``,
    - ``sigma_in``: what the sigma head read, without gradient: the keypoint net's features
      ``(B, 256)`` (``sigma_input="features"``, the paper's head) or the predicted primitives
      ``(B, 3, 3, 64, 64)`` (``"primitives"``: :class:`SigmaNet`); :attr:`sigma_head` maps it
      to ``log_sigma`` (the post-training sigma fit, :mod:`model.sigma_fit`, uses both).

    The keypoint net reads the *predicted* primitives. ``detach_primitives=False`` (default,
    as the public PrimA6D++ training code, which backpropagates one summed loss through
    both nets) lets the keypoint loss also shape the primitive generator; ``True`` trains
    the two parts as separate stages (the keypoint loss does not reach the PrimitiveNet).

    The discriminator is not part of this module: it has its own optimizer.
    """

    def __init__(self, width: int = 64, code_dim: int = 128, primitive_depth: int = 34,
                 keypoint_depth: int = 18, detach_primitives: bool = False,
                 maxpool: bool = False, skips: bool = False, sigma_input: str = "features",
                 keypoint_head: str = "fc") -> None:
        super().__init__()
        if sigma_input not in ("features", "primitives"):
            raise ValueError(f"sigma_input must be 'features' or 'primitives', got {sigma_input!r}")
        self.width = width
        self.detach_primitives = detach_primitives
        self.primitive_net = PrimitiveNet(code_dim, width, primitive_depth, maxpool=maxpool, skips=skips)
        self.keypoint_net = KeypointNet(width, keypoint_depth, maxpool=maxpool, sigma=sigma_input == "features",
                                        head=keypoint_head)
        self.sigma_net = SigmaNet(width) if sigma_input == "primitives" else None

    @property
    def sigma_head(self) -> nn.Module:
        """The module that maps ``forward``'s ``sigma_in`` to ``log_sigma``."""
        return self.keypoint_net.log_sigma if self.sigma_net is None else self.sigma_net

    @classmethod
    def from_config(cls, net: dict) -> PrimA6D:
        """The network of a ``net`` config section (``model.config.NetConfig`` as a dict,
        as stored in ``run.json`` and ``model.pt``).

        ``width`` and ``code_dim`` are required (KeyError); ``detach_primitives`` and
        ``skips`` default to False, ``sigma_input`` and ``keypoint_head`` to ``"features"``
        and ``"fc"`` (the weights of earlier runs); the other constructor arguments keep
        their defaults.
        """
        return cls(width=net["width"], code_dim=net["code_dim"], detach_primitives=net.get("detach_primitives", False),
                   skips=net.get("skips", False), sigma_input=net.get("sigma_input", "features"),
                   keypoint_head=net.get("keypoint_head", "fc"))

    def forward(self, crops: Tensor, keypoint_input: Tensor | None = None) -> dict[str, Tensor]:
        """Predict primitives, keypoints and their uncertainty.

        Args:
            crops: ``(B, 3, 64, 64)`` normalized crops (:func:`normalize`).
            keypoint_input: optional ``(B, 3, 3, 64, 64)`` primitives fed to the keypoint net
                instead of the predicted ones (teacher forcing during training).

        Returns:
            ``{"primitives", "code", "keypoints", "log_sigma", "sigma_in"}`` (shapes in
            the class docstring).
        """
        primitives, code = self.primitive_net(crops)
        if keypoint_input is not None:
            kp_in = keypoint_input
        else:
            kp_in = primitives.detach() if self.detach_primitives else primitives
        feat = self.keypoint_net.features(kp_in)
        keypoints, log_sigma = self.keypoint_net.heads(feat, tuple(kp_in.shape[-2:]))
        if self.sigma_net is None:
            sigma_in = feat.detach()
        else:
            sigma_in = primitives.detach()
            log_sigma = self.sigma_net(sigma_in)
        return {"primitives": primitives, "code": code, "keypoints": keypoints,
                "log_sigma": log_sigma, "sigma_in": sigma_in}
