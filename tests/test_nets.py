"""bss.nets: shapes, value ranges, dropout switch, checkpoints, ResNet initialisation, parameter counts."""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from bss.nets import (AdapNetPP, CheckpointError, DepthOutput, DispNet, PoseNet, build_model, init_from_resnet,
                      load_model, preferred_memory_format, reestimate_batchnorm, save_model, to_device)
import bss.nets.adapnet as adapnet_module
from bss.nets.adapnet import LOSS_WEIGHTS, MultiscaleConv, conv_bn

SIZES = [(64, 128), (64, 192)]
WIDTHS = {"dispnet": (0.125, 0.25), "posenet": (0.125, 0.25), "adapnet": (0.0625, 0.125)}


def _count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def _flat(out) -> list[torch.Tensor]:
    """Every output tensor of any of the three networks."""
    return out.disps + out.masks if isinstance(out, DepthOutput) else out if isinstance(out, list) else [out]


def _images(b: int, h: int, w: int, seed: int = 0) -> torch.Tensor:
    return torch.rand(b, 3, h, w, generator=torch.Generator().manual_seed(seed))


# --- shapes and value ranges ---------------------------------------------------------------------------------

@pytest.mark.parametrize("h,w", SIZES)
@pytest.mark.parametrize("width", WIDTHS["dispnet"])
@pytest.mark.parametrize("b", [1, 2])
def test_dispnet_shapes_and_ranges(b, width, h, w):
    torch.manual_seed(0)
    with torch.no_grad():
        out = DispNet(width).eval()(_images(b, h, w))
    assert isinstance(out, DepthOutput) and len(out.disps) == 4 and len(out.masks) == 4
    for s, (disp, mask) in enumerate(zip(out.disps, out.masks)):
        assert disp.shape == mask.shape == (b, 1, h // 2**s, w // 2**s)
        assert disp.min() > 0.01 and disp.max() < 10.01
        assert mask.min() > 0 and mask.max() < 1


@pytest.mark.parametrize("h,w", SIZES)
@pytest.mark.parametrize("width", WIDTHS["posenet"])
@pytest.mark.parametrize("b", [1, 2])
def test_posenet_shapes(b, width, h, w):
    frames = torch.rand(b, 3, 3, h, w)
    with torch.no_grad():
        assert PoseNet(width).eval()(frames).shape == (b, 2, 6)
        assert PoseNet(width, num_source=4)(torch.rand(b, 5, 3, h, w)).shape == (b, 4, 6)


@pytest.mark.parametrize("h,w", SIZES)
@pytest.mark.parametrize("width", WIDTHS["adapnet"])
@pytest.mark.parametrize("b", [1, 2])
def test_adapnet_shapes(b, width, h, w):
    with torch.no_grad():
        out = AdapNetPP(5, width).eval()(_images(b, h, w))
    assert [tuple(o.shape) for o in out] == [(b, 5, h, w), (b, 5, h // 4, w // 4), (b, 5, h // 8, w // 8)]
    assert LOSS_WEIGHTS == (1.0, 0.6, 0.5)


def test_other_resolutions():
    # 64x208 (KITTI stand-in in the contract) is a multiple of 16 but not 32; the paper's 128x416 and 384x768.
    for h, w in [(64, 208), (128, 416), (384, 768)]:
        with torch.no_grad():
            assert DispNet(0.125)(_images(1, h, w)).disps[3].shape == (1, 1, h // 8, w // 8)
            assert AdapNetPP(3, 0.0625).eval()(_images(1, h, w))[0].shape == (1, 3, h, w)


def test_disp_formula_bounds():
    # disp = 10 * sigmoid(x) + 0.01: saturating the heads' biases reaches the two ends of the range.
    net = DispNet(0.125)
    for bias, target in [(60.0, 10.01), (-60.0, 0.01)]:
        for i in range(1, 5):
            torch.nn.init.constant_(getattr(net, f"predict_disp{i}").bias, bias)
        with torch.no_grad():
            disps = net(_images(1, 64, 128)).disps
        for d in disps:
            torch.testing.assert_close(d, torch.full_like(d, target))


def _with_random_head(net: PoseNet) -> PoseNet:
    """The pose net starts at zero motion (a zero prediction conv); a random one makes its outputs testable."""
    nn.init.xavier_uniform_(net.pose_pred.weight)
    nn.init.uniform_(net.pose_pred.bias, -0.1, 0.1)
    return net


def test_posenet_starts_at_zero_motion_with_every_layer_alive():
    """He initialisation keeps the encoder's activations at scale through its 7 ReLUs (Xavier's fell to 0.009 rms
    after conv7, where Adam's first steps killed every unit) and the zero prediction conv outputs no motion."""
    torch.manual_seed(0)
    net = PoseNet(0.25)
    frames = torch.rand(8, 3, 3, 64, 192)
    with torch.no_grad():
        assert torch.equal(net(frames), torch.zeros(8, 2, 6))
        features = net.encoder((frames[:, [1, 0, 2]].flatten(1, 2) - 0.5) / 0.5)  # (8, C, 1, 2) after conv7
    assert features.pow(2).mean().sqrt() > 0.05
    assert (features > 0).flatten(2).any(-1).any(0).float().mean() > 0.9  # units active on some input


def test_posenet_stacks_centre_frame_first():
    net = _with_random_head(PoseNet(0.125)).eval()
    frames = torch.rand(2, 3, 3, 64, 128)
    stacked = torch.cat([frames[:, 1], frames[:, 0], frames[:, 2]], 1)
    manual = 0.01 * net.pose_pred(net.encoder((stacked - 0.5) / 0.5)).mean(dim=(2, 3)).view(2, 2, 6)
    with torch.no_grad():
        torch.testing.assert_close(net(frames), manual)


@pytest.mark.parametrize("arch,cfg,x", [
    ("dispnet", {"width": 0.125}, (2, 3, 64, 128)),
    ("posenet", {"width": 0.125}, (2, 3, 3, 64, 128)),
    ("adapnet", {"num_classes": 4, "width": 0.0625}, (1, 3, 64, 128)),  # batch 1 trains too
])
def test_every_parameter_gets_a_gradient(arch, cfg, x):
    # DistributedDataParallel fails on parameters that take no part in the loss.
    model = build_model(arch, **cfg).train()
    if arch == "posenet":  # its zero prediction conv passes no gradient to the encoder at the very first step
        _with_random_head(model)
    out = model(torch.rand(*x))
    sum(t.mean() for t in _flat(out)).backward()
    assert [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0] == []


def test_input_shape_errors():
    with pytest.raises(ValueError, match=r"img: expected shape \(B, 3, H, W\), got \(1, 1, 64, 128\)"):
        DispNet(0.125)(torch.rand(1, 1, 64, 128))
    with pytest.raises(ValueError, match=r"img: H and W must be multiples of 16, got \(64, 100\)"):
        AdapNetPP(3, 0.0625)(torch.rand(1, 3, 64, 100))
    with pytest.raises(ValueError, match=r"frames: expected shape \(B, 3, 3, H, W\), got \(1, 2, 3, 64, 128\)"):
        PoseNet(0.125)(torch.rand(1, 2, 3, 64, 128))


# --- dropout -------------------------------------------------------------------------------------------------

def test_set_dropout_makes_train_mode_deterministic():
    torch.manual_seed(0)
    net = AdapNetPP(4, 0.0625, dropout=0.5).train()
    x = _images(2, 64, 128)
    assert not torch.equal(net(x)[0], net(x)[0])  # dropout on: two passes differ
    net.set_dropout(False)
    torch.testing.assert_close(net(x)[0], net(x)[0], rtol=0, atol=0)
    net.set_dropout(True)
    assert net.layer4[2].dropout.p == 0.5


# --- build / save / load -------------------------------------------------------------------------------------

def test_build_model_errors_and_none_keys():
    assert isinstance(build_model("dispnet", width=0.125, init=None, dropout=None), DispNet)
    with pytest.raises(ValueError, match=r"posenet: unknown config keys \['dropout'\]; valid keys"):
        build_model("posenet", width=0.125, dropout=0.5)
    with pytest.raises(ValueError, match="arch: expected one of"):
        build_model("resnet")


@pytest.mark.parametrize("arch,cfg,x", [
    ("dispnet", {"width": 0.125}, (2, 3, 64, 128)),
    ("posenet", {"width": 0.125}, (2, 3, 3, 64, 128)),
    ("adapnet", {"num_classes": 4, "width": 0.0625, "dropout": 0.3}, (2, 3, 64, 128)),
])
def test_save_load_round_trip(tmp_path, arch, cfg, x):
    torch.manual_seed(1)
    model = build_model(arch, **cfg).eval()
    inp = torch.rand(*x)
    path = tmp_path / "ckpt" / "m.pt"
    save_model(path, model, arch, cfg, extra={"step": 7})
    assert sorted(p.name for p in path.parent.iterdir()) == ["m.pt"]  # no temporary file left behind
    loaded, meta = load_model(path, arch=arch, cfg=cfg)
    assert meta["arch"] == arch and meta["extra"] == {"step": 7}
    assert {k: meta["cfg"][k] for k in cfg} == cfg
    with torch.no_grad():
        a, b = model(inp), loaded.eval()(inp)
    for u, v in zip(_flat(a), _flat(b)):
        assert torch.equal(u, v)


def test_load_keeps_saved_cfg_but_takes_dropout(tmp_path):
    path = tmp_path / "seg.pt"
    save_model(path, AdapNetPP(4, 0.0625, dropout=0.5), "adapnet", {"num_classes": 4, "width": 0.0625})
    model, meta = load_model(path, cfg={"num_classes": 4, "width": 0.0625, "dropout": 0.0, "init": "x.pth"})
    assert model.dropout == 0.0 and meta["cfg"] == {"num_classes": 4, "width": 0.0625, "dropout": 0.0,
                                                    "variant": "torchvision"}


def test_load_mismatch_errors(tmp_path):
    path = tmp_path / "seg.pt"
    save_model(path, AdapNetPP(4, 0.0625), "adapnet", {"num_classes": 4, "width": 0.0625})
    with pytest.raises(CheckpointError, match=r"seg\.pt: holds arch 'adapnet' \(cfg .*\), expected arch 'dispnet'"):
        load_model(path, arch="dispnet")
    with pytest.raises(CheckpointError,
                       match=r"seg\.pt: holds adapnet with width=0.0625, expected width=0.125 \(saved cfg"):
        load_model(path, cfg={"num_classes": 4, "width": 0.125})
    with pytest.raises(CheckpointError, match=r"holds adapnet with num_classes=4, expected num_classes=11"):
        load_model(path, arch="adapnet", cfg={"num_classes": 11, "width": 0.0625})
    with pytest.raises(CheckpointError, match=r"missing\.pt: no such checkpoint file"):
        load_model(tmp_path / "missing.pt")
    torch.save({"conv1.weight": torch.zeros(1)}, tmp_path / "raw.pt")
    with pytest.raises(CheckpointError, match=r"raw\.pt: not a bss checkpoint \(expected keys arch, cfg"):
        load_model(tmp_path / "raw.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match=r"junk\.pt: cannot be read as a checkpoint file"):
        load_model(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match=r"seg\.pt: cannot build arch 'adapnet' from cfg .*unknown config keys"):
        load_model(path, cfg={"num_classes": 4, "width": 0.0625, "num_source": 2})
    blob = torch.load(path, weights_only=True)
    blob["state_dict"].pop("aux_eighth.0.weight")
    torch.save(blob, tmp_path / "cut.pt")
    with pytest.raises(CheckpointError, match=r"(?s)cut\.pt: weights do not fit arch 'adapnet' with cfg .*aux_eighth"):
        load_model(tmp_path / "cut.pt")
    with pytest.raises(ValueError, match=r"cfg does not describe the model: width=0.25 \(model: 0.0625\)"):
        save_model(tmp_path / "x.pt", AdapNetPP(4, 0.0625), "adapnet", {"num_classes": 4, "width": 0.25})
    with pytest.raises(ValueError, match="arch 'dispnet' expects a DispNet, got AdapNetPP"):
        save_model(tmp_path / "x.pt", AdapNetPP(4, 0.0625), "dispnet", {})


# --- torchvision ResNet-50 initialisation ------------------------------------------------------------------

def _torchvision_resnet50_shapes() -> dict[str, tuple[int, ...]]:
    """Key names and shapes of torchvision's resnet50().state_dict(), written out from its definition."""
    shapes: dict[str, tuple[int, ...]] = {"conv1.weight": (64, 3, 7, 7)}

    def bn(name, c):
        shapes.update({f"{name}.weight": (c,), f"{name}.bias": (c,), f"{name}.running_mean": (c,),
                       f"{name}.running_var": (c,), f"{name}.num_batches_tracked": ()})

    bn("bn1", 64)
    cin = 64
    for li, (n, planes) in enumerate(zip((3, 4, 6, 3), (64, 128, 256, 512)), start=1):
        for u in range(n):
            p = f"layer{li}.{u}"
            shapes[f"{p}.conv1.weight"] = (planes, cin, 1, 1)
            bn(f"{p}.bn1", planes)
            shapes[f"{p}.conv2.weight"] = (planes, planes, 3, 3)
            bn(f"{p}.bn2", planes)
            shapes[f"{p}.conv3.weight"] = (planes * 4, planes, 1, 1)
            bn(f"{p}.bn3", planes * 4)
            if u == 0:
                shapes[f"{p}.downsample.0.weight"] = (planes * 4, cin, 1, 1)
                bn(f"{p}.downsample.1", planes * 4)
            cin = planes * 4
    shapes.update({"fc.weight": (1000, 2048), "fc.bias": (1000,)})
    return shapes


@pytest.fixture(scope="module")
def resnet_file(tmp_path_factory):
    gen = torch.Generator().manual_seed(3)
    state = {}
    for k, s in _torchvision_resnet50_shapes().items():
        if k.endswith("num_batches_tracked"):
            state[k] = torch.tensor(100)
        elif k.endswith("running_var"):
            state[k] = torch.rand(s, generator=gen) + 0.5
        else:
            state[k] = torch.randn(s, generator=gen) * 0.1
    path = tmp_path_factory.mktemp("resnet") / "resnet50.pth"
    torch.save(state, path)
    return path, state


def test_synthetic_resnet_matches_torchvision_size(resnet_file):
    _, state = resnet_file
    assert len(state) == 320  # torchvision resnet50: 320 state-dict entries, 25,557,032 parameters
    params = sum(v.numel() for k, v in state.items() if not k.split(".")[-1].startswith(("running", "num_")))
    assert params == 25_557_032


def test_init_from_resnet_loads_the_backbone(resnet_file):
    path, state = resnet_file
    model = AdapNetPP(11, 1.0)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    loaded = init_from_resnet(model, path)
    after = model.state_dict()
    assert set(loaded) == {k for k in state if not k.startswith("fc.")}
    for k in loaded:
        assert torch.equal(after[k], state[k]), k
    for k in set(after) - set(loaded):  # eASPP, decoder and heads untouched
        assert torch.equal(after[k], before[k]), k
    assert torch.equal(model.layer3[2].conv2.weight, state["layer3.2.conv2.weight"])  # a multiscale unit


def test_init_torchvision_takes_the_file_from_torch_hubs_cache_and_checks_its_hash(resnet_file, tmp_path,
                                                                                 monkeypatch):
    import hashlib
    import shutil
    import bss.nets as nets_module
    path, state = resnet_file
    prefix = hashlib.sha256(path.read_bytes()).hexdigest()[:8]
    monkeypatch.setattr(nets_module, "TORCHVISION_RESNET50_URL", f"https://example.invalid/resnet50-{prefix}.pth")
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    (tmp_path / "hub" / "checkpoints").mkdir(parents=True)
    shutil.copy(path, tmp_path / "hub" / "checkpoints" / f"resnet50-{prefix}.pth")  # as torch.hub caches it
    model = AdapNetPP(11, 1.0)
    assert set(init_from_resnet(model, "torchvision")) == {k for k in state if not k.startswith("fc.")}
    (tmp_path / "hub" / "checkpoints" / f"resnet50-{prefix}.pth").write_bytes(b"not the weights")
    with pytest.raises(CheckpointError, match=f"sha256 .*expected {prefix}"):
        init_from_resnet(model, "torchvision")


def test_init_torchvision_offline_names_the_file_to_place(tmp_path, monkeypatch):
    from urllib.error import URLError

    def offline(url, dst, hash_prefix=None, progress=True):
        raise URLError("no route to host")
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    target = tmp_path / "hub" / "checkpoints" / "resnet50-0676ba61.pth"
    with pytest.raises(CheckpointError, match=f"could not download .*resnet50-0676ba61.pth.*place that file at "
                                              f"{target}"):
        build_model("adapnet", num_classes=11, init="torchvision")
    assert not target.exists()


def test_init_from_resnet_without_bn_counters(resnet_file, tmp_path):
    # torchvision's original resnet50 file predates BatchNorm's num_batches_tracked.
    _, state = resnet_file
    old = {k: v for k, v in state.items() if not k.endswith("num_batches_tracked")}
    torch.save(old, tmp_path / "old.pth")
    model = AdapNetPP(11, 1.0)
    assert set(init_from_resnet(model, tmp_path / "old.pth")) == {k for k in old if not k.startswith("fc.")}
    assert torch.equal(model.layer4[2].bn3.running_var, old["layer4.2.bn3.running_var"])


def test_init_from_resnet_folds_conv1_into_dispnet(resnet_file):
    path, state = resnet_file
    net = DispNet(0.25)
    assert init_from_resnet(net, path) == ["conv1.0.weight", "conv1.0.bias"]
    x = _images(1, 64, 64, seed=5)
    mean = torch.tensor((0.485, 0.456, 0.406)).view(1, 3, 1, 1)
    std = torch.tensor((0.229, 0.224, 0.225)).view(1, 3, 1, 1)
    ref = F.conv2d((x - mean) / std, state["conv1.weight"], stride=2, padding=3)
    ref = F.batch_norm(ref, state["bn1.running_mean"], state["bn1.running_var"], state["bn1.weight"],
                       state["bn1.bias"])[:, :8]
    with torch.no_grad():
        out = net.conv1[0]((x - 0.5) / 0.5)
    # Equal wherever the 7x7 window stays inside the image (the two normalisations pad with different colours).
    torch.testing.assert_close(out[..., 2:-2, 2:-2], ref[..., 2:-2, 2:-2], rtol=1e-4, atol=1e-4)


def test_init_from_resnet_errors(resnet_file, tmp_path):
    path, _ = resnet_file
    with pytest.raises(CheckpointError, match=r"resnet50\.pth: does not fit the AdapNet\+\+ backbone at width "
                                              r"0\.125 \(a torchvision ResNet-50 fits width 1\.0\)"):
        init_from_resnet(AdapNetPP(11, 0.125), path)
    torch.save({"weight": torch.zeros(3)}, tmp_path / "other.pth")
    with pytest.raises(CheckpointError, match=r"other\.pth: not a torchvision-format ResNet-50 state dict"):
        init_from_resnet(AdapNetPP(11, 0.125), tmp_path / "other.pth")
    with pytest.raises(CheckpointError, match=r"nowhere\.pth: no such ResNet-50 state dict file"):
        init_from_resnet(AdapNetPP(11, 0.125), tmp_path / "nowhere.pth")
    with pytest.raises(ValueError, match="no ResNet-50 tensor fits a PoseNet"):
        init_from_resnet(PoseNet(0.125), path)


# --- parameter counts at width 1 ---------------------------------------------------------------------------

def _conv(cin, cout, k, bias=True):
    return k * k * cin * cout + (cout if bias else 0)


def test_width_one_parameter_counts():
    # SfMLearner's DispNetS, from its layer table (conv planes, kernels, up-conv planes, iconv inputs).
    enc, ks, dec = (32, 64, 128, 256, 512, 512, 512), (7, 5, 3, 3, 3, 3, 3), (512, 512, 256, 128, 64, 32, 16)
    dispnets = sum(_conv(cin, c, k) + _conv(c, c, k) for cin, c, k in zip((3,) + enc[:-1], enc, ks))
    ups_in = (enc[-1],) + dec[:-1]
    skips = (512, 512, 256, 128, 64, 32, 0)
    dispnets += sum(_conv(i, o, 3) + _conv(o + s + (1 if j >= 4 else 0), o, 3)
                    for j, (i, o, s) in enumerate(zip(ups_in, dec, skips)))
    dispnets += sum(_conv(c, 1, 3) for c in dec[3:])
    assert dispnets == 31_596_900  # the 31.6M usually quoted for SfMLearner's depth network
    assert _count(DispNet(1.0)) == dispnets + sum(_conv(c, 1, 3) for c in dec[3:])  # + the four mask heads
    # SfMLearner's pose net without the explainability decoder.
    pose = sum(_conv(cin, c, k) for cin, c, k in zip((9, 16, 32, 64, 128, 256, 256),
                                                      (16, 32, 64, 128, 256, 256, 256), ks)) + _conv(256, 12, 1)
    assert _count(PoseNet(1.0)) == pose == 1_590_668
    # AdapNet++: the paper reports 30.2M; ResNet-50 without fc is 23,508,032 of ours.
    adap = AdapNetPP(11, 1.0)
    assert abs(_count(adap) - 30.2e6) < 0.01 * 30.2e6
    backbone = sum(p.numel() for n, p in adap.named_parameters() if n.startswith(("conv1.", "bn1.", "layer")))
    assert backbone == 25_557_032 - 2048 * 1000 - 1000


def test_disparity_heads_start_inside_the_sigmoids_working_range():
    from bss.nets.dispnet import DISP_BIAS_INIT

    torch.manual_seed(0)
    expected = 10 * torch.sigmoid(torch.tensor(DISP_BIAS_INIT)) + 0.01  # 0.30: depth 3.3 m
    grey = DispNet(width=0.125)(torch.full((1, 3, 64, 128), 0.5))  # normalises to 0: zero features
    assert torch.allclose(grey.disps[3], expected.expand_as(grey.disps[3]), atol=1e-5)  # coarsest: its bias
    for disp in DispNet(width=0.125)(torch.rand(2, 3, 64, 128)).disps:
        assert 0.1 < disp.min() and disp.max() < 1.0  # far from both flat tails (0.01 and 10.01)


def test_pose_output_scale_multiplies_the_raw_output_and_is_checked_on_load(tmp_path):
    torch.manual_seed(0)
    small, large = _with_random_head(PoseNet(width=0.125)), PoseNet(width=0.125, output_scale=0.1)
    large.load_state_dict(small.state_dict())
    frames = torch.rand(2, 3, 3, 64, 128)
    assert small(frames).abs().min() > 0 and torch.allclose(large(frames), 10 * small(frames), atol=1e-7)
    path = tmp_path / "pose.pt"
    save_model(path, large, "posenet", {"width": 0.125, "output_scale": 0.1})
    assert load_model(path, "posenet")[0].output_scale == 0.1
    with pytest.raises(CheckpointError, match="output_scale=0.1.*expected output_scale=0.01"):
        load_model(path, "posenet", {"width": 0.125})


# --- memory format --------------------------------------------------------------------------------------------

def test_channels_last_on_cpu_gives_the_same_contiguous_outputs_and_gradients(dtype):
    assert preferred_memory_format("cpu") == torch.channels_last
    assert preferred_memory_format(torch.device("cuda")) == torch.contiguous_format
    # float64 checks the layout handling exactly; float32 runs oneDNN's channels-last kernels, whose other
    # summation order differs by float32 rounding, amplified by the random networks' large activations.
    rtol = 1e-10 if dtype == torch.float64 else 1e-3
    torch.manual_seed(0)
    nets = {"dispnet": build_model("dispnet", width=0.25), "adapnet": build_model("adapnet", num_classes=5, width=0.125),
            "posenet": build_model("posenet", width=0.25)}
    frames = torch.rand(2, 3, 3, 64, 128, generator=torch.Generator().manual_seed(1), dtype=dtype)
    for arch, net in nets.items():
        net.to(dtype).eval()
        x = frames if arch == "posenet" else frames[:, 0]
        reference = _flat(net(x))
        grads_ref = torch.autograd.grad(sum(o.sum() for o in reference), list(net.parameters()), allow_unused=True)
        assert to_device(net, "cpu") is net
        conv = next(m for m in net.modules() if isinstance(m, torch.nn.Conv2d))
        assert conv.weight.is_contiguous(memory_format=torch.channels_last) and not conv.weight.is_contiguous()
        outputs = _flat(net(x))
        grads = torch.autograd.grad(sum(o.sum() for o in outputs), list(net.parameters()), allow_unused=True)
        for out, ref in zip(outputs, reference):
            assert out.is_contiguous(), arch  # the losses expect NCHW whatever the weights' layout
            torch.testing.assert_close(out, ref, rtol=rtol, atol=rtol * ref.abs().max().item())
        for g, g_ref in zip(grads, grads_ref):
            assert (g is None) == (g_ref is None)
            if g is not None and dtype == torch.float64:
                torch.testing.assert_close(g, g_ref, rtol=rtol, atol=rtol * g_ref.abs().max().item())


# --- BatchNorm folded into the convolution in eval mode ------------------------------------------------------

@pytest.mark.parametrize("kind", ["conv", "biased_conv", "multiscale", "transposed"])
def test_conv_bn_in_eval_mode_is_bn_of_conv_in_value_and_gradient(kind):
    torch.manual_seed(0)
    conv = {"conv": torch.nn.Conv2d(5, 6, 3, stride=2, padding=2, dilation=2, bias=False),
            "biased_conv": torch.nn.Conv2d(5, 6, 1),
            "multiscale": MultiscaleConv(5, 6),
            "transposed": torch.nn.ConvTranspose2d(5, 6, 4, stride=2, padding=1, bias=False)}[kind].double()
    bn = torch.nn.BatchNorm2d(6).double()
    with torch.no_grad():  # statistics and affine parameters far from the identity
        bn.running_mean.uniform_(-1, 1), bn.running_var.uniform_(0.5, 2), bn.weight.uniform_(0.5, 2)
        bn.bias.uniform_(-1, 1)
    bn.eval()
    x = torch.randn(2, 5, 8, 12, dtype=torch.float64, requires_grad=True)
    leaves = [x, *conv.parameters(), bn.weight, bn.bias]
    folded, reference = conv_bn(conv, bn, x), bn(conv(x))
    torch.testing.assert_close(folded, reference, rtol=1e-12, atol=1e-12)
    g = torch.randn_like(reference)
    for a, b in zip(torch.autograd.grad(folded, leaves, g), torch.autograd.grad(reference, leaves, g)):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    bn.train()  # training mode: plain BatchNorm with batch statistics
    torch.testing.assert_close(conv_bn(conv, bn, x), bn(conv(x)))


def test_adapnet_eval_with_folded_batchnorm_equals_the_unfolded_network(monkeypatch):
    torch.manual_seed(0)
    net = build_model("adapnet", num_classes=5, width=0.0625).double()
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            with torch.no_grad():
                m.running_mean.uniform_(-0.1, 0.1), m.running_var.uniform_(0.5, 1.5)
    net.eval()
    x = _images(2, 64, 128).double()
    folded = net(x)
    monkeypatch.setattr(adapnet_module, "conv_bn", lambda conv, bn, y: bn(conv(y)))
    for a, b in zip(folded, net(x)):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_reestimate_batchnorm_averages_the_batches_statistics_and_changes_no_weight():
    net = nn.Sequential(nn.BatchNorm2d(2, momentum=0.3), nn.Dropout(0.5))
    net[0].running_mean.fill_(5.0)
    net.train()
    net[1].train()
    weights = {k: v.clone() for k, v in net.named_parameters()}
    a = torch.tensor([1.0, 3.0, 5.0, 7.0]).view(4, 1, 1, 1).expand(4, 2, 1, 2).contiguous()  # each channel 1,3,5,7
    b = torch.full((4, 2, 1, 2), 2.0)
    reestimate_batchnorm(net, [a, b], "cpu")
    bn = net[0]
    # torch's cumulative average over the 2 batches: means 4 and 2; unbiased variances 40/7 (8 values) and 0.
    assert torch.allclose(bn.running_mean, torch.full((2,), 3.0))
    assert torch.allclose(bn.running_var, torch.full((2,), 20 / 7))
    assert not bn.training and net[1].training and bn.momentum == 0.3
    assert all(torch.equal(weights[k], v) for k, v in net.named_parameters())
