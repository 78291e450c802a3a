"""The public AdapNet++ variant (bss.nets.adapnet_public) and the loading of the public TF variables onto it
(bss.nets.adapnet_public_variables), against names and shapes retraced here from DeepSceneSeg/AdapNet-pp's code;
TF1's bilinear resize of its auxiliary losses against the formula."""
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from bss.config import parse_params, read_yaml
from bss.errors import ConfigError
from bss.nets import AdapNetPP, AdapNetPPPublic, CheckpointError, DispNet, build_model, load_model, save_model
from bss.nets.adapnet import LOSS_WEIGHTS
from bss.nets.adapnet_public import SamePad, drop_void, resize_bilinear_tf1, same_padding
from bss.nets.adapnet_public_variables import (TF_SCOPES, checkpoint_scope, is_trainable, load_public_variables,
                                               public_variable_shapes, public_variables)
from bss.train.supervised import segmentation_loss, supervised_loss

ROOT = Path(__file__).resolve().parents[1]
SCOPE = "resnet_v2_50"  # the public code's since 2019-03-04; resnet_v1_50 before (both load)
PUBLIC_COUNTS = {11: 30_151_558, 20: 30_177_550, 37: 30_254_934}  # the module docstring's numbers


def retraced_public_variables(outputs: int, top: str = SCOPE) -> dict[str, tuple[int, ...]]:
    """TF name -> shape of every variable the public code creates inside variable_scope `top`, retraced call by
    call from AdapNet_pp._setup and network_base's conv_batchN_relu, aconv_batchN_relu, tconv2d and unit_0/1/3/4
    (their own scopes)."""
    found = {}

    def bn(scope, c):
        for name in ("gamma", "beta", "moving_mean", "moving_variance"):
            found[f"{top}/{scope}/BatchNorm/{name}"] = (c,)

    def kernel(scope, shape):
        found[f"{top}/{scope}/weights"] = shape

    def conv_bn(scope, k, cin, cout):  # conv_batchN_relu and aconv_batchN_relu
        kernel(scope, (k, k, cin, cout))
        bn(scope, cout)

    def tconv_bn(scope, k, cin, cout):  # tconv2d's [k, k, out_channels, in_channels], then batch_norm
        kernel(scope, (k, k, cout, cin))
        bn(scope, cout)

    def unit(block, u, cin, out, shortcut_in=None, preact=None):
        if preact is not None:  # the `x_bn` BatchNorm, scoped under another unit's conv3
            bn(preact, cin)
        s = f"block{block}/unit_{u}/bottleneck_v1"
        conv_bn(f"{s}/conv1", 1, cin, out // 4)
        conv_bn(f"{s}/conv2", 3, out // 4, out // 4)  # split_conv2d: one kernel too
        kernel(f"{s}/conv3", (1, 1, out // 4, out))
        if shortcut_in is not None:
            kernel(f"{s}/shortcut", (1, 1, shortcut_in, out))

    def prev(block, u):
        return f"block{block}/unit_{u}/bottleneck_v1/conv3"

    bn("conv0", 3)
    conv_bn("conv1", 7, 3, 64)
    unit(1, 1, 64, 256, shortcut_in=64)  # unit_0: the shortcut takes conv1's 64 channels
    for u in (2, 3):
        unit(1, u, 256, 256, preact=prev(1, u - 1))
    bn(prev(1, 3), 256)
    unit(2, 1, 256, 512, shortcut_in=256)
    for u in (2, 3, 4):
        unit(2, u, 512, 512, preact=prev(2, u - 1))
    bn(prev(2, 4), 512)
    unit(3, 1, 512, 1024, shortcut_in=512)
    for u in range(2, 7):
        unit(3, u, 1024, 1024, preact=prev(3, u - 1))
    unit(4, 1, 1024, 2048, shortcut_in=1024, preact=prev(3, 6))
    for u in (2, 3):
        unit(4, u, 2048, 2048, preact=prev(4, u - 1))
    bn(prev(4, 3), 2048)
    conv_bn("conv32", 1, 256, 24)
    conv_bn("conv174", 1, 512, 24)
    conv_bn("conv256", 1, 2048, 256)
    for names in (("conv70", "conv7", "conv247", "conv71"), ("conv80", "conv8", "conv248", "conv81"),
                  ("conv90", "conv9", "conv249", "conv91")):
        conv_bn(names[0], 1, 2048, 64)
        conv_bn(names[1], 3, 64, 64)
        conv_bn(names[2], 3, 64, 64)
        conv_bn(names[3], 1, 64, 256)
    conv_bn("conv57", 1, 2048, 256)
    conv_bn("conv10", 1, 5 * 256, 256)
    tconv_bn("conv41", 4, 256, 256)
    conv_bn("conv89", 3, 256 + 24, 256)
    conv_bn("conv96", 3, 256, 256)
    tconv_bn("conv16", 4, 256, 256)
    conv_bn("conv88", 3, 256 + 24, 256)
    conv_bn("conv95", 3, 256, 256)
    conv_bn("conv78", 1, 256, outputs)
    tconv_bn("conv5", 8, outputs, outputs)
    conv_bn("conv911", 1, 256, outputs)
    conv_bn("conv912", 1, 256, outputs)
    return found


def random_variables(shapes: dict[str, tuple[int, ...]], seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {name: rng.uniform(0.5, 1.5, shape).astype(np.float32) for name, shape in shapes.items()}


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model("adapnet", variant="public", num_classes=11)


@pytest.fixture(scope="module")
def loaded(model):
    tensors = random_variables(retraced_public_variables(12))
    load_public_variables(model, tensors)
    return model, tensors


# --- names and shapes ------------------------------------------------------------------------------------------

def test_the_variable_map_is_the_public_codes(model):
    assert public_variable_shapes(model) == retraced_public_variables(12)
    # the names before 2019-03-04: the same below the scope
    assert public_variable_shapes(model, "resnet_v1_50") == retraced_public_variables(12, "resnet_v1_50")
    assert TF_SCOPES == ("resnet_v1_50", "resnet_v2_50")
    with pytest.raises(ValueError, match=r"scope: expected one of \['resnet_v1_50', 'resnet_v2_50'\], got 'resnet_50'"):
        public_variables(model, "resnet_50")


def test_a_few_variables_written_out_from_the_public_code(model):
    shapes = public_variable_shapes(model)
    assert len(shapes) == 388 and not any(name.endswith("/biases") for name in shapes)
    assert shapes[f"{SCOPE}/conv0/BatchNorm/moving_mean"] == (3,)
    assert shapes[f"{SCOPE}/conv1/weights"] == (7, 7, 3, 64)
    assert shapes[f"{SCOPE}/block1/unit_1/bottleneck_v1/shortcut/weights"] == (1, 1, 64, 256)
    assert shapes[f"{SCOPE}/block2/unit_1/bottleneck_v1/conv2/weights"] == (3, 3, 128, 128)
    assert shapes[f"{SCOPE}/block3/unit_6/bottleneck_v1/conv3/BatchNorm/gamma"] == (1024,)
    assert shapes[f"{SCOPE}/block4/unit_1/bottleneck_v1/shortcut/weights"] == (1, 1, 1024, 2048)
    assert shapes[f"{SCOPE}/conv7/weights"] == (3, 3, 64, 64)
    assert shapes[f"{SCOPE}/conv57/BatchNorm/moving_variance"] == (256,)
    assert shapes[f"{SCOPE}/conv10/weights"] == (1, 1, 1280, 256)
    assert shapes[f"{SCOPE}/conv89/weights"] == (3, 3, 280, 256)
    assert shapes[f"{SCOPE}/conv41/weights"] == (4, 4, 256, 256)
    assert shapes[f"{SCOPE}/conv78/weights"] == (1, 1, 256, 12)
    assert shapes[f"{SCOPE}/conv5/weights"] == (8, 8, 12, 12)
    assert shapes[f"{SCOPE}/conv912/BatchNorm/beta"] == (12,)


@pytest.mark.parametrize("num_classes", sorted(PUBLIC_COUNTS))
def test_parameter_count_is_the_public_trainable_variables(num_classes):
    net = build_model("adapnet", variant="public", num_classes=num_classes)
    trainable = sum(math.prod(s) for n, s in retraced_public_variables(num_classes + 1).items() if is_trainable(n))
    assert sum(p.numel() for p in net.parameters()) == trainable == PUBLIC_COUNTS[num_classes]


# --- loading ---------------------------------------------------------------------------------------------------

def test_loading_sets_every_parameter_and_statistic_transposed(loaded):
    model, tensors = loaded
    state = model.state_dict()
    variables = public_variables(model)
    assert {v.key for v in variables.values()} == {k for k in state if not k.endswith("num_batches_tracked")}
    for name, var in variables.items():
        expected = tensors[name].transpose(3, 2, 0, 1) if tensors[name].ndim == 4 else tensors[name]
        assert np.array_equal(state[var.key].numpy(), expected), name


def test_loading_puts_kernels_where_the_public_code_uses_them(loaded):
    model, tensors = loaded
    conv1 = tensors[f"{SCOPE}/conv1/weights"]  # (h, w, in, out)
    assert torch.equal(model.conv1.weight[5, 2, 1, 6], torch.tensor(conv1[1, 6, 2, 5]))
    tconv = tensors[f"{SCOPE}/conv5/weights"]  # conv2d_transpose: (h, w, out, in)
    assert torch.equal(model.up3[0].weight[3, 7, 0, 4], torch.tensor(tconv[0, 4, 7, 3]))  # torch (in, out, h, w)
    split = tensors[f"{SCOPE}/block2/unit_4/bottleneck_v1/conv2/weights"]  # split_conv2d: outputs 64.. dilated
    assert torch.equal(model.block2[3].conv2.weight[100, 3, 2, 0], torch.tensor(split[2, 0, 3, 100]))
    gamma = tensors[f"{SCOPE}/block1/unit_3/bottleneck_v1/conv3/BatchNorm/gamma"]  # normalises res2 (b1_out)
    assert torch.equal(model.block1[2].bn3.weight, torch.from_numpy(gamma))
    pool_var = tensors[f"{SCOPE}/conv57/BatchNorm/moving_variance"]  # the image pooling's BatchNorm
    assert torch.equal(model.aspp.pool[1].running_var, torch.from_numpy(pool_var))


def test_either_scope_loads_the_same_tensors_and_is_returned(loaded):
    model, tensors = loaded
    net = build_model("adapnet", variant="public", num_classes=11)
    expected = model.state_dict()
    for scope in TF_SCOPES:
        for value in net.state_dict().values():  # parameters and statistics, all but the BatchNorm counters
            if value.is_floating_point():
                value.zero_()
        renamed = {name.replace(SCOPE, scope, 1): value for name, value in tensors.items()}
        assert load_public_variables(net, renamed) == scope == checkpoint_scope(renamed)
        assert all(torch.equal(value, expected[key]) for key, value in net.state_dict().items()), scope


def test_a_checkpoint_mixing_the_scopes_or_under_neither_is_one_error(model):
    net = model
    before = net.conv1.weight.clone()
    tensors = random_variables(retraced_public_variables(12))
    mixed = {**tensors, "resnet_v1_50/conv1/weights": tensors[f"{SCOPE}/conv1/weights"],
             "resnet_v1_50/conv57/weights/Adam": np.zeros(1)}  # a slot is not a network variable: not counted
    del mixed[f"{SCOPE}/conv1/weights"]
    with pytest.raises(CheckpointError, match=r"^the checkpoint mixes the public AdapNet\+\+'s two scope names \(1 "
                                              r"under resnet_v1_50/, e\.g\. resnet_v1_50/conv1/weights; 387 under "
                                              r"resnet_v2_50/, e\.g\. resnet_v2_50/block1/unit_1/bottleneck_v1/"
                                              r"conv1/BatchNorm/beta\); expected every network variable under one"):
        load_public_variables(net, mixed)
    unscoped = {name.split("/", 1)[1]: value for name, value in tensors.items()} | {"Global_Step": np.array(5)}
    with pytest.raises(CheckpointError, match=r"^the checkpoint has no variable under resnet_v1_50/ or resnet_v2_50/, "
                                              r"the public AdapNet\+\+'s scope names \(e\.g\. resnet_v2_50/conv1/"
                                              r"weights\); it has e\.g\. block1/unit_1/bottleneck_v1/conv1/"
                                              r"BatchNorm/beta \(388 network variables\)$"):
        load_public_variables(net, unscoped)
    with pytest.raises(CheckpointError, match=r"it has no network variable$"):
        checkpoint_scope(["Global_Step", "beta1_power"])
    assert torch.equal(net.conv1.weight, before)


def test_optimizer_slots_and_counters_are_ignored():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    before = net.bn1.num_batches_tracked.clone()
    extra = {f"{SCOPE}/conv1/weights/Adam": np.zeros((7, 7, 3, 64)), f"{SCOPE}/conv1/weights/Adam_1": np.zeros(1),
             f"{SCOPE}/conv10/weights/Momentum": np.zeros(1), "Global_Step": np.array(5), "global_step": np.array(5),
             "beta1_power": np.array(0.9), "beta2_power": np.array(0.99)}
    load_public_variables(net, {**tensors, **extra})
    assert torch.equal(net.bn1.num_batches_tracked, before)


def test_a_wrong_class_count_says_so_and_changes_nothing():
    net = build_model("adapnet", variant="public", num_classes=11)
    before = net.conv1.weight.clone()
    with pytest.raises(CheckpointError, match=r"resnet_v2_50/conv5/BatchNorm/beta: expected shape \(12,\), got "
                                              r"\(21,\) \(the checkpoint has 21 outputs, void \+ 20 classes; the "
                                              r"model has void \+ 11: build it with num_classes=20\)"):
        load_public_variables(net, random_variables(retraced_public_variables(21)))
    assert torch.equal(net.conv1.weight, before)


def test_a_wrong_shape_names_variable_expected_and_got():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    tensors[f"{SCOPE}/conv7/weights"] = np.zeros((3, 3, 64, 32), np.float32)
    with pytest.raises(CheckpointError, match=r"^resnet_v2_50/conv7/weights: expected shape \(3, 3, 64, 64\), "
                                              r"got \(3, 3, 64, 32\)$"):
        load_public_variables(net, tensors)


def test_a_missing_variable_is_named():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    del tensors[f"{SCOPE}/conv57/BatchNorm/gamma"]
    with pytest.raises(CheckpointError, match=r"resnet_v2_50/conv57/BatchNorm/gamma: missing from the checkpoint "
                                              r"\(1 of the public AdapNet\+\+'s 388 variables are\)"):
        load_public_variables(net, tensors)


def test_a_variable_without_a_place_is_named():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    tensors[f"{SCOPE}/conv57/biases"] = np.zeros(256, np.float32)
    with pytest.raises(CheckpointError, match=r"^resnet_v2_50/conv57/biases: no variable of the public AdapNet\+\+ "
                                              r"has this name"):
        load_public_variables(net, tensors)
    with pytest.raises(TypeError, match="expected an AdapNetPPPublic, got AdapNetPP"):
        load_public_variables(AdapNetPP(11, 0.0625), tensors)


# --- TF semantics, by hand -------------------------------------------------------------------------------------

def test_same_padding_puts_the_odd_row_after():
    assert same_padding(4, 3, 2) == (0, 1)
    assert same_padding(64, 7, 2) == (2, 3)  # the stem's 7x7
    assert same_padding(5, 3, 2) == (1, 1)
    assert same_padding(64, 1, 2) == (0, 0)  # the strided 1x1 shortcuts
    assert same_padding(8, 3, 1) == (1, 1)


def tf1_resize_by_the_formula(x: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """TF1 resize_bilinear (align_corners=False, half_pixel_centers=False) written out pixel by pixel in float32:
    output (y, x) samples the input at (y * in_h / out_h, x * in_w / out_w), its lower neighbours floor(src),
    its upper ones min(ceil(src), in - 1); top = tl + (tr - tl) * x_lerp, bottom likewise, then along y."""
    in_h, in_w = x.shape[-2:]
    out = np.empty(x.shape[:-2] + (out_h, out_w), np.float32)
    sy, sx = np.float32(in_h) / np.float32(out_h), np.float32(in_w) / np.float32(out_w)
    for oy in range(out_h):
        fy = np.float32(oy) * sy
        y0, y1, ly = int(np.floor(fy)), min(int(np.ceil(fy)), in_h - 1), fy - np.floor(fy)
        for ox in range(out_w):
            fx = np.float32(ox) * sx
            x0, x1, lx = int(np.floor(fx)), min(int(np.ceil(fx)), in_w - 1), fx - np.floor(fx)
            top = x[..., y0, x0] + (x[..., y0, x1] - x[..., y0, x0]) * lx
            bottom = x[..., y1, x0] + (x[..., y1, x1] - x[..., y1, x0]) * lx
            out[..., oy, ox] = top + (bottom - top) * ly
    return out


def test_tf1_resize_known_values_and_gradient():
    x = torch.tensor([[0.0, 1.0], [2.0, 3.0]]).view(1, 1, 2, 2).requires_grad_()
    y = resize_bilinear_tf1(x, (4, 4))
    # rows sample input rows at 0, 0.5, 1, 1.5 -> clamped to 1; columns likewise
    assert y[0, 0].tolist() == [[0.0, 0.5, 1.0, 1.0], [1.0, 1.5, 2.0, 2.0], [2.0, 2.5, 3.0, 3.0],
                                [2.0, 2.5, 3.0, 3.0]]
    # torch's half-pixel centres sample at (d + 0.5) / 2 - 0.5 = -0.25 (clamped), 0.25, 0.75, 1.25 (clamped)
    half_pixel = F.interpolate(x.detach(), size=(4, 4), mode="bilinear", align_corners=False)
    assert half_pixel[0, 0, 0].tolist() == [0.0, 0.25, 0.75, 1.0]
    y.sum().backward()
    # each input row's weights over the output rows: 1 + 0.5 = 1.5 and 0.5 + 1 + 1 = 2.5; the gradient their product
    assert x.grad[0, 0].tolist() == [[2.25, 3.75], [3.75, 6.25]]


@pytest.mark.parametrize("shape, size", [((2, 3, 4, 8), (16, 32)), ((1, 2, 2, 4), (16, 32)), ((1, 2, 5, 7), (9, 16)),
                                         ((1, 1, 7, 9), (3, 4))])
def test_tf1_resize_is_the_formula(shape, size):
    x = torch.randn(shape, generator=torch.Generator().manual_seed(0))
    assert np.array_equal(resize_bilinear_tf1(x, size).numpy(), tf1_resize_by_the_formula(x.numpy(), *size))


@pytest.mark.parametrize("factor, shift", [(4, 1.5), (8, 3.5)])
def test_tf1_resize_sits_before_torchs_bilinear(factor, shift):
    """A ramp upsampled x4 (x8), as the aux heads are: TF1 gives d / factor at output d, torch's half-pixel bilinear
    (d + 0.5) / factor - 0.5, the same ramp `shift` pixels later."""
    ramp = torch.arange(6.0).view(1, 1, 1, 6)
    d = torch.arange(6 * factor, dtype=torch.float32)
    tf1 = resize_bilinear_tf1(ramp, (1, 6 * factor))[0, 0, 0]
    half_pixel = F.interpolate(ramp, size=(1, 6 * factor), mode="bilinear", align_corners=False)[0, 0, 0]
    inside = slice(factor, 5 * factor)
    assert torch.equal(tf1, (d / factor).clamp_max(5.0))  # held at the last pixel past it
    assert torch.equal(half_pixel[inside], (d[inside] - shift) / factor)


def test_the_public_variants_aux_losses_upsample_as_tf1():
    torch.manual_seed(0)
    model = build_model("adapnet", variant="public", num_classes=11).train()
    model.set_dropout(False)  # the same logits in both passes; BatchNorm on the batch's statistics, as in stage 1
    depth_net = DispNet(0.0625)
    images = torch.rand(2, 1, 3, 32, 64)
    labels = torch.randint(0, 11, (2, 1, 32, 64))
    labels[:, :, :4] = 255  # some void
    batch = {"images": images, "depth": torch.full((2, 1, 1, 32, 64), 10.0), "labels": labels}
    nets = {"depth": depth_net.eval(), "seg": model}
    with torch.no_grad():
        _, terms = supervised_loss(nets, batch)
        logits = model(images[:, 0])
        target = labels[:, 0]
        valid = (target != 255).sum()
        by_hand = sum(w * F.cross_entropy(resize_bilinear_tf1(z, (32, 64)) if z.shape[-1] != 64 else z, target,
                                          ignore_index=255, reduction="sum") / valid
                      for w, z in zip(LOSS_WEIGHTS, logits))
        torch_way = segmentation_loss(logits, target, "torchvision")
    assert torch.allclose(terms["segmentation"], by_hand, rtol=1e-6, atol=0)
    assert segmentation_loss(logits, target, "public") == terms["segmentation"]
    assert abs(torch_way - by_hand) > 1e-4  # the half-pixel upsampling gives another loss


def test_stride_2_conv_on_4x4_pads_bottom_right_as_tf():
    x = torch.arange(16.0).view(1, 1, 4, 4)
    # TF 'SAME': output 2x2, one padded row and column, both after: windows rows/cols {0, 1, 2} and {2, 3, pad}.
    y = F.conv2d(SamePad(3, 2)(x), torch.ones(1, 1, 3, 3), stride=2)
    assert y.flatten().tolist() == [45.0, 39.0, 66.0, 50.0]


def test_stem_and_strided_units_use_tf_padding(model):
    x = -1.0 - torch.arange(16.0).view(1, 1, 4, 4)  # all negative: a zero padding would show
    assert model.pool(x).flatten().tolist() == [-1.0, -3.0, -9.0, -11.0]
    assert (model.pad1.kernel, model.pad1.stride, model.conv1.padding) == (7, 2, (0, 0))
    for block in model.blocks():
        for unit in block:
            strided = unit.conv2.stride == (2, 2) if hasattr(unit.conv2, "stride") else False
            assert isinstance(unit.pad2, SamePad) == strided
            if strided:
                assert unit.conv2.padding == (0, 0) and unit.shortcut.stride == (2, 2)
    assert [u.conv2.stride for u in (model.block2[0], model.block3[0])] == [(2, 2), (2, 2)]


@pytest.mark.parametrize("up, crop", [("up1", slice(1, 3)), ("up3", slice(2, 6))])
def test_transposed_convs_are_tfs_same_conv2d_transpose(loaded, up, crop):
    """TF's conv2d_transpose to stride x the size is the gradient of a SAME conv2d, which pads (k - s) / 2 on
    each side: from a 1x1 input, output pixel (r, c) is the input times the kernel at (r + pad, c + pad)."""
    model, tensors = loaded
    conv = getattr(model, up)[0]
    kernel = tensors[f"{SCOPE}/{'conv41' if up == 'up1' else 'conv5'}/weights"]  # (h, w, out, in)
    x = torch.zeros(1, conv.in_channels, 1, 1)
    x[0, 3] = 1.0
    y = F.conv_transpose2d(x, conv.weight, None, conv.stride, conv.padding)  # (1, out, s, s)
    assert np.array_equal(y[0].detach().numpy(), kernel[crop, crop, :, 3].transpose(2, 0, 1))


def test_input_is_bgr_0_255_into_the_input_batchnorm(loaded):
    model, _ = loaded
    seen = []
    handle = model.input_bn.register_forward_hook(lambda m, inputs, out: seen.append(inputs[0]))
    img = torch.rand(1, 3, 32, 32)
    with torch.no_grad():
        model.eval()(img)
    handle.remove()
    assert torch.equal(seen[0], img[:, [2, 1, 0]] * 255)


# --- the forward contract --------------------------------------------------------------------------------------

def test_forward_shapes_and_void_dropped(loaded):
    model, _ = loaded
    img = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        with_void = model.eval().forward_with_void(img)
        out = model(img)
    assert [tuple(z.shape) for z in with_void] == [(2, 12, 64, 64), (2, 12, 16, 16), (2, 12, 8, 8)]
    assert [tuple(z.shape) for z in out] == [(2, 11, 64, 64), (2, 11, 16, 16), (2, 11, 8, 8)]
    for z, v in zip(out, with_void):
        assert z.is_contiguous() and torch.equal(z, v[:, 1:]) and torch.equal(drop_void(v), v[:, 1:])


def test_train_mode_needs_two_images_and_set_dropout_switches_res5c(model):
    model.train()
    model.set_dropout(False)
    assert model.block4[2].dropout.p == 0.0
    img = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        a, b = model(img)[0], model(img)[0]
    assert a.shape == (2, 11, 32, 32) and torch.equal(a, b)
    model.set_dropout(True)
    assert model.block4[2].dropout.p == model.dropout == 0.5
    with pytest.raises(ValueError, match=r"image-pooling BatchNorm .* needs >= 2 images per batch"):
        model(torch.rand(1, 3, 32, 32))
    model.eval()


def test_public_variant_only_at_width_one_and_known_variants():
    with pytest.raises(ValueError, match=r"width: the public AdapNet\+\+ variant has the public code's channels, "
                                         r"width 1.0 only .*got 0.125"):
        build_model("adapnet", variant="public", num_classes=11, width=0.125)
    with pytest.raises(ValueError, match=r"variant: expected one of \['torchvision', 'public'\], got 'tf'"):
        build_model("adapnet", variant="tf", num_classes=11)
    with pytest.raises(ValueError, match="pre-activation units that no torchvision ResNet-50 maps onto"):
        build_model("adapnet", variant="public", num_classes=11, init="resnet50.pth")


def test_config_checks_the_variant():
    raw = read_yaml(ROOT / "params.yaml")
    assert parse_params(raw).models.adapnet.variant == "torchvision"
    raw["models"]["adapnet"]["variant"] = "tf"
    with pytest.raises(ConfigError, match=r"models\.adapnet\.variant: expected one of \['torchvision', 'public'\]"):
        parse_params(raw)


# --- checkpoints and the default variant -----------------------------------------------------------------------

def test_checkpoints_of_another_variant_fail_clearly(tmp_path, model):
    path = tmp_path / "seg.pt"
    save_model(path, model, "adapnet", {"num_classes": 11, "variant": "public"})
    loaded, meta = load_model(path, "adapnet", {"num_classes": 11, "variant": "public"})
    assert isinstance(loaded, AdapNetPPPublic) and meta["cfg"]["variant"] == "public"
    with pytest.raises(CheckpointError, match=r"seg\.pt: holds adapnet with variant=public, expected "
                                              r"variant=torchvision"):
        load_model(path, "adapnet", {"num_classes": 11, "width": 1.0})


def test_a_checkpoint_from_before_variants_loads_as_torchvision(tmp_path):
    path = tmp_path / "old.pt"
    net = AdapNetPP(4, 0.0625)
    torch.save({"arch": "adapnet", "cfg": {"num_classes": 4, "width": 0.0625, "dropout": 0.5},
                "state_dict": net.state_dict(), "extra": {}}, path)
    loaded, meta = load_model(path, "adapnet", {"num_classes": 4, "width": 0.0625})
    assert isinstance(loaded, AdapNetPP) and meta["cfg"]["variant"] == "torchvision"


def test_the_default_variant_is_unchanged():
    net = build_model("adapnet", num_classes=11)
    assert isinstance(net, AdapNetPP) and net.variant == "torchvision"
    assert sum(p.numel() for p in net.parameters()) == 30_156_728
    keys = "\n".join(f"{k}:{tuple(v.shape)}" for k, v in net.state_dict().items())
    # sha256 of the 476 keys and shapes before the public variant existed (commit 30e692d)
    assert hashlib.sha256(keys.encode()).hexdigest() == \
        "36221aff42a9d86ad58470fabb8e0ee950975b3469df9c2bf71dec6d64d7cc0b"
