"""The public AdapNet++ variant (bss.nets.adapnet_public) and the loading of the public TF variables onto it
(bss.nets.adapnet_public_variables), against names and shapes retraced here from DeepSceneSeg/AdapNet-pp's code."""
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from bss.config import parse_params, read_yaml
from bss.errors import ConfigError
from bss.nets import AdapNetPP, AdapNetPPPublic, CheckpointError, build_model, load_model, save_model
from bss.nets.adapnet_public import SamePad, drop_void, same_padding
from bss.nets.adapnet_public_variables import (is_trainable, load_public_variables, public_variable_shapes,
                                               public_variables)

ROOT = Path(__file__).resolve().parents[1]
SCOPE = "resnet_v1_50"
PUBLIC_COUNTS = {11: 30_151_558, 20: 30_177_550, 37: 30_254_934}  # the module docstring's numbers


def retraced_public_variables(outputs: int) -> dict[str, tuple[int, ...]]:
    """TF name -> shape of every variable the public code creates, retraced call by call from AdapNet_pp._setup
    and network_base's conv_batchN_relu, aconv_batchN_relu, tconv2d and unit_0/1/3/4 (their own scopes)."""
    found = {}

    def bn(scope, c):
        for name in ("gamma", "beta", "moving_mean", "moving_variance"):
            found[f"{SCOPE}/{scope}/BatchNorm/{name}"] = (c,)

    def kernel(scope, shape):
        found[f"{SCOPE}/{scope}/weights"] = shape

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
    with pytest.raises(CheckpointError, match=r"resnet_v1_50/conv5/BatchNorm/beta: expected shape \(12,\), got "
                                              r"\(21,\) \(the checkpoint has 21 outputs, void \+ 20 classes; the "
                                              r"model has void \+ 11: build it with num_classes=20\)"):
        load_public_variables(net, random_variables(retraced_public_variables(21)))
    assert torch.equal(net.conv1.weight, before)


def test_a_wrong_shape_names_variable_expected_and_got():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    tensors[f"{SCOPE}/conv7/weights"] = np.zeros((3, 3, 64, 32), np.float32)
    with pytest.raises(CheckpointError, match=r"^resnet_v1_50/conv7/weights: expected shape \(3, 3, 64, 64\), "
                                              r"got \(3, 3, 64, 32\)$"):
        load_public_variables(net, tensors)


def test_a_missing_variable_is_named():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    del tensors[f"{SCOPE}/conv57/BatchNorm/gamma"]
    with pytest.raises(CheckpointError, match=r"resnet_v1_50/conv57/BatchNorm/gamma: missing from the checkpoint "
                                              r"\(1 of the public AdapNet\+\+'s 388 variables are\)"):
        load_public_variables(net, tensors)


def test_a_variable_without_a_place_is_named():
    net = build_model("adapnet", variant="public", num_classes=11)
    tensors = random_variables(retraced_public_variables(12))
    tensors[f"{SCOPE}/conv57/biases"] = np.zeros(256, np.float32)
    with pytest.raises(CheckpointError, match=r"^resnet_v1_50/conv57/biases: no variable of the public AdapNet\+\+ "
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
