"""Faults and bad inputs: what a user gets for a damaged shard, a mis-sized Cityscapes image, a full disk, a
killed prepare, and a failing stage (one line, no traceback). Resume-state faults are in test_loop.py."""
from __future__ import annotations

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import psutil
import pytest

from bss import io
from bss.config import DatasetConfig
from bss.data import cityscapes, snippets
from bss.data.realio import DatasetError
from bss.data.snippets import PreparedDataError, PreparedSplit, read_manifest, write_prepared
from bss.data.sources import SOURCES
from conftest import make_prepared, write_params
from fixtures_real import CS_SIZE, flat_rgb, write_cityscapes, write_png

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def read_all(folder: Path) -> int:
    """Read every item of every split (the way training does); returns the item count."""
    n = 0
    for split in read_manifest(folder)["splits"]:
        data = PreparedSplit(folder, split)
        for i in range(len(data)):
            data[i]
            n += 1
    return n


# ------------------------------------------------------------------------------------------------ bss.io
def test_write_json_keeps_the_bytes_and_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "m.json"
    io.write_json(path, {"b": 1, "a": [1.5, "x"], "p": Path("p")})
    assert path.read_bytes() == b'{\n  "a": [\n    1.5,\n    "x"\n  ],\n  "b": 1,\n  "p": "p"\n}\n'

    def fills_the_disk(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(io.DiskFullError, match=rf"{path}: the disk is full") as caught:
        io.atomic_write(path, fills_the_disk)
    assert caught.value.errno == errno.ENOSPC
    assert io.read_json(path) == {"a": [1.5, "x"], "b": 1, "p": "p"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]  # no temporary file left behind


def test_read_json_names_a_missing_or_corrupt_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=rf"{tmp_path / 'no.json'}: no such metrics file"):
        io.read_json(tmp_path / "no.json", "metrics file")
    (tmp_path / "bad.json").write_text('{"a": 1,')
    with pytest.raises(ValueError, match=r"bad.json: not a valid JSON file \(Expecting .* line 1 column 9\)"):
        io.read_json(tmp_path / "bad.json")


# ------------------------------------------------------------------------------------- damaged shards
@pytest.fixture
def prepared(tmp_path, tiny_data) -> Path:
    """A private copy of the tiny cs folder, to damage."""
    return Path(shutil.copytree(tiny_data("cs"), tmp_path / "cs"))


def test_truncated_shard_names_the_shard_and_the_stage_to_rerun(prepared):
    shard = prepared / "train_000.h5"
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    with pytest.raises(PreparedDataError, match=rf"{shard}: damaged prepared data .*rerun prepare_cs"):
        PreparedSplit(prepared, "train")


def test_damaged_bytes_in_one_item_name_the_shard_when_that_item_is_read(prepared):
    shard = prepared / "train_000.h5"
    with h5py.File(shard, "r") as f:
        chunk = f["images"].id.get_chunk_info(1)  # item 1's compressed image bytes
    raw = bytearray(shard.read_bytes())
    raw[chunk.byte_offset:chunk.byte_offset + chunk.size] = b"\xff" * chunk.size
    shard.write_bytes(bytes(raw))
    data = PreparedSplit(prepared, "train")
    assert data[0].images.shape == (1, 32, 64, 3)  # the other items still read
    with pytest.raises(PreparedDataError, match=rf"{shard}: damaged prepared data .*rerun prepare_cs"):
        data[1]


def storage_folder(folder: Path, storage: str) -> Path:
    """Three items of the synthetic cs world's train split (frames with depth and labels) in `storage`, two
    items a shard: item 2 of the split is item 0 of train_001.h5."""
    cfg = DatasetConfig(source="synthetic", root=None, height=32, width=64, seed=11, splits={"train": 3},
                        options={})
    classes, sources = SOURCES["synthetic"]("cs", cfg)
    write_prepared(folder, dataset="cs", source="synthetic", classes=classes, height=32, width=64, splits=sources,
                   workers=1, shard_size=2, progress=False, storage=storage)
    return folder


def stored_bytes(shard: Path, dataset: str, item: int) -> tuple[int, int]:
    """(file offset, length) of item's bytes of `dataset`: its gzip chunk, its contiguous row, or its first
    encoded frame (PNG or JPEG bytes, found in the file)."""
    with h5py.File(shard, "r") as f:
        data = f[dataset]
        if h5py.check_vlen_dtype(data.dtype) is not None:
            frame = data[item, 0].tobytes()
            return shard.read_bytes().index(frame), len(frame)
        if data.chunks:
            chunk = data.id.get_chunk_info(item)
            return chunk.byte_offset, chunk.size
        row = data.dtype.itemsize * int(np.prod(data.shape[1:]))
        return data.id.get_offset() + item * row, row


def change_8_bytes(shard: Path, offset: int, length: int) -> None:
    raw = bytearray(shard.read_bytes())
    middle = offset + length // 2 - 4
    raw[middle:middle + 8] = bytes(b ^ 0x5A for b in raw[middle:middle + 8])
    shard.write_bytes(bytes(raw))


@pytest.mark.parametrize("storage", ["jpeg", "png", "raw"])
def test_8_changed_bytes_of_a_stored_image_name_the_shard_the_item_and_the_field(tmp_path, storage):
    folder = storage_folder(tmp_path / "cs", storage)
    shard = folder / "train_001.h5"
    clean = PreparedSplit(folder, "train")
    first, before = clean[0].images, clean[2].images
    del clean  # closes its files: HDF5 would serve a file it holds open from its caches
    change_8_bytes(shard, *stored_bytes(shard, "images", 0))
    data = PreparedSplit(folder, "train")
    np.testing.assert_array_equal(data[0].images, first)  # the other shard reads as before
    if storage == "jpeg":  # the damaged JPEG still decodes, to other pixels: only its checksum tells
        with h5py.File(shard, "r") as f:
            damaged = snippets.layout.decode_image(f["images"][0, 0], (32, 64, 3))
        assert damaged.shape == (32, 64, 3) and (damaged != before[0]).any()
    cause = r"OSError: .*filter returned failure" if storage == "raw" else r"CRC-32 [0-9a-f]{8} of the stored bytes"
    with pytest.raises(PreparedDataError, match=rf"{shard}: damaged prepared data \(split 'train' item 2 \(item 0 "
                                                rf"of this shard\), field 'images': {cause}.*rerun prepare_cs"):
        data[2]
    assert data[1].images.shape == (1, 32, 64, 3)


def test_changed_bytes_of_an_uncompressed_field_are_caught_by_its_checksum(tmp_path):
    """intrinsics and poses are stored as plain arrays (no gzip to object): the checksum alone catches them."""
    folder = storage_folder(tmp_path / "cs", "raw")
    shard = folder / "train_000.h5"
    change_8_bytes(shard, *stored_bytes(shard, "intrinsics", 1))
    data = PreparedSplit(folder, "train")
    assert data[0].images.shape == (1, 32, 64, 3)
    message = (rf"{shard}: damaged prepared data \(split 'train' item 1 \(item 1 of this shard\), field "
               r"'intrinsics': CRC-32")
    with pytest.raises(PreparedDataError, match=message):
        data[1]
    with pytest.raises(PreparedDataError, match=message):  # also where fx is read without the images
        data.median_focal()


# ------------------------------------------------------------------------------------------ Cityscapes
def test_a_half_size_cityscapes_image_beside_full_size_ones_is_refused(tmp_path):
    root = write_cityscapes(tmp_path / "cs")
    h, w = CS_SIZE
    small = root / "leftImg8bit" / "train" / "bochum" / "bochum_000000_000313_leftImg8bit.png"
    write_png(small, flat_rgb(h // 2, w // 2, 90))  # same camera file, half the pixels
    cfg = DatasetConfig(source="cityscapes", root=str(root), height=16, width=32, seed=0, splits={"train": 2},
                        options={})
    _, splits = cityscapes.cityscapes_splits("cs", cfg)
    train = splits["train"]
    assert train.load(train.items[0]).intrinsics[0, 0] == pytest.approx(80.0 * 32 / 64)  # aachen: full size
    camera = root / "camera" / "train" / "bochum" / "bochum_000000_000313_camera.json"
    with pytest.raises(DatasetError, match=rf"{small}: image is 32x20, but its camera file {camera} is for 64x40 "
                                           r"images \(the size of .*aachen_000000_000019_leftImg8bit\.png"):
        train.load(train.items[1])


def test_downsampled_cityscapes_training_images_are_named_on_a_line_of_their_own(tmp_path):
    """Every training image (labeled and clip frames) at half size, val as released: the camera files (whose
    principal point (31.5, 19.5) is the middle of 64x40, not of 32x20) say the training images are the odd ones;
    the error is printed after the progress bar's line, not on it."""
    root = write_cityscapes(tmp_path / "cs")
    h, w = CS_SIZE
    for folder in ("leftImg8bit", "leftImg8bit_sequence"):
        for image in (root / folder / "train").glob("*/*.png"):
            write_png(image, flat_rgb(h // 2, w // 2, 90))
    params = write_params(tmp_path / "params.yaml", {"datasets.cs.source": "cityscapes", "datasets.cs.root": str(root),
                                                      "datasets.cs.options": {},
                                                      "datasets.cs.splits": {"train": 2, "test": 1}})  # 2 workers
    cmd = [sys.executable, "-m", "stages.prepare", "--dataset", "cs", "--params", str(params), "--out",
           str(tmp_path / "out"), "--workers", "2"]
    proc = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, timeout=120)  # bytes: "\r" stays "\r"
    assert proc.returncode == 1
    bar, newline, error = proc.stderr.decode().rpartition("\nprepare: ")  # the bar ended its line
    assert newline and all(line.startswith("prepare cs:") for line in bar.replace("\r", "\n").split("\n") if line)
    assert error.count("\n") == 1, proc.stderr  # and nothing after the error
    image = rf"{root}/leftImg8bit/train/(aachen/aachen_000000_000019|bochum/bochum_000000_000313)_leftImg8bit\.png"
    camera = rf"{root}/camera/train/\1_camera\.json"
    assert re.match(rf"{image}: image is 32x20, but its camera file {camera} is for 64x40 images \(the size of "
                    rf"{root}/leftImg8bit/val/frankfurt/frankfurt_000000_000294_leftImg8bit\.png", error), error
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------ full disk
def test_full_disk_during_prepare_names_the_shard_and_keeps_the_old_folder(tmp_path, monkeypatch):
    out = make_prepared(tmp_path / "cs", "cs", {"train": 2, "test": 2})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real_fill = snippets.writers._fill_shard

    def fill_then_run_out_of_space(path, *args):
        real_fill(path, *args)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(snippets.writers, "_fill_shard", fill_then_run_out_of_space)
    with pytest.raises(io.DiskFullError, match=r"cs.partial/\w+_000.h5: the disk is full"):
        make_prepared(out, "cs", {"train": 3, "test": 2})  # other items: every shard is written again
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in (tmp_path / "cs.partial").iterdir() if p.suffix == ".tmp"]


FSIZE_SCRIPT = textwrap.dedent("""
    import resource, signal, sys
    from pathlib import Path
    from bss.config import DatasetConfig
    from bss.data.snippets import write_prepared
    from bss.data.sources import SOURCES

    loads = []
    cfg = DatasetConfig(source="synthetic", root=None, height=32, width=64, seed=11, splits={"train": 20},
                        options={})
    classes, sources = SOURCES["synthetic"]("cs", cfg)
    src = sources["train"]

    def counted(ref):
        loads.append(ref)
        return src.load(ref)

    sources["train"] = type(src)(src.kind, src.items, counted)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG, as ENOSPC would
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), resource.RLIM_INFINITY))
    try:
        write_prepared(Path(sys.argv[1]), dataset="cs", source="synthetic", classes=classes, height=32, width=64,
                       splits=sources, workers=1, progress=False)
    except OSError as e:
        print(f"{len(loads)} loads; {type(e).__name__}: {e}")
""")


def test_a_failed_hdf5_write_stops_prepare_at_that_item(tmp_path):
    """A real failing write (the file-size limit) inside HDF5: the first item past the limit stops prepare."""
    proc = subprocess.run([sys.executable, "-c", FSIZE_SCRIPT, str(tmp_path / "cs"), "20000"], env=ENV,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    loads, _, message = proc.stdout.strip().partition(" loads; ")
    # 20 items of ~2.7 kB compressed each would need ~55 kB: the limit is reached within the first ten
    assert 1 <= int(loads) < 10, proc.stdout
    assert message.startswith(f"WriteError: {tmp_path / 'cs.partial' / 'train_000.h5'}: cannot be written "
                              "(File too large)"), message
    assert not (tmp_path / "cs").exists()


# ------------------------------------------------------------------------------------------ killed prepare
def test_sigkill_of_prepare_takes_its_workers_and_the_rerun_publishes_readable_data(tmp_path):
    splits = {"train": 40, "snippets": 12, "test": 30}
    params = write_params(tmp_path / "params.yaml", {"datasets.cs.splits": splits})
    out = tmp_path / "cs"
    cmd = [sys.executable, "-m", "stages.prepare", "--dataset", "cs", "--params", str(params), "--out", str(out),
           "--workers", "2"]
    proc = subprocess.Popen(cmd + ["--figure", str(tmp_path / "sheet.png")], cwd=ROOT, env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = tmp_path / "cs.partial"
    deadline = time.time() + 120
    workers: list[psutil.Process] = []
    while len(workers) < 2 or not any(p.suffix == ".tmp" for p in partial.glob("*")):  # mid-shard
        assert proc.poll() is None and time.time() < deadline, "prepare ended before it was killed"
        workers = psutil.Process(proc.pid).children()
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"workers outlived the killed prepare: {alive}"
    assert not out.exists()

    rerun = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert read_all(out) == sum(splits.values())
    assert not partial.exists() and not [p for p in out.iterdir() if p.suffix == ".tmp"]


def test_a_damaged_shard_left_in_partial_is_rendered_again(tmp_path):
    out = make_prepared(tmp_path / "cs", "cs", {"train": 2, "test": 2})
    expected = (out / "train_000.h5").read_bytes()
    partial = tmp_path / "cs.partial"
    partial.mkdir()
    (partial / "train_000.h5").write_bytes(expected[: len(expected) // 2])  # what an orphaned writer left
    shutil.copy(out / "test_000.h5", partial / "test_000.h5")
    make_prepared(out, "cs", {"train": 2, "test": 2})
    assert (out / "train_000.h5").read_bytes() == expected and read_all(out) == 4


# ------------------------------------------------------------------------------------------ killed torchrun
TORCHRUN = shutil.which("torchrun", path=str(Path(sys.executable).parent))


@pytest.mark.skipif(TORCHRUN is None, reason="torchrun missing")
def test_sigkill_of_torchrun_takes_its_workers_and_a_second_run_is_refused_while_they_live(tmp_path, tiny_data):
    """torchrun starts its workers in sessions of their own: without the parent-death signal (bss.launcher) a
    SIGKILL to the launcher's process group (as to `dvc repro`'s) left them training on into the resume state."""
    import re

    import torch

    from bss.train.resume_state import StateInUseError, claim_state, release_state
    from bss.train.runtime import Runtime

    params = write_params(tmp_path / "params.yaml", {"supervise.steps": 100_000})  # it is killed long before
    out, state = tmp_path / "supervise_cs", tmp_path / "supervise_cs.state"
    args = ["--dataset", "cs", "--data", str(tiny_data("cs")), "--imported", str(tmp_path / "imported"),
            "--out", str(out), "--live", str(tmp_path / "live"), "--params", str(params)]
    proc = subprocess.Popen([TORCHRUN, "--standalone", "--nproc_per_node=2", "-m", "stages.supervise", *args],
                            cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        workers: list[psutil.Process] = []
        while len(workers) < 2 or not (state / "last.pt").exists():  # both training, a checkpoint written
            assert proc.poll() is None and time.time() < deadline, "the torchrun stage ended before it was killed"
            workers = psutil.Process(proc.pid).children()
            time.sleep(0.05)
        holder = int((state / "lock").read_text())
        assert holder in {w.pid for w in workers}
        with pytest.raises(StateInUseError, match=re.escape(f"{state}: this stage's resume state is in use by "
                                                            f"another run (pid {holder}); let it finish or stop it")):
            claim_state(state, Runtime(torch.device("cpu")))  # what a second run of the stage does first
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    gone, alive = psutil.wait_procs(workers, timeout=20)
    for orphan in alive:  # not to leave them training on when this fails
        orphan.kill()
    assert not alive, f"torchrun workers outlived their launcher: {alive}"
    claim_state(state, Runtime(torch.device("cpu")))  # the kernel dropped the dead holder's lock
    assert int((state / "lock").read_text()) == os.getpid()
    release_state(state)


PDEATHSIG_SCRIPT = textwrap.dedent("""
    import ctypes, ctypes.util, sys
    from bss import launcher

    print(launcher.die_with_launcher())
    signal = ctypes.c_int(-1)
    ctypes.CDLL(ctypes.util.find_library("c")).prctl(2, ctypes.byref(signal))  # PR_GET_PDEATHSIG
    print(signal.value, flush=True)
    launcher._launcher = -1  # as if the launcher had died before the first call: the parent is another now
    launcher.die_with_launcher()
    print("still running")
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_torchrun_worker_gets_sigkill_when_its_launcher_dies_and_stops_when_it_has_died():
    worker = subprocess.run([sys.executable, "-c", PDEATHSIG_SCRIPT], env={**ENV, "TORCHELASTIC_RUN_ID": "t"},
                            capture_output=True, text=True, timeout=60)
    assert worker.returncode == 1 and worker.stdout.split() == ["True", str(int(signal.SIGKILL))], worker.stdout
    assert worker.stderr.strip() == "bss: the launcher that started this torchrun worker (pid -1) has ended; stopping"
    alone = subprocess.run([sys.executable, "-c", PDEATHSIG_SCRIPT], env=ENV, capture_output=True, text=True,
                           timeout=60)  # one process outside torchrun: left as it was
    assert alone.returncode == 0 and alone.stdout.split() == ["False", "0", "still", "running"]


# ------------------------------------------------------------------------------------------ stage errors
@pytest.mark.parametrize("stage, args", [
    ("supervise", ["--dataset", "cs", "--data", "{tmp}/absent", "--imported", "{tmp}/i", "--out", "{tmp}/m", "--live", "{tmp}/l"]),
    ("evaluate", ["--exp", "nope", "--data", "{tmp}/d", "--sup", "{tmp}/s", "--boot", "{tmp}/b", "--out", "{tmp}/e",
                  "--figures", "{tmp}/f", "--metrics", "{tmp}/m.json"]),
])
def test_a_failing_stage_prints_one_line_and_exits_non_zero(tmp_path, stage, args):
    params = write_params(tmp_path / "params.yaml")
    cmd = [sys.executable, "-m", f"stages.{stage}", *(a.format(tmp=tmp_path) for a in args), "--params", str(params)]
    proc = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{stage}: "), proc.stderr
    traced = subprocess.run(cmd, cwd=ROOT, env={**ENV, "BSS_TRACEBACK": "1"}, capture_output=True, text=True,
                            timeout=120)
    assert traced.returncode == 1 and "Traceback (most recent call last)" in traced.stderr
