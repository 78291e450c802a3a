"""bss.nets.import_adapnet: a public AdapNet++ release (a TF checkpoint folder in a zip, written here in TF's
format) through the CLI's main() into a bss checkpoint, and the clear errors of what cannot be imported."""
import contextlib
import hashlib
import io
import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import fixtures_paper
from bss.config import parse_params, read_yaml
from bss.data.classes import CLASSES
from bss.nets import AdapNetPPPublic, CheckpointError, build_model, load_model
from bss.nets.adapnet_public_variables import load_public_variables, public_variable_shapes, public_variables
from bss.nets.import_adapnet import main
from bss.nets.tf_checkpoint import TFCheckpointError, write_checkpoint
from bss.train.supervised import given_segmentation
from stages.cli import run_main

ROOT = Path(__file__).resolve().parents[1]

SCOPE = fixtures_paper.ADAPNET_SCOPE
RELEASE = fixtures_paper.ADAPNET_RELEASES["cs"]  # the README's Cityscapes RGB zip, void + 11 classes
PREFIX = fixtures_paper.ADAPNET_PREFIX
EXTRA = {f"{SCOPE}/conv1/weights/Adam": np.zeros((7, 7, 3, 64), np.float32),
         f"{SCOPE}/conv1/weights/Adam_1": np.zeros((7, 7, 3, 64), np.float32), "Global_Step": np.array(150000)}


def in_torch_layout(array: np.ndarray) -> np.ndarray:
    """TF (h, w, in, out) kernels as torch's (out, in, h, w), by hand; vectors as they are."""
    return array.transpose(3, 2, 0, 1) if array.ndim == 4 else array


@pytest.fixture(scope="module")
def reference():
    """The public variant for cs built and loaded directly, and the TF variables it was loaded from."""
    torch.manual_seed(0)
    net = build_model("adapnet", variant="public", num_classes=len(CLASSES["cs"]))
    tensors = fixtures_paper.fake_public_variables(public_variable_shapes(net))
    load_public_variables(net, tensors)
    return net.eval(), tensors


@pytest.fixture(scope="module")
def release(tmp_path_factory, reference):
    """The release zip (tests/fixtures_paper.py: the TF bundle, TF's `checkpoint` file and the graph's .meta in a
    folder) and the folder itself."""
    root = tmp_path_factory.mktemp("release")
    _, tensors = reference
    zip_path = fixtures_paper.write_adapnet_release(root, "cs", tensors, EXTRA)
    return zip_path, root / RELEASE


@pytest.fixture(scope="module")
def imported(release, tmp_path_factory):
    """The release zip imported through main(), then loaded: (out folder, stdout lines, model, meta)."""
    zip_path, _ = release
    out = tmp_path_factory.mktemp("imported") / "public_cs"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        main([str(zip_path), "--dataset", "cs", "--out", str(out)])
    return out, stdout.getvalue().splitlines(), *load_model(out / "seg.pt", "adapnet")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --- the variables the test writes ------------------------------------------------------------------------------

def test_the_written_names_and_shapes_include_the_public_codes(reference):
    _, tensors = reference
    # written out from the public AdapNet_pp._setup / network_base: the 7x7 stem, the class layer (void + 11)
    # and the conv2d_transpose (h, w, out, in) to full resolution
    assert tensors[f"{SCOPE}/conv1/weights"].shape == (7, 7, 3, 64)
    assert tensors[f"{SCOPE}/conv78/weights"].shape == (1, 1, 256, 12)
    assert tensors[f"{SCOPE}/conv5/weights"].shape == (8, 8, 12, 12)
    assert tensors[f"{SCOPE}/block4/unit_3/bottleneck_v1/conv3/BatchNorm/moving_variance"].shape == (2048,)
    assert len(tensors) == 388


# --- a release zip ----------------------------------------------------------------------------------------------

def test_release_zip_imports_with_a_summary_line_and_a_record(imported, release):
    out, lines, model, meta = imported
    zip_path, _ = release
    assert lines == [f"{out / 'seg.pt'}: 391 variables read from {RELEASE}.zip (3 optimizer slots and bookkeeping "
                     f"ignored), 388 tensors set from scope resnet_v2_50 (30,151,558 parameters), classes: void + 11 "
                     f"of cs (void dropped in forward)"]
    assert isinstance(model, AdapNetPPPublic) and model.num_classes == 11
    assert meta["cfg"] == {"num_classes": 11, "width": 1.0, "dropout": 0.7, "variant": "public"}
    assert meta["extra"] == {"variant": "public", "dataset": "cs", "classes": list(CLASSES["cs"]),
                             "tf_scope": "resnet_v2_50", "source": f"{RELEASE}.zip",
                             "sha256": {f"{RELEASE}.zip": sha256(zip_path)}}
    assert sorted(p.name for p in zip_path.parent.iterdir()) == [RELEASE, f"{RELEASE}.zip"]  # nothing extracted here
    assert sorted(p.name for p in out.iterdir()) == ["seg.pt"]


def test_every_imported_tensor_is_the_tf_variable_in_torch_layout(imported, reference):
    _, tensors = reference
    model = imported[2]
    state = model.state_dict()
    variables = public_variables(model)
    assert {v.key for v in variables.values()} == {k for k in state if not k.endswith("num_batches_tracked")}
    for name, var in variables.items():
        assert np.array_equal(state[var.key].numpy(), in_torch_layout(tensors[name])), name
    # two by their literal torch names: the stem's conv and the last transposed conv's (in, out, h, w)
    assert np.array_equal(state["conv1.weight"].numpy(), tensors[f"{SCOPE}/conv1/weights"].transpose(3, 2, 0, 1))
    assert np.array_equal(state["up3.0.weight"].numpy(), tensors[f"{SCOPE}/conv5/weights"].transpose(3, 2, 0, 1))
    assert np.array_equal(state["input_bn.running_mean"].numpy(), tensors[f"{SCOPE}/conv0/BatchNorm/moving_mean"])


def test_the_imported_net_computes_what_the_directly_loaded_one_does(imported, reference):
    net, _ = reference
    model = imported[2]
    img = torch.rand(1, 3, 32, 64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        got, expected = model.eval()(img), net(img)
    assert [tuple(z.shape) for z in got] == [(1, 11, 32, 64), (1, 11, 8, 16), (1, 11, 4, 8)]
    for a, b in zip(got, expected):
        assert torch.isfinite(a).all() and torch.equal(a, b)


def test_releases_under_either_scope_give_the_same_seg_pt(imported, reference, tmp_path, capsys):
    """The release saved under the public code's scope before 2019-03-04 (the `imported` one: since): the same
    tensors, the scope found printed and recorded."""
    _, tensors = reference
    zip_path = fixtures_paper.write_adapnet_release(tmp_path, "cs", tensors, EXTRA, scope="resnet_v1_50")
    main([str(zip_path), "--dataset", "cs", "--out", str(tmp_path / "out")])
    assert "388 tensors set from scope resnet_v1_50 (30,151,558 parameters)" in capsys.readouterr().out
    old, new = (torch.load(path, weights_only=True) for path in (tmp_path / "out" / "seg.pt", imported[0] / "seg.pt"))
    assert (old["extra"]["tf_scope"], new["extra"]["tf_scope"]) == ("resnet_v1_50", "resnet_v2_50")
    assert old["cfg"] == new["cfg"] and old["state_dict"].keys() == new["state_dict"].keys()
    assert all(torch.equal(value, new["state_dict"][key]) for key, value in old["state_dict"].items())
    kernel = tensors[f"{SCOPE}/conv78/weights"]  # (1, 1, 256, void + 11), by its torch name
    assert np.array_equal(old["state_dict"]["refine2.2.0.weight"].numpy(), in_torch_layout(kernel))


def test_the_scannet_release_has_its_public_name_and_is_read(tmp_path):
    beta = {f"{SCOPE}/conv0/BatchNorm/beta": np.zeros(3, np.float32)}
    zip_path = fixtures_paper.write_adapnet_release(tmp_path, "sn", beta)
    assert zip_path.name == "adapnet++_scannetv2_rgb.zip"  # the public README's link
    with zipfile.ZipFile(zip_path) as archive:
        assert f"adapnet++_scannetv2_rgb/{PREFIX}.index" in archive.namelist()
    with pytest.raises(CheckpointError, match=f"^{SCOPE}/block1/unit_1/bottleneck_v1/conv1/BatchNorm/beta: missing"):
        main([str(zip_path), "--dataset", "sn", "--out", str(tmp_path / "out")])


def test_a_checkpoint_mixing_the_scopes_names_the_source(tmp_path):
    prefix = tmp_path / RELEASE / PREFIX
    write_checkpoint(prefix, {"resnet_v1_50/conv1/weights": np.zeros((7, 7, 3, 64), np.float32),
                              "resnet_v2_50/conv0/BatchNorm/beta": np.zeros(3, np.float32)})
    with pytest.raises(CheckpointError, match=re.escape(
            f"{prefix}: the checkpoint mixes the public AdapNet++'s two scope names (1 under resnet_v1_50/, e.g. "
            "resnet_v1_50/conv1/weights; 1 under resnet_v2_50/, e.g. resnet_v2_50/conv0/BatchNorm/beta)")):
        main([str(prefix), "--dataset", "cs", "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


def test_the_imported_dropout_is_the_public_codes_and_a_trainer_takes_the_params(imported):
    """The rule (bss.nets.adapnet_public.PUBLIC_DROPOUT): the file records the drop probability its weights trained
    with, keep_prob 0.3; a stage building a network to train from it (stage 1's given segmentation, stage 2's
    student) passes models.adapnet.dropout, which load_model puts over the record."""
    out, _, model, _ = imported
    assert model.dropout == 0.7 and model.block4[2].dropout.p == 0.7
    params = parse_params(read_yaml(ROOT / "params.yaml")).models.adapnet  # dropout 0.5
    cfg = {"num_classes": 11, "width": 1.0, "dropout": params.dropout, "variant": "public"}  # as supervised.run's
    net, meta = given_segmentation(out / "seg.pt", cfg, list(CLASSES["cs"]))
    assert params.dropout == 0.5 and net.dropout == meta["cfg"]["dropout"] == 0.5
    net.set_dropout(True)
    assert net.block4[2].dropout.p == 0.5
    assert torch.load(out / "seg.pt", weights_only=True)["cfg"]["dropout"] == 0.7  # the record stays


def test_a_folder_replaces_with_force_and_records_index_and_data(release, imported, tmp_path, capsys):
    _, folder = release
    target = tmp_path / "seg.pt"
    target.write_bytes(b"an older import")
    main([str(folder), "--dataset", "cs", "--out", str(tmp_path), "--force"])
    assert capsys.readouterr().out.startswith(f"{target}: 391 variables read from {RELEASE} ")
    blob = torch.load(target, weights_only=True)  # the zip's import was load_model's: its blob suffices here
    names = (f"{PREFIX}.index", f"{PREFIX}.data-00000-of-00001")
    assert blob["extra"]["source"] == RELEASE
    assert blob["extra"]["sha256"] == {name: sha256(folder / name) for name in names}
    from_zip = imported[2].state_dict()
    assert blob["state_dict"].keys() == from_zip.keys()
    assert all(torch.equal(value, from_zip[key]) for key, value in blob["state_dict"].items())


def test_an_existing_output_is_kept_without_force(release, tmp_path):
    zip_path, _ = release
    (tmp_path / "seg.pt").write_bytes(b"an older import")
    with pytest.raises(FileExistsError, match=re.escape(f"{tmp_path / 'seg.pt'}: exists; kept (pass --force")):
        main([str(zip_path), "--dataset", "cs", "--out", str(tmp_path)])
    assert (tmp_path / "seg.pt").read_bytes() == b"an older import"


def test_help_says_what_happens_to_an_existing_output(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "usage: python -m bss.nets.import_adapnet [-h] --dataset {cs,sn,sun} --out OUT [--force] source" in help_text
    assert "An existing <out>/seg.pt is kept and the import fails, unless --force replaces it" in help_text


# --- what cannot be imported ------------------------------------------------------------------------------------

def test_a_wrong_dataset_says_expected_and_got(release, tmp_path):
    zip_path, _ = release
    with pytest.raises(CheckpointError, match=re.escape(
            f"{SCOPE}/conv78/weights: the checkpoint has 12 outputs (void + 11 classes, shape (1, 1, 256, 12)); "
            "--dataset sn expects 21 (void + 20 classes); it fits --dataset cs")):
        main([str(zip_path), "--dataset", "sn", "--out", str(tmp_path)])
    assert not (tmp_path / "seg.pt").exists()


def test_a_missing_variable_is_one_line_naming_it(reference, tmp_path, capsys, monkeypatch):
    _, tensors = reference
    prefix = tmp_path / "ckpt" / PREFIX
    write_checkpoint(prefix, {k: v for k, v in tensors.items() if k != f"{SCOPE}/conv57/BatchNorm/gamma"})
    monkeypatch.setattr(sys, "argv", ["import_adapnet", str(prefix), "--dataset", "cs", "--out", str(tmp_path)])
    assert run_main(main) == 1
    assert capsys.readouterr().err == (f"import_adapnet: {SCOPE}/conv57/BatchNorm/gamma: missing from the checkpoint "
                                       "(1 of the public AdapNet++'s 388 variables are)\n")
    assert not (tmp_path / "seg.pt").exists()


def test_a_variable_without_a_place_is_named(tmp_path):
    prefix = tmp_path / PREFIX
    write_checkpoint(prefix, {f"{SCOPE}/conv57/biases": np.zeros(256, np.float32)})
    with pytest.raises(CheckpointError, match=f"^{SCOPE}/conv57/biases: no variable of the public AdapNet"):
        main([f"{prefix}.index", "--dataset", "cs", "--out", str(tmp_path)])


def test_a_truncated_data_file_names_it(tmp_path):
    prefix = tmp_path / RELEASE / PREFIX
    write_checkpoint(prefix, {f"{SCOPE}/conv0/BatchNorm/beta": np.zeros(3, np.float32)})
    data = tmp_path / RELEASE / f"{PREFIX}.data-00000-of-00001"
    data.write_bytes(data.read_bytes()[:-1])
    with pytest.raises(TFCheckpointError, match=re.escape(f"{data}: variable '{SCOPE}/conv0/BatchNorm/beta' needs "
                                                          "bytes [0, 12), the file has 11: truncated data shard")):
        main([str(tmp_path / RELEASE), "--dataset", "cs", "--out", str(tmp_path / "out")])


def test_a_zip_without_a_checkpoint_says_what_it_holds(tmp_path):
    zip_path = tmp_path / "images.zip"
    with zipfile.ZipFile(zip_path, "w") as archive:
        archive.writestr("readme.txt", "not a model")
        archive.writestr("__MACOSX/run/._model.ckpt.index", "a resource fork")
        archive.writestr("images/city2.png", b"png")
    with pytest.raises(CheckpointError, match=re.escape(f"{zip_path}: holds no TensorFlow checkpoint (expected a "
                                                        "folder with a 'checkpoint' file or a *.index file")) as info:
        main([str(zip_path), "--dataset", "cs", "--out", str(tmp_path / "out")])
    assert str(info.value).endswith("it holds: readme.txt, images/city2.png")


def test_a_file_that_is_not_a_zip_or_no_file_says_so(tmp_path):
    fake = tmp_path / "adapnet++_sun_rgb.zip"
    fake.write_bytes(b"<html>404 Not Found</html>")
    with pytest.raises(CheckpointError, match=re.escape(f"{fake}: not a readable zip archive (File is not a zip")):
        main([str(fake), "--dataset", "sun", "--out", str(tmp_path / "out")])
    with pytest.raises(FileNotFoundError, match=re.escape(f"{tmp_path / 'gone.zip'}: no such file")):
        main([str(tmp_path / "gone.zip"), "--dataset", "sun", "--out", str(tmp_path / "out")])
