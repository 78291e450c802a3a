"""Segmentation network, `public` variant: AdapNet++ as DeepSceneSeg/AdapNet-pp's TensorFlow code builds it
(models/AdapNet_pp.py `_setup`, models/network_base.py), so that its public checkpoints (Cityscapes void + 11
classes, SUN RGB-D void + 37, ScanNet v2 void + 20) load onto it (bss.nets.adapnet_public_variables).

Where it differs from the torchvision variant (bss.nets.adapnet), each as the public code has it:
- input: the public code feeds cv2.imread's BGR bytes cast to float, 0-255 (dataset/convert_to_tfrecords.py,
  dataset/helper.py `parser`), to a learned BatchNorm (`conv0`); forward turns the project's RGB in [0, 1] into that.
- pre-activation bottlenecks (network_base's unit_0, unit_1, unit_3, unit_4): a unit adds its bias-free 1x1 conv3
  (no BatchNorm of its own) to its shortcut; the BatchNorm + ReLU that the public code names after that conv3
  (`block<b>/unit_<u>/bottleneck_v1/conv3/BatchNorm`, applied by the next unit, or after res2, res3 and res5 for
  the skips and the eASPP) is `bn3` of that unit here. The identity shortcut carries the un-normalised sum; a
  projection shortcut (each block's first unit) takes the normalised input, except block1/unit_1's (`unit_0`),
  which takes its own conv1's output.
- strides on the 3x3 of block2/unit_1 and block3/unit_1 and on their 1x1 shortcuts; TF 'SAME' padding, which for a
  stride-2 layer of a 7x7 or 3x3 kernel on an even size pads one row and column more at the bottom and right than
  at the top and left (`SamePad`); at stride 1 it is symmetric, a plain padding here.
- split 3x3s: res3d and res4c-res4f (unit_3) run the first half of their filters at dilation 1, the second half at
  dilation 2 (`MultiscaleConv`); every res5 unit (unit_4, both_atrous) runs all of them at dilation 2.
- dropout on res5c's conv3 output before the addition (`DROPOUT_UNIT`; the public keep_prob 0.3 is a drop
  probability of 0.7, `PUBLIC_DROPOUT`; here `dropout`, as in the torchvision variant).
- the auxiliary losses' upsampling: TF1's tf.image.resize_images, whose bilinear samples output pixel d of an axis
  at input coordinate d * in / out (`resize_bilinear_tf1`), not torch's half-pixel centres (bss.train.supervised).
- the eASPP's image-pooling branch has a BatchNorm (`conv57`), so training needs >= 2 images per batch.
- BatchNorm epsilon 1e-5 (torch's default), moving averages at decay 0.99 (torch momentum 0.01); no conv has a bias;
  kernels start as the public 'he' initializer's truncated normal.
The eASPP (rates 3, 6, 12) and the decoder with its skips and auxiliary heads are the torchvision variant's
(`AdapNetDecoder`, with `pool_batchnorm`): the same layers in the same order, TF's SAME-padded conv2d_transpose to
stride x the input size being torch's ConvTranspose2d(kernel 2 stride, padding stride / 2), symmetric.

Void: the public networks have void + C outputs, void first (the public `num_classes` counts void, label id 0);
`num_classes` here is C, the project's classes, which are the public ones in the public order. `forward` drops the
void logit (`drop_void`, the one place that knows where it is), because then the imported network scores as the
public one does on the pixels that are not void: evaluate.py predicts the argmax over all outputs and scores
classes 1..C only where the label is not void (`prediction[gt == 0] = 0`, compute_iou skips row 0); the argmax over
the C class logits is that prediction wherever it is not void, and the public loss never makes void a target (its
class weight is 0: `self.weights`), so training only lowers the void logit. Where the public network still predicts
void on a labelled pixel (a miss in its score) this one predicts a class; `forward_with_void` keeps all the
public outputs for scoring such a pixel as the public code does (e.g. as a wrong "other" prediction, the way
bss.evaluate.segmentation's pred_lut maps a class it does not evaluate).

Parameters (width 1; the sum of the public trainable variables, weights, gamma and beta): 30,151,558 for Cityscapes
(C = 11, 12 outputs), 30,177,550 for ScanNet v2 (C = 20, 21 outputs), 30,254,934 for SUN RGB-D (C = 37, 38 outputs).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from bss.config import AdapNetConfig
from bss.nets.adapnet import (EXPANSION, PLANES, RES5_DILATION, AdapNetDecoder, MultiscaleConv, as_output,
                              check_adapnet_args, conv_bn)
from bss.nets.dispnet import check_image

PIXEL_SCALE = 255.0  # the public code's input is uint8 values as float
TF_BN_DECAY = 0.99  # network_base's bn_decay_: moving = decay * moving + (1 - decay) * batch
# Each block's units as the public `_setup` calls them: (conv2, stride, shortcut). conv2: "plain" 3x3 (unit_0,
# unit_1), "split" (unit_3's split_conv2d), "atrous" (unit_4's both_atrous split_conv2d); shortcut: None for
# identity, "input" for a 1x1 conv of the normalised input, "conv1" for one of the unit's conv1 output (unit_0).
UNITS = (
    (("plain", 1, "conv1"), ("plain", 1, None), ("plain", 1, None)),
    (("plain", 2, "input"), ("plain", 1, None), ("plain", 1, None), ("split", 1, None)),
    (("plain", 2, "input"), ("plain", 1, None), ("split", 1, None), ("split", 1, None), ("split", 1, None),
     ("split", 1, None)),
    (("atrous", 1, "input"), ("atrous", 1, None), ("atrous", 1, None)),
)
DROPOUT_UNIT = (4, 3)  # (block, unit), 1-based as the public names: res5c, `unit_index == 2` in `_setup`
# The public code's drop probability (AdapNet_pp.py: keep_prob 0.3 while training). An imported checkpoint records
# it as its cfg's dropout, the one its weights trained with; every stage that builds a network from a checkpoint
# passes models.adapnet.dropout instead, which is what the network then trains with (bss.nets.load_model).
PUBLIC_DROPOUT = 0.7


def same_padding(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """TF 'SAME' padding of one spatial axis of `size`: (before, after); an odd total puts the extra one after."""
    out = -(-size // stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


class SamePad(nn.Module):
    """Pads x (B, C, H, W) as TF's 'SAME' does for a `kernel` x `kernel` conv or pool of `stride`, with `value`
    (-inf before a max pool: TF's max pool ignores its padding)."""

    def __init__(self, kernel: int, stride: int, value: float = 0.0):
        super().__init__()
        self.kernel, self.stride, self.value = kernel, stride, value

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        top, bottom = same_padding(x.shape[2], self.kernel, self.stride)
        left, right = same_padding(x.shape[3], self.kernel, self.stride)
        return F.pad(x, (left, right, top, bottom), value=self.value)


def _tf1_bilinear_taps(in_size: int, out_size: int, device: torch.device) -> tuple[torch.Tensor, ...]:
    """TF1 resize_bilinear's taps along one axis (image_resizer_state.h, resize_bilinear_op.cc, LegacyScaler):
    output d samples the input at src = d * scale, scale = in / out in float32, between lower = floor(src) and
    upper = min(ceil(src), in - 1) with weight lerp = src - floor(src) on upper. (out,) int64, int64, float32."""
    scale = torch.tensor(in_size / out_size, dtype=torch.float32)  # a float64 quotient rounds as float32's would
    src = torch.arange(out_size, dtype=torch.float32) * scale
    floor = torch.floor(src)
    lower = floor.long().clamp_min(0)
    upper = torch.ceil(src).long().clamp_max(in_size - 1)
    return lower.to(device), upper.to(device), (src - floor).to(device)


def resize_bilinear_tf1(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """x (B, C, h, w) resized to `size` (H, W) as TF1's tf.image.resize_images does by default (resize_bilinear,
    align_corners=False, half_pixel_centers=False), which the public code's auxiliary heads go through: no
    half-pixel offset, so a x4 upsampling sits 1.5 output pixels before torch's align_corners=False bilinear and
    a x8 one 3.5; past the last input pixel it holds that pixel. Along W first, then H, each as a + (b - a) * lerp
    (TF's order of operations); differentiable in x."""
    for dim, out_size in ((3, size[1]), (2, size[0])):
        lower, upper, lerp = _tf1_bilinear_taps(x.shape[dim], out_size, x.device)
        a, b = x.index_select(dim, lower), x.index_select(dim, upper)
        x = a + (b - a) * lerp.to(x.dtype).view([-1 if d == dim else 1 for d in range(4)])
    return x


def _conv3x3(kind: str, channels: int, stride: int) -> nn.Module:
    if kind == "split":
        return MultiscaleConv(channels, channels)  # split_conv2d(..., 3, 2, ...): halves at dilations 1 and 2
    dilation = RES5_DILATION if kind == "atrous" else 1
    padding = dilation if stride == 1 else 0  # stride 2: SamePad before it
    return nn.Conv2d(channels, channels, 3, stride=stride, padding=padding, dilation=dilation, bias=False)


class PublicUnit(nn.Module):
    """A pre-activation bottleneck of the public code. forward(x, x_act) -> (out, out_act).

    x: (B, cin, h, w), the previous unit's sum (the identity shortcut); x_act: relu(BatchNorm(x)), the branch's
    input (for block1/unit_1 both are the max pool's output). out = conv3(branch) + shortcut,
    (B, cout, h / stride, w / stride); out_act = relu(bn3(out)).
    """

    def __init__(self, cin: int, planes: int, cout: int, conv2: str = "plain", stride: int = 1,
                 shortcut: str | None = None, dropout: float | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.pad2 = SamePad(3, stride) if stride > 1 else nn.Identity()
        self.conv2 = _conv3x3(conv2, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut_from_conv1 = shortcut == "conv1"
        self.shortcut = None
        if shortcut is not None:  # 1x1 at stride 2: TF's SAME pads nothing, so no SamePad
            self.shortcut = nn.Conv2d(planes if self.shortcut_from_conv1 else cin, cout, 1, stride=stride, bias=False)
        self.dropout = nn.Dropout(dropout) if dropout is not None else None

    def forward(self, x: torch.Tensor, x_act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        reduced = self.relu(conv_bn(self.conv1, self.bn1, x_act))
        y = self.relu(conv_bn(self.conv2, self.bn2, self.pad2(reduced)))
        y = self.conv3(y)
        if self.dropout is not None:
            y = self.dropout(y)
        if self.shortcut is not None:
            x = self.shortcut(reduced if self.shortcut_from_conv1 else x_act)
        out = y + x
        return out, self.relu(self.bn3(out))


def drop_void(logits: torch.Tensor) -> torch.Tensor:
    """The project's class logits (B, C, h, w) from the public outputs (B, 1 + C, h, w), void (output 0) first."""
    return logits[:, 1:]


def _he_truncated_normal_(weight: torch.Tensor, fan_in: int) -> None:
    """The public 'he' initializer: a normal of std sqrt(2 / fan_in), redrawn beyond 2 std as TF's truncated one."""
    std = math.sqrt(2.0 / fan_in)
    nn.init.trunc_normal_(weight, std=std, a=-2 * std, b=2 * std)


class AdapNetPPPublic(AdapNetDecoder):
    """AdapNet++ of the public TensorFlow code with its two auxiliary outputs (paper §III-A/B); module docstring.

    Args:
        num_classes: C, the project's classes; the network has 1 + C outputs, void first (`forward_with_void`).
        width: 1.0 only, the public code's channels (its checkpoints' shapes).
        dropout: drop probability on res5c's residual branch (the public code: 0.7); `set_dropout(False)`
            turns it off for the bootstrapped stage.

    forward(img): img (B, 3, H, W) RGB in [0, 1], H and W multiples of 16 -> list of 3 logits, main first:
        [(B, C, H, W), (B, C, H/4, W/4), (B, C, H/8, W/8)] (void dropped); weights for their losses:
        bss.nets.adapnet.LOSS_WEIGHTS.
    """

    variant = "public"

    def __init__(self, num_classes: int, width: float = AdapNetConfig.width,
                 dropout: float = AdapNetConfig.dropout):
        super().__init__()
        check_adapnet_args(num_classes, width, dropout)
        if width != 1.0:
            raise ValueError(f"width: the public AdapNet++ variant has the public code's channels, width 1.0 only "
                             f"(its checkpoints' shapes), got {width}")
        self.num_classes, self.width, self.dropout = num_classes, width, dropout
        self.num_outputs = num_classes + 1
        self.input_bn = nn.BatchNorm2d(3)
        self.pad1 = SamePad(7, 2)
        self.conv1 = nn.Conv2d(3, PLANES[0], 7, stride=2, bias=False)
        self.bn1 = nn.BatchNorm2d(PLANES[0])
        self.relu = nn.ReLU(inplace=True)
        self.pool = nn.Sequential(SamePad(3, 2, value=-math.inf), nn.MaxPool2d(3, stride=2))
        cin = PLANES[0]
        for b, (units, planes) in enumerate(zip(UNITS, PLANES), start=1):
            block = []
            for u, (conv2, stride, shortcut) in enumerate(units, start=1):
                block.append(PublicUnit(cin, planes, planes * EXPANSION, conv2, stride, shortcut,
                                        dropout if (b, u) == DROPOUT_UNIT else None))
                cin = planes * EXPANSION
            self.add_module(f"block{b}", nn.ModuleList(block))
        self._add_decoder(PLANES[0] * EXPANSION, PLANES[1] * EXPANSION, cin, self.num_outputs, width,
                          pool_batchnorm=True)
        self._init_as_public()

    def _init_as_public(self) -> None:
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, MultiscaleConv)):
                _he_truncated_normal_(m.weight, m.weight[0].numel())  # (out, in, k, k): in * k * k
            elif isinstance(m, nn.ConvTranspose2d):
                _he_truncated_normal_(m.weight, m.weight.shape[0] * m.weight[0, 0].numel())  # tconv2d: k * k * in
            elif isinstance(m, nn.BatchNorm2d):
                m.momentum = 1 - TF_BN_DECAY

    def blocks(self) -> tuple[nn.ModuleList, ...]:
        """block1..block4 (res2..res5), each its units in order."""
        return self.block1, self.block2, self.block3, self.block4

    def set_dropout(self, enabled: bool) -> None:
        """Switch res5c's dropout on or off (off during bootstrapped training, paper §III-C)."""
        block, unit = DROPOUT_UNIT
        self.blocks()[block - 1][unit - 1].dropout.p = self.dropout if enabled else 0.0

    def _check_pooling_batch(self, img: torch.Tensor) -> None:
        if self.aspp.pool[1].training and img.shape[0] < 2:
            raise ValueError(f"img: the public AdapNet++'s image-pooling BatchNorm (eASPP conv57) sees one value per "
                             f"channel and image, so in training mode it needs >= 2 images per batch (or eval-mode "
                             f"BatchNorm); got shape {tuple(img.shape)}")

    def _public_logits(self, img: torch.Tensor) -> list[torch.Tensor]:
        check_image(img)
        self._check_pooling_batch(img)
        x = self.input_bn(img.flip(1) * PIXEL_SCALE)  # BGR 0-255, what the public code feeds its conv0
        x = self.pool(self.relu(conv_bn(self.conv1, self.bn1, self.pad1(x))))  # (B, 64, H/4, W/4)
        x_act, acts = x, []
        for block in self.blocks():
            for unit in block:
                x, x_act = unit(x, x_act)
            acts.append(x_act)
        res2, res3, _, res5 = acts  # (B, 256, H/4, W/4), (B, 512, H/8, W/8), (B, 2048, H/16, W/16)
        return self._decode(res2, res3, res5)

    def forward_with_void(self, img: torch.Tensor) -> list[torch.Tensor]:
        """All the public outputs, void first: [(B, 1 + C, H, W), (B, 1 + C, H/4, W/4), (B, 1 + C, H/8, W/8)]."""
        return [as_output(z) for z in self._public_logits(img)]

    def forward(self, img: torch.Tensor) -> list[torch.Tensor]:
        """Class logits at full, 1/4 and 1/8 resolution, void dropped; img (B, 3, H, W) RGB in [0, 1]."""
        return [as_output(drop_void(z)) for z in self._public_logits(img)]
