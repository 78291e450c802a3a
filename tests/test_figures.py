"""Figures: they are written, have the size figure_size promises, and mark what their captions say."""
import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from bss.data.classes import CLASSES, VOID
from bss.report import figures


def _size(path):
    with Image.open(path) as img:
        return img.size


def _expected(rows, cols, aspect, extra=0.0):
    w, h = figures.figure_size(rows, cols, aspect, extra)
    return round(w * figures.DPI), round(h * figures.DPI)


def test_change_map_marks_fixed_green_broke_red_and_leaves_void():
    image = np.full((1, 4, 3), 200, np.uint8)
    gt = np.array([[1, 1, 2, VOID]])
    sup = np.array([[0, 1, 2, 0]])
    boot = np.array([[1, 0, 2, 1]])
    out = figures.change_map(image, gt, sup, boot)
    assert tuple(out[0, 0]) == figures.FIXED and tuple(out[0, 1]) == figures.BROKE
    assert tuple(out[0, 2]) == tuple(out[0, 3]) == (70, 70, 70)  # unchanged and void: dimmed input


def test_colorize_void_black_other_grey():
    colours = figures.palette("cs")
    out = figures.colorize(np.array([[0, VOID, 11]]), colours)
    assert tuple(out[0, 0]) == tuple(colours[0]) and tuple(out[0, 1]) == (0, 0, 0)
    assert tuple(out[0, 2]) == figures.OTHER_COLOUR
    assert figures.palette("sun").shape == (37, 3) and figures.palette("sn").shape == (20, 3)


def test_qualitative_grid_size_and_marks(tmp_path):
    gen = np.random.default_rng(0)
    images = [gen.integers(0, 255, (32, 64, 3), dtype=np.uint8) for _ in range(2)]
    gts = [gen.integers(0, 11, (32, 64)) for _ in range(2)]
    sups = [g.copy() for g in gts]
    boots = [g.copy() for g in gts]
    sups[0][:, :32] = (gts[0][:, :32] + 1) % 11  # left half fixed by the bootstrap
    boots[1][:, 32:] = (gts[1][:, 32:] + 1) % 11  # right half broken
    path = tmp_path / "q.png"
    figures.qualitative_grid(images, gts, sups, boots, ("c",) * 11, figures.palette("cs"), path, "test")
    assert _size(path) == _expected(2, 5, 0.5, figures.legend_height(11 + 4))
    pixels = np.asarray(Image.open(path).convert("RGB")).reshape(-1, 3)
    assert (pixels == figures.FIXED).all(axis=1).sum() > 100
    assert (pixels == figures.BROKE).all(axis=1).sum() > 100
    with pytest.raises(ValueError, match="equally long"):
        figures.qualitative_grid(images, gts[:1], sups, boots, ("c",) * 11, figures.palette("cs"), path, "t")


def test_depth_grid_size(tmp_path):
    images = [np.zeros((32, 96, 3), np.uint8)] * 3
    gt = [np.linspace(1, 50, 40 * 120).reshape(40, 120), np.zeros((40, 120)), None]  # sizes may differ
    preds = {"supervised": [np.full((32, 96), 5.0)] * 3, "bootstrapped": [np.full((32, 96), 4.0)] * 3}
    path = tmp_path / "d.png"
    figures.depth_grid(images, gt, preds, path, "depth")
    assert _size(path) == _expected(3, 4, 32 / 96)


def test_training_curves_from_dvclive_tsv(tmp_path):
    metrics = tmp_path / "live" / "plots" / "metrics"
    (metrics / "train").mkdir(parents=True)
    for name in ("train/loss", "train/photometric", "lr"):  # dvclive 3.x: step and the value
        rows = "\n".join(f"{s}\t{1.0 / (s + 1)}" for s in range(10))
        (metrics / f"{name}.tsv").write_text(f"step\t{name.split('/')[-1]}\n{rows}\n")
    rows = "\n".join(f"{1700000000 + s}\t{s}\t{s}" for s in range(10))  # older dvclive adds a timestamp
    (metrics / "miou.tsv").write_text(f"timestamp\tstep\tmiou\n{rows}\n")
    path = tmp_path / "curves.png"
    figures.plot_training_curves(tmp_path / "live", path)
    width, height = figures.CURVE_COLS * figures.CURVE_W_IN, 2 * figures.CURVE_H_IN + figures.TITLE_IN
    assert _size(path) == (round(width * figures.DPI), round(height * figures.DPI))
    steps, values, name = figures.read_dvclive_tsv(metrics / "lr.tsv")
    assert name == "lr" and steps.tolist() == list(range(10)) and values[1] == 0.5
    with pytest.raises(ValueError, match="no dvclive metric files"):
        figures.plot_training_curves(tmp_path / "empty", path)


def test_contact_sheet_draws_the_dataset_palette_and_captions_missing_panels(tiny_data, tmp_path, monkeypatch):
    from bss.data.snippets import PreparedSplit

    closed = []  # contact_sheet closes its figure after saving; keep it to look at its panels
    monkeypatch.setattr(plt, "close", closed.append)
    data = tiny_data("k", splits={"snippets": 1, "test": 1, "odom_09": 2})
    path = tmp_path / "prepared_k.png"
    figures.contact_sheet(data, path)
    assert path.stat().st_size > 10_000 and not list(tmp_path.glob(".*.tmp"))
    axes = np.asarray(closed[0].axes).reshape(-1, 3)
    captions = {row[0].get_ylabel(): [" ".join(t.get_text() for t in ax.texts) for ax in row] for row in axes}
    assert sorted(captions) == ["odom_09[0] t0", "odom_09[1] t0", "snippets[0] t0", "snippets[0] t1",
                                "snippets[0] t2", "test[0] t0"]
    for title, row in captions.items():  # only the labeled test split has depth and labels to draw
        assert row == (["", "", ""] if title.startswith("test") else ["", "no depth", "no labels"]), title
    test_row = next(row for row in axes if row[0].get_ylabel() == "test[0] t0")
    sample = PreparedSplit(data, "test")[0]
    drawn = test_row[2].get_images()[0].get_array()
    assert np.array_equal(drawn, figures.colorize(sample.labels[0], figures.palette("k")))
    assert {h.get_label() for h in closed[0].legends[0].legend_handles} <= set(CLASSES["k"])


def test_palette_of_a_class_list_is_its_datasets_or_one_colour_per_class():
    assert np.array_equal(figures.palette_of(CLASSES["k"]), figures.palette("cs"))
    assert np.array_equal(figures.palette_of(list(CLASSES["sun"])), figures.palette("sun"))
    own = figures.palette_of(["road", "car", "tree"])  # a user's own list: tab20's first three
    assert own.tolist() == [[31, 119, 180], [174, 199, 232], [255, 127, 14]]
    assert len({tuple(c) for c in figures.palette_of([str(i) for i in range(60)])}) == 60
    assert figures.palette_of(None).shape == (0, 3)


def test_heldout_grid_size_and_changed_pixels(tmp_path):
    gen = np.random.default_rng(0)
    images = [gen.integers(0, 255, (32, 64, 3), dtype=np.uint8) for _ in range(2)]
    sups = [gen.integers(0, 3, (32, 64)) for _ in range(2)]
    boots = [s.copy() for s in sups]
    boots[0][:, :20] = (sups[0][:, :20] + 1) % 3  # stage 2 relabelled the left 20 columns of the first image
    depths = [np.linspace(1, 20, 32 * 64).reshape(32, 64)] * 2
    path, classes = tmp_path / "h.png", ("a", "b", "c")
    figures.heldout_grid(images, sups, boots, depths, depths, classes, figures.palette_of(classes), path, "t")
    assert _size(path) == _expected(2, 6, 0.5, figures.legend_height(3 + 1))
    pixels = np.asarray(Image.open(path).convert("RGB")).reshape(-1, 3)
    assert (pixels == figures.CHANGED).all(axis=1).sum() > 20 * 32  # the panel is drawn larger than 64 px wide
    with pytest.raises(ValueError, match="equally long"):
        figures.heldout_grid(images, sups[:1], boots, depths, depths, classes, figures.palette_of(classes), path, "t")
