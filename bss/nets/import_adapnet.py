"""Import a public AdapNet++ TensorFlow checkpoint (DeepSceneSeg/AdapNet-pp's release) as a bss checkpoint.

  python -m bss.nets.import_adapnet adapnet++_cityscapes_rgb.zip --dataset cs --out models/public_cs

SOURCE is the release zip as the public README links it (a folder holding a TF checkpoint; its files are
extracted to a temporary folder, removed afterwards), an extracted folder, or a checkpoint prefix
(`.../model.ckpt-150000`, or its .index). Writes <out>/seg.pt (bss.nets.save_model, arch adapnet, cfg variant
public): the `public` variant (bss.nets.adapnet_public) with the dataset's classes, void + C outputs, extra
{variant, dataset, classes, tf_scope: the variable scope its names were under (resnet_v1_50, the public code's
until 2019-03-04, or resnet_v2_50 since: both load), source: the SOURCE's file name, sha256: {file name: sha256}
of the zip, or of the .index and data files}. Its cfg's dropout is the public code's (keep_prob 0.3 on res5c),
the one its weights trained with; every stage that builds a network from it passes models.adapnet.dropout
instead (bss.nets.load_model's cfg). An existing <out>/seg.pt is kept and the import fails, unless --force replaces it; the
file is written to a temporary name and renamed, so a failed import leaves no partial file.
"""
from __future__ import annotations

import argparse
import posixpath
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np
from torch import nn

from bss.data.classes import CLASSES
from bss.io import file_sha256
from bss.nets import CheckpointError, build_model, save_model
from bss.nets.adapnet_public import PUBLIC_DROPOUT
from bss.nets.adapnet_public_variables import (CLASS_SCOPES, checkpoint_scope, is_ignored, load_public_variables,
                                               public_variables)
from bss.nets.tf_checkpoint import checkpoint_files, read_checkpoint

DATASETS = ("cs", "sn", "sun")  # the public releases with the project's classes: void + 11, 20 and 37
OUTPUT_NAME = "seg.pt"
OUTPUTS_LAYER = CLASS_SCOPES[0]  # its kernel, (1, 1, 256, void + C), is where the class count shows
ZIP_JUNK = ("__MACOSX/",)  # resource forks that macOS's archiver adds beside each file


def _zip_checkpoint_folder(zip_path: Path, names: list[str]) -> str:
    """The folder inside the zip (a member-name prefix, '' for the top) that holds its TF checkpoint."""
    names = [n for n in names if not n.startswith(ZIP_JUNK)]
    folders = sorted({posixpath.dirname(n) for n in names
                      if n.endswith(".index") or posixpath.basename(n) == "checkpoint"})
    if not folders:
        shown = ", ".join(names[:5]) + (f", ... ({len(names)} entries)" if len(names) > 5 else "")
        raise CheckpointError(f"{zip_path}: holds no TensorFlow checkpoint (expected a folder with a 'checkpoint' "
                              f"file or a *.index file, as the public AdapNet++ releases); it holds: "
                              f"{shown or 'nothing'}")
    if len(folders) > 1:
        raise CheckpointError(f"{zip_path}: holds TensorFlow checkpoints in {len(folders)} folders "
                              f"({', '.join(f or '.' for f in folders)}); expected one")
    return folders[0]


def extract_checkpoint(zip_path: Path, into: Path) -> Path:
    """Extract the files of the zip's checkpoint folder into `into`; returns the extracted folder."""
    if not zip_path.is_file():
        raise FileNotFoundError(f"{zip_path}: no such file (expected a public AdapNet++ release zip)")
    try:
        with zipfile.ZipFile(zip_path) as archive:
            folder = _zip_checkpoint_folder(zip_path, archive.namelist())
            members = [n for n in archive.namelist() if posixpath.dirname(n) == folder and not n.endswith("/")]
            # zipfile drops '..' and leading '/' from member names, so nothing lands outside `into`.
            extracted = [Path(archive.extract(member, into)) for member in members]
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise CheckpointError(f"{zip_path}: not a readable zip archive ({exc})") from None
    return extracted[0].parent


def is_zip(path: Path) -> bool:
    """Whether SOURCE names a zip archive (by its suffix, or by its bytes when it has another)."""
    return path.suffix.lower() == ".zip" or (path.is_file() and zipfile.is_zipfile(path))


def read_source(source: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The TF variables of SOURCE (a release zip, a folder or a prefix) and {file name: sha256} of what was read:
    the zip itself, or the checkpoint's .index and data files."""
    if is_zip(source):
        with tempfile.TemporaryDirectory(prefix="bss-import-adapnet-") as tmp:
            tensors = read_checkpoint(extract_checkpoint(source, Path(tmp)))
        return tensors, {source.name: file_sha256(source)}
    tensors = read_checkpoint(source)
    return tensors, {path.name: file_sha256(path) for path in checkpoint_files(source)}


def check_class_count(tensors: dict[str, np.ndarray], dataset: str, scope: str) -> None:
    """Raise CheckpointError when the checkpoint's outputs (its variables under `scope`) are not void + the classes
    of `dataset`; a missing or malformed output layer is left for load_public_variables to name."""
    name = f"{scope}/{OUTPUTS_LAYER}/weights"
    kernel = tensors.get(name)
    if kernel is None or kernel.ndim != 4:
        return
    outputs, expected = kernel.shape[-1], len(CLASSES[dataset]) + 1
    if outputs != expected:
        fits = [ds for ds in DATASETS if len(CLASSES[ds]) + 1 == outputs]
        hint = f"; it fits --dataset {fits[0]}" if fits else ""
        raise CheckpointError(f"{name}: the checkpoint has {outputs} outputs (void + {outputs - 1} "
                              f"classes, shape {kernel.shape}); --dataset {dataset} expects {expected} (void + "
                              f"{expected - 1} classes){hint}")


def public_model(tensors: dict[str, np.ndarray], dataset: str, scope: str) -> tuple[nn.Module, dict]:
    """The `public` AdapNet++ for `dataset`, its every tensor set from the TF variables under `scope`; and its cfg
    (with the public code's dropout: module docstring)."""
    check_class_count(tensors, dataset, scope)
    cfg = {"num_classes": len(CLASSES[dataset]), "width": 1.0, "dropout": PUBLIC_DROPOUT, "variant": "public"}
    model = build_model("adapnet", **cfg)
    load_public_variables(model, tensors)
    return model, cfg


def import_adapnet(source: Path, dataset: str, out: Path, force: bool = False) -> str:
    """Import SOURCE (module docstring) into `out`/seg.pt; returns the summary line."""
    if dataset not in DATASETS:
        raise ValueError(f"dataset: expected one of {list(DATASETS)}, got {dataset!r}")
    target = out / OUTPUT_NAME
    if target.exists() and not force:
        raise FileExistsError(f"{target}: exists; kept (pass --force to replace it)")
    tensors, sha256 = read_source(source)
    try:
        scope = checkpoint_scope(tensors)
    except CheckpointError as exc:
        raise CheckpointError(f"{source}: {exc}") from None
    model, cfg = public_model(tensors, dataset, scope)
    extra = {"variant": "public", "dataset": dataset, "classes": list(CLASSES[dataset]), "tf_scope": scope,
             "source": source.name, "sha256": sha256}
    save_model(target, model, "adapnet", cfg, extra)
    ignored = sum(map(is_ignored, tensors))
    parameters = sum(p.numel() for p in model.parameters())
    return (f"{target}: {len(tensors)} variables read from {source.name} ({ignored} optimizer slots and bookkeeping "
            f"ignored), {len(public_variables(model, scope))} tensors set from scope {scope} ({parameters:,} "
            f"parameters), classes: void + {cfg['num_classes']} of {dataset} (void dropped in forward)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bss.nets.import_adapnet", description=__doc__.splitlines()[0],
                                     epilog=__doc__.split("\n\n", 2)[2],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path, help="release zip, extracted folder, or checkpoint prefix")
    parser.add_argument("--dataset", required=True, choices=DATASETS,
                        help="the checkpoint's dataset: cs (void + 11 classes), sn (void + 20), sun (void + 37)")
    parser.add_argument("--out", required=True, type=Path, help="output folder for seg.pt")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing <out>/seg.pt (without it, the import fails and keeps the file)")
    args = parser.parse_args(argv)
    print(import_adapnet(args.source, args.dataset, args.out, args.force))


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
