"""The training stages on tiny synthetic data: losses fall, gradients reach exactly the networks the paper
says, and the stage scripts (supervise -> freeze -> bootstrap, selfsup) write what dvc.yaml expects."""
import copy
import csv
import importlib.util
import json
import shutil
import statistics
from pathlib import Path

import pytest
import torch
import yaml
from torch import nn

from bss.config import load_params
from conftest import write_params
from bss.data.classes import CLASSES
from bss.data.snippets import FORMAT_VERSION, PreparedSplit, SnippetDataset, snippet_frame_batches
from bss.losses import RECON_TERMS, TERM_NAMES, reconstruction_errors
from bss.nets import CheckpointError, build_model, load_model, reestimate_batchnorm, save_model, to_device
from bss.train import bootstrap as bootstrap_module
from bss.train.bootstrap import (PAPER_WIDTH, BootstrapLoss, PoseWarmupLoss, camera_ratio, freeze, teacher_disparity,
                                 set_student_batchnorm, smoothness_at_resolution, teacher_focal)
from bss.train.loop import Runtime, file_sha256, make_optimizer, train
from bss.train.supervised import FOCAL_KEY, supervised_loss

ROOT = Path(__file__).resolve().parents[1]
TINY = load_params(ROOT / "profiles" / "tiny.yaml")
W = TINY.models


def stage(name: str):
    return importlib.import_module(f"stages.{name}").main


def logged(live: Path, name: str) -> list[float]:
    with open(live / "plots" / "metrics" / f"{name}.tsv") as f:
        return [float(row[name]) for row in csv.DictReader(f, delimiter="\t")]


def terms_logged(live: Path) -> set[str]:
    return {p.stem for p in (live / "plots" / "metrics").glob("*.tsv")}


def states(*paths: Path) -> list[dict]:
    return [load_model(p)[0].state_dict() for p in paths]


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def nets(num_classes: int = 11) -> dict:
    torch.manual_seed(0)
    return {"depth": build_model("dispnet", width=W.dispnet.width),
            "seg": build_model("adapnet", num_classes=num_classes, width=W.adapnet.width, dropout=0.0),
            "pose": build_model("posenet", width=W.posenet.width)}


def batch_of(data, n: int = 2) -> dict:
    return torch.utils.data.default_collate([data[i] for i in range(n)])


# ------------------------------------------------------------------------------------------- losses fall
def test_supervised_losses_fall_on_a_fixed_batch(tiny_data, tmp_path, bound):
    data = SnippetDataset(tiny_data("cs"), "train")  # no augmentation: every step sees the same 4 frames
    models = nets()
    del models["pose"]
    train(models, supervised_loss, data, steps=30, batch_size=4, lr=2e-3, seed=0, state_dir=tmp_path / "state",
          checkpoint_every=30, log_every=5, live_dir=tmp_path / "live", progress=False)
    for term in ("depth", "segmentation"):
        values = logged(tmp_path / "live", term)
        bound(term, values[-1], 0.7 * values[0], values)


def test_bootstrapped_losses_fall_on_a_fixed_batch(tiny_data, tmp_path, bound):
    """60 steps: at 30, L_om's last / first was 0.794 on this machine's kernels and 0.805 on the baselines, against
    0.8. The pose net at the default's own rate (bootstrap.pose_lr 5e-4): at the others' 2e-3 its warps moved
    so fast that L_sc, measured through them, fell to only 0.68x its start (limit 0.6x). Margins at 1 and 2
    threads, default and baseline dispatch: reports/test_margins.md (measured / limit 0.76 for the total, 0.51
    for L_om, 0.60 for L_sc's lowest on this machine's kernels)."""
    data = SnippetDataset(tiny_data("cs"), "snippets")
    models = nets()
    models["seg"].set_dropout(False)
    teacher_depth, teacher_seg = (freeze(copy.deepcopy(models[k])) for k in ("depth", "seg"))
    loss = BootstrapLoss(TINY.resolved_weights("cs2cs"), teacher_depth, teacher_seg)
    train(models, loss, data, steps=60, batch_size=4, lr={"depth": 2e-3, "seg": 2e-3, "pose": 5e-4}, seed=0,
          state_dir=tmp_path / "state",
          checkpoint_every=60, log_every=5, live_dir=tmp_path / "live", progress=False)
    assert terms_logged(tmp_path / "live") == {"loss", *TERM_NAMES, *RECON_TERMS}
    values = logged(tmp_path / "live", "loss")
    bound("loss", values[-1], 0.8 * values[0], values)
    # L_om drives O towards 1 (which raises the O-weighted L_pho and L_SSIM at first); it takes ~40 steps here.
    outlier = logged(tmp_path / "live", "outlier")
    bound("outlier", outlier[-1], 0.6 * outlier[0], outlier)
    # L_sc falls while depth and pose are near their start; it is measured through their warps, so it rises
    # again once they move (step 25 on): its lowest value is what the segmentation net's learning shows.
    consistency = logged(tmp_path / "live", "semantic_consistency")
    bound("semantic_consistency (lowest)", min(consistency), 0.6 * consistency[0], consistency)


# --------------------------------------------------------------------------------- which net learns what
# Expected gradient routes of paper §III-C: L_sc is detached from depth/pose/mask, priors touch one net each,
# and the ego-motion net learns only from the photometric and SSIM terms.
ROUTES = {"photometric": {"depth", "pose"}, "ssim": {"depth", "pose"}, "semantic_consistency": {"seg"},
          "smoothness": {"depth"}, "outlier": {"depth"}, "depth_prior": {"depth"}, "semantic_prior": {"seg"}}


@pytest.fixture(scope="module")
def snippet_batch(tiny_data):
    return batch_of(SnippetDataset(tiny_data("cs"), "snippets", augment=True, seed=1))


def one_hot(term: str):
    return TINY.weights.__class__(**{name: float(name == term) for name in TERM_NAMES})


def test_each_loss_term_sends_gradients_only_to_its_networks(snippet_batch):
    for term, expected in ROUTES.items():
        models = nets()
        models["seg"].set_dropout(False)
        # A teacher different from the student, so that the prior terms have a non-zero gradient.
        teachers = [freeze(build_model("dispnet", width=W.dispnet.width)),
                    freeze(build_model("adapnet", num_classes=11, width=W.adapnet.width))]
        total, _ = BootstrapLoss(one_hot(term), *teachers)(models, snippet_batch)
        total.backward()
        reached = {name for name, m in models.items()
                   if any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.parameters())}
        assert reached == expected, term


def test_semantic_consistency_changes_only_segmentation_weights(snippet_batch, tmp_path):
    models = nets()
    models["seg"].set_dropout(False)
    before = {k: copy.deepcopy(m.state_dict()) for k, m in models.items()}
    teachers = [freeze(copy.deepcopy(models["depth"])), freeze(copy.deepcopy(models["seg"]))]
    items = [{k: v[i] for k, v in snippet_batch.items()} for i in range(2)]
    train(models, BootstrapLoss(one_hot("semantic_consistency"), *teachers), items, steps=2, batch_size=2,
          lr=1e-3, seed=0, state_dir=tmp_path, checkpoint_every=2, log_every=1, progress=False)
    assert same(before["depth"], models["depth"].state_dict())
    assert same(before["pose"], models["pose"].state_dict())
    changed = [k for k, v in models["seg"].named_parameters() if not torch.equal(v, before["seg"][k])]
    assert len(changed) > 0.5 * len(list(models["seg"].parameters()))


# ----------------------------------------------------------------------------------------- stage scripts
@pytest.fixture(scope="module")
def chain(tiny_data, tmp_path_factory):
    """supervise_cs -> freeze_cs -> bootstrap_cs2cs, and selfsup on cs with the cs2cs weights (tiny profile)."""
    work = tmp_path_factory.mktemp("stages")
    data = tiny_data("cs")
    params = str(ROOT / "profiles" / "tiny.yaml")
    m = work / "models"
    stage("supervise")(["--dataset", "cs", "--data", str(data),
                        "--imported", str(ROOT / "models" / "imported" / "cs"), "--out", str(m / "supervise_cs"),
                        "--live", str(work / "live/supervise_cs"), "--params", params])
    stage("freeze")(["--dataset", "cs", "--checkpoint", str(m / "supervise_cs"), "--out", str(m / "freeze_cs"),
                     "--params", params])
    boot_args = ["--exp", "cs2cs", "--data", str(data), "--init", str(m / "supervise_cs"), "--teacher",
                 str(m / "freeze_cs"), "--out", str(m / "bootstrap_cs2cs"),
                 "--live", str(work / "live/bootstrap_cs2cs")]
    stage("bootstrap")(boot_args + ["--params", params])
    stage("selfsup")(["--exp", "cs2cs", "--data", str(data), "--out", str(m / "selfsup_cs"),
                      "--live", str(work / "live/selfsup_cs"), "--params", params])
    return {"work": work, "models": m, "live": work / "live", "data": data, "boot_args": boot_args}


def test_supervise_writes_checkpoints_config_and_curves(chain):
    out, live = chain["models"] / "supervise_cs", chain["live"] / "supervise_cs"
    assert {p.name for p in out.iterdir()} == {"depth.pt", "seg.pt", "config.json"}
    seg, meta = load_model(out / "seg.pt", "adapnet", {"num_classes": 11, "width": W.adapnet.width})
    assert meta["extra"]["classes"] == list(CLASSES["cs"])
    _, meta = load_model(out / "depth.pt", "dispnet")  # the camera its depth is metric for: the train split's fx
    train_fx = [float(SnippetDataset(chain["data"], "train")[i]["K"][0, 0]) for i in range(2)]
    assert meta["extra"][FOCAL_KEY] == pytest.approx(train_fx[0]) and train_fx[0] == train_fx[1] > 0
    config = json.loads((out / "config.json").read_text())
    assert config["schedule"]["steps"] == TINY.supervise.steps and config["classes"] == list(CLASSES["cs"])
    assert terms_logged(live) == {"loss", "depth", "segmentation"}
    assert len(logged(live, "loss")) == TINY.supervise.steps // TINY.supervise.log_every


def test_supervise_is_deterministic(chain, tmp_path):
    stage("supervise")(["--dataset", "cs", "--data", str(chain["data"]),
                        "--imported", str(ROOT / "models" / "imported" / "cs"), "--out", str(tmp_path / "again"),
                        "--live", str(tmp_path / "live"), "--params", str(ROOT / "profiles" / "tiny.yaml")])
    for name in ("depth.pt", "seg.pt"):
        assert same(*states(chain["models"] / "supervise_cs" / name, tmp_path / "again" / name)), name


def test_freeze_keeps_the_weights_and_records_their_source(chain):
    sup, frozen = chain["models"] / "supervise_cs", chain["models"] / "freeze_cs"
    record = json.loads((frozen / "teacher.json").read_text())
    assert record["mode"] == "eval" and record["dropout"] is False
    for name, teacher in (("depth", "teacher_depth.pt"), ("seg", "teacher_seg.pt")):
        assert record["source"][name]["sha256"] == file_sha256(sup / f"{name}.pt")
        assert same(*states(sup / f"{name}.pt", frozen / teacher))


def test_bootstrap_student_moves_away_from_the_teacher_which_stays_frozen(chain):
    boot, frozen = chain["models"] / "bootstrap_cs2cs", chain["models"] / "freeze_cs"
    assert {p.name for p in boot.iterdir()} == {"depth.pt", "seg.pt", "pose.pt", "config.json"}
    for student, teacher in (("depth.pt", "teacher_depth.pt"), ("seg.pt", "teacher_seg.pt")):
        assert not same(*states(boot / student, frozen / teacher)), student
    record = json.loads((frozen / "teacher.json").read_text())
    assert record["source"]["seg"]["sha256"] == file_sha256(chain["models"] / "supervise_cs" / "seg.pt")
    # tiny's cs2cs re-estimates the BatchNorm statistics on the video once, then keeps them through training.
    student = states(boot / "seg.pt")[0]
    adapted = to_device(load_model(frozen / "teacher_seg.pt", "adapnet")[0], "cpu").eval()
    reestimate_batchnorm(adapted, snippet_frame_batches(chain["data"]), "cpu")
    running = {k: v for k, v in adapted.state_dict().items() if k.endswith(("running_mean", "running_var"))}
    assert running and all(torch.equal(student[k], v) for k, v in running.items())
    config = json.loads((boot / "config.json").read_text())
    assert TINY.resolved_bootstrap("cs2cs").batchnorm == "reestimate" and "re-estimated" in config["batchnorm"]
    scale = TINY.datasets["cs"].width / PAPER_WIDTH["cs"]  # L_sm's weight follows the width (768 px in the paper)
    assert config["smoothness_scale"] == pytest.approx(scale)
    expected = TINY.resolved_weights("cs2cs").as_dict()
    assert config["weights"] == {**expected, "smoothness": pytest.approx(expected["smoothness"] * scale)}
    assert terms_logged(chain["live"] / "bootstrap_cs2cs") == {"loss", *TERM_NAMES, *RECON_TERMS}
    # The pose warm-up logs its own curves beside the joint stage's, for its own steps.
    warmup = chain["live"] / "bootstrap_cs2cs" / "pose_warmup"
    assert terms_logged(warmup) == {"loss", "photometric", "ssim", *RECON_TERMS}
    assert len(logged(warmup, "photometric")) == TINY.bootstrap.pose_warmup_steps
    assert config["schedule"]["pose_lr"] == TINY.bootstrap.pose_lr
    _, meta = load_model(frozen / "teacher_depth.pt", "dispnet")  # freeze keeps the camera, bootstrap uses it
    assert config["teacher_focal_px"] == meta["extra"][FOCAL_KEY] > 0 and config["teacher_scale"] == 1.0
    # The student records the snippets' camera, so it can teach a next round (teacher_focal reads it).
    _, student_meta = load_model(boot / "depth.pt", "dispnet")
    snippets_fx = PreparedSplit(chain["data"], "snippets").focal_lengths()
    assert teacher_focal(student_meta, boot / "depth.pt") == pytest.approx(statistics.median(snippets_fx.tolist()))
    assert snippets_fx.min() > 0


@pytest.mark.parametrize("mode, moves", [("frozen", False), ("reestimate", False), ("batch", True)])
def test_the_students_batchnorm_statistics_move_in_training_only_in_batch_mode(mode, moves):
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4)).train()
    before = net[1].running_mean.clone()
    set_student_batchnorm(net, mode)
    net(torch.rand(2, 3, 8, 8) + 1.0)
    assert net.training and (not torch.equal(before, net[1].running_mean)) == moves
    assert net[1].momentum == (bootstrap_module.BATCH_STATISTICS_MOMENTUM if moves else 0.1)


def test_the_teacher_is_seen_through_the_snippets_camera(tiny_data, tmp_path):
    """camera_ratio = teacher focal / the snippets' fx: 1 for the same camera, f / f' for another lens."""
    data = tiny_data("k", splits={"snippets": 2, "test": 1}, height=32, width=96)
    fx = PreparedSplit(data, "snippets").focal_lengths()
    assert fx.shape == (2,) and fx[0] == fx[1] == SnippetDataset(data, "snippets")[0]["K"][0, 0].item()
    assert camera_ratio(float(fx[0]), data) == 1.0
    assert camera_ratio(0.8 * float(fx[0]), data) == pytest.approx(0.8)


def test_bootstrap_loss_pulls_towards_the_teacher_through_the_snippets_camera(tiny_data):
    """With teacher_scale 2 the depth prior equals that of a teacher whose inverse depth is doubled; with 1 it is
    the teacher's own (a copy of the student: 0)."""
    from bss.nets.dispnet import DepthOutput

    models = nets()
    models["seg"].set_dropout(False)
    teacher_depth, teacher_seg = (freeze(copy.deepcopy(models[k])) for k in ("depth", "seg"))

    class Doubled(torch.nn.Module):
        def forward(self, img):
            out = teacher_depth(img)
            return DepthOutput([2 * d for d in out.disps], out.masks)

    snippet_batch = batch_of(SnippetDataset(tiny_data("cs"), "snippets", augment=True, seed=1))
    weights = TINY.resolved_weights("cs2cs")
    with torch.no_grad():
        _, same_camera = BootstrapLoss(weights, teacher_depth, teacher_seg, teacher_scale=1.0)(models, snippet_batch)
        _, twice = BootstrapLoss(weights, teacher_depth, teacher_seg, teacher_scale=2.0)(models, snippet_batch)
        _, doubled = BootstrapLoss(weights, Doubled(), teacher_seg)(models, snippet_batch)
    assert same_camera["depth_prior"].item() == 0.0
    assert twice["depth_prior"].item() == pytest.approx(doubled["depth_prior"].item(), rel=1e-6)
    assert doubled["depth_prior"].item() > 0


def test_bootstrap_names_a_teacher_without_its_camera(chain, tmp_path):
    teacher = tmp_path / "teacher"
    for name in ("teacher_depth.pt", "teacher_seg.pt", "teacher.json"):
        (teacher / name).parent.mkdir(parents=True, exist_ok=True)
        (teacher / name).write_bytes((chain["models"] / "freeze_cs" / name).read_bytes())
    model, meta = load_model(teacher / "teacher_depth.pt", "dispnet")
    extra = {k: v for k, v in meta["extra"].items() if k != FOCAL_KEY}
    save_model(teacher / "teacher_depth.pt", model, "dispnet", meta["cfg"], extra)
    args = [a if a != str(chain["models"] / "freeze_cs") else str(teacher) for a in chain["boot_args"]]
    args = [a if not a.endswith("bootstrap_cs2cs") or "live" in a else str(tmp_path / "out") for a in args]
    with pytest.raises(ValueError, match=r"teacher_depth\.pt: no 'focal_px'.*rerun supervise and freeze"):
        stage("bootstrap")(args + ["--params", str(ROOT / "profiles" / "tiny.yaml")])
    assert not (tmp_path / "out").exists()


def test_selfsup_trains_depth_and_pose_only_with_four_losses(chain):
    out = chain["models"] / "selfsup_cs"
    assert {p.name for p in out.iterdir()} == {"depth.pt", "pose.pt", "config.json"}
    assert terms_logged(chain["live"] / "selfsup_cs") == {"loss", "photometric", "ssim", "smoothness", "outlier",
                                                           *RECON_TERMS}
    weights = json.loads((out / "config.json").read_text())["weights"]
    assert weights["smoothness"] == pytest.approx(TINY.resolved_weights("cs2cs").smoothness
                                                  * TINY.datasets["cs"].width / PAPER_WIDTH["cs"])
    assert weights["semantic_consistency"] == weights["depth_prior"] == weights["semantic_prior"] == 0.0


def test_each_pose_training_phase_drops_its_rates_where_the_schedule_says(chain, tiny_params, tmp_path, monkeypatch):
    """bootstrap.lr_drop_at reaches the warm-up and the joint phase, selfsup.lr_drop_at the ablation."""
    phases = []
    real = bootstrap_module.train

    def recorded(models, *args, **kwargs):
        phases.append((sorted(models), kwargs["steps"], kwargs["lr_drop_at"]))
        return real(models, *args, **kwargs)

    monkeypatch.setattr(bootstrap_module, "train", recorded)
    params = str(tiny_params({"bootstrap.lr_drop_at": 0.5, "selfsup.lr_drop_at": 0.25}))
    args = list(chain["boot_args"])
    args[args.index("--out") + 1], args[args.index("--live") + 1] = str(tmp_path / "boot"), str(tmp_path / "live")
    stage("bootstrap")(args + ["--params", params])
    stage("selfsup")(["--exp", "cs2cs", "--data", str(chain["data"]), "--out", str(tmp_path / "self"),
                      "--live", str(tmp_path / "live_self"), "--params", params])
    assert phases == [(["pose"], TINY.bootstrap.pose_warmup_steps, 0.5),
                      (["depth", "pose", "seg"], TINY.bootstrap.steps, 0.5),
                      (["depth", "pose"], TINY.selfsup.steps, 0.25)]


def test_bootstrap_rejects_a_checkpoint_of_another_width(chain, tiny_params):
    params = tiny_params({"models.adapnet.width": 0.125})
    with pytest.raises(CheckpointError, match=r"width=0\.0625.*expected width=0\.125"):
        stage("bootstrap")(chain["boot_args"] + ["--params", str(params)])


def test_bootstrap_rejects_an_init_the_teacher_was_not_frozen_from(chain, tmp_path):
    other = tmp_path / "supervise_other"
    other.mkdir()
    for name in ("depth.pt", "seg.pt"):
        model, meta = load_model(chain["models"] / "supervise_cs" / name)
        if name == "depth.pt":
            with torch.no_grad():
                next(model.parameters()).add_(1.0)
        save_model(other / name, model, meta["arch"], meta["cfg"], meta["extra"])
    args = list(chain["boot_args"])
    args[args.index("--init") + 1] = str(other)
    with pytest.raises(ValueError, match="is not the checkpoint the teacher"):
        stage("bootstrap")(args + ["--params", str(ROOT / "profiles" / "tiny.yaml")])


def test_interrupted_bootstrap_resumes_to_the_uninterrupted_weights(chain, tmp_path, monkeypatch):
    args = list(chain["boot_args"])
    args[args.index("--out") + 1] = str(tmp_path / "boot")
    args[args.index("--live") + 1] = str(tmp_path / "live")
    args += ["--params", str(ROOT / "profiles" / "tiny.yaml")]
    calls, real = {"n": 0, "die_at": 3}, BootstrapLoss.__call__

    def counted(self, nets, batch):
        calls["n"] += 1
        if calls["n"] == calls["die_at"]:
            raise KeyboardInterrupt  # in step 3, after the step-2 checkpoint (tiny: checkpoint_every 2)
        return real(self, nets, batch)

    monkeypatch.setattr(BootstrapLoss, "__call__", counted)
    with pytest.raises(KeyboardInterrupt):
        stage("bootstrap")(args)
    assert torch.load(tmp_path / "boot.state/last.pt", weights_only=True)["step"] == 2
    assert not (tmp_path / "boot" / "depth.pt").exists()
    # what `dvc repro` removes before it reruns the stage: its declared outputs (dvc.yaml)
    for declared in (tmp_path / "boot", tmp_path / "live" / "plots" / "metrics"):
        shutil.rmtree(declared)
    (tmp_path / "live" / "metrics.json").unlink()
    calls.update(n=0, die_at=None)
    stage("bootstrap")(args)
    assert calls["n"] == TINY.bootstrap.steps - 2  # resumed, not restarted
    assert not (tmp_path / "boot.state").exists()  # a completed run leaves no resume state behind
    for name in ("depth.pt", "seg.pt", "pose.pt"):
        assert same(*states(tmp_path / "boot" / name, chain["models"] / "bootstrap_cs2cs" / name)), name
    whole = chain["live"] / "bootstrap_cs2cs"  # the whole curve, as the uninterrupted run wrote it
    files = sorted(f.relative_to(whole) for f in whole.rglob("*") if f.is_file())
    assert Path("plots/metrics/loss.tsv") in files and Path("pose_warmup/plots/metrics/loss.tsv") in files
    assert logged(whole, "loss") and len(logged(whole, "loss")) == TINY.bootstrap.steps // TINY.bootstrap.log_every
    assert sorted(f.relative_to(tmp_path / "live") for f in (tmp_path / "live").rglob("*") if f.is_file()) == files
    for f in files:
        assert (tmp_path / "live" / f).read_bytes() == (whole / f).read_bytes(), f


def test_depth_l1_ignores_pixels_without_depth_or_beyond_dispnets_range():
    from bss.nets.dispnet import MAX_DEPTH
    from bss.train.supervised import depth_l1_loss

    depth = torch.tensor([[[[2.0, 0.0], [4.0, 2 * MAX_DEPTH]]]])  # (1, 1, 2, 2): two usable pixels
    disp = torch.full((1, 1, 2, 2), 0.25)
    # |0.25 - 0.5| and |0.25 - 0.25| over the 2 usable pixels, one scale
    assert depth_l1_loss([disp], depth).item() == pytest.approx(0.125)


def test_pose_warmup_trains_only_the_pose_net_through_the_teacher_depth(tiny_data, tmp_path):
    models = nets()
    teacher = freeze(copy.deepcopy(models["depth"]))
    runtime = Runtime(torch.device("cpu"))
    maps = teacher_disparity(teacher, tiny_data("cs"), 1.3, tmp_path / "maps.npy", runtime, batch_snippets=3)
    data = SnippetDataset(tiny_data("cs"), "snippets", teacher_disp=maps)
    with torch.no_grad():  # the maps: the teacher's finest inverse depth of the unaugmented frames, x the scale
        expected = teacher(data[1]["images"]).disps[0] * 1.3
    assert torch.allclose(data[1]["teacher_disp"], expected, rtol=1e-3)  # float16
    batch = {k: v[None] for k, v in data[0].items() if k in ("images", "K", "teacher_disp")}
    total, terms = PoseWarmupLoss(TINY.weights)({"pose": models["pose"]}, batch)
    assert set(terms) == {"photometric", "ssim", *RECON_TERMS}
    assert total.item() == pytest.approx(TINY.weights.photometric * terms["photometric"].item()
                                         + TINY.weights.ssim * terms["ssim"].item())
    total.backward()
    assert all(p.grad is not None for p in models["pose"].parameters())
    assert all(p.grad is None for p in teacher.parameters())


def test_teacher_maps_are_zoomed_cropped_and_mirrored_with_their_frames(tiny_data, tmp_path):
    """A map that records each pixel's column: after the augmentation it must be the augmented frames' view of
    it, i.e. what scale_crop (bilinear, as for a prediction) and mirror do to it with the same draws (seeded by
    (seed, epoch, index)), and its value the source column that the output pixel's centre maps to."""
    from bss.data.snippets import FrameMaps, Sample, mirror, scale_crop
    import numpy as np
    plain = SnippetDataset(tiny_data("cs"), "snippets")
    n, (h, w) = len(plain), (plain.height, plain.width)
    columns = np.broadcast_to(np.arange(w, dtype=np.float32), (n, 3, h, w))
    maps = FrameMaps(tmp_path / "columns.npy", (n, 3, h, w)).write(lambda out: out.__setitem__(..., columns))
    data = SnippetDataset(tiny_data("cs"), "snippets", augment=True, scale_max=1.3, seed=4, flip=0.5,
                          teacher_disp=maps)
    flipped = 0
    for i in range(n):
        rng = np.random.default_rng([4, 0, i])
        scale = rng.uniform(1.0, 1.3)
        h2, w2 = int(round(h * scale)), int(round(w * scale))
        x0 = int(rng.integers(0, w2 - w + 1))
        s = scale_crop(Sample(data.data[i].images, data.data[i].intrinsics, depth=columns[i].copy()), scale,
                       x0, int(rng.integers(0, h2 - h + 1)), smooth_depth=True)
        source = (np.arange(w) + x0 + 0.5) * w / w2 - 0.5  # pixel centres: u = (u' + 0.5) / s - 0.5
        inside = (source >= 0) & (source <= w - 1)
        np.testing.assert_allclose(s.depth[0, h // 2, inside], source[inside], atol=0.02)  # cv2's fixed point
        if rng.uniform() < 0.5:
            s, flipped = mirror(s), flipped + 1
        item = data[i]
        assert np.array_equal(item["teacher_disp"][:, 0].numpy(), s.depth)
        assert np.array_equal(item["images"].numpy(), s.images.transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
    assert 0 < flipped < n  # both cases seen


def test_reconstruction_errors_are_zero_for_the_true_warp_of_a_static_scene_and_identity_otherwise():
    # A fronto-parallel textured plane at depth 2 seen from three cameras 0.1 apart along x: the true
    # motion reproduces each frame where valid, the zero-motion warp does not.
    from bss.geometry import inverse_warp
    torch.manual_seed(0)
    h, w = 16, 24
    K = torch.tensor([[[20.0, 0.0, w / 2], [0.0, 20.0, h / 2], [0.0, 0.0, 1.0]]])
    centre = torch.rand(1, 3, h, w)
    depth = torch.full((1, 1, h, w), 2.0)
    poses = torch.tensor([[[0.1, 0, 0, 0, 0, 0], [-0.1, 0, 0, 0, 0, 0]]])  # T_{c->c-1}, T_{c->c+1}
    # Render each neighbour from the centre frame by the inverse warp of its own pose (plane: exact up to V).
    from bss.geometry import pose_vec2mat
    neighbours = [inverse_warp(centre, depth, torch.linalg.inv(pose_vec2mat(poses[:, i])), K)[0] for i in (0, 1)]
    images = torch.stack([neighbours[0], centre, neighbours[1]], dim=1)
    disp = torch.full((1, 3, 1, h, w), 0.5)
    true = reconstruction_errors(images, disp, poses, K)
    still = reconstruction_errors(images, disp, torch.zeros_like(poses), K)
    assert true["recon_identity"] == still["recon_identity"] > 0.05
    assert true["recon_error"] < 0.25 * true["recon_identity"]
    assert still["recon_error"] == pytest.approx(still["recon_identity"].item(), rel=0.05)


def test_per_model_learning_rates_make_one_adam_group_each_and_refuse_missing_models():
    models = {"a": torch.nn.Linear(2, 2), "b": torch.nn.Linear(2, 2)}
    optimizer = make_optimizer(models, {"a": 1e-3, "b": 1e-5})
    assert [g["lr"] for g in optimizer.param_groups] == [1e-3, 1e-5]
    with pytest.raises(ValueError, match=r"a rate for each trainable model \['a', 'b'\]"):
        make_optimizer(models, {"a": 1e-3})


def _write_manifest(folder: Path, dataset: str, width: int, **fields) -> None:
    """The manifest fields smoothness_at_resolution reads, as stages/prepare.py writes them."""
    (folder / "manifest.json").write_text(json.dumps({"format_version": FORMAT_VERSION, "dataset": dataset,
                                                      "resolution": [64, width], **fields}))


@pytest.mark.parametrize("dataset, width, scale", [("cs", 768, 1.0), ("cs", 128, 1 / 6), ("k", 416, 1.0),
                                                    ("k", 192, 192 / 416)])
def test_smoothness_weight_follows_the_width_from_the_papers(tmp_path, dataset, width, scale):
    _write_manifest(tmp_path, dataset, width)
    weights = TINY.resolved_weights("cs2k")
    scaled, got = smoothness_at_resolution(weights, tmp_path)
    assert got == pytest.approx(scale) and scaled.smoothness == pytest.approx(weights.smoothness * scale)
    assert {**scaled.as_dict(), "smoothness": 0} == {**weights.as_dict(), "smoothness": 0}  # nothing else moves


@pytest.mark.parametrize("fields, width, scale", [
    ({"source": "cityscapes"}, 416, 416 / 768),  # Cityscapes under another name (the paper profile's cs416)
    ({"source": "video", "options": {}}, 416, 1.0),  # a user's video: KITTI's conventions by default
    ({"source": "video", "options": {"like": "sn"}}, 384, 0.5),
    ({"source": "synthetic", "options": {"world": "k"}}, 208, 0.5)])
def test_a_dataset_of_any_name_scales_as_the_paper_dataset_it_follows(tmp_path, fields, width, scale):
    _write_manifest(tmp_path, "mine", width, **fields)
    assert smoothness_at_resolution(TINY.resolved_weights("cs2k"), tmp_path)[1] == pytest.approx(scale)


def test_smoothness_scaling_names_a_dataset_without_a_paper_resolution(tmp_path):
    _write_manifest(tmp_path, "xx", 128)
    with pytest.raises(ValueError, match=r"manifest.json: dataset 'xx' follows 'xx', which has no paper resolution"):
        smoothness_at_resolution(TINY.resolved_weights("cs2k"), tmp_path)


# ------------------------------------------------------------------- stage 1 given its segmentation network
def test_supervise_given_a_segmentation_checkpoint_trains_depth_alone(chain, tmp_path):
    imported = tmp_path / "imported" / "cs"
    imported.mkdir(parents=True)
    given = imported / "seg.pt"
    given.write_bytes((chain["models"] / "supervise_cs" / "seg.pt").read_bytes())
    params = write_params(tmp_path / "params.yaml", {"supervise.segmentation": {"cs": str(given)}})
    out, live = tmp_path / "sup", tmp_path / "live"
    stage("supervise")(["--dataset", "cs", "--data", str(chain["data"]), "--imported", str(imported),
                        "--out", str(out), "--live", str(live), "--params", str(params)])
    assert same(*states(given, out / "seg.pt"))  # taken as it is
    # The two networks share nothing, and DispNet is built first and sees the same batches: its weights are those
    # of the run that trained both, to the bit.
    assert same(*states(chain["models"] / "supervise_cs" / "depth.pt", out / "depth.pt"))
    config = json.loads((out / "config.json").read_text())
    assert config["segmentation"]["sha256"] == file_sha256(given) and config["init"]["adapnet"] is None
    assert load_model(out / "seg.pt")[1]["extra"]["given"]["sha256"] == file_sha256(given)
    assert terms_logged(live) == {"loss", "depth"}


def test_a_given_checkpoint_outside_the_tracked_folder_or_missing_is_one_error(chain, tmp_path):
    imported = tmp_path / "imported" / "cs"
    imported.mkdir(parents=True)
    args = ["--dataset", "cs", "--data", str(chain["data"]), "--imported", str(imported), "--out", str(tmp_path / "o"),
            "--live", str(tmp_path / "l")]
    outside = chain["models"] / "supervise_cs" / "seg.pt"
    params = write_params(tmp_path / "outside.yaml", {"supervise.segmentation": {"cs": str(outside)}})
    with pytest.raises(ValueError, match=r"supervise\.segmentation\.cs: .* lies outside .*imported/cs/, the folder"):
        stage("supervise")(args + ["--params", str(params)])
    # a dataset of another name: the import command it suggests names the classes (cs), not the dataset
    tiny = yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())
    params = write_params(tmp_path / "city.yaml", {"datasets.city": tiny["datasets"]["cs"],
                                                   "supervise.segmentation": {"city": str(outside)}})
    city = [*args[2:4], "--dataset", "city", *args[4:]]
    with pytest.raises(ValueError, match=r"supervise\.segmentation\.city: .* lies outside .*\(python -m "
                                         r"bss\.nets\.import_adapnet <release zip> --dataset cs --out .*imported/cs\)"):
        stage("supervise")(city + ["--params", str(params)])
    params = write_params(tmp_path / "missing.yaml", {"supervise.segmentation": {"cs": str(imported / "seg.pt")}})
    with pytest.raises(ValueError, match=r"seg\.pt: no such checkpoint file"):
        stage("supervise")(args + ["--params", str(params)])
    assert not (tmp_path / "o").exists()


def test_a_given_checkpoint_of_other_classes_names_the_file(chain, tmp_path):
    imported = tmp_path / "imported" / "cs"
    given = imported / "seg.pt"
    save_model(given, nets(num_classes=20)["seg"], "adapnet", {"num_classes": 20, "width": W.adapnet.width})
    params = write_params(tmp_path / "params.yaml", {"supervise.segmentation": {"cs": str(given)}})
    with pytest.raises(CheckpointError, match=r"seg\.pt: holds adapnet with num_classes=20, expected num_classes=11"):
        stage("supervise")(["--dataset", "cs", "--data", str(chain["data"]), "--imported", str(imported),
                            "--out", str(tmp_path / "o"), "--live", str(tmp_path / "l"), "--params", str(params)])
