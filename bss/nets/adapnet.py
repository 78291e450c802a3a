"""Segmentation network: AdapNet++ (Valada et al. 2019), as in its public TensorFlow code (paper §III-A).

Encoder: ResNet-50 (bottleneck units 3, 4, 6, 3; strides 1, 2, 2, 1, so output stride 16). As in the public
code, res3d (layer2[3]) and res4c-res4f (layer3[2:6]) are multiscale residual units (half of the 3x3 filters
at dilation 1, half at dilation 2) and all res5 units (layer4) use dilation 2; dropout acts on the residual
branch of res5c (layer4[2]) before the addition.
eASPP (rates 3, 6, 12) on res5: a 1x1 branch, three cascaded branches 1x1(64) -> 3x3 atrous(64) -> 3x3
atrous(64) -> 1x1(256), image pooling, concat -> 1x1(256).
Decoder: x2 up-conv -> concat 1x1(24) skip of res3 (1/8) -> two 3x3(256); x2 up-conv -> concat 1x1(24) skip of
res2 (1/4) -> two 3x3(256) -> 1x1(C); x4 up-conv. Auxiliary heads: a 1x1(C) on each x2 up-conv's output (1/8
and 1/4), trained in the public code with weights 0.5 and 0.6 (`LOSS_WEIGHTS`, main output weight 1).

Two deliberate differences from the public code, both so torchvision's ImageNet ResNet-50 maps on:
- post-activation bottlenecks named like torchvision's `resnet50` (conv1/bn1/layer1..4, Bottleneck
  conv1..3/bn1..3/downsample) instead of the public code's pre-activation units;
- ImageNet mean/std input normalisation instead of a learned input BatchNorm.
And one for robustness: the image-pooling branch has a biased 1x1 conv without BatchNorm, since BatchNorm over
a pooled (B, C, 1, 1) map fails in training on one image per process (e.g. DDP with a small global batch).
Parameters at width 1, 11 classes: 30,156,728 = 30.2M (the AdapNet++ paper: 30.2M); ResNet-50 without fc
is 23,508,032 of them.
This is the `torchvision` variant (models.adapnet.variant); bss.nets.adapnet_public has the `public` one, the
public code's own topology, which shares this module's eASPP (with its pooling BatchNorm) and decoder
(`AdapNetDecoder`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bss.config import AdapNetConfig
from bss.nets.dispnet import check_image, scale_channels

LAYERS = (3, 4, 6, 3)
STRIDES = (1, 2, 2, 1)
PLANES = (64, 128, 256, 512)
EXPANSION = 4
MULTISCALE_UNITS = {(2, 3), (3, 2), (3, 3), (3, 4), (3, 5)}  # (layer, unit): res3d, res4c-res4f
RES5_DILATION = 2
ASPP_RATES = (3, 6, 12)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
LOSS_WEIGHTS = (1.0, 0.6, 0.5)  # main, aux at 1/4, aux at 1/8 (public code: loss + 0.6 aux1 + 0.5 aux2)


class MultiscaleConv(nn.Module):
    """3x3 conv whose first half of output filters runs at dilation 1 and second half at dilation 2.

    Hand-written because torch has no per-filter dilation; the kernel stays one (out, in, 3, 3) tensor split by
    output channel at run time, like the public code's `split_conv2d`, so a ResNet conv2 kernel maps on as is.
    forward(x, weight, bias) runs another (out, in, 3, 3) kernel and bias in its place (see `conv_bn`).
    """

    def __init__(self, cin: int, cout: int, dilations: tuple[int, int] = (1, 2)):
        super().__init__()
        self.dilations = dilations
        self.weight = nn.Parameter(torch.empty(cout, cin, 3, 3))
        self.bias = None  # like a bias-free nn.Conv2d
        nn.init.kaiming_normal_(self.weight, mode="fan_in", nonlinearity="relu")

    def forward(self, x: torch.Tensor, weight: torch.Tensor | None = None,
                bias: torch.Tensor | None = None) -> torch.Tensor:
        weight = self.weight if weight is None else weight
        half = weight.shape[0] // 2
        a, b = self.dilations
        bias_a, bias_b = (None, None) if bias is None else (bias[:half], bias[half:])
        return torch.cat([F.conv2d(x, weight[:half], bias_a, padding=a, dilation=a),
                          F.conv2d(x, weight[half:], bias_b, padding=b, dilation=b)], 1)


Conv = nn.Conv2d | nn.ConvTranspose2d | MultiscaleConv


def conv_bn(conv: Conv, bn: nn.BatchNorm2d, x: torch.Tensor) -> torch.Tensor:
    """bn(conv(x)). With bn in eval mode (the teacher, evaluation, the bootstrapped student's frozen statistics)
    it runs as one convolution whose kernel and bias carry bn's scale and shift: the same function and the same
    gradients (to the kernel, gamma and beta), without BatchNorm's own pass over the activations, forward and
    backward (the student's AdapNet++ forward + backward: 79 -> about 67 ms on 2 cores)."""
    if bn.training:
        return bn(conv(x))
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)  # (C_out,)
    shift = bn.bias - bn.running_mean * scale
    if conv.bias is not None:
        shift = shift + conv.bias * scale
    if isinstance(conv, MultiscaleConv):
        return conv(x, conv.weight * scale[:, None, None, None], shift)
    if isinstance(conv, nn.ConvTranspose2d):  # kernel (C_in, C_out / groups, kh, kw)
        return F.conv_transpose2d(x, conv.weight * scale[None, :, None, None], shift, conv.stride, conv.padding,
                                  conv.output_padding, conv.groups, conv.dilation)
    return F.conv2d(x, conv.weight * scale[:, None, None, None], shift, conv.stride, conv.padding, conv.dilation,
                    conv.groups)


class ConvBN(nn.Sequential):
    """Sequential(conv, BatchNorm[, ReLU]) whose first two layers run through `conv_bn` (state-dict keys of a
    plain Sequential: 0.*, 1.*)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = conv_bn(self[0], self[1], x)
        return self[2](y) if len(self) > 2 else y


class Bottleneck(nn.Module):
    """torchvision-style ResNet bottleneck (stride on the 3x3), optionally multiscale, dilated or with dropout."""

    def __init__(self, cin: int, planes: int, stride: int = 1, dilation: int = 1, multiscale: bool = False,
                 dropout: float | None = None):
        super().__init__()
        cout = planes * EXPANSION
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        if multiscale:
            self.conv2 = MultiscaleConv(planes, planes)
        else:
            self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = ConvBN(nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout))
        self.dropout = nn.Dropout(dropout) if dropout is not None else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(conv_bn(self.conv1, self.bn1, x))
        out = self.relu(conv_bn(self.conv2, self.bn2, out))
        out = conv_bn(self.conv3, self.bn3, out)
        if self.dropout is not None:
            out = self.dropout(out)
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(out + identity)


def _conv_bn(cin: int, cout: int, kernel: int = 1, dilation: int = 1, relu: bool = True) -> ConvBN:
    pad = dilation * (kernel - 1) // 2
    layers = [nn.Conv2d(cin, cout, kernel, padding=pad, dilation=dilation, bias=False), nn.BatchNorm2d(cout)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return ConvBN(*layers)


def _upconv_bn(cin: int, cout: int, factor: int) -> ConvBN:
    # kernel 2f, padding f/2: exactly f times the input size, like the public code's SAME-padded tconv2d.
    return ConvBN(nn.ConvTranspose2d(cin, cout, 2 * factor, stride=factor, padding=factor // 2, bias=False),
                  nn.BatchNorm2d(cout))


class EASPP(nn.Module):
    """Efficient atrous spatial pyramid pooling of AdapNet++: (B, cin, h, w) -> (B, out, h, w).

    pool_batchnorm: the image-pooling branch as the public code has it, a bias-free 1x1 conv + BatchNorm + ReLU
    (the public variant); False: a biased 1x1 conv + ReLU (the torchvision variant, see the module docstring).
    """

    def __init__(self, cin: int, out: int, mid: int, rates: tuple[int, ...] = ASPP_RATES,
                 pool_batchnorm: bool = False):
        super().__init__()
        self.branch1x1 = _conv_bn(cin, out)
        self.cascades = nn.ModuleList(
            nn.Sequential(_conv_bn(cin, mid), _conv_bn(mid, mid, 3, r), _conv_bn(mid, mid, 3, r), _conv_bn(mid, out))
            for r in rates)
        if pool_batchnorm:
            self.pool = _conv_bn(cin, out)
        else:  # no BN: see the module docstring
            self.pool = nn.Sequential(nn.Conv2d(cin, out, 1), nn.ReLU(inplace=True))
        self.fuse = _conv_bn(out * (len(rates) + 2), out, relu=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.pool(x.mean(dim=(2, 3), keepdim=True)).expand(-1, -1, x.shape[2], x.shape[3])
        parts = [self.branch1x1(x), *(c(x) for c in self.cascades), pooled]
        return self.fuse(torch.cat(parts, 1))


def check_adapnet_args(num_classes: int, width: float, dropout: float) -> None:
    """Raise ValueError naming the first of AdapNet++'s constructor arguments that is out of range."""
    if num_classes < 1:
        raise ValueError(f"num_classes: expected >= 1, got {num_classes}")
    if width <= 0:
        raise ValueError(f"width: expected a positive multiplier, got {width}")
    if not 0 <= dropout < 1:
        raise ValueError(f"dropout: expected a probability in [0, 1), got {dropout}")


class AdapNetDecoder(nn.Module):
    """eASPP, decoder and auxiliary heads of AdapNet++, the same in both variants; a subclass builds the encoder.

    `_add_decoder` registers the modules on the network itself (state-dict keys aspp.*, skip_res3.*, ...);
    `_decode(res2, res3, res5)` runs them: res2 (B, c2, H/4, W/4), res3 (B, c3, H/8, W/8), res5 (B, c5, H/16,
    W/16) -> [(B, K, H, W), (B, K, H/4, W/4), (B, K, H/8, W/8)] logits over the K outputs it was built with.
    """

    def _add_decoder(self, res2_channels: int, res3_channels: int, res5_channels: int, outputs: int,
                     width: float, pool_batchnorm: bool) -> None:
        ch = lambda c: scale_channels(c, width)  # noqa: E731
        dec, skip = ch(256), ch(24)
        self.aspp = EASPP(res5_channels, dec, ch(64), pool_batchnorm=pool_batchnorm)
        self.skip_res3 = _conv_bn(res3_channels, skip, relu=False)
        self.skip_res2 = _conv_bn(res2_channels, skip, relu=False)
        self.up1 = _upconv_bn(dec, dec, 2)
        self.refine1 = nn.Sequential(_conv_bn(dec + skip, dec, 3), _conv_bn(dec, dec, 3))
        self.up2 = _upconv_bn(dec, dec, 2)
        self.refine2 = nn.Sequential(_conv_bn(dec + skip, dec, 3), _conv_bn(dec, dec, 3), _conv_bn(dec, outputs))
        self.up3 = _upconv_bn(outputs, outputs, 4)
        self.aux_quarter = _conv_bn(dec, outputs, relu=False)
        self.aux_eighth = _conv_bn(dec, outputs, relu=False)

    def _decode(self, res2: torch.Tensor, res3: torch.Tensor, res5: torch.Tensor) -> list[torch.Tensor]:
        y = self.aspp(res5)  # (B, 256w, H/16, W/16)
        up1 = self.up1(y)  # (B, 256w, H/8, W/8)
        y = self.refine1(torch.cat([up1, self.skip_res3(res3)], 1))
        up2 = self.up2(y)  # (B, 256w, H/4, W/4)
        y = self.refine2(torch.cat([up2, self.skip_res2(res2)], 1))  # (B, K, H/4, W/4)
        return [self.up3(y), self.aux_quarter(up2), self.aux_eighth(up1)]


def as_output(logits: torch.Tensor) -> torch.Tensor:
    """Logits as the losses expect them: contiguous whatever the weights' memory format (bss.nets.to_device),
    float32 under bf16 autocast too (bss.nets)."""
    return logits.float().contiguous()


class AdapNetPP(AdapNetDecoder):
    """AdapNet++ semantic segmentation with its two auxiliary outputs (paper §III-A/B), the torchvision variant.

    Args:
        num_classes: C, the number of output classes.
        width: channel multiplier for every layer but the C-channel heads (see `scale_channels`).
        dropout: drop probability on res5c's residual branch (the public code: 0.7); `set_dropout(False)`
            turns it off for the bootstrapped stage.

    forward(img): img (B, 3, H, W) in [0, 1], H and W multiples of 16 -> list of 3 logits, main first:
        [(B, C, H, W), (B, C, H/4, W/4), (B, C, H/8, W/8)]; weights for their losses: `LOSS_WEIGHTS`.
    """

    variant = "torchvision"

    def __init__(self, num_classes: int, width: float = AdapNetConfig.width,
                 dropout: float = AdapNetConfig.dropout):
        super().__init__()
        check_adapnet_args(num_classes, width, dropout)
        self.num_classes, self.width, self.dropout = num_classes, width, dropout
        ch = lambda c: scale_channels(c, width)  # noqa: E731
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.conv1 = nn.Conv2d(3, ch(64), 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(ch(64))
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        cin = ch(64)
        for li, (n, stride, planes) in enumerate(zip(LAYERS, STRIDES, PLANES), start=1):
            units = []
            for u in range(n):
                units.append(Bottleneck(
                    cin, ch(planes), stride=stride if u == 0 else 1,
                    dilation=RES5_DILATION if li == 4 else 1,
                    multiscale=(li, u) in MULTISCALE_UNITS,
                    dropout=dropout if (li, u) == (4, 2) else None))
                cin = ch(planes) * EXPANSION
            self.add_module(f"layer{li}", nn.Sequential(*units))
        self._add_decoder(ch(PLANES[0]) * EXPANSION, ch(PLANES[1]) * EXPANSION, cin, num_classes, width,
                          pool_batchnorm=False)
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                # He initialisation over the fan-in, as the public code's 'he' initializer.
                nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def set_dropout(self, enabled: bool) -> None:
        """Switch res5c's dropout on or off (off during bootstrapped training, paper §III-C)."""
        self.layer4[2].dropout.p = self.dropout if enabled else 0.0

    def forward(self, img: torch.Tensor) -> list[torch.Tensor]:
        """Class logits at full, 1/4 and 1/8 resolution; img (B, 3, H, W) in [0, 1]."""
        check_image(img)
        x = (img - self.mean) / self.std
        x = self.maxpool(self.relu(conv_bn(self.conv1, self.bn1, x)))  # (B, 64w, H/4, W/4)
        res2 = self.layer1(x)  # (B, 256w, H/4, W/4)
        res3 = self.layer2(res2)  # (B, 512w, H/8, W/8)
        res5 = self.layer4(self.layer3(res3))  # (B, 2048w, H/16, W/16)
        return [as_output(z) for z in self._decode(res2, res3, res5)]
