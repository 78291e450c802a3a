"""stages/prepare.py: params -> prepared folder + contact sheet; determinism, clear errors, atomic resume."""
from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from bss.data import synthetic
from bss.data.snippets import FORMAT_VERSION, PreparedSplit
from stages import prepare


def _run(params, out, ds="k", figure=None, workers=1):
    argv = ["--dataset", ds, "--params", str(params), "--out", str(out), "--workers", str(workers)]
    return prepare.main(argv + (["--figure", str(figure)] if figure else []))


def test_prepare_writes_manifest_figure_and_is_byte_identical(tmp_path, tiny_params):
    params = tiny_params({"datasets.k.splits": {"snippets": 3, "test": 2, "odom_09": 4}})
    out, fig = tmp_path / "data" / "k", tmp_path / "figs" / "prepared_k.png"
    assert _run(params, out, figure=fig) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["source"] == "synthetic" and manifest["dataset"] == "k" and manifest["resolution"] == [32, 96]
    assert len(manifest["classes"]) == 11 and manifest["format_version"] == FORMAT_VERSION
    assert {k: (v["kind"], v["count"], v["frames"]) for k, v in manifest["splits"].items()} == {
        "snippets": ("snippets", 3, 3), "test": ("frames", 2, 1), "odom_09": ("sequence", 4, 1)}
    assert fig.stat().st_size > 10_000 and not list(fig.parent.glob("*.tmp*"))
    odom = PreparedSplit(out, "odom_09")
    assert odom[3].poses.shape == (1, 4, 4) and odom[3].labels is None
    test = PreparedSplit(out, "test")[1]
    assert test.labels.shape == (1, 32, 96) and test.depth.shape == (1, 32, 96)
    _run(params, tmp_path / "again", workers=2)  # worker processes change nothing
    for p in out.iterdir():
        assert p.read_bytes() == (tmp_path / "again" / p.name).read_bytes(), p.name


@pytest.mark.parametrize("override, message", [
    ({"datasets.k.options": {"world": "mars"}}, r"datasets\.k: unknown synthetic world 'mars'"),
    ({"datasets.k.splits": {"snippets": 0}}, r"datasets\.k\.splits\.snippets"),
    ({"datasets.k.splits": {"validation": 2}}, r"datasets\.k\.splits: unknown split 'validation'"),
    ({"datasets.k.options": {"fps": 3}}, r"datasets\.k\.options: unknown keys \['fps'\]"),
    ({"datasets.sn.splits": {"train": 2, "odom_09": 2}}, r"datasets\.sn\.splits: unknown split 'odom_09'"),
])
def test_bad_params_give_one_clear_error(tmp_path, tiny_params, override, message):
    params = tiny_params(override)
    ds = "sn" if "sn" in next(iter(override)) else "k"
    with pytest.raises(SystemExit, match=message):
        _run(params, tmp_path / "out", ds)
    assert not (tmp_path / "out").exists()


def test_unknown_dataset(tmp_path, tiny_params):
    with pytest.raises(SystemExit, match="no datasets.mars"):
        _run(tiny_params(), tmp_path / "out", "mars")


def test_interrupted_prepare_leaves_no_output_and_resumes(tmp_path, tiny_params, monkeypatch):
    params = tiny_params({"datasets.sn.splits": {"train": 3, "test": 2}})
    out = tmp_path / "sn"
    real = synthetic.render_item
    calls = []

    @functools.wraps(real)  # same name, so the shard keys match those of a normal run
    def crashing(spec, ref):
        calls.append(ref)
        if ref[0] == "test":
            raise KeyboardInterrupt("simulated interruption")
        return real(spec, ref)

    monkeypatch.setattr(synthetic, "render_item", crashing)
    with pytest.raises(KeyboardInterrupt):
        _run(params, out, "sn")
    assert not out.exists() and (tmp_path / "sn.partial" / "train_000.h5").exists()
    calls.clear()
    monkeypatch.setattr(synthetic, "render_item", functools.wraps(real)(lambda spec, ref: calls.append(ref) or
                                                                         real(spec, ref)))
    _run(params, out, "sn")
    assert not (tmp_path / "sn.partial").exists()
    assert calls and all(r[0] == "test" for r in calls)  # the finished train shard is reused
    _run(params, tmp_path / "clean", "sn")
    for p in out.iterdir():
        assert p.read_bytes() == (tmp_path / "clean" / p.name).read_bytes(), p.name
    assert np.isin(PreparedSplit(out, "test")[0].labels, list(range(20)) + [255]).all()
